"""The arms: Pinocchio models, the joint states along the trajectory, symbolic dynamics.

- `model`: `ArmModel`, one URDF through Pinocchio (the only numeric Pinocchio edge):
  placement, locked joints, IK, Jacobians, τ' = M q̈ + C q̇ + g + D q̇;
- `tracking`: one arm's joint states along the object's motion (grasp targets, IK per
  sample, the checks), shared by both trackers;
- `states`: `build_samples`, every arm's q, q̇, q̈ and τ' along the trajectory from the
  rigid grasp, as the `Samples` arrays every program takes (the reference tracker here,
  the batched one in `stream`);
- `posture`: the posture rule of redundant arms (IK pulled toward ``ik_seed``);
- `cache`: arm models and arm states kept per process, keyed by what they depend on
  (`cached_arms`, `cached_samples`: a sweep's points reuse them);
- `symbolic`: the same dynamics as CasADi expressions, through `adam_` (adam-robotics)
  or `pinocchio_` (``pinocchio.casadi``, where the installed Pinocchio has it).

May import: `allocator.errors`, `allocator.spatial`, `allocator.sample`,
`allocator.progress`, `allocator.scene`, pinocchio, casadi, adam-robotics.
"""

from .model import ArmModel
from .states import build_samples, load_arms

__all__ = ["ArmModel", "build_samples", "load_arms"]
