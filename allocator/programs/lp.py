"""A program as its variables, its objective and the blocks it stacks: `BlockLP`.

A `BlockLP` is `LPArrays` (``size`` instances of min fᵀx s.t. bl ≤ [x; A x] ≤ bu) laid
out from `allocator.programs.blocks`: each block places its constant entries once and
fills what changes from sample to sample. The same object serves both engines:

- the reference engine fills one sample and reads it as a `Program` (`BlockLP.program`),
  which any backend of `allocator.solvers` solves cold;
- the fast engine fills a chunk of samples (`BlockLP.fill`) and a warm engine of
  `allocator.solvers.warm` re-solves them one after the other.

A new LP is a subclass whose ``__init__`` names its variables, blocks and objective
(P0–P5 are in `allocator.programs.joint` and `allocator.programs.load`; the toy method of
tests/test_toy_method.py is another).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ..errors import AllocatorError
from .blocks import Block, Torque, Variable
from .form import EQUALITY, LPArrays, Program, variable_layout
from .stacked import ClosedForms, Stacked, Team, stack_one

__all__ = ["BlockLP"]


class BlockLP(LPArrays):
    """Variables, blocks and an objective over ``size`` instances (module docstring).

    Args:
        team: the arms' joints and limits.
        size: instances held at once (a chunk of samples; 1 for the reference engine).
        variables: the blocks of x, in order.
        blocks: the rows, in order.
        objective: variable name → its cost per entry (a number or an array of its shape):
            the program minimises Σ cost·x, or maximises −Σ cost·x with ``maximise``.
        maximise: the program's value is −fᵀx (a capability).
        name: the program's name (``P4``, …), also its key on the fast engine.

    Attributes: those of `LPArrays`, and ``team``, ``layout`` (name → (slice, shape)),
    ``blocks``, ``cones`` (from the blocks, for a conic backend), ``meta`` (numbers a
    readout needs, set by the subclass).
    """

    def __init__(self, team: Team, size: int, variables: Sequence[Variable],
                 blocks: Sequence[Block], objective: Mapping[str, Any], maximise: bool,
                 name: str) -> None:
        self.layout, n = variable_layout(*((v.name, v.shape) for v in variables))
        self.team, self.blocks = team, tuple(blocks)
        m = sum(b.size(self) for b in self.blocks)
        super().__init__(n, m, size, maximise=maximise, name=name)
        for v in variables:
            cols = self.column(v.name)
            self.bl[:, cols] = np.broadcast_to(np.asarray(v.lower, float).reshape(-1)
                                               if np.ndim(v.lower) else v.lower, cols.shape)
            self.bu[:, cols] = np.broadcast_to(np.asarray(v.upper, float).reshape(-1)
                                               if np.ndim(v.upper) else v.upper, cols.shape)
        row = 0
        for b in self.blocks:
            b.place(self, row)
            row += b.rows
        for key, cost in objective.items():
            self.f[self.column(key)] = np.asarray(cost, float).reshape(-1) \
                if np.ndim(cost) else cost
        self.cones = tuple(c for b in self.blocks for c in b.cones(self))
        self._dynamic = np.concatenate([b.dynamic(self) for b in self.blocks])
        self._fillers = tuple(b for b in self.blocks if type(b).fill is not Block.fill)
        self.meta: dict[str, Any] = {}

    def column(self, name: str) -> np.ndarray:
        """The columns of x that hold the variable ``name``."""
        try:
            sl, _ = self.layout[name]
        except KeyError:
            raise AllocatorError(f"program {self.name or type(self).__name__}: no variable "
                                 f"'{name}' (variables: {', '.join(self.layout)})") from None
        return np.arange(sl.start, sl.stop)

    def block(self, kind: type) -> Any:
        """The first block of the given class (its ``torque_map``, …)."""
        return next(b for b in self.blocks if isinstance(b, kind))

    def fill(self, st: Stacked, cf: ClosedForms | None = None) -> None:
        """Write the samples ``st`` into instances 0 … len(st) (``cf`` where a block needs it)."""
        if len(st) > self.size:
            raise AllocatorError(f"{len(st)} samples for a program that holds {self.size}")
        for b in self._fillers:
            b.fill(self, st, cf)

    def fill_sample(self, sample: Any) -> None:
        """One `Sample` into instance 0 (its shapes checked by the caller)."""
        self.fill(stack_one(sample))

    def dynamic(self) -> np.ndarray:
        """Flat indices (into A[k] of shape (m, n)) of the entries `fill` writes."""
        return self._dynamic

    @property
    def pattern(self) -> np.ndarray:
        """(m, n) bool: every entry that can be nonzero (constant ones and those `fill` writes)."""
        out = self.A[0] != 0
        out.reshape(-1)[self._dynamic] = True
        return out

    def part(self, x: np.ndarray, name: str) -> np.ndarray:
        """The variable ``name`` of solutions x (..., n), in its shape."""
        sl, shape = self.layout[name]
        x = np.asarray(x)
        return x[..., sl].reshape(x.shape[:-1] + shape)

    def program(self, k: int = 0, name: str | None = None,
                without: Sequence[Block] = (), **meta: Any) -> Program:
        """Instance k as a `Program` for any backend (the reference engine).

        Rows marked equal become A_eq; every finite upper side a row of A_ub, then every
        finite lower side a negated one. Bounds are the variables' own. ``without``: blocks
        whose rows are left out.
        """
        n = self.n
        A, lo, hi = self.A[k], self.bl[k, n:], self.bu[k, n:]
        keep = np.ones(self.m, bool)
        for b in without:
            keep[b.row0:b.row0 + b.rows] = False
        eq = (self.sense[n:] == EQUALITY) & keep
        upper = ~eq & keep & np.isfinite(hi)
        lower = ~eq & keep & np.isfinite(lo)
        return Program(name=name or self.name, sense="max" if self.maximise else "min",
                       c=self.f.copy(), A_eq=A[eq].copy(), b_eq=hi[eq].copy(),
                       A_ub=np.vstack([A[upper], -A[lower]]),
                       b_ub=np.concatenate([hi[upper], -lo[lower]]),
                       lb=self.bl[k, :n].copy(), ub=self.bu[k, :n].copy(),
                       layout=dict(self.layout), cones=self.cones,
                       meta=self.meta | meta)


def torque_map(lp: BlockLP, k: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(T, τ') of the program's `Torque` block at instance k: the joint torques are τ' + T x."""
    return lp.block(Torque).torque_map(lp, k)
