"""The allocation programs P0–P5 as plain data: build once, then hand to any backend.

Every program is stored in one minimisation form::

    min  ½ xᵀ P x + cᵀ x + c0
    s.t. A_eq x = b_eq,   A_ub x ≤ b_ub,   lb ≤ x ≤ ub,
         x[idx[0]] ≥ ‖x[idx[1:]]‖₂   for every cone ``idx``.

P0–P4 maximise a capability. They are stored as the minimisation of the negated
objective, with ``sense = "max"``: the program's value is −(cᵀx* + c0), which is
what `Program.value` and every backend's `Solution.objective` report.

The builders take a `Sample` (arrays only). For a given number of arms, joints,
task dimension and options, the matrix pattern of a program is the same at every
sample: only the numbers change (dense storage, structural zeros included).

Notation (FORMULATIONS.md): a_i = J_iᵀ h_o^d, τ'_i the bias torque, τ_max,i the
limits, G_i the grasp matrices, t_Δ = (Σ β_i r_i) × f_o, h_Δ = (0, −t_Δ).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal, NamedTuple

import numpy as np

from .capability import DEFAULT_RULE, capability_p0, disturbance_moment, rule_coefficients
from .errors import AllocatorError, SolverFailed
from .sample import Sample, Samples
from .wrench import force_part, grasp_matrix, moment_wrench

if TYPE_CHECKING:
    from .solvers.base import Solution

SUM_TOL = 1e-9  # accepted |Σβ − 1|, |Σα − 1|
ALPHA_EPS = 1e-12  # |t_Δ| [N·m] below which α cannot be recovered from m


class Residuals(NamedTuple):
    """Largest violation of each constraint family at a point (0 when satisfied)."""

    eq: float  # max |A_eq x − b_eq|
    ub: float  # max (A_ub x − b_ub)⁺
    bounds: float  # max (lb − x)⁺, (x − ub)⁺
    cones: float  # max (‖x[idx[1:]]‖ − x[idx[0]])⁺

    @property
    def worst(self) -> float:
        """The largest of the four."""
        return max(self)


@dataclass(frozen=True, eq=False)
class Program:
    """One LP, QP or SOCP in the minimisation form of the module docstring.

    Attributes:
        name: e.g. ``"P4"``.
        sense: ``"max"`` if the program's value is −(½xᵀPx + cᵀx + c0), else ``"min"``.
        c, A_eq, b_eq, A_ub, b_ub, lb, ub: dense arrays; bounds may be ±inf.
        P: (n, n) symmetric PSD, or None for LP/SOCP.
        c0: constant of the objective.
        cones: index arrays of second-order cones x[idx[0]] ≥ ‖x[idx[1:]]‖.
        layout: variable name → (slice of x, shape), e.g. ``"h": (slice(0, 12), (4, 3))``.
        meta: numbers the builder used (β, t_Δ, sign, ...), for reading results.
    """

    name: str
    sense: Literal["max", "min"]
    c: np.ndarray
    A_eq: np.ndarray
    b_eq: np.ndarray
    A_ub: np.ndarray
    b_ub: np.ndarray
    lb: np.ndarray
    ub: np.ndarray
    layout: dict[str, tuple[slice, tuple[int, ...]]]
    P: np.ndarray | None = None
    c0: float = 0.0
    cones: tuple[np.ndarray, ...] = ()
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        n = self.c.shape[0]
        shapes = {"A_eq": (self.b_eq.shape[0], n), "A_ub": (self.b_ub.shape[0], n)}
        for key, shape in shapes.items():
            if getattr(self, key).shape != shape:
                raise AllocatorError(f"program {self.name}: {key} has shape "
                                     f"{getattr(self, key).shape}, expected {shape}")
        if self.lb.shape != (n,) or self.ub.shape != (n,):
            raise AllocatorError(f"program {self.name}: bounds must have shape ({n},)")
        if self.P is not None and self.P.shape != (n, n):
            raise AllocatorError(f"program {self.name}: P must have shape ({n}, {n})")

    @property
    def n(self) -> int:
        """Number of variables."""
        return int(self.c.shape[0])

    @property
    def kind(self) -> Literal["LP", "QP", "SOCP"]:
        """Program class: ``"SOCP"`` with cones, ``"QP"`` with P, else ``"LP"``."""
        if self.cones:
            return "SOCP"
        return "QP" if self.P is not None else "LP"

    @property
    def names(self) -> tuple[str, ...]:
        """One name per entry of x, e.g. ``h[2,1]``, ``lam``."""
        out = [""] * self.n
        for key, (sl, shape) in self.layout.items():
            idx = list(np.ndindex(*shape)) if shape else [()]
            for j, ix in zip(range(sl.start, sl.stop), idx, strict=True):
                out[j] = key + (f"[{','.join(map(str, ix))}]" if ix else "")
        return tuple(out)

    def part(self, x: np.ndarray, name: str) -> np.ndarray:
        """The variable ``name`` read out of x, in its shape (a 0-d array for scalars)."""
        sl, shape = self.layout[name]
        return np.asarray(x)[sl].reshape(shape)

    def minimised(self, x: np.ndarray) -> float:
        """½xᵀPx + cᵀx + c0, the stored (minimisation) objective."""
        f = float(self.c @ x) + self.c0
        return f + 0.5 * float(x @ self.P @ x) if self.P is not None else f

    def value(self, x: np.ndarray) -> float:
        """The program's objective in its own sense (λ for P4, u for P5, Σk for P0–P3)."""
        f = self.minimised(x)
        return -f if self.sense == "max" else f

    def residuals(self, x: np.ndarray) -> Residuals:
        """Largest violation of each constraint family at x (absolute, in the rows' units)."""
        x = np.asarray(x, float)
        eq = np.abs(self.A_eq @ x - self.b_eq).max(initial=0.0)
        ub = np.maximum(self.A_ub @ x - self.b_ub, 0.0).max(initial=0.0)
        bd = max(np.maximum(self.lb - x, 0.0).max(initial=0.0),
                 np.maximum(x - self.ub, 0.0).max(initial=0.0))
        cone = max((np.linalg.norm(x[i[1:]]) - x[i[0]] for i in self.cones), default=0.0)
        return Residuals(float(eq), float(ub), float(bd), float(max(cone, 0.0)))

    def max_violation(self, x: np.ndarray) -> float:
        """The worst of `residuals`."""
        return self.residuals(x).worst


@dataclass(frozen=True)
class Friction:
    """Coulomb friction at every grasp, for P4 and P5.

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


# --- helpers ------------------------------------------------------------------------


def _layout(*blocks: tuple[str, tuple[int, ...]]) -> tuple[dict, int]:
    out, start = {}, 0
    for name, shape in blocks:
        size = int(np.prod(shape)) if shape else 1
        out[name] = (slice(start, start + size), shape)
        start += size
    return out, start


def _joint_rows(sample: Sample) -> list[slice]:
    ends = np.cumsum([b.shape[0] for b in sample.tau_bias])
    return [slice(int(e - b.shape[0]), int(e)) for e, b in zip(ends, sample.tau_bias, strict=True)]


def _torque_rows(T: np.ndarray, bias: np.ndarray, tau_max: np.ndarray,
                 scale: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Rows of |bias + T x| ≤ tau_max (or ≤ u·tau_max, when ``scale`` is u's column)."""
    A = np.vstack([T, -T])
    if scale is None:
        return A, np.concatenate([tau_max - bias, tau_max + bias])
    A[:, scale] -= np.concatenate([tau_max, tau_max])
    return A, np.concatenate([-bias, bias])


def _coefficients(v: np.ndarray, n_arms: int, what: str, nonneg: bool = True) -> np.ndarray:
    v = np.asarray(v, float).reshape(-1)
    if v.shape != (n_arms,) or not np.all(np.isfinite(v)):
        raise AllocatorError(f"{what} must be {n_arms} finite numbers, got {v}")
    if abs(v.sum() - 1.0) > SUM_TOL or (nonneg and np.any(v < 0)):
        raise AllocatorError(f"{what} must be {'non-negative and ' if nonneg else ''}"
                             f"sum to 1, got {v}")
    return v


def as_samples(sample: Sample) -> Samples:
    """One `Sample` as a `Samples` of length 1, for the vectorised closed forms."""
    return Samples(t=np.array([sample.t]), wrench_object=sample.wrench_object[None],
                   grasp_offsets=sample.grasp_offsets[None],
                   jacobians=tuple(J[None] for J in sample.jacobians),
                   tau_bias=tuple(b[None] for b in sample.tau_bias), tau_max=sample.tau_max,
                   arm_names=tuple(f"arm{i + 1}" for i in range(sample.n_arms)))


def rule_beta(sample: Sample, rule: str = DEFAULT_RULE) -> np.ndarray:
    """β of a named rule of capability.RULES (default: β ∝ k from P0), shape (N,)."""
    _, beta = rule_coefficients(rule, capability_p0(as_samples(sample)))
    return beta[0]


def t_delta(sample: Sample, beta: np.ndarray) -> np.ndarray:
    """t_Δ = (Σ β_i r_i) × f_o, shape (3,) [N·m] (capability.disturbance_moment)."""
    return disturbance_moment(as_samples(sample), np.asarray(beta, float)[None])[0]


def _stack(sample: Sample) -> tuple[np.ndarray, np.ndarray, list[slice]]:
    return np.concatenate(sample.tau_bias), np.concatenate(sample.tau_max), _joint_rows(sample)


# --- P0, P1, P2: capabilities with given or joint α -----------------------------------


def build_p1(sample: Sample, alpha: np.ndarray, beta: np.ndarray) -> Program:
    """P1 for all arms at once: max Σ k_i s.t. |τ'_i + k_i a_i + α_i J_iᵀ h_Δ| ≤ τ_max,i, k ≥ 0.

    The program is separable, so each k_i at the optimum is arm i's P1 value. α is
    taken as given (it need not sum to 1; α = 0 gives P0). Unlike the closed form
    (capability.capability_p1), the LP also finds k_i > 0 when k = 0 is infeasible.
    Variables: ``k`` (N,).
    """
    N = sample.n_arms
    beta = _coefficients(beta, N, "beta")
    alpha = np.asarray(alpha, float).reshape(N)
    h_delta = moment_wrench(-t_delta(sample, beta), sample.d)
    layout, n = _layout(("k", (N,)))
    bias, tmax, rows = _stack(sample)
    T = np.zeros((bias.size, n))
    bias = bias.copy()
    for i, (J, sl) in enumerate(zip(sample.jacobians, rows, strict=True)):
        T[sl, i] = J.T @ sample.wrench_object
        bias[sl] += alpha[i] * (J.T @ h_delta)
    A_ub, b_ub = _torque_rows(T, bias, tmax)
    return Program("P1", "max", -np.ones(n), np.zeros((0, n)), np.zeros(0), A_ub, b_ub,
                   np.zeros(n), np.full(n, np.inf), layout, meta={"alpha": alpha, "beta": beta})


def build_p0(sample: Sample, arm: int) -> Program:
    """P0 of one arm, a 1-D LP: max k s.t. |τ'_i + k J_iᵀ h_o^d| ≤ τ_max,i, k ≥ 0."""
    J, b, tm = sample.jacobians[arm], sample.tau_bias[arm], sample.tau_max[arm]
    A_ub, b_ub = _torque_rows((J.T @ sample.wrench_object)[:, None], b, tm)
    return Program("P0", "max", -np.ones(1), np.zeros((0, 1)), np.zeros(0), A_ub, b_ub,
                   np.zeros(1), np.full(1, np.inf), {"k": (slice(0, 1), ())}, meta={"arm": arm})


def build_p2(sample: Sample, beta: np.ndarray | None = None,
             alpha_nonneg: bool = True) -> Program:
    """P2, joint α: max Σ k_i over k ≥ 0 and α.

    s.t. |τ'_i + k_i J_iᵀ h_o^d + α_i J_iᵀ h_Δ| ≤ τ_max,i for every arm, Σ α_i = 1,
    and α ≥ 0 when ``alpha_nonneg`` (else α free: opposing internal moments allowed).
    β is fixed; None takes the default rule (β ∝ k from P0, `rule_beta`).
    Variables: ``k`` (N,), ``alpha`` (N,).
    """
    N = sample.n_arms
    beta = _coefficients(rule_beta(sample) if beta is None else beta, N, "beta")
    td = t_delta(sample, beta)
    h_delta = moment_wrench(-td, sample.d)
    layout, n = _layout(("k", (N,)), ("alpha", (N,)))
    bias, tmax, rows = _stack(sample)
    T = np.zeros((bias.size, n))
    for i, (J, sl) in enumerate(zip(sample.jacobians, rows, strict=True)):
        T[sl, i] = J.T @ sample.wrench_object
        T[sl, N + i] = J.T @ h_delta
    A_ub, b_ub = _torque_rows(T, bias, tmax)
    A_eq = np.concatenate([np.zeros(N), np.ones(N)])[None]
    lb = np.concatenate([np.zeros(N), np.zeros(N) if alpha_nonneg else np.full(N, -np.inf)])
    c = np.concatenate([-np.ones(N), np.zeros(N)])
    return Program("P2" if alpha_nonneg else "P2_free", "max", c, A_eq, np.ones(1), A_ub, b_ub,
                   lb, np.full(n, np.inf), layout,
                   meta={"beta": beta, "t_delta": td, "alpha_nonneg": alpha_nonneg})


# --- P3: joint α and β, exact LP reformulation ----------------------------------------


def build_p3_lp(sample: Sample, alpha_nonneg: bool = False, sign: int = 1) -> Program:
    """P3 as an LP in (k, m, β), with m_i = α_i (−t_Δ(β)) the moment arm i contributes.

    max Σ k_i s.t. |τ'_i + k_i J_iᵀ h_o^d + J_iᵀ (0, m_i)| ≤ τ_max,i,
    Σ m_i = −t_Δ(β) = −Σ β_i (r_i × f_o), Σ β = 1, β ≥ 0, k ≥ 0.

    - α free: m free. In the plane this is P3 exactly (a supremum where t_Δ = 0).
      In space m_i ∈ R³ may point anywhere, so it bounds P3 (α_i scalar) from above.
    - α ≥ 0 (plane only): m_i has the sign of −t_Δ; ``sign = +1`` is m ≥ 0,
      ``sign = −1`` is m ≤ 0. The better of the two LPs is P3's global optimum.

    Variables: ``k`` (N,), ``m`` (N,) in the plane or (N, 3) in space [N·m], ``beta`` (N,).
    """
    N, d = sample.n_arms, sample.d
    if alpha_nonneg and d != 3:
        raise AllocatorError("P3 with α ≥ 0 in space is non-convex (m_i ∥ t_Δ); "
                             "build the α-free LP, an upper bound")
    if alpha_nonneg and sign not in (1, -1):
        raise AllocatorError(f"sign must be +1 or −1, got {sign}")
    p = 1 if d == 3 else 3
    mom_rows = [2] if d == 3 else [3, 4, 5]  # moment rows of the task wrench
    layout, n = _layout(("k", (N,)), ("m", (N,) if p == 1 else (N, 3)), ("beta", (N,)))
    bias, tmax, rows = _stack(sample)
    T = np.zeros((bias.size, n))
    for i, (J, sl) in enumerate(zip(sample.jacobians, rows, strict=True)):
        T[sl, i] = J.T @ sample.wrench_object
        T[sl, N + p * i:N + p * (i + 1)] = J[mom_rows].T
    A_ub, b_ub = _torque_rows(T, bias, tmax)
    r_cross_f = np.cross(sample.grasp_offsets, force_part(sample.wrench_object))  # (N, 3)
    A_eq = np.zeros((p + 1, n))
    A_eq[:p, N:N + p * N] = np.tile(np.eye(p), N)  # Σ m_i
    A_eq[:p, N + p * N:] = (r_cross_f[:, [1]] if p == 1 else r_cross_f).T  # + t_Δ(β)
    A_eq[p, N + p * N:] = 1.0
    b_eq = np.concatenate([np.zeros(p), [1.0]])
    lb = np.concatenate([np.zeros(N), np.full(p * N, -np.inf), np.zeros(N)])
    ub = np.full(n, np.inf)
    if alpha_nonneg:
        (lb if sign > 0 else ub)[N:N + p * N] = 0.0
    c = np.concatenate([-np.ones(N), np.zeros(n - N)])
    name = "P3_free" if not alpha_nonneg else ("P3_pos" if sign > 0 else "P3_neg")
    return Program(name, "max", c, A_eq, b_eq, A_ub, b_ub, lb, ub, layout,
                   meta={"alpha_nonneg": alpha_nonneg, "sign": sign if alpha_nonneg else 0})


@dataclass(frozen=True)
class P3Result:
    """The best of the P3 LPs and the coefficients it implies.

    Attributes:
        value: Σ k_i at the optimum.
        k, beta: (N,). m: (N,) or (N, 3) [N·m]. t_delta: (3,) t_Δ(β) [N·m].
        alpha: α_i = m_i / (−t_Δ), or None where it is not recoverable
            (t_Δ ≈ 0, or in space m_i not parallel to t_Δ).
        exact: True if ``value`` is P3's optimum; False if it is an upper bound (space).
        solution: the winning LP's `Solution`.
        failed: program name → raw status of a sign LP that did not solve.
    """

    value: float
    k: np.ndarray
    beta: np.ndarray
    m: np.ndarray
    t_delta: np.ndarray
    alpha: np.ndarray | None
    exact: bool
    solution: Solution
    failed: dict[str, str]


def _recover_alpha(m: np.ndarray, td: np.ndarray, d: int) -> np.ndarray | None:
    t = np.array([td[1]]) if d == 3 else td
    tt = float(t @ t)
    if tt <= ALPHA_EPS ** 2:
        return None
    m2 = m.reshape(len(m), -1)
    alpha = m2 @ (-t) / tt
    if np.abs(m2 - alpha[:, None] * (-t)).max() > 1e-9 * max(1.0, np.abs(m2).max()):
        return None
    return alpha


def p3_exact(sample: Sample, alpha_nonneg: bool = True, solver: str = "highs",
             **options: Any) -> P3Result:
    """P3 by its LP reformulation (two LPs for α ≥ 0 in the plane; one otherwise).

    Raises:
        SolverFailed: if every LP failed (the first failure is raised).
    """
    from .solve import solve  # local: solve imports the backends, which import this module

    plane = sample.d == 3
    progs = ([build_p3_lp(sample, True, s) for s in (1, -1)] if alpha_nonneg and plane
             else [build_p3_lp(sample, False)])
    sols: list[Solution] = []
    errors: list[SolverFailed] = []
    for prog in progs:
        try:
            sols.append(solve(prog, solver=solver, **options))
        except SolverFailed as e:
            errors.append(e)
    if not sols:
        raise errors[0]
    best = max(sols, key=lambda s: float(s.objective or -np.inf))
    k, m, beta = (best.part(key) for key in ("k", "m", "beta"))
    td = t_delta(sample, beta)
    return P3Result(float(best.objective or np.nan), k, beta, m, td,
                    _recover_alpha(m, td, sample.d), plane, best,
                    {e.program.name: e.status for e in errors})


# --- P4, P5: load distributions -------------------------------------------------------


def _tangents(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    e = np.eye(3)[np.argmin(np.abs(n))]
    t1 = np.cross(n, e)
    t1 /= np.linalg.norm(t1)
    return t1, np.cross(n, t1)


def _wrench_program(sample: Sample, scalar: str | None, grasp_box: np.ndarray | None,
                    friction: Friction | None) -> dict[str, Any]:
    """Structure shared by P4 and P5: variables h (N, d) [, scalar] [, z (N, 3) in space]."""
    N, d = sample.n_arms, sample.d
    space_cone = friction is not None and d == 6
    blocks = [("h", (N, d))] + ([(scalar, ())] if scalar else [])
    layout, n = _layout(*blocks, *([("z", (N, 3))] if space_cone else []))
    bias, tmax, rows = _stack(sample)
    T = np.zeros((bias.size, n))
    for i, (J, sl) in enumerate(zip(sample.jacobians, rows, strict=True)):
        T[sl, i * d:(i + 1) * d] = J.T
    A_eq = np.zeros((d, n))
    A_eq[:, :N * d] = np.hstack([grasp_matrix(r, d) for r in sample.grasp_offsets])
    lb, ub = np.full(n, -np.inf), np.full(n, np.inf)
    if grasp_box is not None:
        box = np.asarray(grasp_box, float)
        if box.shape not in ((), (d,), (N, d)) or np.any(box < 0) or np.any(np.isnan(box)):
            raise AllocatorError(f"grasp box must be non-negative magnitudes of shape (), "
                                 f"({d},) or ({N}, {d}), got {box}")
        box = np.broadcast_to(box, (N, d)).reshape(-1)
        lb[:N * d], ub[:N * d] = -box, box
    fr_A, fr_eq = np.zeros((0, n)), np.zeros((0, n))
    cones: list[np.ndarray] = []
    if friction is not None:
        fr_A, fr_eq, cones = _friction_rows(sample, friction, n, layout)
    return dict(layout=layout, n=n, T=T, bias=bias, tmax=tmax, A_eq=A_eq, lb=lb, ub=ub,
                fr_A=fr_A, fr_eq=fr_eq, cones=tuple(cones))


def _friction_rows(sample: Sample, fr: Friction, n: int, layout: dict
                   ) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
    N, d = sample.n_arms, sample.d
    normals = np.asarray(fr.normals, float).reshape(N, 3)
    mu = np.broadcast_to(np.asarray(fr.mu, float), (N,))
    if np.any(mu <= 0) or not np.all(np.isfinite(mu)):
        raise AllocatorError(f"friction coefficients must be finite and > 0, got {mu}")
    rows, eq, cones = [], [], []
    for i in range(N):
        nv = normals[i] if d == 6 else normals[i][[0, 2]]
        if np.linalg.norm(nv) == 0:
            raise AllocatorError(f"friction normal of arm {i} has no component in the task space")
        nv = nv / np.linalg.norm(nv)
        if d == 3:  # |t·f| ≤ μ n·f with f = (f_x, f_z), t ⟂ n
            tv = np.array([-nv[1], nv[0]])
            for s in (1.0, -1.0):
                row = np.zeros(n)
                row[i * d:i * d + 2] = s * tv - mu[i] * nv
                rows.append(row)
        else:  # z_i = (μ n·f, t1·f, t2·f) in the second-order cone
            zsl = layout["z"][0].start + 3 * i
            C = np.vstack([mu[i] * nv, *_tangents(nv)])
            block = np.zeros((3, n))
            block[:, i * d:i * d + 3] = -C
            block[:, zsl:zsl + 3] = np.eye(3)
            eq.append(block)
            cones.append(np.arange(zsl, zsl + 3))
    return (np.array(rows).reshape(-1, n), (np.vstack(eq) if eq else np.zeros((0, n))),
            cones)


def build_p4(sample: Sample, grasp_box: np.ndarray | None = None,
             friction: Friction | None = None) -> Program:
    """P4, the optimal load distribution: λ* = max λ over λ ≥ 0 and h_i.

    s.t. Σ G_i h_i = λ h_o^d, |τ'_i + J_iᵀ h_i| ≤ τ_max,i for every arm,
    optionally |h_i| ≤ grasp_box elementwise ((d,) or (N, d) [N, N·m], inf allowed)
    and friction cones (`Friction`; an SOCP in space).
    Variables: ``h`` (N, d) [N, N·m], ``lam``, and ``z`` (N, 3) with friction in space.
    """
    w = _wrench_program(sample, "lam", grasp_box, friction)
    n, lam = w["n"], w["layout"]["lam"][0].start
    A_ub, b_ub = _torque_rows(w["T"], w["bias"], w["tmax"])
    A_eq = w["A_eq"]
    A_eq[:, lam] = -sample.wrench_object
    w["lb"][lam] = 0.0
    c = np.zeros(n)
    c[lam] = -1.0
    return _finish("P4", "max", c, w, A_eq, np.zeros(sample.d), A_ub, b_ub)


def build_p5_lp(sample: Sample, grasp_box: np.ndarray | None = None,
                friction: Friction | None = None) -> Program:
    """P5 LP, minimum utilisation u*.

    u* = min u s.t. Σ G_i h_i = h_o^d, |τ'_i + J_iᵀ h_i| ≤ u τ_max,i, u ≥ 0, with
    grasp limits as in `build_p4`. Variables: ``h`` (N, d), ``u``, and ``z`` with friction in space.
    """
    w = _wrench_program(sample, "u", grasp_box, friction)
    n, u = w["n"], w["layout"]["u"][0].start
    A_ub, b_ub = _torque_rows(w["T"], w["bias"], w["tmax"], scale=u)
    w["lb"][u] = 0.0
    c = np.zeros(n)
    c[u] = 1.0
    return _finish("P5", "min", c, w, w["A_eq"], sample.wrench_object.copy(), A_ub, b_ub)


def build_p5_qp(sample: Sample, limits: bool = True, grasp_box: np.ndarray | None = None,
                friction: Friction | None = None) -> Program:
    """P5 QP, the torque-minimal distribution at the nominal load.

    min Σ_i ‖(τ'_i + J_iᵀ h_i) / τ_max,i‖² s.t. Σ G_i h_i = h_o^d and, if ``limits``,
    |τ'_i + J_iᵀ h_i| ≤ τ_max,i (grasp limits as in `build_p4`).

    Stored as ½ xᵀ P x + cᵀ x + c0 with P = 2 Tᵀ W² T, c = 2 Tᵀ W² τ', c0 = ‖W τ'‖²,
    W = diag(1/τ_max). Variables: ``h`` (N, d) [, ``z``].
    """
    w = _wrench_program(sample, None, grasp_box, friction)
    T, bias, W2 = w["T"], w["bias"], 1.0 / w["tmax"] ** 2
    A_ub, b_ub = _torque_rows(T, bias, w["tmax"]) if limits else (np.zeros((0, w["n"])),
                                                                   np.zeros(0))
    P = 2.0 * T.T @ (W2[:, None] * T)
    prog = _finish("P5_qp", "min", 2.0 * T.T @ (W2 * bias), w, w["A_eq"],
                   sample.wrench_object.copy(), A_ub, b_ub)
    return Program(**{**prog.__dict__, "P": 0.5 * (P + P.T), "c0": float(bias @ (W2 * bias))})


def _finish(name: str, sense: Literal["max", "min"], c: np.ndarray, w: dict, A_eq: np.ndarray,
            b_eq: np.ndarray, A_ub: np.ndarray, b_ub: np.ndarray) -> Program:
    A_eq = np.vstack([A_eq, w["fr_eq"]])
    b_eq = np.concatenate([b_eq, np.zeros(w["fr_eq"].shape[0])])
    A_ub = np.vstack([A_ub, w["fr_A"]])
    b_ub = np.concatenate([b_ub, np.zeros(w["fr_A"].shape[0])])
    return Program(name, sense, c, A_eq, b_eq, A_ub, b_ub, w["lb"], w["ub"], w["layout"],
                   cones=w["cones"])
