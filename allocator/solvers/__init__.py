"""Solver backends, one per file, each registered only if its package imports.

``BACKENDS`` maps a ``solver=`` name to its `Backend` (qpsolvers' pattern). Use
`allocator.solve.solve` rather than calling a backend directly: it checks that the
backend handles the program's class and raises `SolverFailed` on a non-optimal status.
"""

from __future__ import annotations

from .base import KINDS, Backend, Solution

BACKENDS: dict[str, Backend] = {}
INSTALL: dict[str, str] = {  # every known backend → what to install
    "highs": "pip install highspy",
    "clarabel": "pip install clarabel",
    "daqp": "pip install daqp",
    "cvxpy": "pip install cvxpy clarabel",
    "casadi": "pip install casadi",
}

try:
    from .highs_ import BACKEND as _highs

    BACKENDS[_highs.name] = _highs
except ImportError:
    pass

try:
    from .clarabel_ import BACKEND as _clarabel

    BACKENDS[_clarabel.name] = _clarabel
except ImportError:
    pass

try:
    from .daqp_ import BACKEND as _daqp

    BACKENDS[_daqp.name] = _daqp
except ImportError:
    pass

try:
    from .cvxpy_ import BACKEND as _cvxpy

    BACKENDS[_cvxpy.name] = _cvxpy
except ImportError:
    pass

try:
    from .casadi_ import BACKEND as _casadi

    BACKENDS[_casadi.name] = _casadi
except ImportError:
    pass

__all__ = ["BACKENDS", "INSTALL", "KINDS", "Backend", "Solution"]
