"""The registry of solver backends: one per file, each registered only if its package imports.

``BACKENDS`` maps a ``solver=`` name to its `Backend` (qpsolvers' pattern); ``INSTALL``
says what to install for each known one.
"""

from __future__ import annotations

from importlib import import_module

from .base import Backend

BACKENDS: dict[str, Backend] = {}
INSTALL: dict[str, str] = {  # every known backend → what to install
    "highs": "pip install highspy",
    "clarabel": "pip install clarabel",
    "daqp": "pip install daqp",
    "cvxpy": "pip install cvxpy clarabel",
    "casadi": "pip install casadi",
}

for _module in ("highs_", "clarabel_", "daqp_", "cvxpy_", "casadi_"):  # preference order
    try:
        _backend: Backend = import_module(f".{_module}", __package__).BACKEND
    except ImportError as e:  # the wrapped package is not installed: the backend is not offered
        if (e.name or "").startswith("allocator"):  # but a broken backend module is a bug
            raise
        continue
    BACKENDS[_backend.name] = _backend

