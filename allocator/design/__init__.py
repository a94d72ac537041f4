"""Design optimisation: change the setup so the team carries more.

- `goals`: `design(scenario, goal, metric)`, the front door, and `DesignResult`;
- `samples`: the design samples and the capability series they are judged by;
- `nlp`: the shared CasADi pieces (symbolic wrenches, the λ* / K1 constraints);
- `period`: the shortest period (or highest line speed) with capability ≥ 1;
- `min_time`: P6, the fastest time law along the path (`path`: the path's dynamics;
  `speed_law`: its search where torque falls with speed);
- `grasp/`: grasp points on the object's boundary (`variables`, `optimise`);
- `posture/`: redundant arms' postures (`pipeline`, `nlp`, `search`, `design`).

Every design is checked against a brute-force baseline evaluated with the numeric
pipeline. May import everything below it: `allocator.scene`, `allocator.arms`,
`allocator.programs`, `allocator.solvers`, `allocator.methods`, casadi.
"""

from .goals import DesignResult, design

__all__ = ["DesignResult", "design"]
