"""Wrench polytopes: each arm's set of object wrenches, and the team's, their Minkowski sum.

- `hull`: `Polytope` (vertices and exact facets, sections, the task ray's exit) from
  vertices or half-spaces, `minkowski_sum`, `coordinate_section`;
- `team`: `arm_polytope` (W_i = G_i H_i), `TeamSet` (the team's set by its support LP,
  without vertices), `team_polytope` (the set at one sample, and where the task ray
  leaves it: λ*).

May import: `allocator.errors`, `allocator.sample`, `allocator.spatial`,
`allocator.progress`, `allocator.solvers` (the warm LP layer), numpy, scipy. It sits above
the solvers because its support and centre LPs run on them; nothing below imports it.
"""

from .hull import Polytope, coordinate_section, from_halfspaces, from_vertices, minkowski_sum
from .team import TeamPolytope, TeamSet, arm_polytope, hull_from_support, team_polytope

__all__ = ["Polytope", "TeamPolytope", "TeamSet", "arm_polytope", "coordinate_section",
           "from_halfspaces", "from_vertices", "hull_from_support", "minkowski_sum",
           "team_polytope"]
