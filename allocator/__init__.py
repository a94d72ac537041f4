"""allocator: how much of a task can a team of arms do, and how should the load be split.

The front door: the commands' functions, their result types and the errors, 30 names
in all. Every other name is reached through its subpackage (`allocator.scene`,
`allocator.arms`, `allocator.programs`, `allocator.solvers`, `allocator.methods`,
`allocator.fast`, `allocator.design`, `allocator.check`, `allocator.report`,
`allocator.sweep`), each with its own ``__all__``.

Nothing heavy is imported with the package: each name is imported from its home
(`_HOME`, the one table of them) on first use, so that ``allocator --help`` and a
scenario file's first error answer at once.
"""

import sys
import types
from typing import TYPE_CHECKING, Any

from .errors import AllocatorError, ArgumentError, ScenarioError

if TYPE_CHECKING:
    from .arms.states import build_samples
    from .arms.stream import iter_samples
    from .check.simulate import SimulationResult, simulate
    from .check.validate import ValidationReport, validate
    from .design.goals import DesignResult, design
    from .design.min_time import min_time
    from .fast.batch import batch_metrics
    from .fast.monitor import CapabilityMonitor
    from .methods.compare import compare
    from .methods.failure import failure_study
    from .methods.registry import METHODS, evaluate
    from .polytope import team_polytope
    from .sample import Samples
    from .scene.scenario import Scenario, load_scenario, parse_scenario
    from .scene.write import write_scenario
    from .study import StudyResult, run_study
    from .sweep import SweepResult, load_sweep, read_table, run_sweep

__version__ = "0.5.0"

# Each public name → the module it lives in (imported on first use, PEP 562).
_HOME = {
    # scenarios and the arms along them
    "Scenario": "scene.scenario", "load_scenario": "scene.scenario",
    "parse_scenario": "scene.scenario", "write_scenario": "scene.write",
    "Samples": "sample", "build_samples": "arms.states", "iter_samples": "arms.stream",
    # the methods, the study and its fast paths
    "METHODS": "methods.registry", "evaluate": "methods.registry",
    "compare": "methods.compare",
    "StudyResult": "study", "run_study": "study",
    "batch_metrics": "fast.batch", "CapabilityMonitor": "fast.monitor",
    "failure_study": "methods.failure", "team_polytope": "polytope",
    # design, the independent check, sweeps
    "DesignResult": "design.goals", "design": "design.goals", "min_time": "design.min_time",
    "ValidationReport": "check.validate", "validate": "check.validate",
    "SimulationResult": "check.simulate", "simulate": "check.simulate",
    "SweepResult": "sweep", "load_sweep": "sweep", "read_table": "sweep", "run_sweep": "sweep",
}
_EAGER = ("AllocatorError", "ArgumentError", "ScenarioError")  # allocator.errors

__all__ = [
    "AllocatorError", "ArgumentError", "CapabilityMonitor", "DesignResult", "METHODS", "Samples",
    "Scenario", "ScenarioError", "SimulationResult", "StudyResult", "SweepResult",
    "ValidationReport", "batch_metrics", "build_samples", "compare", "design", "evaluate",
    "failure_study", "iter_samples", "load_scenario", "load_sweep", "min_time", "parse_scenario",
    "read_table", "run_study", "run_sweep", "simulate", "team_polytope", "validate",
    "write_scenario",
]


class _FrontDoor(types.ModuleType):
    """The package, whose front-door names keep their meaning.

    ``design`` is both a command (`design.goals.design`) and a subpackage; importing
    the subpackage would rebind ``allocator.design`` to it. The subpackage stays in
    ``sys.modules`` (every ``from allocator.design… import`` finds it there), and
    the name stays the command's.
    """

    def __setattr__(self, name: str, value: Any) -> None:
        if name in _HOME and isinstance(value, types.ModuleType):
            return
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _FrontDoor


def __getattr__(name: str) -> Any:
    """The names of `_HOME`, imported from their module on first use."""
    if name in _HOME:
        import importlib

        value = getattr(importlib.import_module(f".{_HOME[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'allocator' has no attribute '{name}'")


def __dir__() -> list[str]:
    return sorted({*globals(), *_HOME})
