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
# # Allocation study: the paper's K0 and K1 against the optimised programs
#
# The paper's numbers come from fixed rules for sharing the load. The joint programs
# of `docs/FORMULATIONS.md` optimise the sharing (P2: α; P3: α and β; P3′: β tied to
# k), and P4 finds the optimal load distribution λ*, which bounds every rule. Each
# method implies an allocation at the nominal load; we check whether its "≥ 1" is a
# certificate.

# %%
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from allocator import load_scenario, run_study
from allocator.methods.registry import grasp_moment_sweep
from allocator.report.draw import plot_polytope, polytope_at
from allocator.report.plots import plot_capability, plot_certificates
from allocator.report.reproduction import certificate_counts

root = Path.cwd() if (Path.cwd() / "problems").is_dir() else Path.cwd().parent
scenario = load_scenario(root / "problems" / "paper_omx4.toml")
result = run_study(scenario, rate=20.0)
cols, t = result.columns, result.t

# %% [markdown]
# ## Capability along the trajectory

# %%
fig, ax = plt.subplots(figsize=(8, 4))
plot_capability(ax, t, {m: cols[m] for m in ("K0", "K1", "K_alpha", "K_alpha_beta",
                                              "K_beta_consistent", "lambda_opt")})
plt.show()
for name, s in result.summary().items():
    if not name.startswith("K1_"):
        print(f"{name:18s} min {s['min']:.4f}  mean {s['mean']:.4f}")

# %% [markdown]
# ## Per-arm shares and torque utilisation
#
# With the capability-proportional rule, arm i is asked to carry β_i = k_i / K0 of the
# task. Where β_i > k_i an arm is overloaded, which is why K1 ≥ 1 does not always
# prove the task feasible.

# %%
fig, axes = plt.subplots(1, 2, figsize=(11, 3.5))
K0 = cols["K0"]
for arm, ls in zip(scenario.arms, ("-", "--", "-.", ":"), strict=True):
    axes[0].plot(t, cols[f"k0_{arm.name}"] / K0, ls=ls, label=f"β {arm.name}")
axes[0].set_xlabel("time t [s]")
axes[0].set_ylabel("share β_i [-]")
axes[0].legend(fontsize="small")
for m, ls in zip(("K1", "K_alpha", "K_beta_consistent", "lambda_opt", "u_opt"),
                 ("-", "-.", ":", (0, (5, 1, 1, 1)), (0, (1, 1))), strict=True):
    axes[1].plot(t, cols[f"util_{m}"], ls=ls, label=m)
axes[1].axhline(1.0, color="k", ls="--", label="limit")
axes[1].set_xlabel("time t [s]")
axes[1].set_ylabel("worst joint utilisation [-]")
axes[1].legend(fontsize="small")
plt.show()

# %% [markdown]
# ## What each number certifies

# %%
fig = plt.figure(figsize=(10, 5.5))
methods = ("K0", "K1", "K_alpha", "K_alpha_beta", "K_beta_consistent", "lambda_opt")
plot_certificates(fig, t, cols, methods)
plt.show()
for m, c in certificate_counts(result).items():
    print(f"{m:18s} claims at {c['claimed']:3d} of {c['samples']} samples, "
          f"certified at {c['certified']:3d}")

# %% [markdown]
# ## The team's wrench polytope at the worst instant
#
# The set of object wrenches the four arms can realise within every joint's limit is
# the Minkowski sum of the arms' sets G_i W_i. P4's λ* is exactly where the task
# wrench's ray s·h_o^d leaves it; K1 is a point further in.

# %%
tp, k1_worst, t_worst = polytope_at(scenario)
fig = plt.figure(figsize=(12, 5))
fig.subplots_adjust(wspace=0.35)
plot_polytope(fig, tp, k1_worst, True, scenario.name, t_worst)
plt.show()
print(f"t = {t_worst:.2f} s: {tp.team.vertices.shape[0]} vertices, {tp.team.A.shape[0]} "
      f"facets; ray exit {tp.exit_scale:.6f}, K1 {k1_worst:.4f}")

# %% [markdown]
# ## A gripper that can hold only so much moment
#
# Real grippers hold a limited moment. Bounding each grasp's moment by t_max keeps
# P4 an LP. We sweep t_max from 0 (point contacts that transmit force only) to
# unlimited and report the worst λ* over the trajectory.

# %%
limits = np.array([0.0, 0.05, 0.1, 0.2, 0.4, 0.8, np.inf])  # [N·m]
worst = grasp_moment_sweep(result.samples, limits)
for tm, lam in zip(limits, worst):
    print(f"t_max = {tm:5.2f} N·m: min λ* = {lam:.4f}")
fig, ax = plt.subplots(figsize=(6, 3.4))
finite = np.isfinite(limits)
ax.plot(limits[finite], worst[finite], "o-", label="min λ* over the trajectory")
ax.axhline(worst[~finite][0], color="tab:green", ls=":", label="unlimited grasp moment")
ax.axhline(1.0, color="k", ls="--", label="K = 1")
ax.set_xlabel("grasp moment limit t_max [N·m]")
ax.set_ylabel("min λ* [-]")
ax.legend(fontsize="small")
plt.show()

# %% [markdown]
# ## The same team on a recorded path
#
# `paper_omx4_poses` replays the paper circle as a tracker would record it: the CoM at
# 100 Hz with 0.1 mm of noise, read from a CSV and fitted by a smoothing spline
# (λ = 1e-3 s³). Its capability follows the circle's; interpolated exactly, the noise's
# accelerations would move it by more than 10 %.

# %%
recorded = load_scenario(root / "problems" / "paper_omx4_poses.toml")
rec = run_study(recorded, rate=20.0, metrics=["K0", "K1", "lambda_opt"])
fig, ax = plt.subplots(figsize=(8, 4))
for m, style in (("K1", "-"), ("lambda_opt", "-")):
    ax.plot(t, cols[m], style, lw=2, alpha=0.5, label=f"{m}, circle")
    ax.plot(rec.t, rec.columns[m], "--", label=f"{m}, recorded poses")
ax.axhline(1.0, color="k", ls=":", lw=1)
ax.set_xlabel("time t [s]")
ax.set_ylabel("capability [-]")
ax.legend(fontsize="small", ncol=2)
plt.show()
inner = (t >= 1) & (t <= 9)
for m in ("K0", "K1", "lambda_opt"):
    gap = np.max(np.abs(rec.columns[m][inner] / cols[m][inner] - 1))
    print(f"{m:10s} largest relative gap to the circle for 1 s ≤ t ≤ 9 s: {gap:.2%}")

# %% [markdown]
# ## Grasps that can slip: four point contacts
#
# `paper_omx4_pads` holds the same plate by four point contacts instead of welds: each
# gripper presses on a face, pushes but cannot pull, holds sideways by friction (μ = 0.6)
# and grips with at most 30 N. λ* keeps every contact inside its cone; the paper's K1 is
# computed as the paper does, and its certificate says where its allocation would let a
# grasp slip.

# %%
pads = load_scenario(root / "problems" / "paper_omx4_pads.toml")
held = run_study(pads, rate=20.0, metrics=["K1", "lambda_opt"])
fig, ax = plt.subplots(figsize=(8, 4))
ax.plot(t, cols["lambda_opt"], lw=2, alpha=0.5, label="λ*, welded grasps")
ax.plot(held.t, held.columns["lambda_opt"], label="λ*, point contacts (μ 0.6, 30 N)")
ax.plot(held.t, held.columns["K1"], "--", label="K1 (the paper's rule; its grasps slip)")
ax.axhline(1.0, color="k", ls=":", lw=1)
ax.set_xlabel("time t [s]")
ax.set_ylabel("capability [-]")
ax.legend(fontsize="small")
plt.show()
lam_weld, lam_pads = np.nanmin(cols["lambda_opt"]), np.nanmin(held.columns["lambda_opt"])
print(f"min λ*: welded {lam_weld:.3f}, point contacts {lam_pads:.3f} "
      f"({100 * (lam_pads / lam_weld - 1):+.0f} %); λ* ≥ 1 at "
      f"{int(np.sum(held.columns['lambda_opt'] >= 1))} of {held.t.size} samples")
first = min(((a["spans_s"][0][0], arm) for arm, a in held.contacts["K1"].items()))
print(f"under K1's rule the first grasp to slip is {first[1]}'s, at t = {first[0]:.2f} s; "
      f"K1's allocation slips at {', '.join(held.contacts['K1'])}")
