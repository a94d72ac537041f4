"""allocator: how much of a task can a team of arms do, and how should the load be split."""

from .errors import (
                     AllocatorError,
                     BranchJump,
                     ConditioningWarning,
                     FrameNotFound,
                     Infeasible,
                     JointLimitViolated,
                     JointNotFound,
                     OutputError,
                     ScenarioError,
                     SingularConfiguration,
                     SolverFailed,
                     SolverNotFound,
                     Unreachable,
)
from .sample import Sample, Samples
from .scene.scenario import ArmSpec, ObjectSpec, Scenario, TrajectorySpec, load_scenario

__version__ = "0.1.0"

__all__ = [
    "AllocatorError", "ArmSpec", "BranchJump", "ConditioningWarning", "FrameNotFound",
    "Infeasible", "JointLimitViolated",
    "JointNotFound", "ObjectSpec", "OutputError", "Sample", "Samples", "Scenario", "ScenarioError",
    "SingularConfiguration", "SolverFailed", "SolverNotFound", "TrajectorySpec",
    "Unreachable", "load_scenario",
]

# P6 (fastest motion) and P7 (arm failure), imported on first use: they pull in Pinocchio.
_LAZY = {
    "build_samples": "allocator.arms.states",
    "batch_metrics": "allocator.fast.batch",
    "certify_wrenches": "allocator.programs.certify",
    "min_time": "allocator.design.min_time",
    "MinTimeResult": "allocator.design.min_time",
    "TimeLaw": "allocator.design.min_time",
    "path_dynamics": "allocator.design.min_time",
    "path_grid": "allocator.design.min_time",
    "reachability": "allocator.design.min_time",
    "transcription": "allocator.design.min_time",
    "rule_reachability": "allocator.design.min_time",
    "with_time_law": "allocator.design.min_time",
    "lambda_series": "allocator.design.min_time",
    "lambda_allocation": "allocator.design.min_time",
    "nominal_allocation": "allocator.design.min_time",
    "shortest_period": "allocator.design.period",
    "time_scaled": "allocator.design.period",
    "failure_study": "allocator.methods.failure",
    "failure_summary": "allocator.methods.failure",
    "FailureStudy": "allocator.methods.failure",
}
__all__ += list(_LAZY)


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'allocator' has no attribute {name!r}")
