"""tools/mutate.py's planted bugs still apply to the source: a refactor that moves a
mutant's text must move the mutant with it, or the mutation score silently shrinks.
"""

from __future__ import annotations

import importlib.util
import sys

from .problems import ROOT


def _mutate():
    spec = importlib.util.spec_from_file_location("allocator_tools_mutate",
                                                  ROOT / "tools" / "mutate.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


def test_every_mutant_occurs_exactly_once_in_its_file():
    mutate = _mutate()
    counts = {m.name: mutate.applies(m, ROOT) for m in mutate.MUTANTS}
    assert len(counts) == len(mutate.MUTANTS) >= 30  # names are unique
    assert {n: c for n, c in counts.items() if c != 1} == {}
    for m in mutate.MUTANTS:  # a mutant changes something, and its tests exist
        assert m.old != m.new, m.name
        assert all((ROOT / t).is_file() for t in m.tests), m.name
