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
# # A capability atlas of the paper's team
#
# Four OpenMANIPULATOR-X arms carry a plate around the paper's circle (radius 5 cm). Which
# payloads, speeds and grasps can the team handle? Two capability measures, each the
# minimum over the trajectory:
#
# - **K1**, the paper's task capability with the load shared by its fixed rule (P1);
# - **λ\***, the optimal load distribution (P4): the largest scaling of the task wrench
#   that some split of the load among the arms carries within every joint's torque limit.
#
# Both are ≥ 1 exactly when the task is feasible by their measure. λ* ≥ K1 always (P4
# optimises over every split, P1 fixes one), so there is a region where the paper's K1
# says no but an optimal allocation says yes. Each map is a design-space sweep
# (`allocator sweep`, here through the library): every point is a scenario through the
# same loader and checks as a file, then the study. The grids and the sample rate are
# coarse so that the notebook runs in about a minute; `allocator sweep` on a cluster
# runs the same sweeps finely.

# %%
import math
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Patch

from allocator import run_sweep
from allocator.sweep import parse_sweep

root = Path.cwd() if (Path.cwd() / "problems").is_dir() else Path.cwd().parent
problems = root / "problems"
out = Path(tempfile.mkdtemp(prefix="atlas-"))
RATE = 4.0  # [Hz] coarse: 21 samples over the 5 s of one paper cycle


def sweep(name, axes, metrics=("K1", "lambda_opt"), rate=RATE, duration=5.0):
    """Run one sweep of the paper scenario in-process; return its rows."""
    data = {"scenario": "paper_omx4.toml", "metrics": list(metrics), "rate": rate,
            "axes": [{"key": "trajectory.duration", "values": [duration]}] + axes}
    spec = parse_sweep(data, base_dir=problems, path=f"{name}.toml")
    result = run_sweep(spec, out / name, workers=0)
    print(f"{name}: {len(result.rows)} points, {result.counts}")
    return list(result.rows)  # one dict per point, read once (the table stays in Arrow)


def grid_of(rows, kx, ky, col):
    """(x values, y values, Z[y, x]) of a grid sweep; NaN where the point failed."""
    xs = sorted({r[kx] for r in rows})
    ys = sorted({r[ky] for r in rows})
    z = np.full((len(ys), len(xs)), np.nan)
    for r in rows:
        if r["status"] == "ok":
            z[ys.index(r[ky]), xs.index(r[kx])] = r[col]
    return np.array(xs), np.array(ys), z


def atlas(ax, x, y, k1, lam, xlabel, ylabel, title, vmin=0.0):
    """Draw min λ* in grey levels, the lines K1 = 1 and λ* = 1, and K1 < 1 ≤ λ* hatched."""
    mesh = ax.pcolormesh(x, y, lam, shading="nearest", cmap="Greys_r", vmin=vmin,
                         vmax=np.nanmax(lam))
    plt.colorbar(mesh, ax=ax, label="min λ* over the trajectory [-]")
    gap = ((k1 < 1) & (lam >= 1)).astype(float)
    ax.contourf(x, y, gap, levels=[0.5, 1.5], colors="none", hatches=["///"])
    for z, style in ((k1, "-"), (lam, "--")):
        if np.nanmin(z) < 1 < np.nanmax(z):
            ax.contour(x, y, z, levels=[1.0], colors="tab:red", linestyles=style,
                       linewidths=2)
    bad = np.isnan(lam)
    if bad.any():
        yy, xx = np.nonzero(bad)
        ax.plot(x[xx], y[yy], "X", mfc="w", mec="k", ms=10, ls="none")
    ax.legend(handles=[
        plt.Line2D([], [], color="tab:red", ls="-", lw=2, label="K1 = 1 (paper, P1)"),
        plt.Line2D([], [], color="tab:red", ls="--", lw=2, label="λ* = 1 (optimal, P4)"),
        Patch(facecolor="w", edgecolor="k", hatch="///", label="K1 < 1 ≤ λ*"),
        plt.Line2D([], [], marker="X", mfc="w", mec="k", ms=9, ls="none",
                   label="failed point"),
    ], loc="upper right", fontsize="small", framealpha=0.9)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)


# %% [markdown]
# ## Payload mass × circle period
#
# The circle's period T sets the speed (ω = 2π / T); the paper runs T = 5 s with a 2 kg
# plate. One paper cycle (5 s) covers at least one period of every T here.

# %%
masses = [1.0, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0, 6.0]  # [kg]
periods = [1.67, 2.5, 5.0]  # [s]
rows = sweep("mass_period", [
    {"key": "object.mass", "values": masses},
    {"key": "trajectory.angular_rate", "values": [2 * math.pi / T for T in periods]},
], rate=6.0)  # 6 Hz: at T = 1.67 s, 10 samples per cycle keep the IK on its branch
for r in rows:
    r["period"] = round(2 * math.pi / r["trajectory.angular_rate"], 6)  # [s]
x, y, k1 = grid_of(rows, "object.mass", "period", "K1_min")
_, _, lam = grid_of(rows, "object.mass", "period", "lambda_opt_min")

for j, T in enumerate(y):
    print(f"T = {T:4.2f} s: min K1 " + " ".join(f"{v:5.2f}" for v in k1[j]) +
          " | min λ* " + " ".join(f"{v:5.2f}" for v in lam[j]) + f"  (m = {x.tolist()} kg)")
fig, ax = plt.subplots(figsize=(7.5, 4.5))
atlas(ax, x, y, k1, lam, "payload mass m [kg]", "circle period T [s]",
      "paper team: payload × speed")
ax.axhline(5.0, color="k", lw=0.8, ls=":")
ax.plot([2.0], [5.0], "o", color="w", mec="k", ms=8)
ax.annotate("paper: 2 kg, T = 5 s", (2.0, 5.0), xytext=(8, -14), textcoords="offset points",
            fontsize="small", color="k", backgroundcolor="w")
plt.tight_layout()
plt.show()

# %% [markdown]
# ## The heaviest payload at the paper's speed
#
# Along T = 5 s, a finer line over the mass: K1 by its closed form at the paper's
# 100 Hz over two cycles, λ* at 10 Hz over one cycle. The heaviest payload by each
# measure is where its minimum crosses 1 (linear interpolation between neighbours).


# %%
def heaviest(rows, col):
    """The mass [kg] where the minimum of a metric falls through 1, interpolated."""
    m = np.array([r["object.mass"] for r in rows])
    v = np.array([r[col] for r in rows])
    i = int(np.flatnonzero((v[:-1] >= 1) & (v[1:] < 1))[0])
    return float(m[i] + (1 - v[i]) * (m[i + 1] - m[i]) / (v[i + 1] - v[i]))


line_k1 = sweep("heaviest_K1", [{"key": "object.mass",
                                 "values": [float(m) for m in np.arange(1.5, 2.55, 0.05)]}],
                metrics=("K1",), rate=100.0, duration=10.0)
line_lam = sweep("heaviest_lambda", [{"key": "object.mass",
                                      "values": [4.6, 4.8, 5.0, 5.2, 5.4, 5.6, 5.8]}],
                 metrics=("K1", "lambda_opt"), rate=10.0)
m_k1, m_lam = heaviest(line_k1, "K1_min"), heaviest(line_lam, "lambda_opt_min")
print(f"heaviest payload at T = 5 s: {m_k1:.2f} kg by K1, {m_lam:.2f} kg by λ* "
      f"({m_lam / m_k1:.1f}×)")

# %% [markdown]
# ## Grasp offsets
#
# The side arms (arm1 on the right edge, arm3 on the left) slide their grasps up or down
# their edges (the plate is 15 cm high; 0 is the middle, the paper's grasp); 2 kg,
# T = 5 s. The paper's grasps sit at the edge of joint 4's range: arm1 cannot grasp higher
# nor arm3 lower without leaving it. A grasp the arm cannot follow (a joint out of its
# limits, a point out of reach) is a failed point, marked ×.

# %%
rows = sweep("grasp_offsets", [
    {"key": "arms.arm1.grasp.point[2]", "values": [-0.06, -0.04, -0.02, 0.0, 0.02]},  # [m]
    {"key": "arms.arm3.grasp.point[2]", "values": [-0.02, 0.0, 0.02, 0.04, 0.06]},  # [m]
])
failed = {}
for r in rows:
    if r["status"] != "ok":
        failed[r["status"]] = failed.get(r["status"], 0) + 1
print("failed points by status:", failed or "none")
x, y, k1 = grid_of(rows, "arms.arm1.grasp.point[2]", "arms.arm3.grasp.point[2]", "K1_min")
_, _, lam = grid_of(rows, "arms.arm1.grasp.point[2]", "arms.arm3.grasp.point[2]",
                    "lambda_opt_min")
fig, axs = plt.subplots(1, 2, figsize=(12, 4.5))
atlas(axs[0], 100 * x, 100 * y, k1, lam, "arm1 grasp height z₁ [cm]",
      "arm3 grasp height z₃ [cm]", "grasp offsets: min λ*", vmin=None)
k1_mesh = axs[1].pcolormesh(100 * x, 100 * y, k1, shading="nearest", cmap="Greys_r")
plt.colorbar(k1_mesh, ax=axs[1], label="min K1 over the trajectory [-]")
if np.nanmin(k1) < 1 < np.nanmax(k1):
    axs[1].contour(100 * x, 100 * y, k1, levels=[1.0], colors="tab:red", linewidths=2)
yy, xx = np.nonzero(np.isnan(k1))
axs[1].plot(100 * x[xx], 100 * y[yy], "X", mfc="w", mec="k", ms=10, ls="none",
            label="failed point")
axs[1].plot([0], [0], "o", color="w", mec="k", ms=8, label="paper grasps")
axs[1].legend(loc="upper right", fontsize="small")
axs[1].set_xlabel("arm1 grasp height z₁ [cm]")
axs[1].set_ylabel("arm3 grasp height z₃ [cm]")
axs[1].set_title("grasp offsets: min K1 (red: K1 = 1)")
plt.tight_layout()
plt.show()
ok = [r for r in rows if r["status"] == "ok"]
for col, name in (("lambda_opt_min", "min λ*"), ("K1_min", "min K1")):
    v = [r[col] for r in ok]
    print(f"over the {len(ok)} feasible grasps, {name} ranges {min(v):.3f}–{max(v):.3f}")
best = max(ok, key=lambda r: r["lambda_opt_min"])
print(f"best grasp heights by λ*: z1 = {100 * best['arms.arm1.grasp.point[2]']:+.0f} cm, "
      f"z3 = {100 * best['arms.arm3.grasp.point[2]']:+.0f} cm: min λ* "
      f"{best['lambda_opt_min']:.3f}, min K1 {best['K1_min']:.3f}")

# %% [markdown]
# Reading the atlas: the hatched band is where the paper's K1 rejects a task that an
# optimal load distribution carries. It is wide: at the paper's speed K1 stops just
# below 2 kg (with this model the paper's own 2 kg task has min K1 = 0.979, not the
# published 1.0586; docs/reproduction.md discusses the gap), while λ* carries 2.7 times
# that. Over these periods the payload matters more than the speed: halving the period
# from 5 s to 2.5 s costs the team less capability than adding half a kilogram. Within
# the side arms' joint ranges, moving their grasps moves min λ* between 2.54 and 2.88
# (2.67 at the paper's grasps) and min K1 between 0.979 and 1.008: a few grasps just lift
# K1 to 1, but not the one that is best for λ* (its K1 is 0.994). The two measures
# reward different grasps.
