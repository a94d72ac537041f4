"""Constraint blocks: each kind of constraint written once, for both engines.

A program (`allocator.programs.lp.BlockLP`) is its variables, its objective and a stack of
blocks. Each block owns a range of rows of ``bl ≤ A x ≤ bu`` (and may bound its variables):
it writes its constant entries once (`Block.place`) and the entries that change from sample
to sample for S stacked samples at once (`Block.fill`); `Block.dynamic` lists the latter,
so that a warm engine knows the sparsity pattern before the first sample. The reference
engine fills one sample and hands the rows to any backend as a `Program`; the fast engine
fills a chunk of samples and re-solves them warm. Neither has a copy of a row.

========================  ====================================================================
`Torque`                  the joint torques: τ_lower ≤ τ' + Σ terms ≤ τ_upper at every joint
                          (or u τ_lower ≤ … ≤ u τ_upper with a scale variable u). The only
                          place where τ', Jᵀ and the limits meet. Its terms say how each
                          variable moves the torques: `Rate` (k_i a_i), `Along` (J_iᵀ
                          (0, v_i e), e given per sample: P3′), `CounterUnit`
                          (s_i J_iᵀ ĥ_Δ), `MomentArm` (J_iᵀ (0, m_i)), `Wrench` (J_iᵀ h_i),
                          `Given` (a scalar's coefficients the caller knows: P6's s̈, ṡ²);
                          `Shift` adds α_i J_iᵀ h_Δ to τ' (P1)
`Balance`                 the object's wrench balance Σ G_i h_i = λ h_o^d (+ a carried load)
`Sum`                     Σ of a variable = a constant (Σ β = 1)
`CounterShare`            P2's sharing of the counter-moment: Σ s_i = ‖t_Δ‖, s ≥ 0
`MomentShare`             P3's sharing: Σ m_i + Σ β_i (r_i × f_o) = 0
`GraspBox`                |h_i| ≤ h_max, elementwise bounds on the wrenches
`FrictionCone`            Coulomb cones at the grasps: two rows per arm in the plane, a
                          second-order cone per arm in space (for a conic backend)
========================  ====================================================================

The per-sample torque range comes from `Stacked.tau_lower` and ``tau_upper`` where the
samples carry one (asymmetric drives, torque that falls with speed), else ±τ_max of the team.
Notation of FORMULATIONS.md; the flat index of entry (row r, column c) of one sample's A is
``r · n + c``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..errors import AllocatorError
from .stacked import T_DELTA_EPS, ClosedForms, Stacked

if TYPE_CHECKING:
    from .lp import BlockLP

__all__ = [
    "G_ENTRIES", "Along", "Balance", "Block", "CounterShare", "CounterUnit", "Friction",
    "FrictionCone", "Given", "GraspBox", "MomentArm", "MomentShare", "Rate", "Shift", "Sum",
    "Term", "Torque", "Variable", "Wrench",
]

NO_INDEX = np.zeros(0, dtype=np.intp)

# G_i's entries that depend on r_i: (row, column within arm i's block, component of r, sign)
G_ENTRIES = {3: ((2, 0, 2, 1.0), (2, 1, 0, -1.0)),  # t_y += r_z f_x − r_x f_z
             6: ((3, 1, 2, -1.0), (3, 2, 1, 1.0), (4, 0, 2, 1.0), (4, 2, 0, -1.0),
                 (5, 0, 1, -1.0), (5, 1, 0, 1.0))}  # t += S(r) f


@dataclass(frozen=True)
class Variable:
    """One named block of x: its shape and its constant bounds (scalars or arrays)."""

    name: str
    shape: tuple[int, ...]
    lower: float | np.ndarray = -np.inf
    upper: float | np.ndarray = np.inf


def _rate(st: Stacked, cf: ClosedForms | None) -> np.ndarray:
    """A = J_iᵀ h_o^d (S, Σn_i) [N·m], from the closed forms where they were computed."""
    return cf.rate if cf is not None else (st.Jt @ st.wrench_object[:, :, None])[:, :, 0]


def _need(cf: ClosedForms | None, what: str) -> ClosedForms:
    if cf is None:
        raise AllocatorError(f"{what} needs the closed forms (a = J_iᵀ h_o^d, t_Δ, "
                             "c = J_iᵀ h_Δ: `programs.stacked.closed_forms`)")
    return cf


# --- the block's interface -------------------------------------------------------------

class Block:
    """Rows of one kind of constraint (module docstring). Subclasses set ``rows`` in `size`."""

    rows = 0
    row0 = 0

    def size(self, lp: BlockLP) -> int:
        """Its number of rows, for the program's team and variables."""
        return self.rows

    def place(self, lp: BlockLP, row0: int) -> None:
        """Write the constant entries and bounds of rows row0 … row0 + rows, once."""
        self.row0 = row0

    def fill(self, lp: BlockLP, st: Stacked, cf: ClosedForms | None) -> None:
        """Write the entries that change, for the samples ``st`` (rows 0 … len(st) of lp)."""

    def dynamic(self, lp: BlockLP) -> np.ndarray:
        """Flat indices (into one sample's A, shape (m, n)) of the entries `fill` writes."""
        return NO_INDEX

    def cones(self, lp: BlockLP) -> tuple[np.ndarray, ...]:
        """Second-order cones x[idx[0]] ≥ ‖x[idx[1:]]‖ it adds (for a conic backend)."""
        return ()

    def _bounds(self, lp: BlockLP) -> tuple[slice, slice]:
        """The columns of ``bl``/``bu`` of this block's rows."""
        a = lp.n + self.row0
        return slice(a, a + self.rows), slice(a, a + self.rows)


# --- the joint torques ------------------------------------------------------------------

class Term:
    """How one variable moves the joint torques: entries under its columns in `Torque`'s rows."""

    def __init__(self, var: str) -> None:
        self.var = var
        self.flat = NO_INDEX

    def place(self, lp: BlockLP, rows: np.ndarray) -> None:
        """Keep the flat indices of its entries in the stacked joint rows ``rows`` (Σn_i,)."""
        raise NotImplementedError

    def values(self, lp: BlockLP, st: Stacked, cf: ClosedForms | None) -> np.ndarray:
        """(S, len(flat)) its entries at the samples ``st``."""
        raise NotImplementedError


class Rate(Term):
    """k_i a_j at arm i's joints j: the capability k_i scales the task's torque a = J_iᵀ h_o^d."""

    def place(self, lp: BlockLP, rows: np.ndarray) -> None:
        """See `Term.place`."""
        self.flat = rows * lp.n + lp.column(self.var)[lp.team.arm_of_joint]

    def values(self, lp: BlockLP, st: Stacked, cf: ClosedForms | None) -> np.ndarray:
        """See `Term.values`."""
        return _rate(st, cf)


class CounterUnit(Term):
    """s_i c_j / ‖t_Δ‖: s_i = α_i ‖t_Δ‖ [N·m] of the counter-moment, c = J_iᵀ h_Δ (P2).

    0 where ‖t_Δ‖ < `T_DELTA_EPS` (or t_Δ is NaN: K0 = inf), where `CounterShare` fixes s = 0.
    """

    def place(self, lp: BlockLP, rows: np.ndarray) -> None:
        """See `Term.place`."""
        self.flat = rows * lp.n + lp.column(self.var)[lp.team.arm_of_joint]

    def values(self, lp: BlockLP, st: Stacked, cf: ClosedForms | None) -> np.ndarray:
        """See `Term.values`."""
        return _need(cf, "P2's counter-moment").counter_unit


class MomentArm(Term):
    """J_iᵀ (0, m_i): the moment m_i arm i adds (P3; in the plane m_i is about y)."""

    def place(self, lp: BlockLP, rows: np.ndarray) -> None:
        """See `Term.place`."""
        team = lp.team
        p = 1 if team.d == 3 else 3
        cols = lp.column(self.var).reshape(team.n_arms, p)
        self.moments = [2] if team.d == 3 else [3, 4, 5]  # moment rows of the task wrench
        self.flat = (np.repeat(rows, p) * lp.n + cols[team.arm_of_joint].reshape(-1))

    def values(self, lp: BlockLP, st: Stacked, cf: ClosedForms | None) -> np.ndarray:
        """See `Term.values`."""
        return st.Jt[:, :, self.moments].reshape(len(st), -1)


class Along(Term):
    """J_iᵀ (0, v_i e): arm i adds the moment v_i e, e a direction of the sample (P3′).

    ``directions``: (S, 3) for a variable of shape (N,), (S, p, 3) for one of shape
    (N, p), world axes (in the plane only e_y acts), set before each `Block.fill` (P3′ at
    a fixed moment: α_i along μ₀, w_iq along E_q, `allocator.programs.joint.P3FixedMoment`).
    """

    def __init__(self, var: str) -> None:
        super().__init__(var)
        self.directions = np.zeros((0, 3))

    def place(self, lp: BlockLP, rows: np.ndarray) -> None:
        """See `Term.place`."""
        team = lp.team
        cols = lp.column(self.var).reshape(team.n_arms, -1)
        self.flat = (rows[:, None] * lp.n + cols[team.arm_of_joint]).reshape(-1)

    def values(self, lp: BlockLP, st: Stacked, cf: ClosedForms | None) -> np.ndarray:
        """See `Term.values`."""
        S, e = len(st), self.directions[:len(st)]
        if lp.team.d == 3:
            M = np.zeros(st.Jt.shape[:2] + (3,))
            M[..., 1] = st.Jt[..., 2]  # the plane's moment is the y component
        else:
            M = st.Jt[..., 3:]
        if e.ndim == 2:
            return np.einsum("snk,sk->sn", M, e)
        return np.einsum("snk,sqk->snq", M, e).reshape(S, -1)


class Wrench(Term):
    """J_iᵀ h_i: the wrench h_i arm i applies (P4, P5), block-diagonal under h."""

    def place(self, lp: BlockLP, rows: np.ndarray) -> None:
        """See `Term.place`."""
        d, team = lp.team.d, lp.team
        cols = lp.column(self.var).reshape(team.n_arms, d)
        self.flat = np.repeat(rows, d) * lp.n + cols[team.arm_of_joint].reshape(-1)

    def values(self, lp: BlockLP, st: Stacked, cf: ClosedForms | None) -> np.ndarray:
        """See `Term.values`."""
        return st.Jt.reshape(len(st), -1)


class Given(Term):
    """v c_r: a scalar variable v whose coefficient in each of the block's rows is the caller's.

    ``values`` (S, rows) per instance: P6's s̈ and ṡ² move the joint torques (a_i s̈ + b_i ṡ²)
    and the object's wrench (w_a s̈ + w_b ṡ²) by numbers known before the program is built
    (`allocator.programs.min_time`). It serves `Torque` and `Balance`.
    """

    def __init__(self, var: str, values: np.ndarray) -> None:
        super().__init__(var)
        self.given = np.asarray(values, float)

    def place(self, lp: BlockLP, rows: np.ndarray) -> None:
        """See `Term.place`."""
        self.flat = rows * lp.n + int(lp.column(self.var)[0])

    def values(self, lp: BlockLP, st: Stacked, cf: ClosedForms | None) -> np.ndarray:
        """See `Term.values`."""
        return self.given[:len(st)]


class Shift:
    """α_i c_j added to τ' (P1: arm i carries α_i of the counter-wrench h_Δ; α from ``cf``)."""

    def torque(self, lp: BlockLP, st: Stacked, cf: ClosedForms | None) -> np.ndarray:
        """(S, Σn_i) [N·m]."""
        cf = _need(cf, "P1's counter-wrench")
        return cf.alpha[:, lp.team.arm_of_joint] * cf.counter


class Torque(Block):
    """τ_lower ≤ τ' + Σ terms ≤ τ_upper at every joint of every arm (module docstring).

    With ``scale`` (P5's u): T x − u τ_upper ≤ −τ' and T x − u τ_lower ≥ −τ', two rows per
    joint. ``shift`` adds a known torque to τ' (P1). The range is the samples' own
    (`Stacked.torque_range`).
    """

    def __init__(self, *terms: Term, scale: str | None = None, shift: Shift | None = None):
        self.terms, self.scale, self.shift = terms, scale, shift

    def size(self, lp: BlockLP) -> int:
        """See `Block.size`."""
        J = lp.team.n_total
        self.rows = J if self.scale is None else 2 * J
        return self.rows

    def place(self, lp: BlockLP, row0: int) -> None:
        """See `Block.place`."""
        super().place(lp, row0)
        J = lp.team.n_total
        rows = row0 + np.arange(J)
        self._flats = []  # per term, its entries in each set of rows
        for term in self.terms:
            term.place(lp, rows)
            self._flats.append((term.flat,) if self.scale is None else
                               (term.flat, term.flat + J * lp.n))  # and in the second set
        self._lower, self._upper = -lp.team.tau_max, lp.team.tau_max
        a = lp.n + row0
        self._first, self._second = slice(a, a + J), slice(a + J, a + 2 * J)
        self._u_flat = NO_INDEX
        if self.scale is not None:
            u = int(lp.column(self.scale)[0])
            self._u_flat = np.concatenate([rows, rows + J]) * lp.n + u
            lower, upper = -lp.team.tau_max, lp.team.tau_max
            lp.A2[:, self._u_flat] = -np.concatenate([upper, lower])

    def fill(self, lp: BlockLP, st: Stacked, cf: ClosedForms | None) -> None:
        """See `Block.fill`."""
        S = st.t.shape[0]
        A2 = lp.A2
        for term, flats in zip(self.terms, self._flats, strict=True):
            v = term.values(lp, st, cf)
            for flat in flats:
                A2[:S, flat] = v
        bu, bl = lp.bu[:S], lp.bl[:S]
        bias = st.bias if self.shift is None else st.bias + self.shift.torque(lp, st, cf)
        ranged = st.tau_lower is not None or st.tau_upper is not None
        lower, upper = st.torque_range(lp.team) if ranged else (self._lower, self._upper)
        if self.scale is not None and st.tau_centre is not None:
            # u scales the range about 0, not about its middle c/σ: τ' and the range move
            # back by c/σ (`allocator.drives`)
            bias = bias + st.tau_centre
            lower, upper = lower + st.tau_centre, upper + st.tau_centre
            ranged = True
        self.bias = bias
        if self.scale is None:
            np.subtract(upper, bias, out=bu[:, self._first])
            np.subtract(lower, bias, out=bl[:, self._first])
            return
        np.negative(bias, out=bu[:, self._first])
        np.negative(bias, out=bl[:, self._second])
        if ranged:
            J = lp.team.n_total
            A2[:, self._u_flat[:J]] = -np.broadcast_to(upper, (S, J))
            A2[:, self._u_flat[J:]] = -np.broadcast_to(lower, (S, J))

    def dynamic(self, lp: BlockLP) -> np.ndarray:
        """See `Block.dynamic`."""
        return np.concatenate([f for flats in self._flats for f in flats] + [self._u_flat])

    def torque_map(self, lp: BlockLP, k: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """(T (Σn_i, n), τ' (Σn_i,)) of instance k after `fill`: the joint torques are τ' + T x."""
        J = lp.team.n_total
        T = lp.A[k, self.row0:self.row0 + J].copy()
        if self.scale is not None:
            T[:, lp.column(self.scale)] = 0.0
        return T, np.asarray(self.bias[k], float)


# --- the object's balance and the sharing rules ----------------------------------------------

class Balance(Block):
    """Σ_i G_i h_i − λ h_o^d = load (with ``scale`` λ, P4) or Σ_i G_i h_i = h_o^d + load (P5).

    G_i = [[I, 0], [S(r_i), I]] (the planar rows x, z, ω_y); ``load`` is `Stacked.load`
    where the samples carry one (a failed arm's share), else 0. ``terms`` (`Given`) add
    variables whose coefficients the caller knows (P6: Σ G_i h_i − w_a s̈ − w_b ṡ² = w_g).
    """

    def __init__(self, var: str, scale: str | None = None, terms: tuple[Given, ...] = ()
                 ) -> None:
        self.var, self.scale, self.terms = var, scale, terms

    def size(self, lp: BlockLP) -> int:
        """See `Block.size`."""
        self.rows = lp.team.d
        return self.rows

    def place(self, lp: BlockLP, row0: int) -> None:
        """See `Block.place`."""
        super().place(lp, row0)
        d, N, n = lp.team.d, lp.team.n_arms, lp.n
        cols = lp.column(self.var).reshape(N, d)
        for i in range(N):
            lp.A[:, row0 + np.arange(d), cols[i]] = 1.0
        ent = G_ENTRIES[d]
        rows = np.array([row0 + e[0] for _ in range(N) for e in ent])
        gcols = np.array([cols[i, e[1]] for i in range(N) for e in ent])
        self._g_flat = rows * n + gcols
        self._g_src = np.repeat(np.arange(N), len(ent)) * 3 + np.tile([e[2] for e in ent], N)
        self._g_sign = np.tile([e[3] for e in ent], N)
        self._s_flat = NO_INDEX
        if self.scale is not None:
            self._s_col = int(lp.column(self.scale)[0])
            self._s_flat = (row0 + np.arange(d)) * n + self._s_col
        for term in self.terms:
            term.place(lp, row0 + np.arange(d))
        lp.equalities(slice(row0, row0 + d))
        lp.bu[:, n + row0:n + row0 + d] = lp.bl[:, n + row0:n + row0 + d] = 0.0

    def fill(self, lp: BlockLP, st: Stacked, cf: ClosedForms | None) -> None:
        """See `Block.fill`."""
        S, d, a = len(st), lp.team.d, lp.n + self.row0
        lp.A2[:S, self._g_flat] = self._g_sign * st.grasp_offsets.reshape(S, -1)[:, self._g_src]
        for term in self.terms:
            lp.A2[:S, term.flat] = term.values(lp, st, cf)
        if self.scale is not None:  # −h_o^d under λ: a strided view, no gather
            np.negative(st.wrench_object, out=lp.A[:S, self.row0:self.row0 + d, self._s_col])
            if st.load is None:
                return
            rhs = st.load
        else:
            rhs = st.wrench_object if st.load is None else st.wrench_object + st.load
        lp.bu[:S, a:a + d] = rhs
        lp.bl[:S, a:a + d] = rhs

    def dynamic(self, lp: BlockLP) -> np.ndarray:
        """See `Block.dynamic`."""
        return np.concatenate([self._g_flat, self._s_flat, *(t.flat for t in self.terms)])


class Sum(Block):
    """Σ var = total, one equality row (Σ β = 1)."""

    rows = 1

    def __init__(self, var: str, total: float = 1.0) -> None:
        self.var, self.total = var, total

    def place(self, lp: BlockLP, row0: int) -> None:
        """See `Block.place`."""
        super().place(lp, row0)
        lp.A[:, row0, lp.column(self.var)] = 1.0
        lp.equalities(slice(row0, row0 + 1))
        lp.bu[:, lp.n + row0] = lp.bl[:, lp.n + row0] = self.total


class CounterShare(Block):
    """Σ s_i = ‖t_Δ‖, s ≥ 0 (or free: ``nonneg=False``): P2's α_i = s_i / ‖t_Δ‖ share t_Δ.

    Where ‖t_Δ‖ < `T_DELTA_EPS` (or is NaN) α has no effect: s = 0 there (Σ s = 0 with
    s ≥ 0; s free is fixed by its bounds).
    """

    rows = 1

    def __init__(self, var: str, nonneg: bool = True) -> None:
        self.var, self.nonneg = var, nonneg

    def place(self, lp: BlockLP, row0: int) -> None:
        """See `Block.place`."""
        super().place(lp, row0)
        cols = lp.column(self.var)
        self._span = slice(int(cols[0]), int(cols[-1]) + 1)
        lp.A[:, row0, cols] = 1.0
        lp.equalities(slice(row0, row0 + 1))
        if self.nonneg:
            lp.bl[:, self._span] = 0.0

    def fill(self, lp: BlockLP, st: Stacked, cf: ClosedForms | None) -> None:
        """See `Block.fill`."""
        S, a = st.t.shape[0], lp.n + self.row0
        norm = _need(cf, "P2's counter-moment").t_norm
        active = norm >= T_DELTA_EPS
        total = norm if self.nonneg and active.all() else np.where(active, norm, 0.0)
        lp.bu[:S, a] = total
        lp.bl[:S, a] = total
        if not self.nonneg:
            on = active[:, None]
            lp.bu[:S, self._span] = np.where(on, np.inf, 0.0)
            lp.bl[:S, self._span] = np.where(on, -np.inf, 0.0)


class MomentShare(Block):
    """Σ m_i + Σ β_i (r_i × f_o) = 0: the arms' moments m_i carry −t_Δ(β) (P3; p rows)."""

    def __init__(self, moments: str, beta: str) -> None:
        self.moments, self.beta = moments, beta

    def size(self, lp: BlockLP) -> int:
        """See `Block.size`."""
        self.rows = 1 if lp.team.d == 3 else 3
        return self.rows

    def place(self, lp: BlockLP, row0: int) -> None:
        """See `Block.place`."""
        super().place(lp, row0)
        p, N, n = self.rows, lp.team.n_arms, lp.n
        m = lp.column(self.moments).reshape(N, p)
        for i in range(N):
            lp.A[:, row0 + np.arange(p), m[i]] = 1.0
        b = lp.column(self.beta)
        self._rf_flat = ((row0 + np.arange(p))[:, None] * n + b[None, :]).reshape(-1)
        lp.equalities(slice(row0, row0 + p))
        lp.bu[:, n + row0:n + row0 + p] = lp.bl[:, n + row0:n + row0 + p] = 0.0

    def fill(self, lp: BlockLP, st: Stacked, cf: ClosedForms | None) -> None:
        """See `Block.fill`."""
        S, p = len(st), self.rows
        h = st.wrench_object
        f = np.zeros((S, 3))
        if lp.team.d == 3:
            f[:, 0], f[:, 2] = h[:, 0], h[:, 1]
        else:
            f[:] = h[:, :3]
        rf = np.cross(st.grasp_offsets, f[:, None, :])  # (S, N, 3) r_i × f_o [N·m]
        rf = rf[:, :, [1]] if p == 1 else rf
        lp.A2[:S, self._rf_flat] = rf.transpose(0, 2, 1).reshape(S, -1)

    def dynamic(self, lp: BlockLP) -> np.ndarray:
        """See `Block.dynamic`."""
        return self._rf_flat


# --- the grasps ---------------------------------------------------------------------------

class GraspBox(Block):
    """|h_i| ≤ h_max elementwise: bounds on the wrenches, no rows.

    ``box``: magnitudes of shape (), (d,) or (N, d) [N, N·m], inf allowed.
    """

    def __init__(self, var: str, box: np.ndarray | float) -> None:
        self.var, self.box = var, np.asarray(box, float)

    def place(self, lp: BlockLP, row0: int) -> None:
        """See `Block.place`."""
        super().place(lp, row0)
        N, d, box = lp.team.n_arms, lp.team.d, self.box
        if box.shape not in ((), (d,), (N, d)) or np.any(box < 0) or np.any(np.isnan(box)):
            raise AllocatorError(f"grasp box must be non-negative magnitudes of shape (), "
                                 f"({d},) or ({N}, {d}), got {box}")
        cols = lp.column(self.var)
        flat = np.broadcast_to(box, (N, d)).reshape(-1)
        lp.bl[:, cols] = -flat
        lp.bu[:, cols] = flat


@dataclass(frozen=True)
class Friction:
    """Coulomb friction at every grasp, for P4 and P5 (`FrictionCone`).

    f_i, the force arm i applies to the object, with normal component
    f_n,i = n_i·f_i and tangential part f_t,i = f_i − f_n,i n_i, must satisfy
    ‖f_t,i‖ ≤ μ_i f_n,i (so f_n,i ≥ 0: the arm pushes along n_i). Moments are not
    limited by friction; bound them with a grasp box. In the plane the cone is
    |f_t| ≤ μ f_n with f = (f_x, f_z), i.e. two linear rows (the program stays
    an LP); in space it is a second-order cone (SOCP).

    Attributes:
        normals: (N, 3) n_i, world axes, pointing into the object (normalised here).
        mu: (N,) or scalar μ_i > 0.
    """

    normals: np.ndarray
    mu: np.ndarray | float


def _tangents(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    e = np.eye(3)[np.argmin(np.abs(n))]
    t1 = np.cross(n, e)
    t1 /= np.linalg.norm(t1)
    return t1, np.cross(n, t1)


class FrictionCone(Block):
    """`Friction` on the forces of h, as rows.

    In the plane |t·f| − μ n·f ≤ 0 (two rows per arm); in space z_i = (μ n·f, t1·f, t2·f)
    (three equality rows per arm) with z_i in a second-order cone.
    """

    def __init__(self, var: str, friction: Friction, cone_var: str = "z") -> None:
        self.var, self.friction, self.cone_var = var, friction, cone_var

    def size(self, lp: BlockLP) -> int:
        """See `Block.size`."""
        N = lp.team.n_arms
        self.rows = 2 * N if lp.team.d == 3 else 3 * N
        return self.rows

    def place(self, lp: BlockLP, row0: int) -> None:
        """See `Block.place`."""
        super().place(lp, row0)
        N, d, n = lp.team.n_arms, lp.team.d, lp.n
        normals = np.asarray(self.friction.normals, float).reshape(N, 3)
        mu = np.broadcast_to(np.asarray(self.friction.mu, float), (N,))
        if np.any(mu <= 0) or not np.all(np.isfinite(mu)):
            raise AllocatorError(f"friction coefficients must be finite and > 0, got {mu}")
        h = lp.column(self.var).reshape(N, d)
        self._cones: list[np.ndarray] = []
        for i in range(N):
            nv = normals[i] if d == 6 else normals[i][[0, 2]]
            if np.linalg.norm(nv) == 0:
                raise AllocatorError(
                    f"friction normal of arm {i} has no component in the task space")
            nv = nv / np.linalg.norm(nv)
            if d == 3:  # |t·f| ≤ μ n·f with f = (f_x, f_z), t ⟂ n
                tv = np.array([-nv[1], nv[0]])
                for j, s in enumerate((1.0, -1.0)):
                    lp.A[:, row0 + 2 * i + j, h[i, :2]] = s * tv - mu[i] * nv
                    lp.bu[:, n + row0 + 2 * i + j] = 0.0
            else:  # z_i − C f_i = 0, z_i in the second-order cone
                z = lp.column(self.cone_var).reshape(N, 3)[i]
                C = np.vstack([mu[i] * nv, *_tangents(nv)])
                r = row0 + 3 * i + np.arange(3)
                lp.A[:, r[:, None], h[i, :3][None, :]] = -C
                lp.A[:, r, z] = 1.0
                lp.bu[:, n + r] = lp.bl[:, n + r] = 0.0
                lp.equalities(slice(row0 + 3 * i, row0 + 3 * i + 3))
                self._cones.append(z.copy())

    def cones(self, lp: BlockLP) -> tuple[np.ndarray, ...]:
        """See `Block.cones`."""
        return tuple(self._cones)
