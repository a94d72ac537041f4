"""The scene: scenario files read into typed specs and written back, and the object's motion.

- `scenario`: `load_scenario` / `parse_scenario` → `Scenario` (`ObjectSpec`,
  `TrajectorySpec`, `ArmSpec`), every check a file can fail;
- `reader`: one TOML table read key by key, the key path in every error;
- `keys`: key paths into a scenario's TOML (``arms.*.torque_limit``) and scenarios edited
  by them (`edit_scenario`, ``--set KEY=VALUE``), one parser for sweeps and commands;
- `write`: a `Scenario` back to TOML (the design programs write their results so);
- `trajectory`: `object_motion`, the object's pose, twist and acceleration per sample;
- `time_law`: a tabulated time law's grid times and s, ṡ, s̈ at any time;
- `models`: ``package://`` robot models shipped by packages (example-robot-data);
- `ranges`: the physical range of every number a scenario gives;
- `examples`: the bundled scenarios, found by name;
- `contact`: a grasp's contact keys (`ContactSpec`) and the team's contacts along a run.

May import: `allocator.errors`, `allocator.spatial`, `allocator.sample`, `allocator.contacts`,
numpy, tomllib/tomli-w. Nothing
that knows about robots' dynamics or programs.
"""

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from .scenario import (
        ArmSpec,
        ObjectSpec,
        Scenario,
        TrajectorySpec,
        load_scenario,
        parse_scenario,
    )
    from .trajectory import ObjectMotion, ObjectState, object_motion
    from .write import write_scenario

# Each name → its module, imported on first use (so `examples` alone stays light).
_HOME = {"ArmSpec": "scenario", "ObjectSpec": "scenario", "Scenario": "scenario",
         "TrajectorySpec": "scenario", "load_scenario": "scenario", "parse_scenario": "scenario",
         "ObjectMotion": "trajectory", "ObjectState": "trajectory",
         "object_motion": "trajectory", "write_scenario": "write"}

__all__ = [
    "ArmSpec", "ObjectMotion", "ObjectSpec", "ObjectState", "Scenario", "TrajectorySpec",
    "load_scenario", "object_motion", "parse_scenario", "write_scenario",
]


def __getattr__(name: str) -> Any:
    """The names of `_HOME`, imported from their module on first use."""
    if name in _HOME:
        import importlib

        value = getattr(importlib.import_module(f".{_HOME[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'allocator.scene' has no attribute '{name}'")
