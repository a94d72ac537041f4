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

from allocator import load_scenario, run_study
from allocator.report.draw import draw_team, force_scale, frame_at
from allocator.report.plots import plot_capability
from allocator.report.reproduction import PUBLISHED

root = Path.cwd() if (Path.cwd() / "problems").is_dir() else Path.cwd().parent
scenario = load_scenario(root / "problems" / "paper_omx4.toml")
result = run_study(scenario)
summary = result.summary()

# %% [markdown]
# The setup (left) beside our K0 and K1 in the form of the paper's Figure 4 (right; the
# paper's figure itself is not reproduced here). The team is drawn at the worst instant
# of K1: links between the joint frames, each joint filled by its utilisation |τ|/τ_max
# under the optimal load distribution λ*, and the wrench each arm applies to the plate.

# %%
frame = frame_at(scenario)  # default t: the worst instant of K1
fig, (ax_setup, ax_k) = plt.subplots(1, 2, figsize=(15, 6.2),
                                     gridspec_kw={"width_ratios": (1.0, 1.15)})
draw_team(ax_setup, frame, force_scale([frame]), scenario.name)
plot_capability(ax_k, result.t, {"K0": result.columns["K0"], "K1": result.columns["K1"]},
                title="Task capability over two cycles (the paper's Figure 4 form)")
ax_k.axvline(frame.t, color="0.4", lw=0.8, ls=":")
plt.tight_layout()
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
for arm, ls in zip(scenario.arms, ("-", "--", "-.", ":"), strict=True):
    ax.plot(result.t, result.columns[f"k0_{arm.name}"], ls=ls, label=f"k0 {arm.name}")
ax.set_xlabel("time t [s]")
ax.set_ylabel("per-arm capability k_i [-]")
ax.legend(ncol=4, fontsize="small")
plt.show()

# %% [markdown]
# Each α/β rule gives a different K1; none reaches the published 1.0586
# (see `docs/reproduction.md`).

# %%
for name in result.metrics:
    if name.startswith("K1_"):
        print(f"{name:24s} min {summary[name]['min']:.4f}  mean {summary[name]['mean']:.4f}")

# %% [markdown]
# ## The servo's torque falls with speed
#
# The paper's ±1 N·m holds at rest. A Dynamixel servo gives less torque the faster it turns:
# along its torque–speed line the limit in the direction of motion falls to 0 at the no-load
# speed ω₀. ROBOTIS's model gives each joint a speed limit of 4.8 rad/s, the servo's no-load
# speed; `torque_speed = { no_load_speed = 4.8 }` on every arm states it (against the motion
# the full 1 N·m stays). The same study with it:

# %%
import dataclasses

from allocator.design.period import shortest_period

servo = dataclasses.replace(scenario, arms=tuple(
    dataclasses.replace(arm, no_load_speed=4.8) for arm in scenario.arms))  # [rad/s]
at_speed = run_study(servo, metrics="K0,K1,lambda_opt")
fig, ax = plt.subplots(figsize=(9, 3.4))
for name, ls in (("K0", "-"), ("K1", "--"), ("lambda_opt", "-.")):
    line, = ax.plot(result.t, result.columns[name], ls=ls, lw=1.0, label=f"{name}, constant")
    ax.plot(at_speed.t, at_speed.columns[name], ls=ls, lw=1.8, color=line.get_color(),
            alpha=0.55, label=f"{name}, torque–speed line")
ax.axhline(1.0, color="0.3", lw=0.7)
ax.set_xlabel("time t [s]")
ax.set_ylabel("capability [-]")
ax.legend(ncol=3, fontsize="small")
plt.show()
slow = at_speed.summary()
for name in ("K0", "K1", "lambda_opt"):
    a, b = summary[name]["min"], slow[name]["min"]
    print(f"{name:10s} min: constant {a:.4f}, with the speed line {b:.4f} "
          f"({100 * (b - a) / a:+.1f} %)")

# %% [markdown]
# The faster the circle, the more the line takes away. The shortest period at which the
# team still carries the plate (λ* ≥ 1 everywhere, `design --goal period`):

# %%
fast_constant = shortest_period(scenario, "lambda").period
fast_servo = shortest_period(servo, "lambda").period
print(f"shortest period: constant limits {fast_constant:.3f} s, with the torque–speed line "
      f"{fast_servo:.3f} s ({fast_servo / fast_constant:.2f}×)")
