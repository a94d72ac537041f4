"""allocator: how much of a task can a team of arms do, and how should the load be split.

The public API, by layer (each name's home is in brackets):

- scenarios [`allocator.scene`]: `load_scenario`, `parse_scenario`, `write_scenario`,
  `Scenario`, `ArmSpec`, `ObjectSpec`, `TrajectorySpec`, `object_motion`;
- the arms along the trajectory [`allocator.arms`]: `build_samples` → `Samples`
  (one instant: `Sample`), the arrays every program takes;
- programs and solvers [`allocator.programs`, `allocator.solvers`]: `Program`, `solve`,
  `installed_solvers`, `Solution`;
- methods [`allocator.methods`]: `METHODS` (each a `Method`), `evaluate`, `series`,
  `certify_method`, `compare`, `grasp_moment_sweep`;
- the study [`allocator.study`]: `run_study` → `StudyResult`;
- at control rate and over whole trajectories [`allocator.fast`]: `CapabilityMonitor`,
  `batch_metrics`;
- design [`allocator.design`]: `design` → `DesignResult`, and the programs it runs,
  among them the fastest motion along the path, `min_time` (imported on first use);
- arm failure [`allocator.methods.failure`]: `failure_study`, `failure_summary`;
- the team's wrench polytope [`allocator.programs.polytope`]: `team_polytope`, …;
- the independent check [`allocator.check`]: `validate` (imports MuJoCo on first use) and
  the closed loop `simulate` → `SimulationResult` (limits scaled by `scale_limits`),
  drawn by `simulation_figure`;
- outputs [`allocator.report`]: the plot helpers, `certificate_counts`, `PUBLISHED`,
  and the pictures: `frame_at`, `draw_team`, `polytope_at`, `plot_polytope`, …
  (imported on first use, as the polytope).
- errors [`allocator.errors`]: `AllocatorError` and its subclasses.
"""

from typing import TYPE_CHECKING, Any

from .arms.states import build_samples
from .arms.stream import iter_samples
from .design.goals import DesignResult, design
from .design.grasp.optimise import grid_search, optimise_grasps
from .design.grasp.variables import grasp_design
from .design.period import shortest_period, shortest_period_nlp, time_scaled
from .design.samples import cycle_scenario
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
    SelfSupportWarning,
    SingularConfiguration,
    SolverFailed,
    SolverNotFound,
    Unreachable,
)
from .fast.batch import BatchMetrics, batch_metrics
from .fast.monitor import CapabilityMonitor, Metrics
from .methods.compare import compare
from .methods.failure import FailureStudy, failure_study, failure_summary
from .methods.method import Method, MethodValue
from .methods.registry import METHODS, certify_method, evaluate, grasp_moment_sweep, series
from .programs.certify import Certificate, Certification, certify_wrenches
from .programs.form import Program
from .report.plots import plot_capability, plot_certificates, plot_grasps, plot_period_curve
from .report.reproduction import PUBLISHED, certificate_counts
from .sample import Sample, Samples
from .scene.scenario import (
    ArmSpec,
    ObjectSpec,
    Scenario,
    TrajectorySpec,
    load_scenario,
    parse_scenario,
)
from .scene.trajectory import ObjectMotion, ObjectState, object_motion
from .scene.write import write_scenario
from .solvers.base import Solution
from .solvers.dispatch import installed_solvers, solve
from .study import StudyResult, run_study
from .sweep import SweepResult, SweepSpec, load_sweep, parse_sweep, read_table, run_sweep

if TYPE_CHECKING:
    from .check.simulate import SimulationResult, scale_limits, simulate
    from .check.validate import ValidationReport, validate
    from .design.min_time import (
        MinTimeResult,
        TimeLaw,
        min_time,
        nominal_allocation,
        path_dynamics,
        path_grid,
        reachability,
        rule_reachability,
        transcription,
        with_time_law,
    )
    from .programs.polytope import (
        Polytope,
        TeamPolytope,
        arm_polytope,
        coordinate_section,
        minkowski_sum,
        team_polytope,
    )
    from .report.animate import write_animation
    from .report.draw import (
        TeamFrame,
        draw_team,
        force_scale,
        frame_at,
        plot_polytope,
        polytope_at,
        team_figure,
        write_draw,
        write_polytope,
    )
    from .report.simulation import simulation_figure

__version__ = "0.2.0"

__all__ = [
    "METHODS", "PUBLISHED", "AllocatorError", "ArmSpec", "BatchMetrics", "BranchJump",
    "CapabilityMonitor", "Certificate", "Certification", "ConditioningWarning", "DesignResult",
    "FrameNotFound", "Infeasible", "JointLimitViolated", "JointNotFound", "Method",
    "MethodValue", "Metrics", "ObjectMotion", "ObjectSpec", "ObjectState", "OutputError",
    "Program", "Sample",
    "Samples", "Scenario", "ScenarioError", "SelfSupportWarning", "SingularConfiguration",
    "Solution", "SolverFailed", "SolverNotFound", "StudyResult", "TrajectorySpec",
    "Unreachable", "batch_metrics", "build_samples", "iter_samples", "certificate_counts",
    "certify_method", "compare", "cycle_scenario", "design", "evaluate", "grasp_design",
    "grasp_moment_sweep", "grid_search", "installed_solvers", "load_scenario",
    "object_motion", "optimise_grasps", "parse_scenario", "plot_capability",
    "plot_certificates", "plot_grasps", "plot_period_curve", "run_study", "series",
    "shortest_period", "shortest_period_nlp", "solve", "validate", "write_scenario",
    # imported on first use (_LAZY below)
    "Polytope", "TeamFrame", "TeamPolytope", "ValidationReport", "arm_polytope",
    "coordinate_section", "draw_team", "force_scale", "frame_at", "minkowski_sum",
    "plot_polytope", "polytope_at", "team_figure", "team_polytope", "write_animation",
    "write_draw", "write_polytope", "MinTimeResult", "TimeLaw", "min_time",
    "nominal_allocation", "path_dynamics", "path_grid", "reachability", "rule_reachability",
    "transcription", "with_time_law", "FailureStudy", "failure_study", "failure_summary",
    "time_scaled", "certify_wrenches", "simulate", "SimulationResult", "simulation_figure",
    "scale_limits",
    "SweepResult", "SweepSpec", "load_sweep", "parse_sweep", "read_table", "run_sweep",
]


# Imported on first use (PEP 562): MuJoCo for `validate`, the drawing and the polytope.
_LAZY = {
    "validate": "check.validate", "ValidationReport": "check.validate",
    "simulate": "check.simulate", "SimulationResult": "check.simulate",
    "scale_limits": "check.simulate",
    "simulation_figure": "report.simulation",
    "team_polytope": "programs.polytope", "TeamPolytope": "programs.polytope",
    "Polytope": "programs.polytope", "arm_polytope": "programs.polytope",
    "minkowski_sum": "programs.polytope", "coordinate_section": "programs.polytope",
    "TeamFrame": "report.draw", "frame_at": "report.draw", "draw_team": "report.draw",
    "force_scale": "report.draw", "team_figure": "report.draw",
    "polytope_at": "report.draw", "plot_polytope": "report.draw",
    "write_draw": "report.draw", "write_polytope": "report.draw",
    "write_animation": "report.animate",
    "min_time": "design.min_time", "MinTimeResult": "design.min_time",
    "TimeLaw": "design.min_time", "path_dynamics": "design.min_time",
    "path_grid": "design.min_time", "reachability": "design.min_time",
    "transcription": "design.min_time", "rule_reachability": "design.min_time",
    "with_time_law": "design.min_time", "nominal_allocation": "design.min_time",
}


def __getattr__(name: str) -> Any:
    """The names of `_LAZY`, imported from their module on first use."""
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'allocator' has no attribute '{name}'")
