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
# # The fastest motion the team can carry, and what happens when one arm fails
#
# The paper's four OpenMANIPULATOR-X arms carry the 2 kg plate around the circle (radius
# 5 cm). `design --goal period` scales the given constant-speed law uniformly: the
# shortest period with λ* ≥ 1 throughout. A time-optimal law s(t) of the same path (P6 in
# docs/FORMULATIONS.md) goes faster where gravity helps and slower where the arms are
# loaded, with the load split h_i free at every point of the path.
#
# Here: the circle from rest to rest over one cycle, the min-time law beside the best
# uniformly scaled one (s(t), ṡ(s) with the limit curve, the joints' utilisation), then
# the failure table of the team (P7): the capability of the three survivors when one arm
# lets go or goes limp.

# %%
import dataclasses
import math
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from allocator import build_samples, load_scenario, min_time
from allocator.design.min_time import nominal_allocation
from allocator.design.period import shortest_period, time_scaled
from allocator.methods.failure import failure_study, failure_summary
from allocator.programs import certify_wrenches

root = Path.cwd() if (Path.cwd() / "problems").is_dir() else Path.cwd().parent
paper = load_scenario(root / "problems" / "paper_omx4.toml")
one_cycle = dataclasses.replace(paper, trajectory=dataclasses.replace(
    paper.trajectory, duration=2 * math.pi / abs(paper.trajectory.angular_rate)))

# %% [markdown]
# ## Uniform scaling and the min-time law
#
# The uniform law is the scenario's constant angular rate scaled to the shortest period
# with λ* ≥ 1 at 100 samples per cycle (bisection on the numeric pipeline). The min-time
# law is TOPP-RA's reachability on 120 intervals of the path without damping, then the
# CasADi/IPOPT transcription with the URDF damping, started from it; the written
# scenario is checked by the study (λ* at every sample).

# %%
uniform = shortest_period(paper, "lambda", per_cycle=100, coarse=None, rtol=1e-5)
fast = min_time(one_cycle, "lambda", intervals=120)
law = fast.law
print(f"uniform:  period {uniform.period:.4f} s (constant speed, not from rest)")
print(f"min-time: {fast.duration:.4f} s for one cycle from rest to rest "
      f"({law.method}; damping-free {fast.damping_free.duration:.4f} s)")
print(f"study of the written law: min λ* = {fast.study_min:.6f}, "
      f"{100 * fast.saturated:.0f} % of the intervals within 1 % of λ* = 1")

# %%
w_uniform = 2 * math.pi / uniform.period  # [rad/s]
ctrl = fast.damping_free.controllable
fig, ax = plt.subplots(1, 2, figsize=(11, 3.8))
ax[0].plot(law.t, law.s, label="min-time (rest to rest)")
ax[0].plot([0, uniform.period], [0, 2 * math.pi], "--", label="uniform (constant speed)")
ax[0].set(xlabel="t [s]", ylabel="s [rad]", title="s(t)")
ax[0].legend()
ax[1].plot(law.s, law.sd, label="min-time, damped (IPOPT)")
ax[1].plot(law.s, fast.damping_free.sd, ":", label="min-time, damping-free (TOPP-RA)")
ax[1].plot(law.s, np.sqrt(ctrl[:, 1]), "k", lw=0.8,
           label="limit: controllable set, damping-free")
ax[1].axhline(w_uniform, color="C1", ls="--", label="uniform")
ax[1].set(xlabel="s [rad]", ylabel="ṡ [rad/s]", title="ṡ(s) and the limit curve",
          ylim=(0, 1.1 * np.sqrt(ctrl[1:-1, 1]).max()))
ax[1].legend(fontsize=8)
fig.tight_layout()

# %% [markdown]
# ## Joint utilisation along each law
#
# At every sample of each law's study, u* of P5: the smallest worst-joint utilisation
# max_ij |τ_ij| / τ_max,ij over every allocation that carries the task (u* ≤ 1 exactly
# where it is feasible). P5's optimum spreads the load until every arm's worst joint is
# at u*. The min-time law keeps the team at its limit almost everywhere; the uniform law
# reaches it only near one point of the cycle. (Both laws drive single arms beyond what
# they can do alone, |τ′_i| > τ_max,i, at their fastest points; the team still carries
# the task through the object. There P4's h / λ* need not be within the limits, which
# is why the utilisation is read from P5.)

# %%
S_fast = build_samples(fast.scenario)
S_uniform = build_samples(time_scaled(one_cycle, uniform.period))
fig, ax = plt.subplots(figsize=(7, 3.2))
for S, label in ((S_uniform, "uniform"), (S_fast, "min-time")):
    u, h = nominal_allocation(S)
    worst = certify_wrenches(S, h, u, claimed=u <= 1).worst_utilisation
    ax.plot(S.t / S.t[-1], worst, label=f"{label} ({S.t[-1]:.3f} s)")
ax.set(xlabel="t / duration", ylabel="u* = max |τ| / τ_max", ylim=(0, 1.05),
       title="worst joint utilisation of the best allocation (P5)")
ax.legend()
fig.tight_layout()

# %% [markdown]
# ## The paper team when one arm fails
#
# For each arm j: release (h_j = 0, the others carry the task) and limp (τ_j = 0, the
# arm keeps its grasp and loads the object with h_j = −J_j^{−T} τ′_j), along the paper's
# own trajectory (period 5 s). λ* of the survivors, minimum over time; every value is
# certified by the survivors' allocation at the nominal load.

# %%
failures = failure_study(build_samples(paper))
summary = failure_summary(failures)
print(f"{'arm':6} {'release: min λ*':>16} {'at t [s]':>9} {'limp: min λ*':>14} {'at t [s]':>9}")
for name in failures.arm_names:
    r, li = summary["release"]["arms"][name], summary["limp"]["arms"][name]
    print(f"{name:6} {r['min_lambda']:16.4f} {r['t_at_min']:9.2f} {li['min_lambda']:14.4f} "
          f"{li['t_at_min']:9.2f}")
for mode in ("release", "limp"):
    s = summary[mode]
    print(f"worst {mode}: {s['worst_arm']} (min λ* {s['min_lambda']:.4f} at t = "
          f"{s['t_at_min']:.2f} s); the task survives every single {mode}: {s['survives']}")
