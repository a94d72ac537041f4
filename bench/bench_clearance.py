"""What checking the path for collisions costs: the clearance against the study itself.

    python bench/bench_clearance.py [--repeats 5] [--rate 100]

Writes bench/results/clearance.json. For each bundled spatial scenario (Panda teams, whose
URDFs have collision meshes) at ``--rate``: the per-sample time of the clearance check
(`allocator.arms.collision.team_clearance`, the geometry built and cached once per arm) and
of the whole study's programs on the same samples without joint states (so without the
check), and their ratio, taken within each repeat, in rotating order.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import ROOT, fmt, interleaved, ratio, save, stats  # noqa: E402

from allocator import load_scenario, run_study  # noqa: E402
from allocator.arms.collision import team_clearance  # noqa: E402
from allocator.arms.states import build_samples, load_arms  # noqa: E402

SCENARIOS = ("dual_panda_box", "dual_panda_waypoints", "tri_panda_tray")


def main() -> None:
    """Time the check and the study per scenario and write the ratios."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--rate", type=float, default=100.0)
    args = ap.parse_args()
    out: dict[str, object] = {"rate": args.rate, "scenarios": {}}
    for name in SCENARIOS:
        sc = load_scenario(ROOT / "problems" / f"{name}.toml")
        arms = load_arms(sc)
        s = build_samples(sc, rate=args.rate, arms=arms)
        bare = dataclasses.replace(s, q=(), dq=(), ddq=())
        times = interleaved(
            {"clearance": lambda sc=sc, arms=arms, s=s: team_clearance(sc, arms, s.t, s.q),
             "study": lambda sc=sc, bare=bare: run_study(sc, rate=args.rate, samples=bare)},
            args.repeats)
        S = len(s)
        res = {"samples": S, "ms_per_sample": {k: stats(v / S * 1e3) for k, v in times.items()},
               "clearance_over_study": ratio(times, "clearance", "study"),
               "min_clearance_m": float(team_clearance(sc, arms, s.t, s.q).clearance.min())}
        out["scenarios"][name] = res  # type: ignore[index]
        print(f"{name}: clearance {fmt(res['ms_per_sample']['clearance'], unit=' ms')}, "
              f"study {fmt(res['ms_per_sample']['study'], unit=' ms')} per sample; "
              f"ratio {fmt(res['clearance_over_study'])}")
    save("clearance", out)


if __name__ == "__main__":
    main()
