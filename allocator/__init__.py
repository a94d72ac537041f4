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


# --- the notebooks' names, imported on first use (PEP 562) so `import allocator` stays light
_LAZY = {
    "run_study": "study", "StudyResult": "study",
    "evaluate": "methods.registry", "METHODS": "methods.registry",
    "grasp_moment_sweep": "methods.registry",
    "build_samples": "arms.states",
    "team_polytope": "programs.polytope", "TeamPolytope": "programs.polytope",
    "Polytope": "programs.polytope", "arm_polytope": "programs.polytope",
    "minkowski_sum": "programs.polytope", "coordinate_section": "programs.polytope",
    "plot_capability": "report.plots", "plot_certificates": "report.plots",
    "plot_grasps": "report.plots", "plot_period_curve": "report.plots",
    "PUBLISHED": "report.reproduction", "certificate_counts": "report.reproduction",
    "TeamFrame": "report.draw", "frame_at": "report.draw", "draw_team": "report.draw",
    "force_scale": "report.draw", "team_figure": "report.draw",
    "polytope_at": "report.draw", "plot_polytope": "report.draw",
    "write_draw": "report.draw", "write_polytope": "report.draw",
    "write_animation": "report.animate",
    "grid_search": "design.grasp.optimise", "optimise_grasps": "design.grasp.optimise",
    "grasp_design": "design.grasp.variables", "cycle_scenario": "design.samples",
    "shortest_period": "design.period", "shortest_period_nlp": "design.period",
}
__all__ += sorted(_LAZY)


def __getattr__(name: str):
    """The names of `_LAZY`, imported from their module on first use."""
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'allocator' has no attribute '{name}'")
