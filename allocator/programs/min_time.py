"""P6's stage constraints as arrays: the team dynamics along a path, affine in (s̈, ṡ²).

Along a path x(s), s ∈ [0, L], with q_i(s) from IK (FORMULATIONS.md, P6):
v = x′ṡ, a = x′s̈ + x″ṡ², q̇_i = q_i′ṡ, q̈_i = q_i′s̈ + q_i″ṡ², so

    h_o^d(s)  = w_a(s) s̈ + w_b(s) ṡ² + w_g(s),
    τ'_i(s)   = a_i(s) s̈ + b_i(s) ṡ² + g_i(s) + c_i(s) ṡ,

with w_a = (m x′, I ω′), w_b = (m x″, ω′ × I ω′), w_g = (−m g, 0); a_i = M_i q_i′,
b_i = M_i q_i″ + C_i(q_i, q_i′) q_i′, g_i the gravity torque and c_i = D_i q_i′ the
viscous damping (the only term that is not affine in (s̈, ṡ²)).

The path grid s_0 = 0 < … < s_K = L carries x_k = ṡ_k² at the points and a constant
u_k = s̈ on each interval, so x_{k+1} = x_k + 2 Δ_k u_k and the time law is exact
between the points. Each interval k is checked at both of its ends (TOPP-RA's
"interpolation" discretisation): there are wrenches h_a (at s_k, with (u_k, x_k))
and h_b (at s_{k+1}, with (u_k, x_{k+1})) with

    Σ_i G_i h_i = h_o^d,   |τ'_i + J_iᵀ h_i| ≤ τ_max,i.

`StageLP` states these rows on the blocks every program stacks (`Balance`, `Torque`,
the path's terms as `Given` coefficients) over z = [u, x, h_a (N·d), h_b (N·d)], one
instance per interval; `stage_arrays` hands them on as arrays (damping left out: `c_i`
enters only the CasADi transcription).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..contacts import Contacts
from ..drives import Drive, with_drives
from ..errors import AllocatorError
from ..sample import Samples
from .blocks import Balance, Block, Given, Torque, Variable, Wrench
from .contact import ContactRows
from .lp import BlockLP
from .stacked import Stacked, Team


@dataclass(frozen=True)
class PathDynamics:
    """Everything P6 needs at the K + 1 points of the path grid.

    Attributes:
        s: (K + 1,) path parameter [rad on a circle, m on a line], increasing from 0.
        wrench_accel, wrench_speed, wrench_static: (K + 1, d) w_a, w_b, w_g
            [N·s², N·s², N] (and N·m for moments, per unit s).
        grasp_offsets: (K + 1, N, 3) r_i [m].
        jacobians: per arm (K + 1, d, n_i).
        tau_accel, tau_speed, tau_static, tau_damping: per arm (K + 1, n_i)
            a_i, b_i, g_i, c_i [N·m per unit s̈, ṡ², 1, ṡ].
        tau_max: per arm (n_i,) [N·m].
        arm_names: per arm.
        q, dq_ds, ddq_ds: per arm (K + 1, n_i) q_i, q_i′, q_i″ [rad, per unit s, s²].
    """

    s: np.ndarray
    wrench_accel: np.ndarray
    wrench_speed: np.ndarray
    wrench_static: np.ndarray
    grasp_offsets: np.ndarray
    jacobians: tuple[np.ndarray, ...]
    tau_accel: tuple[np.ndarray, ...]
    tau_speed: tuple[np.ndarray, ...]
    tau_static: tuple[np.ndarray, ...]
    tau_damping: tuple[np.ndarray, ...]
    tau_max: tuple[np.ndarray, ...]
    arm_names: tuple[str, ...]
    q: tuple[np.ndarray, ...] = ()
    dq_ds: tuple[np.ndarray, ...] = ()
    ddq_ds: tuple[np.ndarray, ...] = ()
    velocity_max: tuple[np.ndarray, ...] = ()  # per arm (n_i,) [rad/s], |q̇| = |q′| ṡ
    drives: tuple[Drive, ...] = ()  # per arm, its torque range (`allocator.drives`); empty:
    # ±tau_max
    speed: np.ndarray | None = None  # (K + 1,) ṡ [per s] at which a torque–speed line is
    # read (q̇ = q′ ṡ); None: at rest
    contacts: Contacts | None = None  # the grasps that can slip, their frames at the K + 1
    # points (`allocator.contacts`); None: every grasp a weld

    def torque_range(self, limit_scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) [N·m] of every joint, times ``limit_scale``.

        Stacked (Σn_i,); (K + 1, Σn_i) per grid point where a drive's torque falls with
        speed, read at ``speed`` (`allocator.drives.Drive.bounds`).
        """
        if not self.drives:
            tmax = np.concatenate(self.tau_max) * limit_scale
            return -tmax, tmax
        if self.speed is None or all(d.speed_free for d in self.drives):
            return (np.concatenate([d.lower for d in self.drives]) * limit_scale,
                    np.concatenate([d.upper for d in self.drives]) * limit_scale)
        sd = np.asarray(self.speed, float)[:, None]
        parts = [d.bounds(q1 * sd) for d, q1 in zip(self.drives, self.dq_ds, strict=True)]
        return (np.concatenate([lo for lo, _ in parts], axis=1) * limit_scale,
                np.concatenate([up for _, up in parts], axis=1) * limit_scale)

    @property
    def speed_cap(self) -> np.ndarray:
        """(K + 1,) the largest ṡ² [per unit s²] the joint speed limits allow at each point.

        |q̇_j| = |q′_j| ṡ ≤ v_j for every joint of every arm: ṡ² ≤ min_j (v_j / |q′_j|)²
        (inf where no joint moves or none is limited).
        """
        cap = np.full(self.s.size, np.inf)
        for q1, v in zip(self.dq_ds, self.velocity_max, strict=False):
            rate = np.abs(np.asarray(q1, float))
            with np.errstate(divide="ignore"):
                cap = np.minimum(cap, np.min(np.where(rate > 0, (np.asarray(v) / rate) ** 2,
                                                      np.inf), axis=1))
        return cap

    @property
    def d(self) -> int:
        """Task-space dimension."""
        return int(self.wrench_accel.shape[1])

    @property
    def n_arms(self) -> int:
        """Number of arms N."""
        return len(self.jacobians)

    @property
    def damped(self) -> bool:
        """True if some joint has viscous damping along the path (c_i ≠ 0)."""
        return any(np.any(c != 0) for c in self.tau_damping)

    def samples(self, sd: np.ndarray, sdd: np.ndarray, t: np.ndarray | None = None,
                damping: bool = True, points: np.ndarray | None = None,
                limit_scale: float = 1.0) -> Samples:
        """The `Samples` for speeds ṡ and accelerations s̈ at grid points.

        h_o^d = w_a s̈ + w_b ṡ² + w_g and τ'_i = a_i s̈ + b_i ṡ² + g_i (+ c_i ṡ), written for
        the drives' ranges times ``limit_scale`` (`allocator.drives.with_drives`).

        Args:
            sd: (P,) ṡ [per s], one per sample.
            sdd: (P,) s̈ [per s²], one per sample.
            t: (P,) times for messages (default: s at the points).
            damping: include c_i ṡ.
            points: (P,) grid indices of the samples (default: every point, P = K + 1).
            limit_scale: the drives' ranges times this (about 0).
        """
        idx = np.arange(self.s.size) if points is None else np.asarray(points, int)
        sd, sdd = np.asarray(sd, float)[:, None], np.asarray(sdd, float)[:, None]
        wrench = self.wrench_accel[idx] * sdd + self.wrench_speed[idx] * sd**2 + \
            self.wrench_static[idx]
        bias = tuple(a[idx] * sdd + b[idx] * sd**2 + g[idx] + (c[idx] * sd if damping else 0.0)
                     for a, b, g, c in zip(self.tau_accel, self.tau_speed, self.tau_static,
                                           self.tau_damping, strict=True))
        raw = Samples(t=self.s[idx].copy() if t is None else np.asarray(t, float),
                      wrench_object=wrench, grasp_offsets=self.grasp_offsets[idx],
                      jacobians=tuple(J[idx] for J in self.jacobians), tau_bias=bias,
                      tau_max=tuple(t * limit_scale for t in self.tau_max),
                      arm_names=self.arm_names,
                      dq=tuple(q1[idx] * sd for q1 in self.dq_ds) if self.dq_ds else (),
                      contacts=None if self.contacts is None else
                      Contacts(self.contacts.model, self.contacts.frames[idx]))
        if not self.drives:
            return raw
        return with_drives(raw, [Drive(lower=d.lower * limit_scale, upper=d.upper * limit_scale,
                                       no_load_speed=d.no_load_speed) for d in self.drives])


@dataclass(frozen=True)
class StageArrays:
    """The rows of every interval, lo ≤ A z ≤ hi over z = [u, x, h_a (N·d), h_b (N·d)].

    Attributes:
        A: (K, m, n) with m = 2d + 2Σn_i (+ 2c): balance at s_k (d rows), balance at
            s_{k+1} (d), torques at s_k (Σn_i), torques at s_{k+1} (Σn_i), then where
            grasps can slip their c contact rows at s_k and at s_{k+1}.
        lo, hi: (K, m); the balance rows are equalities (lo = hi).
        step: (K,) Δ_k = s_{k+1} − s_k.
    """

    A: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    step: np.ndarray

    @property
    def n(self) -> int:
        """Number of variables."""
        return int(self.A.shape[2])


class StageLP(BlockLP):
    """P6's rows of every interval as a program on blocks: instance k is interval k.

    Variables z = [u, x, h_a (N·d), h_b (N·d)]; rows `Balance` and `Torque` at the
    interval's start (u, x) and end (u, x + 2Δ_k u), the path's terms as `Given`
    coefficients of u and x: Σ G_i h_i − (w_a + 2Δ_k w_b [end]) u − w_b x = w_g and
    τ_lower − g_i ≤ (a_i + 2Δ_k b_i [end]) u + b_i x + J_iᵀ h_i ≤ τ_upper − g_i; where the
    grasps can slip, their contact rows (`allocator.programs.contact.ContactRows`) on h_a
    and h_b, with the contact frames at each end.
    """

    def __init__(self, dyn: PathDynamics, limit_scale: float = 1.0) -> None:
        s = dyn.s
        K, d, N = s.size - 1, dyn.d, dyn.n_arms
        step = np.diff(s)
        lower, upper = dyn.torque_range(limit_scale)
        ta = np.concatenate(dyn.tau_accel, axis=1)  # (K + 1, J)
        tb = np.concatenate(dyn.tau_speed, axis=1)
        Jt = np.concatenate([J.transpose(0, 2, 1) for J in dyn.jacobians], axis=1)
        model = None if dyn.contacts is None else dyn.contacts.model
        frames = None if dyn.contacts is None else dyn.contacts.frames
        balances: list[Block] = []
        torques: list[Block] = []
        grips: list[Block] = []
        self.ends: list[tuple[list[Block], Stacked]] = []
        for end, (pts, h) in enumerate(((slice(0, K), "h_a"), (slice(1, K + 1), "h_b"))):
            shift = (2 * step if end else np.zeros(K))[:, None]  # x′ = x + shift · u
            wa, wb = dyn.wrench_accel[pts], dyn.wrench_speed[pts]
            blocks: list[Block] = [
                Balance(h, terms=(Given("u", -(wa + wb * shift)), Given("x", -wb))),
                Torque(Wrench(h), Given("u", ta[pts] + tb[pts] * shift), Given("x", tb[pts]))]
            balances.append(blocks[0])
            torques.append(blocks[1])
            if model is not None:
                blocks.append(ContactRows(h))
                grips.append(blocks[2])
            J = Jt.shape[1]
            self.ends.append((blocks, Stacked(
                s[pts], dyn.wrench_static[pts], dyn.grasp_offsets[pts], Jt[pts],
                np.concatenate(dyn.tau_static, axis=1)[pts],
                tau_lower=np.broadcast_to(lower[pts] if lower.ndim == 2 else lower, (K, J)),
                tau_upper=np.broadcast_to(upper[pts] if upper.ndim == 2 else upper, (K, J)),
                contact_frames=None if frames is None else frames[pts])))
        team = Team.of(dyn.tau_max, d, dyn.arm_names, model)
        super().__init__(team, K, [Variable("u", ()), Variable("x", ()),
                                   Variable("h_a", (N, d)), Variable("h_b", (N, d))],
                         [*balances, *torques, *grips], {}, maximise=True, name="P6 stage")
        for blocks, st in self.ends:
            for b in blocks:
                b.fill(self, st, None)
        self.step = step


def stage_arrays(dyn: PathDynamics, limit_scale: float = 1.0) -> StageArrays:
    """The damping-free P6 rows of every interval (see the module), from `StageLP`.

    Args:
        dyn: the path's dynamics.
        limit_scale: the torque limits are τ_max,i · limit_scale (≤ 1: a margin).

    Row by row, at the interval's start point p = k (u, x) and end point p = k + 1
    (u, x + 2Δ_k u): balance −w_a u − w_b x′ + [G] h = w_g, and torques
    τ_lower − g_i ≤ a_i u + b_i x′ + J_iᵀ h_i ≤ τ_upper − g_i, with x′ = x or x + 2Δ_k u
    (`PathDynamics.torque_range`, scaled about 0).
    """
    if not 0 < limit_scale <= 1:
        raise AllocatorError(f"limit_scale must be in (0, 1], got {limit_scale}")
    if dyn.s.size < 2 or np.any(np.diff(dyn.s) <= 0):
        raise AllocatorError("the path grid needs ≥ 2 increasing points")
    lp = StageLP(dyn, limit_scale)
    n = lp.n
    return StageArrays(lp.A.copy(), lp.bl[:, n:].copy(), lp.bu[:, n:].copy(), lp.step)
