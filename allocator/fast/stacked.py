"""The stacked samples and the closed forms over them, from `allocator.programs.stacked`.

Kept so that ``from allocator.fast.stacked import Team`` keeps working; the definitions
live in the programs layer, where the blocks of every program read them.
"""

from ..programs.stacked import (
    CHUNK,
    ClosedForms,
    Stacked,
    Team,
    arms_self_supporting,
    closed_forms,
    scale_limit_segments,
    stack,
    stack_one,
    team_of,
)

__all__ = ["CHUNK", "ClosedForms", "Stacked", "Team", "arms_self_supporting", "closed_forms",
           "scale_limit_segments", "stack", "stack_one", "team_of"]
