"""The one form every allocation program is stored in, and the rows they share.

Every program is stored in one minimisation form::

    min  ½ xᵀ P x + cᵀ x + c0
    s.t. A_eq x = b_eq,   A_ub x ≤ b_ub,   lb ≤ x ≤ ub,
         x[idx[0]] ≥ ‖x[idx[1:]]‖₂   for every cone ``idx``.

P0–P4 maximise a capability. They are stored as the minimisation of the negated
objective, with ``sense = "max"``: the program's value is −(cᵀx* + c0), which is
what `Program.value` and every backend's `Solution.objective` report.

The builders (:mod:`allocator.programs.joint` for P0–P3, :mod:`allocator.programs.load`
for P4 and P5) lay out x with `variable_layout` and state the joint-torque limits
|τ' + T x| ≤ τ_max with `torque_rows`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal, NamedTuple

import numpy as np

from ..errors import AllocatorError
from ..sample import Sample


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


def joint_rows(sample: Sample) -> list[slice]:
    """Per arm i, the slice of its n_i joints in the stacked torque vector."""
    ends = np.cumsum([b.shape[0] for b in sample.tau_bias])
    return [slice(int(e - b.shape[0]), int(e)) for e, b in zip(ends, sample.tau_bias, strict=True)]


def stacked_limits(sample: Sample) -> tuple[np.ndarray, np.ndarray, list[slice]]:
    """(τ' stacked over the arms [N·m], τ_max stacked [N·m], `joint_rows`)."""
    return np.concatenate(sample.tau_bias), np.concatenate(sample.tau_max), joint_rows(sample)


def torque_rows(T: np.ndarray, bias: np.ndarray, tau_max: np.ndarray,
                scale: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Rows of |bias + T x| ≤ tau_max (or ≤ u·tau_max, when ``scale`` is u's column)."""
    A = np.vstack([T, -T])
    if scale is None:
        return A, np.concatenate([tau_max - bias, tau_max + bias])
    A[:, scale] -= np.concatenate([tau_max, tau_max])
    return A, np.concatenate([-bias, bias])
