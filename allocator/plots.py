"""Plot helpers: each takes an ``ax`` and returns it."""

from __future__ import annotations

from typing import Any

import numpy as np

PAPER_STYLE = {"K0": dict(color="tab:blue", lw=1.6), "K1": dict(color="tab:red", lw=1.6)}


def plot_capability(ax: Any, t: np.ndarray, series: dict[str, np.ndarray],
                    title: str = "") -> Any:
    """K over time in the paper's Figure 4 form, with the line K = 1 marked."""
    for name, values in series.items():
        ax.plot(t, values, label=name, **PAPER_STYLE.get(name, dict(lw=1.2)))
    ax.axhline(1.0, color="k", ls="--", lw=1.0, label="K = 1")
    ax.set_xlabel("time t [s]")
    ax.set_ylabel("task capability K [-]")
    ax.set_xlim(float(t[0]), float(t[-1]))
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize="small")
    if title:
        ax.set_title(title)
    return ax


def save_figure(fig: Any, path: str) -> None:
    """Save atomically (temporary name, then rename)."""
    from .outputs import atomic_path

    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=120, bbox_inches="tight")
