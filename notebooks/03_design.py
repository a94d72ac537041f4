# ---
# jupyter:
#   jupytext:
#     formats: ipynb,py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # Designing the paper's setup: where to grasp, and how fast to go
#
# Four OpenMANIPULATOR-X arms carry the 2 kg plate around the paper's circle (radius
# 5 cm, period 5 s). Two design questions, each a nonlinear program in which the arms'
# joint states at the design samples are decision variables (IK and the exact rates
# J q̇ = v, J q̈ = a − J̇ q̇ as equality constraints, joints within their URDF limits):
#
# 1. **Grasp placement.** Each arm slides its grasp along the edge of the plate it holds
#    (arm1 the right edge, arm2 the bottom, arm3 the left, arm4 the top). Which positions
#    maximise the capability's minimum over the circle? Capability is λ* (P4, the optimal
#    load distribution) or the paper's K1.
# 2. **Time scaling.** What is the shortest period of the circle at which the capability
#    stays ≥ 1 throughout?
#
# Every optimum is checked by the numeric pipeline (Pinocchio IK and dynamics, then P4 by
# HiGHS or K1 in closed form), and compared with a brute-force baseline over the same
# variables.

# %%
from pathlib import Path

import matplotlib.pyplot as plt

from allocator import load_scenario
from allocator.design.grasp.optimise import grid_search, optimise_grasps
from allocator.design.grasp.variables import grasp_design
from allocator.design.period import shortest_period, shortest_period_nlp
from allocator.design.samples import cycle_scenario
from allocator.report.plots import plot_grasps, plot_period_curve

root = Path.cwd() if (Path.cwd() / "problems").is_dir() else Path.cwd().parent
scenario = load_scenario(root / "problems" / "paper_omx4.toml")
PER_CYCLE = 24  # design samples per cycle of the grasp programs

# %% [markdown]
# ## Brute force: a grid over the four edge positions
#
# Five positions per edge, 5⁴ = 625 grasps, each evaluated by the numeric pipeline at the
# 24 design samples. A grasp that drives a joint within 0.01 rad of its limit, or the arm
# near a singularity (κ_F(J) = ‖J‖_F / σ_min > 100), counts as infeasible — the NLP has
# the same constraints.

# %%
design = grasp_design(scenario)
grid = grid_search(cycle_scenario(scenario, PER_CYCLE), design, points=5)
for metric in ("lambda", "K1"):
    z, value = grid.best(metric)
    print(f"grid best min {metric:6s} = {value:.4f} at {design.labels()} = {z.round(4)}")
print(f"{len(grid.z) - grid.feasible('lambda')} of {len(grid.z)} grid grasps are infeasible; "
      f"grid time {grid.runtime:.1f} s")

# %% [markdown]
# ## The NLP: CasADi and IPOPT from several starts
#
# Starts: the paper's grasps, the two best grid points and a random grasp. The grasps
# found are then re-evaluated by the numeric pipeline at the same samples, and over the
# full trajectory (its 500 distinct samples: the second cycle repeats the first).

# %%
results = {m: optimise_grasps(scenario, metric=m, per_cycle=PER_CYCLE, grid=grid, n_random=1)
           for m in ("lambda", "K1")}
for m, r in results.items():
    print(f"--- maximise min {m}  ({r.runtime:.1f} s)")
    for s in r.starts:
        print(f"  start {s.name:10s} min {m} {s.value0:8.4f} -> {s.value:.6f}  {s.status}")
    print(f"  NLP {r.value:.6f}, numeric re-evaluation {r.value_numeric:.6f}, "
          f"grid best {r.grid_best:.6f}")
    for label, before, after in zip(r.labels, r.z_before, r.z, strict=True):
        print(f"  {label:12s} {before:+.4f} -> {after:+.4f}")
    print(f"  full trajectory: min λ* {r.full_before['lambda']:.4f} -> "
          f"{r.full_after['lambda']:.4f}, min K1 {r.full_before['K1']:.4f} -> "
          f"{r.full_after['K1']:.4f}")

# %%
fig, axes = plt.subplots(1, 2, figsize=(10, 4.2))
plot_grasps(axes[0], scenario, results["lambda"].scenario, "grasps maximising min λ*")
plot_grasps(axes[1], scenario, results["K1"].scenario, "grasps maximising min K1")
plt.tight_layout()
plt.show()

# %% [markdown]
# The two objectives disagree: the grasps that maximise λ* lower K1 below the paper's, and
# the grasps that maximise K1 give a smaller λ* gain. K1 fixes the load shares by a rule,
# so it rewards different geometry from the one that lets an optimal allocation carry the
# most.
#
# ## How fast can the circle be run?
#
# The path stays the same and the period T changes: velocities scale by 5 s / T and
# accelerations by its square. Bisection (safeguarded regula falsi) over the numeric
# pipeline, at 100 samples per cycle, is exact when the minimum capability is monotone
# in T; that is checked on a grid of periods. A CasADi formulation with the period as a
# decision variable (joint states, wrenches and λ_k ≥ 1 at every sample) must agree.

# %%
periods = {m: shortest_period(scenario, m, per_cycle=100) for m in ("lambda", "K1")}
checks = {m: shortest_period_nlp(scenario, m, per_cycle=100) for m in ("lambda", "K1")}
for m in periods:
    b, n = periods[m], checks[m]
    print(f"{m:6s}: shortest period {b.period:.6f} s (bisection, {b.evaluations} evaluations, "
          f"monotone on the check grid: {b.monotone}); CasADi {n.period:.6f} s "
          f"({n.status}); relative gap {abs(n.period - b.period) / b.period:.1e}")

# %%
fig, ax = plt.subplots(figsize=(8, 3.8))
plot_period_curve(ax, {"λ*": periods["lambda"], "K1": periods["K1"]})
ax.axvline(5.0, color="k", lw=0.8, label="paper: 5 s")
ax.legend(fontsize="small")
plt.show()

# %% [markdown]
# By K1 the paper's circle is already too fast (its K1 dips below 1), and the period must
# grow; by λ* an optimal allocation carries the plate at several times the speed. With the
# grasps that maximise λ*, the circle runs faster still:

# %%
faster = shortest_period(results["lambda"].scenario, "lambda", per_cycle=100)
print(f"shortest period by λ* at the λ*-optimal grasps: {faster.period:.4f} s "
      f"(paper's grasps: {periods['lambda'].period:.4f} s)")
