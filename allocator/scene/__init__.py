"""The scene: scenario files read into typed specs and written back, and the object's motion.

- `scenario`: `load_scenario` / `parse_scenario` → `Scenario` (`ObjectSpec`,
  `TrajectorySpec`, `ArmSpec`), every check a file can fail;
- `keys`: key paths into a scenario's TOML (``arms.*.torque_limit``) and scenarios edited
  by them (`edit_scenario`, ``--set KEY=VALUE``), one parser for sweeps and commands;
- `write`: a `Scenario` back to TOML (the design programs write their results so);
- `trajectory`: `object_motion`, the object's pose, twist and acceleration per sample;
- `models`: ``package://`` robot models shipped by packages (example-robot-data).

May import: `allocator.errors`, `allocator.spatial`, numpy, tomllib/tomli-w. Nothing
that knows about robots' dynamics or programs.
"""

from .scenario import ArmSpec, ObjectSpec, Scenario, TrajectorySpec, load_scenario, parse_scenario
from .trajectory import ObjectMotion, ObjectState, object_motion
from .write import write_scenario

__all__ = ["ArmSpec", "ObjectMotion", "ObjectSpec", "ObjectState", "Scenario", "TrajectorySpec",
           "load_scenario", "object_motion", "parse_scenario", "write_scenario"]
