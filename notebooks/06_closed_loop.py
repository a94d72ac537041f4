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
# # Closed loop in MuJoCo: does an allocation carry the object when the drives saturate?
#
# `validate` checks one instant at a time. Here the paper's four OpenMANIPULATOR-X arms
# carry the 2 kg plate around the whole circle (two cycles, 10 s) in MuJoCo, welded at
# the grasps as `validate` builds them. Each joint gets
#
#     τ = clip(τ'_i + J_iᵀ h_i + K_p (q^d − q) + K_d (q̇^d − q̇), ±τ_max)
#
# with h_i a method's allocation at the nominal load (FORMULATIONS.md, P9): the paper's
# K1 rule (β ∝ k, α = β) or P5's torque-minimal allocation. Gains K_p = 20 N·m/rad,
# K_d = 0.5 N·m·s/rad on every joint; RK4 with a 2 ms step on a 20 Hz plan.
#
# Two cases: the nominal limits (1 N·m), and every limit × 0.8, where λ* ≥ 1 is
# certified at every sample but K1 < 1 at some: K1's own allocation then asks a joint
# for more than its limit.

# %%
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from allocator import build_samples, load_scenario, simulate
from allocator.check.simulate import scale_limits
from allocator.methods.registry import series
from allocator.report.simulation import simulation_figure

root = Path.cwd() if (Path.cwd() / "problems").is_dir() else Path.cwd().parent
paper = load_scenario(root / "problems" / "paper_omx4.toml")
RATE, BAND = 20.0, 0.8  # plan rate [Hz]; torque-limit scale of the band case

# %% [markdown]
# ## The capability figures of both cases
#
# λ* (P4) is the exact capability; its allocation at the nominal load is certified where
# it is within every limit and balances the object. K1 claims ≥ 1 where its value is;
# its allocation is certified only where each arm's share β_i stays below its k_i.

# %%
for scale in (1.0, BAND):
    c = series(build_samples(scale_limits(paper, scale), RATE), ["K1", "lambda_opt"])
    lam, k1 = c["lambda_opt"], c["K1"]
    print(f"limits × {scale:g}: min λ* = {lam.value.min():.4f} (certified at "
          f"{lam.n_certified} of {len(lam)} samples); min K1 = {np.nanmin(k1.value):.4f}, "
          f"K1 < 1 at {int((k1.value < 1).sum())} samples, K1's allocation up to "
          f"{k1.worst_utilisation.max():.3f} × τ_max")

# %% [markdown]
# ## Four runs: K1 and P5, nominal and × 0.8

# %%
runs = {(m, s): simulate(paper, m, s, rate=RATE) for s in (1.0, BAND) for m in ("K1", "P5_qp")}
print(f"{'method':7} {'limits':>7} {'peak error [µm]':>16} {'saturated [s]':>14} "
      f"{'peak |τ|/τ_max':>15}")
for (m, s), r in runs.items():
    print(f"{m:7} {s:7g} {r.peak_position_error * 1e6:16.4g} {r.saturated_time:14.3f} "
          f"{r.peak_utilisation:15.3f}")

# %% [markdown]
# At the nominal limits both track within a millimetre. K1's allocation exceeds a limit
# by up to 6.6 % there, and its run saturates joints for part of the circle, but the PD
# of the other joints takes up the missing torque: the object stays on its path (a
# finding in itself). At × 0.8 K1's allocation asks for up to 1.40 × τ_max: its drives
# saturate along the whole run and the plate leaves the path by more than a millimetre,
# while P5's allocation keeps every joint within its limit (no saturation at all) and
# the plate on its path to within a hundredth of a micrometre.

# %%
fig = simulation_figure([runs[("K1", BAND)], runs[("P5_qp", BAND)]])
fig.suptitle(f"limits × {BAND:g}: K1's rule (left) and P5's allocation (right)", y=1.02)
plt.show()

# %%
fig = simulation_figure([runs[("K1", 1.0)], runs[("P5_qp", 1.0)]])
fig.suptitle("nominal limits: K1's rule (left) and P5's allocation (right)", y=1.02)
plt.show()

# %% [markdown]
# ## The integrator step
#
# Halving the step (2 ms → 1 ms) on the band case changes the peak error by less than
# 1e-7 m (the tests assert it on the 100 Hz plan).

# %%
for m in ("K1", "P5_qp"):
    fine = simulate(paper, m, BAND, rate=RATE, step=0.001)
    coarse = runs[(m, BAND)]
    print(f"{m}: peak error {coarse.peak_position_error:.6e} m at 2 ms, "
          f"{fine.peak_position_error:.6e} m at 1 ms (change "
          f"{abs(coarse.peak_position_error - fine.peak_position_error):.1e} m)")
