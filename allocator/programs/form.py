"""The one form every allocation program is stored in, and the rows they share.

Every program is stored in one minimisation form::

    min  ½ xᵀ P x + cᵀ x + c0
    s.t. A_eq x = b_eq,   A_ub x ≤ b_ub,   lb ≤ x ≤ ub,
         x[idx[0]] ≥ ‖x[idx[1:]]‖₂   for every cone ``idx``.

P0–P4 maximise a capability. They are stored as the minimisation of the negated
objective, with ``sense = "max"``: the program's value is −(cᵀx* + c0), which is
what `Program.value` and every backend's `Solution.objective` report.

`LPArrays` holds ``size`` instances of an LP in the two-sided form the warm engines
solve, min fᵀx s.t. bl ≤ [x; A x] ≤ bu; the programs of this project are `LPArrays` laid
out from blocks (`allocator.programs.lp.BlockLP`), read as a `Program` one instance at a time.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal, NamedTuple

import numpy as np

from ..errors import AllocatorError

EQUALITY = 5  # the sense flag of an equality row of `LPArrays` (DAQP's, which its engines take)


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


@dataclass(frozen=True, eq=False, kw_only=True)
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


def variable_layout(*blocks: tuple[str, tuple[int, ...]]) -> tuple[dict, int]:
    """(layout, n): each named block of x in order, as name → (slice of x, shape)."""
    out, start = {}, 0
    for name, shape in blocks:
        size = int(np.prod(shape)) if shape else 1
        out[name] = (slice(start, start + size), shape)
        start += size
    return out, start


class LPArrays:
    """``size`` instances of min fᵀx s.t. bl ≤ [x; A x] ≤ bu, filled in place by the caller.

    Args:
        n, m: variables and rows.
        size: instances held at once (the rows of A, bl, bu).
        maximise: the program maximises c = −f (its value is −fᵀx).
        name: for messages.

    Attributes: ``f`` (n,), ``A`` (size, m, n) and its flat view ``A2`` (size, m·n),
    ``bu``, ``bl`` (size, n + m) (±inf where a side is open), ``sense`` (n + m,) DAQP's
    flags (`equalities` marks rows with bl = bu).
    """

    name = "LP"
    maximise = False

    def __init__(self, n: int, m: int, size: int = 1, maximise: bool | None = None,
                 name: str | None = None) -> None:
        self.n, self.m, self.size = n, m, size
        if maximise is not None:
            self.maximise = maximise
        if name is not None:
            self.name = name
        self.f = np.zeros(n)
        self.A = np.zeros((size, m, n))
        self.A2 = self.A.reshape(size, m * n)  # a view
        self.bu = np.full((size, n + m), np.inf)
        self.bl = np.full((size, n + m), -np.inf)
        self.sense = np.zeros(n + m, dtype=np.intc)

    def equalities(self, rows: slice) -> None:
        """Mark ``rows`` of A as equalities (the caller writes bl = bu there)."""
        self.sense[self.n + rows.start:self.n + rows.stop] = EQUALITY

    @property
    def pattern(self) -> np.ndarray:
        """(m, n) bool: every entry of A that can be nonzero (here: nonzero in some instance).

        A subclass that fills instances later overrides this with the entries it writes.
        """
        return np.asarray(np.any(self.A != 0, axis=0))
