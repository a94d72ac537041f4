"""The closed-loop run's files and pictures: ``simulate.csv`` and ``simulate.png``.

`plot_tracking`, `plot_drive` and `plot_slip` (a run with contacts) take an ``ax`` and
return it; `simulation_figure` puts one run (or several side by side) on a figure;
`write_simulation` writes both files of ``allocator simulate`` together
(`files.staged_dir`).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..check.contact_sim import SLIP_LIMIT, ContactSimulationResult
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


def plot_slip(ax: Any, result: ContactSimulationResult) -> Any:
    """Each contact's slip [mm] on a log axis, the 0.1 mm it is judged by, where it was lost."""
    floor = 1e-6  # [mm]
    for j, name in enumerate(result.contact_names):
        line, = ax.semilogy(result.t, np.maximum(result.slip[:, j] * 1e3, floor), lw=1.0,
                            label=name)
        if result.lost_at[j] is not None:
            ax.axvline(result.lost_at[j], color=line.get_color(), ls=":", lw=1.0)
    ax.axhline(SLIP_LIMIT * 1e3, color="k", ls="--", lw=1.0, label="0.1 mm")
    ax.set_xlabel("time t [s]")
    ax.set_ylabel("slip on the face [mm] (dotted: lost)")
    ax.set_xlim(float(result.t[0]), float(result.t[-1]))
    ax.grid(True, alpha=0.3, which="both")
    ax.legend(loc="lower right", fontsize="x-small", ncol=3)
    return ax


def simulation_figure(results: Sequence[SimulationResult]) -> Any:
    """One column per run: tracking error with capability above, drive utilisation below.

    Runs with contacts get a third row, their slip (`plot_slip`).
    """
    import matplotlib.pyplot as plt

    n = len(results)
    slips = any(isinstance(r, ContactSimulationResult) for r in results)
    rows = 3 if slips else 2
    fig, axes = plt.subplots(rows, n, figsize=(6.2 * n, 3.2 * rows), squeeze=False,
                             sharex="col")
    top = max(float(r.position_error.max()) for r in results) * 1e3
    for j, r in enumerate(results):
        plot_tracking(axes[0, j], r)
        if n > 1:
            axes[0, j].set_ylim(0.0, 1.05 * top if top > 0 else 1.0)
        axes[0, j].tick_params(labelbottom=False)
        axes[0, j].set_xlabel("")
        plot_drive(axes[1, j], r)
        if isinstance(r, ContactSimulationResult):
            axes[1, j].tick_params(labelbottom=False)
            axes[1, j].set_xlabel("")
            plot_slip(axes[2, j], r)
        elif slips:
            axes[2, j].set_axis_off()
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
