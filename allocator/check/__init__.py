"""The independent check: the team in MuJoCo, driven by an allocation's torques.

- `model`: the scenario as one MuJoCo model (arms welded to the object);
- `validate`: `validate`, the planned object and joint accelerations against MuJoCo's;
- `simulate`: `simulate`, the team in closed loop along the trajectory (feed-forward
  allocation + joint PD, clipped to the limits), welded as `validate` builds it.

MuJoCo is imported here only. May import: `allocator.scene`, `allocator.arms`,
`allocator.programs`, `allocator.solvers`, `allocator.methods`, `allocator.sample`,
`allocator.errors`.
"""
