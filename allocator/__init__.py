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
from .sweep import SweepResult, SweepSpec, load_sweep, parse_sweep, read_table, run_sweep

__version__ = "0.1.0"

__all__ = [
    "AllocatorError", "ArmSpec", "BranchJump", "ConditioningWarning", "FrameNotFound",
    "Infeasible", "JointLimitViolated",
    "JointNotFound", "ObjectSpec", "OutputError", "Sample", "Samples", "Scenario", "ScenarioError",
    "SingularConfiguration", "SolverFailed", "SolverNotFound", "TrajectorySpec",
    "Unreachable", "load_scenario",
    "SweepResult", "SweepSpec", "load_sweep", "parse_sweep", "read_table", "run_sweep",
]
