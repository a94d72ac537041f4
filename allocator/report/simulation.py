"""The closed-loop run's files and pictures: ``simulate.csv`` and ``simulate.png``.

`plot_tracking` and `plot_drive` take an ``ax`` and return it; `simulation_figure` puts
one run (or several side by side) on a figure; `write_simulation` writes both files of
``allocator simulate`` together (`files.staged_dir`).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..check.simulate import SimulationResult
from .files import staged_dir, write_csv

FILES = ("simulate.csv", "simulate.png")


def plot_tracking(ax: Any, result: SimulationResult, title: str = "") -> Any:
    """The object's position error [mm] over time, the method's capability on a twin axis.

    The twin axis carries the method's number (λ* for ``P5_qp``) and the line 1.
    """
    ax.plot(result.t, result.position_error * 1e3, color="tab:blue", lw=1.4,
            label="position error")
    ax.set_xlabel("time t [s]")
    ax.set_ylabel("object position error [mm]", color="tab:blue")
    ax.set_xlim(float(result.t[0]), float(result.t[-1]))
    ax.set_ylim(bottom=0.0)
    ax.grid(True, alpha=0.3)
    cap = ax.twinx()
    cap.plot(result.t, result.capability, color="tab:red", lw=1.2, ls="-.",
             label=result.capability_label)
    cap.axhline(1.0, color="k", ls="--", lw=1.0, label="1")
    finite = result.capability[np.isfinite(result.capability)]
    cap.set_ylim(0.0, 1.1 * max(1.0, float(finite.max()) if finite.size else 1.0))
    cap.set_ylabel(f"{result.capability_label} [-]", color="tab:red")
    lines = ax.get_lines()[:1] + cap.get_lines()
    ax.legend(lines, [str(x.get_label()) for x in lines], loc="upper right",
              fontsize="small")
    ax.set_title(title or f"{result.method}, limits × {result.scale:g}: peak "
                 f"{result.peak_position_error * 1e3:.3g} mm", parse_math=False,
                 fontsize="small")
    return ax


def plot_drive(ax: Any, result: SimulationResult) -> Any:
    """Each arm's worst utilisation before clipping, the saturated joints shaded."""
    for i, name in enumerate(result.arm_names):
        ax.plot(result.t, result.utilisation_before[:, i], lw=1.0, label=name)
    ax.axhline(1.0, color="k", ls="--", lw=1.0)
    sat = result.saturated > 0
    if sat.any():
        ax.fill_between(result.t, 0, 1, where=sat, color="0.85", step="mid",
                        transform=ax.get_xaxis_transform(), label="saturated")
    ax.set_xlabel("time t [s]")
    ax.set_ylabel("worst |τ| / τ_max before clipping [-]")
    ax.set_xlim(float(result.t[0]), float(result.t[-1]))
    ax.set_ylim(bottom=0.0)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper right", fontsize="x-small", ncol=3)
    return ax


def simulation_figure(results: Sequence[SimulationResult]) -> Any:
    """One column per run: tracking error with capability above, drive utilisation below."""
    import matplotlib.pyplot as plt

    n = len(results)
    fig, axes = plt.subplots(2, n, figsize=(6.2 * n, 6.4), squeeze=False, sharex="col")
    top = max(float(r.position_error.max()) for r in results) * 1e3
    for j, r in enumerate(results):
        plot_tracking(axes[0, j], r)
        if n > 1:
            axes[0, j].set_ylim(0.0, 1.05 * top if top > 0 else 1.0)
        axes[0, j].tick_params(labelbottom=False)
        axes[0, j].set_xlabel("")
        plot_drive(axes[1, j], r)
    fig.tight_layout()
    return fig


def write_simulation(result: SimulationResult, out: str | Path) -> tuple[Path, ...]:
    """Write ``simulate.csv`` and ``simulate.png`` into ``out``, together or not at all."""
    from .draw import _use_agg
    from .plots import save_figure

    _use_agg()
    import matplotlib.pyplot as plt

    out = Path(out)
    with staged_dir(out, FILES) as stage:
        write_csv(stage / FILES[0], {k: np.asarray(v) for k, v in result.columns().items()})
        fig = simulation_figure([result])
        try:
            save_figure(fig, str(stage / FILES[1]))
        finally:
            plt.close(fig)
    return tuple(out / f for f in FILES)
