"""Capability at control rate: every metric of one instant, from programs built once.

A `CapabilityMonitor` is built once for a team of arms. Each tick it takes the
instant's numbers (a `Sample`, or the arms' joint states, or the object's state
with IK warm-started from the last tick) and returns `Metrics`:

- k_i and K0 (P0), k_i and K1 (P1, default rule β ∝ k from P0, α = β), by their
  closed forms;
- K_alpha, P2 with α ≥ 0 and β from the P0-proportional rule;
- λ* (P4) and u* (P5 LP), the exact capability and the smallest worst-joint
  utilisation at the nominal load;
- the allocations they certify, evaluated at the nominal load: u*'s h_i, and
  λ*'s h_i / λ*, with their joint torques τ_i = τ'_i + J_iᵀ h_i, utilisation and
  object-wrench residual (certify.py's rules).

The three LPs live in preallocated arrays (`fast.lp.LPData`) whose numbers are
rewritten in place each tick, and in one DAQP workspace each, warm-started from
the previous tick's active set. The values equal the reference path
(programs.build_p2/build_p4/build_p5_lp + solve, `programs.closed_form`) to 1e-6.
"""

from __future__ import annotations

import dataclasses
import gc
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..contacts import ContactModel, Contacts
from ..drives import Drive, stacked_form, team_drive
from ..errors import AllocatorError
from ..programs.certify import RESIDUAL_TOL, UTIL_TOL, Certificate
from ..programs.closed_form import DEFAULT_RULE
from ..programs.contact import contact_slip
from ..programs.stacked import (
    T_DELTA_EPS,
    ClosedForms,
    Stacked,
    Team,
    closed_forms,
    stack_one,
    unstack_one,
)
from ..sample import Sample
from ..scene.contact import team_contacts
from ..scene.scenario import Scenario
from ..scene.trajectory import ObjectMotion, ObjectState
from ..solvers.warm import WarmEngine
from ..spatial import object_wrench
from .loop import lambda_allocation_at
from .lp import G_ENTRIES, LPData, P2Data, P4Data, P5Data, make_engine
from .series import FastContext, FastMethod, Workspace, fast_series


@dataclass(frozen=True)
class Metrics:
    """Every metric at one instant.

    Attributes:
        t: [s]. k0: (N,) P0's k_i; K0 = Σ k0. k1: (N,) P1's k_i (rule); K1 = Σ k1.
        alpha, beta: (N,) the rule's coefficients.
        K_alpha: P2 (α ≥ 0, rule's β). k_alpha, alpha_opt: (N,) its k and α.
        lambda_opt: λ*. u_opt: u*.
        allocation: u*'s h_i at the nominal load, evaluated.
        allocation_lambda: λ*'s allocation at the nominal load (h_i / λ*, or P5's where an
            arm cannot move itself or P4 is unbounded), evaluated.
        status: ``K_alpha``, ``lambda_opt``, ``u_opt`` → the outcome of its LP this tick
            (`allocator.solvers.base.OUTCOMES`).
        methods: every further method the monitor was built with → its certified value
            and allocation this tick (`Certificate`).
    """

    t: float
    k0: np.ndarray
    k1: np.ndarray
    alpha: np.ndarray
    beta: np.ndarray
    K_alpha: float
    k_alpha: np.ndarray
    alpha_opt: np.ndarray
    lambda_opt: float
    u_opt: float
    allocation: Certificate
    allocation_lambda: Certificate
    status: dict[str, str]
    methods: dict[str, Certificate] = field(default_factory=dict)

    @property
    def K0(self) -> float:
        """Σ k_i of P0."""
        return float(self.k0.sum())

    @property
    def K1(self) -> float:
        """Σ k_i of P1."""
        return float(self.k1.sum())


class CapabilityMonitor:
    """Every metric, one instant at a time, from programs built once (module docstring).

    Build it from arrays (``tau_max`` per arm and the task dimension) for
    `tick`; `from_scenario` also attaches the arms' models and the object, for
    `tick_joints` and `tick_object`, and their drives' ranges (`allocator.drives`).

    Args:
        tau_max: per arm (n_i,) [N·m], the symmetric limits; with ``drives`` the monitor
            takes their half-ranges instead.
        d: task dimension, 3 (planar) or 6 (spatial).
        arm_names: per arm, for messages.
        rule: the K1 rule (`closed_form.RULES`); P2's β is the rule's β.
        backend: the LP engine per program, ``"auto"`` (DAQP for small programs, HiGHS
            for large ones, batch.make_engine), ``"daqp"`` or ``"highs"``.
        methods: any further methods (`allocator.methods.registry.METHODS` entries, by
            their fast readouts: the study's fast engine on one sample, its LPs kept warm
            from tick to tick), reported in `Metrics.methods`.
        drives: per arm, its torque ranges (`allocator.drives.Drive`): every tick's τ' and J
            as the arms need them are written for them (with a torque–speed line, a tick
            needs the joint speeds: `tick_joints`, `tick_object`).
        contacts: the grasps' contacts (`allocator.contacts.ContactModel`): λ* and u* keep
            them, their certificates check them. A monitor built without takes the
            contacts of the first tick that brings some (its programs built again, once).
        **settings: the engine's settings (DAQP's override batch.DAQP_SETTINGS).
    """

    def __init__(self, tau_max: Sequence[np.ndarray], d: int,
                 arm_names: Sequence[str] | None = None, rule: str = DEFAULT_RULE,
                 backend: str = "auto", methods: Sequence[FastMethod] = (),
                 drives: Sequence[Drive] | None = None,
                 contacts: ContactModel | None = None, **settings: Any) -> None:
        if drives is not None:
            tau_max = tuple(x.half_range for x in drives)
        self.drive = None if drives is None or all(x.is_symmetric for x in drives) else \
            team_drive(drives)
        self.methods = tuple(methods)
        self._backend, self._settings = backend, settings
        self.rule = rule
        self._robots: _Robots | None = None
        self._build(Team.of(tau_max, d, arm_names, contacts))

    def _build(self, team: Team) -> None:
        """The programs of ``team``, once (and again where a tick brings contacts)."""
        backend, settings = self._backend, self._settings
        self.team = team
        self._workspace = Workspace()
        self._p2_data = P2Data(self.team, 1)
        self._p4_data = P4Data(self.team, 1)
        self._p5_data = P5Data(self.team, 1)
        self.p2 = make_engine(self._p2_data, backend, **settings)
        self.p4 = make_engine(self._p4_data, backend, **settings)
        self.p5 = make_engine(self._p5_data, backend, **settings)
        self._shapes = tuple((self.team.d, n) for n in self.team.n_joints)
        self._eval = _Evaluation(self.team)

    @classmethod
    def from_scenario(cls, scenario: Scenario, arms: tuple | None = None,
                      rule: str = DEFAULT_RULE, backend: str = "auto",
                      methods: Sequence[FastMethod] = (), **settings: Any) -> CapabilityMonitor:
        """A monitor for a scenario's arms (states.load_arms unless ``arms`` given) and object."""
        from ..arms.states import load_arms

        arms = load_arms(scenario) if arms is None else tuple(arms)
        contacts = team_contacts(scenario.arms, np.eye(3)[None])
        mon = cls(tuple(a.tau_max for a in arms), scenario.d, tuple(a.name for a in arms), rule,
                  backend, methods, drives=tuple(a.drive for a in arms),
                  contacts=None if contacts is None else contacts.model, **settings)
        mon._robots = _Robots(scenario, arms, mon.drive)
        return mon

    @contextmanager
    def steady(self) -> Iterator[CapabilityMonitor]:
        """``with monitor.steady(): <control loop>``: Python's garbage collector kept out of it.

        On entry everything alive is collected once and frozen (``gc.freeze``: never
        scanned again), and the collector is disabled; on exit it is restored. A tick
        frees what it allocates by reference counting (it leaves no reference cycle,
        tests/test_monitor.py), so nothing accumulates inside; what the loop's own code
        leaves in cycles is collected after it.
        """
        was_enabled = gc.isenabled()
        gc.collect()
        gc.freeze()
        gc.disable()
        try:
            yield self
        finally:
            gc.unfreeze()
            if was_enabled:
                gc.enable()

    def reset(self) -> None:
        """Forget the warm starts: solvers start cold, IK from each arm's seed."""
        for eng in (self.p2, self.p4, self.p5):
            eng.reset()
        self._workspace.reset()
        if self._robots is not None:
            self._robots.reset()

    # --- ticks ------------------------------------------------------------------------
    def tick(self, sample: Sample) -> Metrics:
        """Every metric at one `Sample` (its τ_max is ignored: the monitor's team holds them)."""
        return self.tick_stacked(self._stack(sample))

    def tick_arrays(self, wrench_object: np.ndarray, grasp_offsets: np.ndarray,
                    jacobians: Sequence[np.ndarray], tau_bias: Sequence[np.ndarray],
                    t: float = 0.0) -> Metrics:
        """Every metric from h_o^d (d,), r_i (N, 3) [m], J_i (d, n_i) and τ'_i (n_i,) [N·m]."""
        return self.tick(Sample(np.asarray(wrench_object, float),
                                np.asarray(grasp_offsets, float),
                                tuple(np.asarray(J, float) for J in jacobians),
                                tuple(np.asarray(b, float) for b in tau_bias), (), t))

    def tick_joints(self, q: Sequence[np.ndarray], dq: Sequence[np.ndarray],
                    ddq: Sequence[np.ndarray], obj: ObjectState, t: float = 0.0) -> Metrics:
        """Every metric from each arm's (q, q̇, q̈) [rad, rad/s, rad/s²] and the object's state.

        J_i and τ'_i come from the arms' models; h_o^d and r_i from ``obj``.
        """
        return self.tick_stacked(self._need_robots().from_joints(q, dq, ddq, obj, t))

    def tick_object(self, obj: ObjectState, t: float = 0.0) -> Metrics:
        """Every metric from the object's state; each arm's IK starts from its last solution.

        Raises what states.track raises: Unreachable (BranchJump), JointLimitViolated,
        SingularConfiguration.
        """
        return self.tick_stacked(self._need_robots().from_object(obj, t))

    @property
    def joint_states(self) -> tuple[np.ndarray, ...]:
        """Each arm's q [rad] at the last `tick_object`."""
        return tuple(self._need_robots().q)

    def tick_stacked(self, st: Stacked) -> Metrics:
        """Every metric at one instant in stacked form (batch.Stacked of length 1).

        Written for the drives (`allocator.drives`) as `tick` and `tick_joints` write it.
        """
        t = float(st.t[0])
        self._check(st)
        cf = closed_forms(st, self.team, self.rule)
        supported = bool(cf.supported.all())
        N, d = self.team.n_arms, self.team.d
        x2 = self._solve(self.p2, self._p2_data, st, cf)
        K_alpha = self.p2.value if supported else np.nan
        status2 = self.p2.outcome if supported else "infeasible"
        if not supported or np.isnan(x2[0]):
            x2[:] = np.nan
        elif cf.t_norm[0] < T_DELTA_EPS:  # α has no effect: α = β (`P2Data.alpha_of`)
            x2[N:] = cf.beta[0]
        else:
            x2[N:] /= cf.t_norm[0]
        x4 = self._solve(self.p4, self._p4_data, st, cf)
        x5 = self._solve(self.p5, self._p5_data, st, cf)
        lam, u = self.p4.value, self.p5.value
        h = np.empty((2, N * d))
        h[0] = x5[:N * d]
        h[1] = lambda_allocation_at(x4, lam, self.p4.code, x5, supported, N * d)
        a_u, a_lam = self.certify(st, h, (u, lam), (u <= 1.0, lam >= 1.0))
        return Metrics(t=t, k0=cf.k0[0], k1=cf.k1[0], alpha=cf.alpha[0], beta=cf.beta[0],
                       K_alpha=float(K_alpha), k_alpha=x2[:N], alpha_opt=x2[N:],
                       lambda_opt=float(lam), u_opt=float(u), allocation=a_u,
                       allocation_lambda=a_lam,
                       status={"K_alpha": status2, "lambda_opt": self.p4.outcome,
                               "u_opt": self.p5.outcome},
                       methods=self._methods(st) if self.methods else {})

    def lambda_opt(self, sample: Sample) -> tuple[float, np.ndarray]:
        """λ* of P4 alone and its h_i (N, d) at scale λ* (+inf / NaN and NaN h: see `status`)."""
        if tuple(J.shape for J in sample.jacobians) != self._shapes:
            self._check(self._stack(sample))
        try:
            self._p4_data.fill_sample(sample)
        except ValueError as e:  # τ', r or h_o of the wrong shape
            self._check(self._stack(sample))
            raise AllocatorError(f"tick data do not fit the team: {e}") from e
        self.p4.solve(0)
        return self.p4.value, self.p4.x[:-1].reshape(self.team.n_arms, self.team.d).copy()

    def k_alpha(self, sample: Sample) -> tuple[float, np.ndarray, np.ndarray]:
        """P2 alone (β from the rule, via P0's closed form): (Σk, k (N,), α (N,)).

        NaN where P2 is infeasible or an arm cannot move itself, as in `tick`.
        """
        st = self._stack(sample)
        self._check(st)
        cf = closed_forms(st, self.team, self.rule, with_k1=False)
        x = self._solve(self.p2, self._p2_data, st, cf)
        N = self.team.n_arms
        if not cf.supported.all() or np.isnan(x[0]):
            return np.nan, np.full(N, np.nan), np.full(N, np.nan)
        return self.p2.value, x[:N], P2Data.alpha_of(x[None], cf)[0]

    # --- internals --------------------------------------------------------------------
    def _methods(self, st: Stacked) -> dict[str, Certificate]:
        """The further methods at this tick, by the study's fast engine on one sample."""
        one = unstack_one(st, self.team)
        ctx = FastContext(one, self._backend, 1, self.rule, self._workspace, **self._settings)
        certs = fast_series(one, self.methods, context=ctx).certifications
        return {name: cert[0] for name, cert in certs.items()}

    def _stack(self, sample: Sample) -> Stacked:
        try:
            st = stack_one(sample)
        except ValueError as e:  # arms' J_i of different task dimensions
            raise AllocatorError(f"tick data do not fit the team: {e}") from e
        if sample.contacts is not None and self.team.contacts is None and \
                sample.contacts.model.any:  # grasps that can slip: their rows, from now on
            self._build(Team.of(tuple(self.team.tau_max[a:a + n] for a, n in
                                      zip(self.team.starts, self.team.n_joints, strict=True)),
                                self.team.d, self.team.arm_names, sample.contacts.model))
        if self.drive is None or st.tau_centre is not None:  # written for the drives already
            return st
        self._check(st)
        bias, Jt, centre = stacked_form(self.drive, st.bias, st.Jt, None)
        return dataclasses.replace(st, bias=bias, Jt=Jt, tau_centre=centre)

    def _solve(self, eng: WarmEngine, data: LPData, st: Stacked,
               cf: ClosedForms | None) -> np.ndarray:
        """The program's x this tick (a copy; NaN unless optimal: ``eng.outcome`` says why)."""
        data.fill(st, cf)
        eng.solve(0)
        return eng.x.copy()

    def _check(self, st: Stacked) -> None:
        team = self.team
        if st.Jt.shape[1:] != (team.n_total, team.d) or st.bias.shape[1] != team.n_total or \
                st.wrench_object.shape[1] != team.d or st.grasp_offsets.shape[1:] != (
                team.n_arms, 3):
            raise AllocatorError(
                f"tick data do not fit the team ({team.n_arms} arms, joints {team.n_joints}, "
                f"d = {team.d}): J stack {st.Jt.shape[1:]}, τ' {st.bias.shape[1:]}, "
                f"h_o {st.wrench_object.shape[1:]}, r {st.grasp_offsets.shape[1:]}")

    def certify(self, st: Stacked, h: np.ndarray, values: tuple[float, float],
                claimed: tuple[bool, bool]) -> tuple[Certificate, Certificate]:
        """u*'s and λ*'s allocations h (2, N·d) at the nominal load, evaluated as certify.py does.

        Computed from this tick's J_i and r_i (the stacked sample), never read back out of
        the solvers' matrices: τ_i = τ'_i + J_iᵀ h_i and Σ_i G_i h_i (`spatial.net_wrench`).
        """
        team, d, ev = self.team, self.team.d, self._eval
        tau, res = ev.torques_and_residuals(st, h)  # (2, Σn_i) [N·m], (2, d)
        util = np.maximum.reduceat(np.abs(tau) * ev.inv_tau_max, team.starts, axis=1)
        worst = util.max(axis=1)
        h_o = st.wrench_object[0]
        residual = np.sqrt((res * res).sum(axis=1))
        tol = RESIDUAL_TOL * max(1.0, float(np.sqrt(h_o @ h_o)))
        slip = None
        if team.contacts is not None and st.contact_frames is not None:
            slip = contact_slip(Contacts(team.contacts, st.contact_frames[:1].repeat(2, 0)),
                                np.nan_to_num(h).reshape(2, team.n_arms, d), d)  # (2, N)
        out = []
        for k, method in enumerate(("u_opt", "lambda_opt")):
            ok = bool(claimed[k] and worst[k] <= 1.0 + UTIL_TOL and residual[k] <= tol
                      and not np.isnan(values[k]) and (slip is None or not slip[k].any()))
            tk = tau[k]
            out.append(Certificate(method=method, t=float(st.t[0]), value=float(values[k]),
                                   wrenches=h[k].reshape(team.n_arms, d),
                                   torques=tuple(tk[sl] for sl in ev.arm_slices),
                                   utilisation=util[k], worst_utilisation=float(worst[k]),
                                   residual=float(residual[k]), claimed=bool(claimed[k]),
                                   certified=ok, slip=None if slip is None else slip[k]))
        return out[0], out[1]

    def _need_robots(self) -> _Robots:
        if self._robots is None:
            raise AllocatorError("this monitor has no arm models: build it with "
                                 "CapabilityMonitor.from_scenario to tick from joint or "
                                 "object states")
        return self._robots


class _Evaluation:
    """A tick's [G_1 … G_N] and block-diagonal [J_iᵀ] in buffers kept between ticks, for `certify`.

    Both are written from the tick's own r_i and J_i (never read back out of the
    solvers' matrices): τ = τ' + blockdiag(J_iᵀ) h and Σ_i G_i h_i = [G_1 … G_N] h, with
    G_i = [[I, 0], [S(r_i), I]] (its planar rows x, z, ω_y), as `allocator.spatial.net_wrench`.
    """

    def __init__(self, team: Team) -> None:
        d, N, J = team.d, team.n_arms, team.n_total
        self.G = np.zeros((d, N * d))
        for i in range(N):
            self.G[np.arange(d), i * d + np.arange(d)] = 1.0
        ent = G_ENTRIES[d]
        self._g_flat = np.array([e[0] * N * d + i * d + e[1] for i in range(N) for e in ent])
        self._g_src = np.array([i * 3 + e[2] for i in range(N) for e in ent])
        self._g_sign = np.array([e[3] for _ in range(N) for e in ent])
        self.JT = np.zeros((J, N * d))
        self._j_flat = (np.arange(J)[:, None] * (N * d) + team.arm_of_joint[:, None] * d
                        + np.arange(d)).reshape(-1)
        self.inv_tau_max = 1.0 / team.tau_max
        ends = np.append(team.starts[1:], J)
        self.arm_slices = tuple(slice(int(a), int(b)) for a, b in zip(team.starts, ends,
                                                                    strict=True))

    def torques_and_residuals(self, st: Stacked, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """τ (K, Σn_i) [N·m] and Σ G_i h_i − h_o^d (K, d) of allocations h (K, N·d) at tick 0."""
        G1, J1 = self.G.reshape(-1), self.JT.reshape(-1)
        G1[self._g_flat] = self._g_sign * st.grasp_offsets[0].reshape(-1)[self._g_src]
        J1[self._j_flat] = st.Jt[0].reshape(-1)
        tau = h @ self.JT.T
        tau += st.bias[0]
        res = h @ self.G.T
        res -= st.wrench_object[0]
        return tau, res


class _Robots:
    """The arms' models and the object, turning joint or object states into `Stacked`."""

    def __init__(self, scenario: Scenario, arms: tuple, drive: Drive | None) -> None:
        from ..arms.states import task_rows

        self.scenario, self.arms, self.drive = scenario, arms, drive
        self.rows = list(task_rows(scenario))
        self.grasp_points = np.array([a.spec.grasp_point for a in arms])  # object frame [m]
        self.reset()

    def reset(self) -> None:
        # pin.neutral of a model of revolute/prismatic joints (robot.py refuses others) is 0
        self.seeds = [None if a.spec.ik_seed is None else np.asarray(a.spec.ik_seed, float)
                      for a in self.arms]
        self.q = [np.zeros(a.n) if s is None else s.copy()
                  for a, s in zip(self.arms, self.seeds, strict=True)]
        self.started = False

    def _object(self, obj: ObjectState, t: float) -> tuple[np.ndarray, np.ndarray]:
        sc = self.scenario
        R = np.asarray(obj.rotation, float)
        inertia_world = R @ sc.object.inertia @ R.T  # [kg·m²]
        h_o = object_wrench(sc.object.mass, inertia_world, obj.accel, obj.omega, obj.omega_dot,
                            sc.gravity, sc.d)
        return h_o, self.grasp_points @ R.T

    def _stacked(self, q, dq, ddq, obj: ObjectState, t: float) -> Stacked:
        g = self.scenario.gravity
        Jt = np.concatenate([arm.jacobian_in_world(qi)[self.rows].T
                             for arm, qi in zip(self.arms, q, strict=True)])
        bias = np.concatenate([arm.bias_torque(qi, dqi, ddqi, g)
                               for arm, qi, dqi, ddqi in zip(self.arms, q, dq, ddq, strict=True)])
        h_o, r = self._object(obj, t)
        contacts = team_contacts(self.scenario.arms, np.asarray(obj.rotation, float)[None])
        frames = None if contacts is None else contacts.frames
        if self.drive is None:
            return Stacked(np.array([t], float), h_o[None], r[None], Jt[None], bias[None],
                           contact_frames=frames)
        bias, Jt, centre = stacked_form(self.drive, bias[None], Jt[None],
                                        np.concatenate(dq)[None])
        return Stacked(np.array([t], float), h_o[None], r[None], Jt, bias, tau_centre=centre,
                       contact_frames=frames)

    def from_joints(self, q, dq, ddq, obj: ObjectState, t: float) -> Stacked:
        if not len(q) == len(dq) == len(ddq) == len(self.arms):
            raise AllocatorError(f"need (q, q̇, q̈) of each of the {len(self.arms)} arms")
        return self._stacked([np.asarray(v, float) for v in q], [np.asarray(v, float) for v in dq],
                             [np.asarray(v, float) for v in ddq], obj, t)

    def from_object(self, obj: ObjectState, t: float) -> Stacked:
        from ..arms.states import BRANCH_JUMP, grasp_targets
        from ..errors import BranchJump

        motion = ObjectMotion(np.array([t]), *(np.asarray(v, float)[None] for v in (
            obj.position, obj.rotation, obj.velocity, obj.accel, obj.omega, obj.omega_dot)))
        qs, dqs, ddqs = [], [], []
        for i, arm in enumerate(self.arms):
            pose, twist, accel, _ = grasp_targets(arm, motion, 0)
            q = arm.inverse_kinematics(pose, self.q[i], t=t, q_reference=self.seeds[i])
            if self.started:
                jump = np.abs(q - self.q[i])
                if jump.max() > BRANCH_JUMP:
                    j = int(np.argmax(jump))
                    raise BranchJump(arm.name, arm.joint_names[j], float("nan"), t,
                                     float(jump[j]))
            arm.check_limits(q, t)
            dq, ddq = arm.joint_rates(q, twist, accel, tuple(self.rows), t, warn=False)
            qs.append(q)
            dqs.append(dq)
            ddqs.append(ddq)
        self.q, self.started = qs, True
        return self._stacked(qs, dqs, ddqs, obj, t)
