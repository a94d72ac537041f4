"""Plot helpers: each takes an ``ax`` and returns it."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import AllocatorError
from ..scene.scenario import Scenario, rpy_matrix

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
        ax.set_title(title, parse_math=False)  # a scenario name is text, never mathtext
    return ax


def save_figure(fig: Any, path: str) -> None:
    """Save atomically (temporary name, then rename)."""
    from .files import atomic_path

    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=120, bbox_inches="tight",
                    metadata={"Software": None})  # same bytes whatever the matplotlib version


def plot_certificates(ax: Any, t: np.ndarray, columns: dict[str, np.ndarray],
                      methods: tuple[str, ...]) -> Any:
    """Each method's value over time, crosses where it claims without a certificate.

    A claim is value ≥ 1 (u* ≤ 1 for ``u_opt``).
    """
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


def plot_grasps(ax: Any, before: Scenario, after: Scenario, title: str = "") -> Any:
    """The box in the object's x–z plane with each arm's grasp before (○) and after (●).

    A short line shows each grasp frame's approach axis (its x axis).
    """
    if before.object.size is None:
        raise AllocatorError("plot_grasps needs a box object")
    lx, _, lz = before.object.size
    ax.plot([-lx / 2, lx / 2, lx / 2, -lx / 2, -lx / 2],
            [-lz / 2, -lz / 2, lz / 2, lz / 2, -lz / 2], color="0.3", lw=1.5)
    for k, (a, b) in enumerate(zip(before.arms, after.arms, strict=True)):
        color = f"C{k}"
        for spec, filled in ((a, False), (b, True)):
            x, _, z = spec.grasp_point
            axis = rpy_matrix(spec.grasp_rpy_deg)[:, 0] * 0.03  # approach axis, 3 cm
            ax.plot([x - axis[0], x], [z - axis[2], z], color=color, lw=1,
                    ls="-" if filled else ":")
            ax.plot(x, z, "o", color=color, mfc=color if filled else "none", ms=8,
                    label=f"{spec.name} {'after' if filled else 'before'}")
    ax.set_aspect("equal")
    ax.set_xlabel("object x [m]")
    ax.set_ylabel("object z [m]")
    ax.set_title(title, parse_math=False)
    ax.legend(fontsize="small", ncol=2, loc="center")
    return ax


def plot_period_curve(ax: Any, results: dict[str, Any]) -> Any:
    """Min capability against cycle time for each labelled `PeriodResult`, with T* marked."""
    for k, (label, r) in enumerate(results.items()):
        T, c = r.curve
        ok = np.isfinite(c)
        ax.plot(T[ok], c[ok], "o-", color=f"C{k}", label=f"{label}: T* = {r.period:.4f} s")
        ax.axvline(r.period, color=f"C{k}", ls=":")
    ax.axhline(1.0, color="0.4", lw=1)
    ax.set_xscale("log")
    ax.set_xlabel("cycle time T [s]")
    ax.set_ylabel("min over the cycle [-]")
    ax.legend(fontsize="small")
    return ax
