"""The LPs of the fast engine: the programs' own definitions, on the warm engines.

Each program is defined once, in the programs layer, as the blocks it stacks
(`allocator.programs.lp.BlockLP`: P0–P3 in `allocator.programs.joint`, P4 and P5 in
`allocator.programs.load`). The fast engine holds ``size`` samples of it, fills the
entries that change chunk by chunk (`BlockLP.fill`), and one warm engine per program
(`DaqpEngine`, `HighsEngine`; `make_engine` picks one by a cost model) re-solves it from
the previous sample's answer, with the warm layer's one policy (its feasibility check, its
cold HiGHS, its outcome per solve). Their values equal ``build_p2`` / ``build_p4`` /
``build_p5_lp`` solved by any backend: they are the same rows.

Kept here under their names, for the fast engine's callers: `LPData` (= `BlockLP`), the
programs, and the warm layer's engines.
"""

from __future__ import annotations

from ..programs.blocks import G_ENTRIES
from ..programs.form import EQUALITY
from ..programs.joint import P2Data, P3Data
from ..programs.load import P4Data, P5Data
from ..programs.lp import BlockLP
from ..solvers.warm import (
    DAQP_SETTINGS,
    DaqpEngine,
    HighsEngine,
    WarmEngine,
    dense_is_cheaper,
    make_engine,
)

LPData = BlockLP  # a program held for a chunk of samples (the name the fast engine uses)

__all__ = ["DAQP_SETTINGS", "EQUALITY", "G_ENTRIES", "DaqpEngine", "HighsEngine", "LPData",
           "P2Data", "P3Data", "P4Data", "P5Data", "WarmEngine", "dense_is_cheaper",
           "make_engine"]
