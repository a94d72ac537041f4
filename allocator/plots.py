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
        fig.savefig(tmp, format="png", dpi=120, bbox_inches="tight",
                    metadata={"Software": None})  # same bytes whatever the matplotlib version


def plot_certificates(ax: Any, t: np.ndarray, columns: dict[str, np.ndarray],
                      methods: tuple[str, ...]) -> Any:
    """Each method's value over time; samples where it claims ≥ 1 without a
    certificate are marked with crosses."""
    for name in methods:
        v = columns[name]
        (line,) = ax.plot(t, v, lw=1.2, label=name)
        cert = columns.get(f"certified_{name}")
        if cert is not None:
            bad = (v >= 1.0) & (cert < 0.5) if name != "u_opt" else (v <= 1.0) & (cert < 0.5)
            ax.plot(t[bad], v[bad], "x", ms=3, color=line.get_color())
    ax.axhline(1.0, color="k", ls="--", lw=1.0)
    ax.set_xlabel("time t [s]")
    ax.set_ylabel("value [-]")
    ax.set_title("crosses: claims ≥ 1 (u* ≤ 1) without a certificate", fontsize="small")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize="x-small", ncol=2)
    return ax
