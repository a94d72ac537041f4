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
# # Reproducing the paper's Figure 4
#
# Four OpenMANIPULATOR-X arms carry a 2 kg plate around a circle of radius 5 cm in the
# vertical x–z plane, twice. Each arm's capability k_i is the largest multiple of the
# object's required wrench h_o^d it can add within ±1 N·m (P0); K0 = Σ k_i. Using the
# disturbance moment gives K1 (P1). The paper reports min K0 = 0.9955 and min K1 = 1.0586.

# %%
from pathlib import Path

import matplotlib.pyplot as plt

from allocator.report.plots import plot_capability
from allocator.report.reproduction import PUBLISHED
from allocator.scene.scenario import load_scenario
from allocator.study import run_study

root = Path.cwd() if (Path.cwd() / "problems").is_dir() else Path.cwd().parent
scenario = load_scenario(root / "problems" / "paper_omx4.toml")
result = run_study(scenario)
summary = result.summary()

# %%
fig, ax = plt.subplots(figsize=(8, 3.8))
plot_capability(ax, result.t, {"K0": result.columns["K0"], "K1": result.columns["K1"]},
                title="Task capability over two cycles")
plt.show()

# %% [markdown]
# Our minima next to the published ones:

# %%
for name, key in (("K0", "K0_min"), ("K1", "K1_min")):
    ours, theirs = summary[name]["min"], PUBLISHED[key]
    print(f"{name} min: ours {ours:.4f} at t = {summary[name]['t_at_min']:.2f} s, "
          f"paper {theirs:.4f} ({100 * (ours - theirs) / theirs:+.2f} %)")

# %% [markdown]
# The per-arm capabilities show which arm limits the team at the minimum of K0:

# %%
fig, ax = plt.subplots(figsize=(8, 3.2))
for arm in scenario.arms:
    ax.plot(result.t, result.columns[f"k0_{arm.name}"], label=f"k0 {arm.name}")
ax.set_xlabel("time t [s]")
ax.set_ylabel("k_i [-]")
ax.legend(ncol=4, fontsize="small")
plt.show()

# %% [markdown]
# Each α/β rule gives a different K1; none reaches the published 1.0586
# (see `docs/reproduction.md`).

# %%
for name in result.metrics:
    if name.startswith("K1_"):
        print(f"{name:24s} min {summary[name]['min']:.4f}  mean {summary[name]['mean']:.4f}")
