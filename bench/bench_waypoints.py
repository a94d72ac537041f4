"""A study on the user's path costs what it costs on the circle: waypoints against the circle.

    python bench/bench_waypoints.py [--repeats 7] [--rate 100]

Writes bench/results/waypoints.json. The paper circle (paper_omx4.toml) against the same
circle given as waypoints every 0.025 s (the convergence test's path, tests/test_waypoints.py)
and as the bundled recorded poses (paper_omx4_poses.toml, a smoothing spline through 1001
noisy poses). Each variant is the whole command's work: the arm states (`build_samples`,
the splines evaluated inside it) and the whole study (`run_study`, every method), at
``--rate``. Interleaved; the ratio to the circle is taken within each repeat.
"""

from __future__ import annotations

import argparse
import copy
import sys
import tomllib
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import ROOT, fmt, interleaved, ratio, save, stats  # noqa: E402

from allocator import load_scenario, run_study  # noqa: E402
from allocator.arms.states import build_samples  # noqa: E402
from allocator.scene.scenario import parse_scenario  # noqa: E402
from allocator.scene.trajectory import object_motion  # noqa: E402

PROBLEMS = ROOT / "problems"


def main() -> None:
    """Time the three variants and write the ratios."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--rate", type=float, default=100.0)
    args = ap.parse_args()
    circle = load_scenario(PROBLEMS / "paper_omx4.toml")
    tr = circle.trajectory
    tk = np.arange(0.0, tr.duration + 1e-9, 0.025)
    data = tomllib.loads((PROBLEMS / "paper_omx4.toml").read_text(encoding="utf-8"))
    wp = copy.deepcopy(data)
    wp["trajectory"] = {"kind": "waypoints", "times": tk.tolist(),
                        "positions": object_motion(tr, times=tk).position.tolist(),
                        "boundary": "natural", "sample_rate": tr.sample_rate}
    waypoints = parse_scenario(wp, PROBLEMS, str(PROBLEMS / "waypoints.toml"))
    poses = load_scenario(PROBLEMS / "paper_omx4_poses.toml")

    def study(sc):
        return lambda: run_study(sc, rate=args.rate, samples=build_samples(sc, rate=args.rate))

    times = interleaved({"circle": study(circle), "waypoints": study(waypoints),
                         "poses": study(poses)}, args.repeats)
    S = int(round(tr.duration * args.rate)) + 1
    out = {"rate": args.rate, "samples": S,
           "ms_per_sample": {k: stats(v / S * 1e3) for k, v in times.items()},
           "ratio_to_circle": {k: ratio(times, k, "circle") for k in ("waypoints", "poses")}}
    save("waypoints", out)
    for k, v in out["ms_per_sample"].items():
        print(f"{k:9s} {fmt(v, unit=' ms')} per sample")
    for k, v in out["ratio_to_circle"].items():
        print(f"{k:9s} / circle: {fmt(v)}")


if __name__ == "__main__":
    main()
