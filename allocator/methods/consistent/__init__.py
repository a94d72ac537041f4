"""P3′ (β consistent with k) solved to its global optimum by a parametric LP (FORMULATIONS.md).

P3′, over (k, α, β)::

    max Σ_i k_i
    s.t. |τ'_i + k_i J_iᵀ h_o^d + α_i J_iᵀ (0, T(β))| ≤ τ_max,i   for every arm,
         β_i = k_i / Σ_j k_j,  Σ α = 1,  α ≥ 0,  k ≥ 0,

with T(β) = Σ_i β_i c_i = −t_Δ(β) and c_i = −(r_i × f_o) [N·m]. Every c_i is ⊥ f_o, so
T ranges over the convex hull of the c_i, a set of dimension p ≤ 1 in the plane and
p ≤ 2 in space. Write μ = μ₀ + Eᵀu (μ₀ the mean of the c_i, E (p, 3) an orthonormal
basis of their affine hull, u ∈ ℝᵖ, u_i the coordinates of c_i). For a fixed u the
program is an LP in (k, α): β_i = k_i/K (K = Σk) becomes Σ_i (u_i − u) k_i = 0, and
the moment of arm i is α_i μ. Its value is V(u); P3′ = max_u V(u).

The LP here carries u as variables and the products z = u K, w_i = α_i u as extra
columns: torque rows τ'_i + k_i a_i + α_i M_i μ₀ + M_i Eᵀ w_i, Σα = 1, Σk = K,
Σ_i u_i k_i = z, Σ_i w_i = u. Over a box cell [u_lo, u_hi] the products are replaced
by their McCormick envelopes (K ∈ [0, K̄], α_i ∈ [0, 1]): an LP whose value bounds
V from above on the cell. A degenerate cell (u_lo = u_hi = u*) makes the envelopes
exact, so the same LP gives V(u*). A best-first branch and bound over boxes (1-D
intervals in the plane) with that bound proves the global optimum to an absolute
gap: upper_bound − value ≤ ``gap`` on Σk.

Every bound is a safe dual bound (`_Cells.bound`): valid for any multipliers,
tight for the solver's. The LPs are one dense program per sample refilled in
place: DAQP (warm-started) bounds the cells and evaluates the points. Where
precision decides (a cell whose bound is within `PRECISE_BAND` of the incumbent,
the reported point unless DAQP's meets every row to `POINT_TOL`), DAQP's answer is
polished on its working set (`solvers.warm.polish`); where that fails, HiGHS'
simplex re-solves it. Along a trajectory (`p3_consistent_series`) the samples'
numbers are computed at once (`stack`), and the cells kept from the last sample are
bounded together (`_Search._open_many`).

In the plane (p = 1, K bounded) the search here is replaced by the exact envelope of
V (`plane`), which needs no relaxation; ``search="cells"`` keeps this one.

The modules, bottom to top:

- `layout`: the constants, `ConsistentResult` / `ConsistentSeries`, the c_i's moment hull
  (`moment_hull`), the cell LP's columns and rows (`_Layout`), `stack`;
- `cells`: one cell's LP and its safe bound (`_Cells`), cells cut around a point;
- `envelope`, `cuts`, `plane`: the plane's exact envelope of linear-fractional cuts, the
  cuts kept with their working sets, and its search over windows of samples
  (`PlaneSearch`);
- `search`: the branch and bound (`_Search`) and `p3_consistent` (one sample);
- `series`: `p3_consistent_series` (a trajectory).

May import: `allocator.errors`, `allocator.sample`, `allocator.spatial`, the warm LP layer
(`allocator.solvers.warm`), `allocator.progress`, numpy.
"""

from .cells import _Cells as _Cells
from .layout import (
    ENGINES,
    GAP,
    HIGHS_OPTIONS,
    K_CAP,
    MAX_LPS,
    SEARCHES,
    ConsistentResult,
    ConsistentSeries,
    moment_hull,
    moment_hulls,
    stack,
)
from .layout import _Layout as _Layout
from .layout import _Stack as _Stack
from .layout import _stack_of as _stack_of
from .plane import _plane_data as _plane_data
from .plane import _plane_rows as _plane_rows
from .plane import _row_arms as _row_arms
from .search import _Search as _Search
from .search import p3_consistent
from .series import p3_consistent_series

__all__ = ["ENGINES", "GAP", "HIGHS_OPTIONS", "K_CAP", "MAX_LPS", "SEARCHES", "ConsistentResult",
           "ConsistentSeries", "moment_hull", "moment_hulls", "p3_consistent",
           "p3_consistent_series", "stack"]
