"""Write problems/paper_omx4_circle.csv: the paper circle as a tracker would record it.

    python tools/make_recorded_circle.py

The CoM of paper_omx4.toml's circle at 100 Hz for its 10 s, with seeded normal noise of
0.1 mm on x and z (a tracker's), six decimals. paper_omx4_poses.toml replays it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from allocator import load_scenario
from allocator.scene.trajectory import object_motion

ROOT = Path(__file__).resolve().parent.parent
NOISE = 1e-4  # [m], σ on x and z
RATE = 100.0  # [Hz]
SEED = 7


def main() -> None:
    """Write the CSV."""
    tr = load_scenario(ROOT / "problems" / "paper_omx4.toml").trajectory
    t = np.round(np.arange(0.0, tr.duration + 1e-9, 1 / RATE), 10)
    p = object_motion(tr, times=t).position
    p = p + np.random.default_rng(SEED).normal(0.0, NOISE, p.shape) * np.array([1.0, 0.0, 1.0])
    head = ("# The paper circle (paper_omx4.toml) as a tracker would record it: the CoM at "
            "100 Hz with 0.1 mm of\n# measurement noise on x and z (seeded normal, sigma = "
            "1e-4 m). t [s], x, y, z [m].\nt,x,y,z\n")
    rows = "".join(f"{tk:.2f},{x:.6f},{y:.6f},{z:.6f}\n" for tk, (x, y, z) in zip(t, p,
                                                                                strict=True))
    (ROOT / "problems" / "paper_omx4_circle.csv").write_text(head + rows, encoding="utf-8")


if __name__ == "__main__":
    main()
