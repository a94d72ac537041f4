"""Shared helpers of the benchmark scripts: interleaved timing, ratio statistics, synthetic teams.

Timing: every variant runs once per repeat, in rotating order, so that the
machine's load (other jobs on its 2 cores) hits all of them alike. Ratios are
taken within each repeat, then summarised by their median and interquartile
range over the repeats.
"""

from __future__ import annotations

import json
import os
import platform
import sys
from collections.abc import Callable
from pathlib import Path
from time import perf_counter

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
PAPER = ROOT / "problems" / "paper_omx4.toml"
# Where results go. The committed bench/results/ only when asked: ``--write`` (every
# script takes it; it is taken off sys.argv here, before the script's own arguments are
# read), as `run_all.py` asks on a full run. Without it a run writes into
# bench/results/quick/ (git-ignored), so trying a script never changes a committed figure.
# BENCH_RESULTS names another folder outright.
WRITE = "--write" in sys.argv[1:]
if WRITE:
    sys.argv.remove("--write")
RESULTS = Path(os.environ.get("BENCH_RESULTS")
               or (HERE / "results" if WRITE else HERE / "results" / "quick"))

sys.path.insert(0, str(ROOT))


def machine() -> dict[str, str | int]:
    """Cores, CPU model, load and library versions, recorded with every result."""
    from importlib.metadata import PackageNotFoundError, version

    cpu = ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    out: dict[str, str | int] = {"cores": os.cpu_count() or 0, "cpu": cpu,
                                 "python": platform.python_version()}
    for pkg in ("numpy", "scipy", "daqp", "highspy", "cvxpy", "clarabel", "pin"):
        try:
            out[pkg] = version(pkg)
        except PackageNotFoundError:
            out[pkg] = "-"
    try:
        out["load_average_at_start"] = " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        out["load_average_at_start"] = "-"
    return out


def interleaved(variants: dict[str, Callable[[], object]], repeats: int,
                warmup: bool = True) -> dict[str, np.ndarray]:
    """Wall time [s] of each variant at each repeat, variants run in rotating order."""
    names = list(variants)
    if warmup:
        for name in names:
            variants[name]()
    out: dict[str, list[float]] = {name: [] for name in names}
    for r in range(repeats):
        for name in names[r % len(names):] + names[:r % len(names)]:
            t0 = perf_counter()
            variants[name]()
            out[name].append(perf_counter() - t0)
    return {name: np.array(v) for name, v in out.items()}


def stats(values: np.ndarray) -> dict[str, float]:
    """Median and interquartile range."""
    q1, med, q3 = np.percentile(values, [25, 50, 75])
    return {"median": float(med), "q1": float(q1), "q3": float(q3), "n": int(values.size)}


def ratio(times: dict[str, np.ndarray], slow: str, fast: str) -> dict[str, float]:
    """times[slow] / times[fast], per repeat, summarised."""
    return stats(times[slow] / times[fast])


def fmt(s: dict[str, float], scale: float = 1.0, unit: str = "") -> str:
    """``median (IQR q1–q3, n)`` of `stats`."""
    return (f"{s['median'] * scale:.3g}{unit} (IQR {s['q1'] * scale:.3g}–"
            f"{s['q3'] * scale:.3g}{unit}, n={s['n']})")


def save(name: str, payload: dict, figures: dict[str, str] | None = None) -> Path:
    """Write bench/results/<name>.json: the machine, the script's arguments, the payload.

    ``figures`` (optional) are pre-formatted strings that README regions
    ``<!-- bench:<name>:KEY -->`` show as they are (bench/render.py).
    """
    RESULTS.mkdir(parents=True, exist_ok=True)
    path = RESULTS / f"{name}.json"
    out = {"machine": machine(), "argv": sys.argv[1:], **payload}
    if figures is not None:
        out["figures"] = figures
    path.write_text(json.dumps(out, indent=2))
    return path


def paper_samples(rate: float | None = None):
    """The paper scenario's Samples (`arms.states.build_samples`)."""
    from allocator.arms.states import build_samples
    from allocator.scene.scenario import load_scenario

    return build_samples(load_scenario(PAPER), rate)


def ring_team(n_arms: int, d: int, ticks: int, seed: int = 0, rate: float = 1000.0):
    """A synthetic team of N arms around the object, moving smoothly for ``ticks`` samples.

    Planar (d = 3): grasps on a ring in the x–z plane, 3 joints per arm. Spatial
    (d = 6): grasps on a sphere, 7 joints per arm. J_i, τ'_i and h_o^d drift
    smoothly at the control rate (like a real trajectory, so warm starts apply).
    Returns an `allocator.sample.Samples`.
    """
    from allocator.sample import Samples

    rng = np.random.default_rng(seed)
    n = 3 if d == 3 else 7
    t = np.arange(ticks) / rate
    phase = 2 * np.pi * np.arange(n_arms) / n_arms
    if d == 3:
        r0 = 0.1 * np.stack([np.cos(phase), np.zeros(n_arms), np.sin(phase)], axis=1)
    else:
        z = np.linspace(-0.8, 0.8, n_arms)
        r0 = 0.1 * np.stack([np.sqrt(1 - z**2) * np.cos(phase), np.sqrt(1 - z**2)
                             * np.sin(phase), z], axis=1)
    wave = np.sin(2 * np.pi * 0.5 * t)[:, None, None]  # 0.5 Hz drift
    r = r0[None] + 0.005 * wave * rng.normal(size=(1, n_arms, 3))
    if d == 3:
        r[..., 1] = 0.0
    J0 = rng.normal(scale=0.3, size=(n_arms, d, n))
    dJ = rng.normal(scale=0.03, size=(n_arms, d, n))
    tau_max = tuple(np.full(n, 2.0) for _ in range(n_arms))  # [N·m]
    b0 = rng.uniform(-0.4, 0.4, (n_arms, n))
    weight = 5.0 * n_arms  # [N]
    h = np.zeros((ticks, d))
    h[:, 1 if d == 3 else 2] = weight * (1 + 0.1 * wave[:, 0, 0])
    h[:, 0] = 0.2 * weight * np.cos(2 * np.pi * 0.5 * t)
    return Samples(t=t, wrench_object=h, grasp_offsets=r,
                   jacobians=tuple(J0[i][None] + dJ[i][None] * wave for i in range(n_arms)),
                   tau_bias=tuple(tau_max[i] * (b0[i][None] + 0.1 * wave[:, 0])
                                  for i in range(n_arms)),
                   tau_max=tau_max, arm_names=tuple(f"arm{i + 1}" for i in range(n_arms)))
