"""The closed loop's parts that `simulate` and its run with contacts share.

:mod:`allocator.check.simulate` (welds, its own RK4) and :mod:`allocator.check.contact_sim`
(MuJoCo's contacts, ``mj_step``) both take from here: the gains, the checks of their
arguments, the feed-forward allocation (`feed_forward`), the result (`SimulationResult`),
the plan between samples (`_Plan`) and the team under the drives' law (`_Team`, whose
``accel`` and ``step`` are the rigid welds' physics). The model, law and outputs are
described in :mod:`allocator.check.simulate`.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence
from dataclasses import dataclass, field

import mujoco
import numpy as np
from scipy.interpolate import CubicSpline
from scipy.linalg import lu_factor, lu_solve

from ..arms.model import scaled_limits
from ..drives import Drive, range_use
from ..errors import AllocatorError, ScenarioError, SolverFailed
from ..methods.registry import METHODS
from ..programs.certify import joint_torques
from ..sample import Samples
from ..scene.scenario import Scenario
from ..scene.trajectory import ObjectMotion
from .model import TeamModel
from .validate import p5_lp_allocation, p5_qp_allocation

DEFAULT_METHOD = "P5_qp"  # P5's torque-minimal QP: what a controller would send
DEFAULT_STEP = 2e-3  # [s] largest integrator step
# K_p [N·m/rad], K_d [N·m·s/rad] on every joint. On the paper team the linearised loop
# then has its translation modes at 8–9 Hz with damping ratios 0.8–0.87 and its rotation
# mode overdamped (largest rate ρ ≈ 334 /s): the PD corrects drift, the feed-forward
# carries the load.
DEFAULT_GAINS = (20.0, 0.5)
SATURATION_TOL = 1e-9  # share of τ_max beyond which a joint counts as saturated
MAX_STEPS = 5_000_000  # integrator steps of one run, at most
REGULARISATION = 1e-12  # share of max diag(J M⁻¹ Jᵀ) added to its diagonal (repeated rows)
REFINE = 2  # iterative-refinement passes of the weld solve
RK4_LIMIT = 2.5  # largest step × ρ accepted; RK4 is stable to 2.78 on the real axis
STABILITY_SAMPLES = 5  # samples where ρ is evaluated


def _finite_number(v: object) -> bool:
    """A real, finite number (not a bool)."""
    return isinstance(v, numbers.Real) and not isinstance(v, bool) and math.isfinite(float(v))


def methods() -> tuple[str, ...]:
    """The feed-forward allocations `simulate` accepts: ``P5_qp`` and every `METHODS` name."""
    return (DEFAULT_METHOD, *METHODS)


@dataclass(frozen=True, kw_only=True)
class Gains:
    """Joint-space PD gains, the same on every joint.

    Attributes:
        kp: K_p [N·m/rad], ≥ 0.
        kd: K_d [N·m·s/rad], ≥ 0.
    """

    kp: float = DEFAULT_GAINS[0]
    kd: float = DEFAULT_GAINS[1]

    def __post_init__(self) -> None:
        for key, v in (("kp", self.kp), ("kd", self.kd)):
            if not _finite_number(v) or v < 0:
                raise ScenarioError("", f"gains.{key}", f"must be a finite number >= 0, "
                                    f"got {v!r}")


def parse_gains(text: str) -> Gains:
    """``"KP,KD"`` [N·m/rad, N·m·s/rad] as `Gains`; anything else raises `ScenarioError`."""
    parts = [p.strip() for p in str(text).split(",")]
    if len(parts) != 2:
        raise ScenarioError("", "--gains", f"must be KP,KD (two numbers), got {text!r}")
    try:
        kp, kd = (float(p) for p in parts)
    except ValueError as e:
        raise ScenarioError("", "--gains", f"must be KP,KD (two numbers), got {text!r}") from e
    try:
        return Gains(kp=kp, kd=kd)
    except ScenarioError as e:
        raise ScenarioError("", "--gains", e.why + f" ({e.key})") from e


def parse_number(text: str, key: str) -> float:
    """``text`` as a float, or `ScenarioError` naming ``key``."""
    try:
        return float(text)
    except (TypeError, ValueError) as e:
        raise ScenarioError("", key, f"must be a number, got {text!r}") from e


def scale_limits(scenario: Scenario, scale: float) -> Scenario:
    """The scenario with every arm's torque range multiplied by ``scale`` (> 0) about 0."""
    return scaled_limits(scenario, check_scale(scale))


def check_scale(scale: float) -> float:
    """A torque-limit scale must be a finite number > 0."""
    if not _finite_number(scale) or scale <= 0:
        raise ScenarioError("", "scale_limits", f"must be a finite number > 0, got {scale!r}")
    return float(scale)


def check_method(method: str) -> str:
    """``method`` if `simulate` accepts it, else `ScenarioError` listing the accepted ones."""
    if method not in methods():
        raise ScenarioError("", "method", f"unknown method {method!r}; methods are "
                            f"{', '.join(methods())}")
    return method


def check_step(step: float) -> float:
    """An integrator step must be a finite number > 0 [s]."""
    if not _finite_number(step) or step <= 0:
        raise ScenarioError("", "step", f"must be a finite number > 0 [s], got {step!r}")
    return float(step)


@dataclass(frozen=True, kw_only=True)
class FeedForward:
    """A method's allocation at the nominal load along the plan.

    Attributes:
        method: its name.
        wrenches: (S, N, d) h_i [N, N·m]; zero where the method has none.
        torques: per arm (S, n_i) τ_ff,i = τ'_i + J_iᵀ h_i [N·m].
        capability: (S,) the number the method stands on (λ* for ``P5_qp``).
        capability_label: its name in plots.
        missing: (S,) bool, samples without an allocation (τ_ff,i = τ'_i there).
        fallback: (S,) bool, ``P5_qp`` only: the QP is infeasible (u* > 1) and P5's LP
            allocation (least worst utilisation) is used.
    """

    method: str
    wrenches: np.ndarray
    torques: tuple[np.ndarray, ...]
    capability: np.ndarray
    capability_label: str
    missing: np.ndarray
    fallback: np.ndarray


def feed_forward(samples: Samples, method: str = DEFAULT_METHOD) -> FeedForward:
    """Method ``method``'s allocation h_i and torques τ_ff,i at every sample."""
    check_method(method)
    S, N, d = len(samples), samples.n_arms, samples.d
    fallback = np.zeros(S, bool)
    if method == DEFAULT_METHOD:
        h = np.empty((S, N, d))
        for k in range(S):
            try:
                h[k] = p5_qp_allocation(samples[k])
            except SolverFailed as e:
                if e.outcome != "infeasible":
                    raise
                h[k] = p5_lp_allocation(samples[k])
                fallback[k] = True
        capability = METHODS["lambda_opt"].series(samples).value
        label = "λ* (P4)"
    else:
        cert = METHODS[method].series(samples)
        h, capability, label = cert.wrenches.copy(), cert.value, method
    missing = np.asarray(~np.isfinite(h).all(axis=(1, 2)))
    h[missing] = 0.0
    return FeedForward(method=method, wrenches=h, torques=joint_torques(samples, h),
                       capability=np.asarray(capability, float), capability_label=label,
                       missing=missing, fallback=fallback)


@dataclass(frozen=True, kw_only=True)
class SimulationResult:
    """One closed-loop run, per plan sample.

    Attributes:
        scenario, method: names.
        scale: torque-limit scale.
        gains: the PD gains.
        step: integrator step used [s].
        loop_rate: ρ, the fastest rate of the linearised loop [1/s] (step · ρ ≤ 2.5).
        t: (S,) [s].
        position_error: (S,) ‖p − p^d‖ of the object's CoM [m].
        orientation_error: (S,) rotation angle of R^dᵀ R [rad].
        utilisation_before, utilisation_after: (S, N) max_j |τ_j − c_j| / r_j of each arm
            before and after clipping (`allocator.drives.range_use`: |τ_j| / τ_max,j for a
            symmetric range).
        saturated: (S,) joints beyond their limit before clipping.
        weld_gap: (S,) largest distance between an end effector and its grasp [m].
        capability: (S,) the method's number (λ* for ``P5_qp``); capability_label its name.
        feedforward_utilisation: (S,) worst utilisation of τ_ff alone.
        saturated_time: integrator steps starting with a saturated joint × step [s].
        peak_utilisation: largest worst utilisation before clipping at any stage.
        missing, fallback: samples without an allocation; ``P5_qp`` samples on P5's LP.
        arm_names: per arm.
    """

    scenario: str
    method: str
    scale: float
    gains: Gains
    step: float
    loop_rate: float
    t: np.ndarray
    position_error: np.ndarray
    orientation_error: np.ndarray
    utilisation_before: np.ndarray
    utilisation_after: np.ndarray
    saturated: np.ndarray
    weld_gap: np.ndarray
    capability: np.ndarray
    capability_label: str
    feedforward_utilisation: np.ndarray
    saturated_time: float
    peak_utilisation: float
    missing: np.ndarray
    fallback: np.ndarray
    arm_names: tuple[str, ...]
    settings: dict[str, object] = field(default_factory=dict)

    @property
    def peak_position_error(self) -> float:
        """max_t ‖p − p^d‖ [m]."""
        return float(self.position_error.max())

    @property
    def peak_orientation_error(self) -> float:
        """max_t ∠(R^dᵀ R) [rad]."""
        return float(self.orientation_error.max())

    def columns(self) -> dict[str, np.ndarray]:
        """The per-sample table of ``simulate.csv``."""
        out: dict[str, np.ndarray] = {
            "t": self.t, "position_error": self.position_error,
            "orientation_error": self.orientation_error}
        for i, a in enumerate(self.arm_names):
            out[f"util_before_{a}"] = self.utilisation_before[:, i]
            out[f"util_after_{a}"] = self.utilisation_after[:, i]
        out["saturated_joints"] = self.saturated.astype(float)
        out["feedforward_util"] = self.feedforward_utilisation
        out["capability"] = self.capability
        out["weld_gap"] = self.weld_gap
        return out

    def summary(self) -> str:
        """Two lines: the peak tracking errors and the saturated time."""
        extra = []
        if self.missing.any():
            extra.append(f"{int(self.missing.sum())} samples without an allocation "
                         f"(feed-forward τ' alone)")
        if self.fallback.any():
            extra.append(f"P5's QP infeasible at {int(self.fallback.sum())} samples "
                         f"(P5's LP allocation there)")
        duration = float(self.t[-1] - self.t[0])
        return (f"{self.scenario}, {self.method}, limits × {self.scale:g}, K_p = "
                f"{self.gains.kp:g} N·m/rad, K_d = {self.gains.kd:g} N·m·s/rad, step "
                f"{self.step:.3g} s: peak position error {self.peak_position_error * 1e3:.4g} mm, "
                f"peak orientation error {math.degrees(self.peak_orientation_error):.4g}°\n"
                f"saturated {self.saturated_time:.4g} s of {duration:.4g} s "
                f"(peak utilisation before clipping {self.peak_utilisation:.4g}, feed-forward "
                f"alone {float(np.nanmax(self.feedforward_utilisation)):.4g})"
                + ("; " + "; ".join(extra) if extra else ""))


# --- the plan between samples --------------------------------------------------------------

def _hermite_coefficients(t: np.ndarray, y: np.ndarray, dy: np.ndarray) -> np.ndarray:
    """(S − 1, 4, n) coefficients c_j of y(s) = Σ_j c_j s^j on each interval, s ∈ [0, 1].

    The cubic Hermite interpolant of values y (S, n) with derivatives dy (S, n) [per s]
    at the times t (S,).
    """
    dt = np.diff(t)[:, None]
    y0, y1, d0, d1 = y[:-1], y[1:], dy[:-1] * dt, dy[1:] * dt
    return np.stack([y0, d0, 3 * (y1 - y0) - 2 * d0 - d1, 2 * (y0 - y1) + d0 + d1], axis=1)


@dataclass(frozen=True)
class _Plan:
    """The plan between samples, all joints stacked.

    (q^d, q̇^d) are cubic Hermite from (q, q̇) and (q̇, q̈); τ_ff is the not-a-knot cubic
    spline through its samples (exact for cubics; linear with two samples).

    Attributes:
        t: (S,) [s].
        ref: (S, 2n) (q^d, q̇^d) at the samples; coefficients (S − 1, 4, 2n) between them,
            y(s) = Σ_j c_j s^j for s ∈ [0, 1] on [t_k, t_k+1].
        tau: (S, n) τ_ff [N·m]; tau_coefficients (S − 1, 4, n) the same way.
    """

    t: np.ndarray
    ref: np.ndarray
    coefficients: np.ndarray
    tau: np.ndarray
    tau_coefficients: np.ndarray

    @classmethod
    def build(cls, t: np.ndarray, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray,
              tau: np.ndarray) -> _Plan:
        ref = np.hstack([q, dq])
        if len(t) < 2:
            return cls(t=t, ref=ref, coefficients=np.zeros((0, 4, ref.shape[1])), tau=tau,
                       tau_coefficients=np.zeros((0, 4, tau.shape[1])))
        c = _hermite_coefficients(t, ref, np.hstack([dq, ddq]))
        spline = CubicSpline(t, tau, axis=0).c  # (4, S − 1, n), highest power first, in t − t_k
        dt = np.diff(t)[:, None]
        tc = np.stack([spline[3], spline[2] * dt, spline[1] * dt**2, spline[0] * dt**3], axis=1)
        return cls(t=t, ref=ref, coefficients=c, tau=tau, tau_coefficients=tc)

    def at(self, k: int, s: float) -> tuple[np.ndarray, np.ndarray]:
        """(q^d, q̇^d) stacked (2n,) and τ_ff (n,) at fraction s of [t_k, t_k+1]."""
        if s == 0.0:
            return self.ref[k], self.tau[k]
        c, tc = self.coefficients[k], self.tau_coefficients[k]
        return c[0] + s * (c[1] + s * (c[2] + s * c[3])), \
            tc[0] + s * (tc[1] + s * (tc[2] + s * tc[3]))


# --- the physics ----------------------------------------------------------------------------

class _Team:
    """The MuJoCo team under the drives' law, with the rigid-weld accelerations.

    Holds the run's running figures: ``peak`` (largest worst utilisation before
    clipping at any evaluation of the law) and ``saturated_time`` [s].
    """

    def __init__(self, team: TeamModel, plan: _Plan, gains: Gains,
                 drives: Sequence[Drive]) -> None:
        self.team, self.m, self.plan, self.gains = team, team.model, plan, gains
        self.data = mujoco.MjData(team.model)
        self.qadr = np.concatenate(team.qpos_adr)
        self.vadr = np.concatenate(team.dof_adr)
        self.drive = Drive(lower=np.concatenate([x.lower for x in drives]),
                           upper=np.concatenate([x.upper for x in drives]),
                           no_load_speed=np.concatenate([x.no_load_speed for x in drives]))
        self.split = np.cumsum([len(x.lower) for x in drives])[:-1]
        self.sites = [(self.m.site(f"{a}/grasp").id, self.m.site(f"grasp/{a}").id)
                      for a in team.arm_names]
        self.peak, self.saturated_time = 0.0, 0.0
        self.range = self.drive.bounds(np.zeros(self.vadr.size))

    def command(self, k: int, s: float) -> tuple[np.ndarray, np.ndarray]:
        """τ before and after clipping at fraction s of [t_k, t_k+1], at the state in data.

        τ = τ_ff + K_p (q^d − q) + K_d (q̇^d − q̇), then clipped to the drives' range at the
        joints' speeds in data (`allocator.drives.Drive.bounds`).
        """
        ref, tau_ff = self.plan.at(k, s)
        d, n = self.data, self.qadr.size
        raw = tau_ff + self.gains.kp * (ref[:n] - d.qpos[self.qadr]) + \
            self.gains.kd * (ref[n:] - d.qvel[self.vadr])
        self.range = self.drive.bounds(d.qvel[self.vadr])
        self.peak = max(self.peak, float(np.max(range_use(raw, *self.range))))
        return raw, np.clip(raw, *self.range)

    def saturated(self, raw: np.ndarray) -> int:
        """How many joints of ``raw`` are beyond their range at the last `command`.

        1e-9 of each half-width is spared.
        """
        return int(np.sum(range_use(raw, *self.range) > 1 + SATURATION_TOL))

    def accel(self, tau: np.ndarray) -> np.ndarray:
        """q̈ under joint torques ``tau`` with the welds rigid, at the state in data."""
        m, d = self.m, self.data
        d.qfrc_applied[:] = 0.0
        d.qfrc_applied[self.vadr] = tau  # [N·m]
        mujoco.mj_forward(m, d)
        a_u = d.qacc_smooth.copy()
        if d.nefc == 0:
            return a_u
        J = d.efc_J.reshape(d.nefc, m.nv)
        MinvJT = np.empty((d.nefc, m.nv))
        mujoco.mj_solveM(m, d, MinvJT, J)  # rows: M⁻¹ J_rᵀ
        A = J @ MinvJT.T
        # A is singular where welds repeat rows (planar arms); the regularised solve moves f
        # only along null(Jᵀ), which leaves q̈ unchanged.
        rhs = d.efc_aref - J @ a_u
        lu = lu_factor(A + REGULARISATION * float(A.diagonal().max()) * np.eye(d.nefc))
        f = lu_solve(lu, rhs)
        for _ in range(REFINE):  # iterative refinement: the error of ε I shrinks by ε each
            f += lu_solve(lu, rhs - A @ f)
        return a_u + MinvJT.T @ f

    def step(self, k: int, s0: float, ds: float, h: float) -> None:
        """One classical RK4 step of length h [s] from fraction s0 of interval k.

        Stage states as MuJoCo's RK4: q_j = q_0 ⊕ c_j h v_(j−1), v_j = v_0 + c_j h a_(j−1).
        """
        m, d = self.m, self.data
        q0, v0 = d.qpos.copy(), d.qvel.copy()
        v_sum, a_sum = np.zeros(m.nv), np.zeros(m.nv)
        v, a = v0, np.zeros(m.nv)
        for c, w in RK4:
            if c > 0.0:
                d.qpos[:] = q0
                mujoco.mj_integratePos(m, d.qpos, v, c * h)
                d.qvel[:] = v0 + c * h * a
                v = d.qvel.copy()
            raw, clipped = self.command(k, s0 + c * ds)
            if c == 0.0 and self.saturated(raw):
                self.saturated_time += h
            a = self.accel(clipped)
            v_sum += w * v
            a_sum += w * a
        d.qpos[:] = q0
        mujoco.mj_integratePos(m, d.qpos, v_sum, h)
        d.qvel[:] = v0 + h * a_sum
        if not (np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all()):
            t = self.plan.t[k] + (s0 + ds) * (self.plan.t[k + 1] - self.plan.t[k])
            raise AllocatorError(f"simulate: the state is not finite at t = {t:.4f} s; "
                                 f"use a smaller step")

    def record(self, k: int, motion: ObjectMotion) -> tuple[float, float, list[float],
                                                             list[float], int, float]:
        """At sample k: position and orientation errors, utilisations, saturated joints, gap."""
        last = k == len(self.plan.t) - 1
        raw, clipped = self.command(k - 1 if last else k, 1.0 if last else 0.0)
        mujoco.mj_kinematics(self.m, self.data)
        dp, dR = _object_errors(self.team, self.data, motion, k)
        before = [float(np.max(x)) for x in np.split(range_use(raw, *self.range), self.split)]
        after = [float(np.max(x)) for x in np.split(range_use(clipped, *self.range), self.split)]
        return dp, dR, before, after, self.saturated(raw), self.weld_gap()

    def loop_rate(self) -> float:
        """ρ = max |eigenvalue| of the loop linearised on the welds, at the state in data [1/s].

        With N a basis of null(J), the loop's motions are q̇ = N ż and
        (Nᵀ M N) z̈ + Nᵀ (K_d + D) N ż + Nᵀ K_p N z = 0.
        """
        from scipy.linalg import null_space

        m, d = self.m, self.data
        mujoco.mj_forward(m, d)
        N = null_space(d.efc_J.reshape(d.nefc, m.nv)) if d.nefc else np.eye(m.nv)
        M = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, d, M)
        damping, stiffness = np.array(m.dof_damping, float), np.zeros(m.nv)
        damping[self.vadr] += self.gains.kd
        stiffness[self.vadr] = self.gains.kp
        n = N.shape[1]
        if n == 0:
            return 0.0
        Mr = N.T @ M @ N
        A = np.block([[np.zeros((n, n)), np.eye(n)],
                      [-np.linalg.solve(Mr, N.T @ (stiffness[:, None] * N)),
                       -np.linalg.solve(Mr, N.T @ (damping[:, None] * N))]])
        return float(np.abs(np.linalg.eigvals(A)).max())

    def weld_gap(self) -> float:
        """Largest distance between an end-effector site and its grasp site [m]."""
        x = self.data.site_xpos
        return float(max(np.linalg.norm(x[a] - x[b]) for a, b in self.sites))


RK4 = ((0.0, 1 / 6), (0.5, 1 / 3), (0.5, 1 / 3), (1.0, 1 / 6))  # (c_j, b_j) of classical RK4


def _object_errors(team: TeamModel, data: mujoco.MjData, motion: ObjectMotion,
                   k: int) -> tuple[float, float]:
    """‖p − p^d‖ [m] and the angle of R^dᵀ R [rad] of the object at sample k."""
    o = team.object_qpos
    dp = float(np.linalg.norm(data.qpos[o:o + 3] - motion.position[k]))
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, data.qpos[o + 3:o + 7])
    rel = motion.rotation[k].T @ R.reshape(3, 3)
    c = float(np.clip((np.trace(rel) - 1.0) / 2.0, -1.0, 1.0))
    s = 0.5 * float(np.linalg.norm([rel[2, 1] - rel[1, 2], rel[0, 2] - rel[2, 0],
                                    rel[1, 0] - rel[0, 1]]))
    return dp, math.atan2(s, c)


@dataclass(frozen=True)
class RunPlan:
    """What a run is built from, its inputs checked (`plan_run`).

    The scenario at its limits, the gains, the arms, the plan's samples, the largest step
    and the integrator steps of each plan interval.
    """

    scaled: Scenario
    gains: Gains
    arms: tuple
    plan: Samples
    step: float  # [s] the largest step asked for (capped)
    substeps: int


def plan_run(scenario: Scenario, method: str, scale: float, gains: Gains | None,
             rate: float | None, step: float, cap: float = math.inf) -> RunPlan:
    """The checks and the plan every closed loop starts from (welds and contacts alike).

    ``cap``: the step is at most this [s] (a run with contacts: MuJoCo's timestep).

    Raises:
        ScenarioError: unknown method, scale ≤ 0, bad gains, rate or step, or more than
            `MAX_STEPS` integrator steps.
    """
    from ..arms.model import ArmModel
    from ..arms.states import build_samples, check_rate

    check_method(method)
    scaled = scale_limits(scenario, scale)
    gains = Gains() if gains is None else gains
    if not isinstance(gains, Gains):
        raise ScenarioError("", "gains", f"must be Gains, got {type(gains).__name__}")
    check_rate(rate)
    step = min(check_step(step), cap)
    arms = tuple(ArmModel(a) for a in scaled.arms)
    plan = build_samples(scaled, rate, arms)
    n_sub = _substeps(plan.t, step)
    if (len(plan) - 1) * n_sub > MAX_STEPS:
        raise ScenarioError(scenario.path, "step", f"{step:g} s needs "
                            f"{(len(plan) - 1) * n_sub} steps, more than {MAX_STEPS}; "
                            f"use a larger step")
    return RunPlan(scaled=scaled, gains=gains, arms=arms, plan=plan, step=step,
                   substeps=n_sub)


def _substeps(t: np.ndarray, step: float) -> int:
    """Integrator steps per sample interval: the longest interval over ``step``, rounded up."""
    interval = float(np.max(np.diff(t))) if t.size > 1 else 0.0
    return max(1, math.ceil(interval / step - 1e-9))
