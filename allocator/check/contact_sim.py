"""Closed loop with grasps that can slip: MuJoCo steps the team with its own contacts.

`allocator.check.simulate.simulate` comes here when some grasp of the scenario has a
contact (``point`` or ``soft``). The model is :mod:`allocator.check.contact_model`'s: a
pad on each such arm's end effector pressing on the object's box, MuJoCo's elliptic
friction cone, the other grasps welds. The plan, the feed-forward and the control law
are those of :mod:`allocator.check.simulate` (`feed_forward`, its `_Plan` and `_Team`):

    τ_i = clip(τ'_i + J_iᵀ h_i + K_p (q_i^d − q_i) + K_d (q̇_i^d − q̇_i), drive range),

with h_i the method's allocation at the nominal load (for ``P5_qp`` the torque-minimal
QP with the contact rows, which presses with its internal force). ``friction_margin`` m
plans that allocation on narrowed cones, μ (1 − m) and γ (1 − m) (`narrowed`), while
MuJoCo's contacts keep μ and γ: a torque-minimal allocation lies on the boundary of the
cones it needs (‖f_t‖ = μ f_n), and a margin keeps it off. The methods without contact
rows (the paper's K0/K1 rules) do not read it. The physics is
MuJoCo's own: ``mj_step`` with the model's integrator (implicit-fast Euler) at a step h
of at most `ContactSettings.timestep`, the law evaluated at the start of every step and
held over it. No force holds a grasp but the contact's: a pad that is pushed outside its
friction cone slides, one that is pulled comes off.

Measured per plan sample and per contact arm: the slip, the tangential displacement
since t = 0 of the pad's contact point (the end effector's grasp site) on the face, in
the object frame, ‖(I − n nᵀ) (p(t) − p(0))‖ [m]; the normal force f_n [N]
(``mj_contactForce``, summed over the pad's active contacts); the share of the cone
used, ‖f_t‖ / (μ f_n); the pad's separation from the face (``mj_geomDistance``, < 0:
penetration) and whether the contact is held: the pad is less than `HOLD_GAP` off the
face. A contact is lost at the first step that starts with its pad further off. A pad
that carries nothing (P5 may give an arm no load) hovers on the face with sub-µm bounces
and counts as held. The object's errors, the utilisations and
the saturated time are `simulate`'s.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import mujoco
import numpy as np

from ..arms.model import ArmModel
from ..drives import range_use
from ..errors import AllocatorError, ScenarioError
from ..progress import progress_bar
from ..sample import Samples
from ..scene.scenario import Scenario
from ..scene.trajectory import object_motion
from .closed_loop import (
    DEFAULT_METHOD,
    DEFAULT_STEP,
    FeedForward,
    Gains,
    SimulationResult,
    _Plan,
    _Team,
    check_method,
    feed_forward,
    plan_run,
)
from .contact_model import ContactSettings, ContactTeam, build_contact_model
from .validate import set_state

DEFAULT_FRICTION_MARGIN = 0.0  # the certified allocation as it is
DEFAULT_GRIP = 0.0  # [N]
SLIP_LIMIT = 1e-4  # [m] the slip the summary judges a contact by (0.1 mm)
HOLD_GAP = 1e-5  # [m] a pad further off its face than this has lost its contact (10 µm)


@dataclass(frozen=True, kw_only=True)
class ContactSimulationResult(SimulationResult):
    """A run with contacts: `SimulationResult` and its contacts' figures.

    Per sample and per contact arm (C of them):

    Attributes:
        contact_names: the contact arms' names.
        slip: (S, C) tangential displacement of the contact point on the face [m].
        normal_force: (S, C) f_n [N] (0 where the contact is not held).
        cone_use: (S, C) ‖f_t‖ / (μ f_n) (nan where f_n = 0).
        separation: (S, C) the pad's distance from the face [m] (< 0: penetration).
        held: (S, C) bool, separation < `HOLD_GAP`.
        lost_at: per contact arm, the first time [s] a step started without its contact,
            None if never.
        friction_margin: the share of μ and γ the feed-forward's cones were narrowed by.
        grip: the least normal force the feed-forward's allocation asked of a contact [N].
    """

    contact_names: tuple[str, ...]
    slip: np.ndarray
    normal_force: np.ndarray
    cone_use: np.ndarray
    separation: np.ndarray
    held: np.ndarray
    lost_at: tuple[float | None, ...]
    friction_margin: float = 0.0
    grip: float = 0.0

    @property
    def peak_slip(self) -> float:
        """The largest slip of any contact [m]."""
        return float(self.slip.max()) if self.slip.size else 0.0

    def columns(self) -> dict[str, np.ndarray]:
        """`SimulationResult.columns` and, per contact arm, its five columns.

        ``slip_<arm>`` [m], ``normal_force_<arm>`` [N], ``cone_use_<arm>``,
        ``separation_<arm>`` [m], ``held_<arm>`` (1 or 0).
        """
        out = super().columns()
        for j, a in enumerate(self.contact_names):
            out[f"slip_{a}"] = self.slip[:, j]
            out[f"normal_force_{a}"] = self.normal_force[:, j]
            out[f"cone_use_{a}"] = self.cone_use[:, j]
            out[f"separation_{a}"] = self.separation[:, j]
            out[f"held_{a}"] = self.held[:, j].astype(float)
        return out

    def slip_summary(self) -> str:
        """One line: the largest slip, where and when, and which contacts were lost."""
        k, j = np.unravel_index(int(np.argmax(self.slip)), self.slip.shape)
        line = (f"largest slip {self.peak_slip * 1e3:.4g} mm at {self.contact_names[j]}, "
                f"t = {self.t[k]:.2f} s (judged against {SLIP_LIMIT * 1e3:g} mm"
                + (f"; feed-forward on cones narrowed by {self.friction_margin:g}"
                   if self.friction_margin else "")
                + (f"; feed-forward gripping with at least {self.grip:g} N" if self.grip
                   else "") + ")")
        lost = [f"{a} lost its contact at t = {t:.4f} s"
                for a, t in zip(self.contact_names, self.lost_at, strict=True) if t is not None]
        return line + ("; " + "; ".join(lost) if lost else "; every contact held")

    def summary(self) -> str:
        """`SimulationResult.summary` and the slip line."""
        return super().summary() + "\n" + self.slip_summary()


class _ContactTeam(_Team):
    """`_Team` stepped by MuJoCo with its contacts; measures slip, normal force, hold."""

    def __init__(self, contacts: ContactTeam, plan: _Plan, gains: Gains,
                 drives: list) -> None:
        super().__init__(contacts.team, plan, gains, drives)
        self.contacts = contacts
        self.ee = [self.m.site(f"{self.team.arm_names[i]}/grasp").id
                   for i in contacts.contact_arms]
        self.origin = np.zeros((len(self.ee), 3))
        self.lost_at: list[float | None] = [None] * len(self.ee)

    def points(self) -> np.ndarray:
        """(C, 3) the pads' contact points (grasp sites) in the object frame [m]."""
        d, o = self.data, self.team.object_qpos
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, d.qpos[o + 3:o + 7] / np.linalg.norm(d.qpos[o + 3:o + 7]))
        return (d.site_xpos[self.ee] - d.qpos[o:o + 3]) @ R.reshape(3, 3)

    def separation(self) -> np.ndarray:
        """(C,) each pad's signed distance from the box at the positions in data [m]."""
        c = self.contacts
        return np.array([mujoco.mj_geomDistance(self.m, self.data, g, c.box_geom, 1.0, None)
                         for g in c.pad_geoms])

    def forces(self) -> tuple[np.ndarray, np.ndarray]:
        """Per contact arm: f_n and ‖f_t‖ [N] of its active contacts in data."""
        m, d, c = self.m, self.data, self.contacts
        fn, ft = np.zeros(len(self.ee)), np.zeros(len(self.ee))
        f = np.zeros(6)
        for n in range(d.ncon):
            con = d.contact[n]
            if con.efc_address < 0 or c.box_geom not in con.geom:
                continue
            for j, g in enumerate(c.pad_geoms):
                if g in con.geom:
                    mujoco.mj_contactForce(m, d, n, f)
                    fn[j] += f[0]
                    ft[j] = math.hypot(ft[j], math.hypot(f[1], f[2]))
        return fn, ft

    def step(self, k: int, s0: float, ds: float, h: float) -> None:
        """One ``mj_step`` of length h [s] from fraction s0 of interval k, τ held over it."""
        raw, clipped = self.command(k, s0)
        if self.saturated(raw):
            self.saturated_time += h
        d = self.data
        d.qfrc_applied[:] = 0.0
        d.qfrc_applied[self.vadr] = clipped  # [N·m]
        mujoco.mj_step(self.m, d)  # leaves xpos, geom_xpos of the step's start in data
        t = self.plan.t[k] + s0 * (self.plan.t[k + 1] - self.plan.t[k])
        # the positions of this step's start are those mj_step's kinematics saw
        for j in np.flatnonzero(self.separation() >= HOLD_GAP):
            if self.lost_at[j] is None:
                self.lost_at[j] = float(t)
        if not (np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all()):
            raise AllocatorError(f"simulate: the state is not finite at t = {t:.4f} s; "
                                 f"use a smaller step")

    def record_contacts(self) -> tuple[np.ndarray, ...]:
        """At the state in data: slip [m], f_n [N], cone use, separation [m], per contact arm."""
        mujoco.mj_forward(self.m, self.data)
        p = self.points() - self.origin
        n = self.contacts.normals
        slip = np.linalg.norm(p - np.sum(p * n, axis=1)[:, None] * n, axis=1)
        fn, ft = self.forces()
        with np.errstate(divide="ignore", invalid="ignore"):
            use = np.where(fn > 0, ft / (self.contacts.mu * fn), np.nan)
        return slip, fn, use, self.separation()


def check_grip(grip: float) -> float:
    """A least grip must be a finite number ≥ 0 [N]."""
    if isinstance(grip, bool) or not isinstance(grip, (int, float)) or \
            not (math.isfinite(grip) and grip >= 0.0):
        raise ScenarioError("", "grip", f"must be a finite number >= 0 [N], got {grip!r}")
    return float(grip)


def check_margin(margin: float) -> float:
    """A friction margin must be a number in [0, 1)."""
    if isinstance(margin, bool) or not isinstance(margin, (int, float)) or \
            not 0.0 <= margin < 1.0:
        raise ScenarioError("", "friction_margin", f"must be a number in [0, 1), got "
                            f"{margin!r}")
    return float(margin)


def narrowed(plan: Samples, margin: float, grip: float = 0.0) -> Samples:
    """``plan`` for the feed-forward, its contacts' cones narrowed and gripped.

    Every contact's μ and γ times (1 − ``margin``), and n·f ≥ ``grip`` [N] on every
    contact (`allocator.contacts.ContactModel.normal_force_min`).
    """
    c = plan.contacts
    if c is None or (margin == 0.0 and grip == 0.0):
        return plan
    low = np.where(np.array(c.model.kind) == "rigid", 0.0, grip)
    model = dataclasses.replace(c.model, mu=c.model.mu * (1.0 - margin),
                                torsion=c.model.torsion * (1.0 - margin),
                                normal_force_min=low if grip else None)
    return dataclasses.replace(plan, contacts=dataclasses.replace(c, model=model))


def simulate_contacts(scenario: Scenario, method: str = DEFAULT_METHOD, scale: float = 1.0,
                      gains: Gains | None = None, rate: float | None = None,
                      step: float = DEFAULT_STEP, settings: ContactSettings | None = None,
                      friction_margin: float = DEFAULT_FRICTION_MARGIN,
                      grip: float = DEFAULT_GRIP) -> ContactSimulationResult:
    """The closed loop with MuJoCo's contacts (module docstring); arguments as `simulate`'s.

    ``step`` [s] is capped at ``settings.timestep``; the step used divides each plan
    interval evenly. ``friction_margin`` in [0, 1): the feed-forward is planned on cones
    narrowed by it (`narrowed`).

    Raises:
        ScenarioError: unknown method, scale ≤ 0, bad gains, rate, step or margin; no
            contact.
    """
    check_method(method)
    margin, grip = check_margin(friction_margin), check_grip(grip)
    settings = settings or ContactSettings()
    run = plan_run(scenario, method, scale, gains, rate, step, cap=settings.timestep)
    scaled, gains, arms, plan, step = run.scaled, run.gains, run.arms, run.plan, run.step
    S, n_sub = len(plan), run.substeps
    h = float(np.max(np.diff(plan.t))) / n_sub if S > 1 else step
    if S > 1 and np.ptp(np.diff(plan.t)) > 1e-9 * h:
        raise ScenarioError(scenario.path, "rate", "a run with contacts needs evenly spaced "
                            "samples")
    ff = feed_forward(narrowed(plan, margin, grip), method)
    motion = object_motion(scaled.trajectory, rate)
    contacts = build_contact_model(scaled, arms, settings, h)
    between = _Plan.build(plan.t, np.hstack(plan.q), np.hstack(plan.dq), np.hstack(plan.ddq),
                          np.hstack(ff.torques))
    sim = _ContactTeam(contacts, between, gains, [a.drive for a in arms])
    set_state(contacts.team, sim.data, tuple(x[0] for x in plan.q),
              tuple(x[0] for x in plan.dq), motion, 0)
    mujoco.mj_forward(sim.m, sim.data)
    sim.origin = sim.points()
    rows, contact_rows = [], []
    with progress_bar((S - 1) * n_sub, "closed loop (MuJoCo steps)", enabled=False) as tick:
        for k in range(S - 1):
            rows.append(sim.record(k, motion))
            contact_rows.append(sim.record_contacts())
            for j in range(n_sub):
                sim.step(k, j / n_sub, 1 / n_sub, h)
            tick(n_sub)
    rows.append(sim.record(S - 1, motion))
    contact_rows.append(sim.record_contacts())
    result = _result(scenario, method, scale, gains, h, plan, ff, sim, rows, contact_rows,
                     arms, contacts)
    return dataclasses.replace(result, friction_margin=margin, grip=grip)


def _result(scenario: Scenario, method: str, scale: float, gains: Gains, h: float,
            plan: Samples, ff: FeedForward, sim: _ContactTeam, rows: list,
            contact_rows: list, arms: tuple[ArmModel, ...],
            contacts: ContactTeam) -> ContactSimulationResult:
    dp, dR, before, after, sat, gap = (np.array(c) for c in zip(*rows, strict=True))
    slip, fn, use, gap_c = (np.array(c) for c in zip(*contact_rows, strict=True))
    tau_ff = range_use(np.hstack(ff.torques),
                       *sim.drive.bounds(np.hstack(plan.dq)))
    return ContactSimulationResult(
        scenario=scenario.name, method=method, scale=float(scale), gains=gains,
        step=h, loop_rate=math.nan, t=plan.t.copy(),
        position_error=dp, orientation_error=dR, utilisation_before=before,
        utilisation_after=after, saturated=sat.astype(int), weld_gap=gap,
        capability=ff.capability,
        capability_label=ff.capability_label,
        feedforward_utilisation=np.max(np.abs(tau_ff), axis=1),
        saturated_time=sim.saturated_time, peak_utilisation=sim.peak,
        missing=ff.missing, fallback=ff.fallback,
        arm_names=tuple(a.name for a in arms),
        settings={**contacts.settings.as_dict(), "step": h},
        contact_names=tuple(arms[i].name for i in contacts.contact_arms),
        slip=slip, normal_force=fn, cone_use=use, separation=gap_c, held=gap_c < HOLD_GAP,
        lost_at=tuple(sim.lost_at))
