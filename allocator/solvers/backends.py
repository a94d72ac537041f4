"""The registry of solver backends: one per file, each offered only if its package imports.

``BACKENDS`` maps a ``solver=`` name to its `Backend` (qpsolvers' pattern); ``INSTALL``
says what to install for each known one. A backend's module (and the package it wraps)
is imported the first time its name is looked up, so a command that solves with HiGHS
alone never imports cvxpy or CasADi; listing the backends imports them all.
"""

from __future__ import annotations

from collections.abc import Iterator, MutableMapping
from importlib import import_module

from .base import Backend

INSTALL: dict[str, str] = {  # every known backend → what to install
    "highs": "pip install highspy",
    "clarabel": "pip install clarabel",
    "daqp": "pip install daqp",
    "cvxpy": "pip install cvxpy clarabel",
    "casadi": "pip install casadi",
}
_MODULES = {"highs": "highs_", "clarabel": "clarabel_", "daqp": "daqp_", "cvxpy": "cvxpy_",
            "casadi": "casadi_"}  # name → module, in preference order


class _Registry(MutableMapping[str, Backend]):
    """Name → `Backend`, each known one imported on first look-up; absent if it cannot be.

    A backend registered by assignment comes after the known ones; ``del`` hides one.
    """

    def __init__(self) -> None:
        self._found: dict[str, Backend | None] = {}  # None: its package does not import

    def _get(self, name: str) -> Backend | None:
        if name not in self._found and name in _MODULES:
            try:
                self._found[name] = import_module(f".{_MODULES[name]}", __package__).BACKEND
            except ImportError as e:  # the wrapped package is not installed: not offered
                if (e.name or "").startswith("allocator"):  # but a broken module is a bug
                    raise
                self._found[name] = None
        return self._found.get(name)

    def __getitem__(self, name: str) -> Backend:
        found = self._get(name)
        if found is None:
            raise KeyError(name)
        return found

    def __setitem__(self, name: str, backend: Backend) -> None:
        self._found[name] = backend

    def __delitem__(self, name: str) -> None:
        if self._get(name) is None:
            raise KeyError(name)
        self._found[name] = None

    def __contains__(self, name: object) -> bool:
        return isinstance(name, str) and self._get(name) is not None

    def __iter__(self) -> Iterator[str]:
        names = list(_MODULES) + [n for n in self._found if n not in _MODULES]
        return iter([n for n in names if self._get(n) is not None])

    def __len__(self) -> int:
        return len(list(iter(self)))

    def __repr__(self) -> str:
        return f"BACKENDS({', '.join(self)})"


BACKENDS: MutableMapping[str, Backend] = _Registry()
