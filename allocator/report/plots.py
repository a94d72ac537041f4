"""Plot helpers: each takes an ``ax`` and returns it."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import AllocatorError
from ..scene.scenario import Scenario, rpy_matrix

PAPER_STYLE = {"K0": dict(color="tab:blue", lw=1.6),
               "K1": dict(color="tab:red", lw=1.6, ls="-.")}  # styles differ in greyscale
LINE_STYLES = ("-", "--", "-.", ":", (0, (5, 1, 1, 1)), (0, (1, 1)), (0, (8, 2)),
               (0, (3, 1, 1, 1, 1, 1)))
MARKERS = ("o", "s", "^", "v", "D", "x", "+", "*")
SERIES_STYLES = tuple(x for x in LINE_STYLES if x != "--")  # "--" is the line K = 1


BUCKETS = 2000  # a figure's series above 2 × this many samples is drawn by its envelope


def envelope(t: np.ndarray, y: np.ndarray, buckets: int = BUCKETS
             ) -> tuple[np.ndarray, np.ndarray]:
    """(t, y) with at most ``2 · buckets`` points that draw the same picture.

    A longer series is cut into ``buckets`` runs of consecutive samples; each keeps its
    minimum, its maximum and its first NaN (a gap stays a gap), in time order. A figure a
    few thousand pixels wide shows no more, and the extremes, where capability is lowest,
    are kept exactly.
    """
    t, y = np.asarray(t, float), np.asarray(y, float)
    n = t.size
    if n <= 2 * buckets:
        return t, y
    edges = np.linspace(0, n, buckets + 1).astype(int)
    out_t, out_y = [], []
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        seg = y[a:b]
        ok = ~np.isnan(seg)
        keep = {a + int(np.nanargmin(seg)), a + int(np.nanargmax(seg))} if ok.any() else set()
        if not ok.all():
            keep.add(a + int(np.argmax(~ok)))  # its first NaN, in its place in time
        for k in sorted(keep):
            out_t.append(t[k])
            out_y.append(y[k])
    return np.array(out_t), np.array(out_y)


def plot_capability(ax: Any, t: np.ndarray, series: dict[str, np.ndarray],
                    title: str = "") -> Any:
    """K over time in the paper's Figure 4 form, with the line K = 1 marked (`envelope`)."""
    for k, (name, values) in enumerate(series.items()):
        ax.plot(*envelope(t, values), label=name, **PAPER_STYLE.get(
            name, dict(lw=1.2, ls=SERIES_STYLES[k % len(SERIES_STYLES)])))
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


# certified / claimed without a certificate / no claim: three lightness levels, so the
# raster reads the same in greyscale (dark, mid, white)
CERT_COLOURS = ("#1b5e20", "#f4a742", "#ffffff")
CERT_LABELS = ("certified", "claimed, not certified", "no claim")


def certificate_states(columns: dict[str, np.ndarray], method: str) -> np.ndarray:
    """Per sample: 0 certified, 1 claimed but not certified, 2 no claim.

    A claim is the method's (`Method.claims`: value ≥ 1, u* ≤ 1 for ``u_opt``);
    ``certified_<method>`` is 1 where the method's allocation at the nominal load is
    within every limit and exact.
    """
    from ..methods.registry import METHODS

    v = np.asarray(columns[method], float)
    claimed = METHODS[method].claims(v) if method in METHODS else v >= 1.0
    cert = np.asarray(columns[f"certified_{method}"]) > 0.5
    return np.where(cert, 0, np.where(claimed, 1, 2))


def plot_certificates(fig: Any, t: np.ndarray, columns: dict[str, np.ndarray],
                      methods: tuple[str, ...]) -> tuple[Any, Any]:
    """Which method is certified where: values over time above, a certificate raster below.

    Top: each method's value (u* for ``u_opt``) with K = 1 marked; lines differ in
    style and marker as well as colour. Bottom: one row per method and one column
    per sample, dark where certified, mid where the method claims ≥ 1 (u* ≤ 1)
    without a certificate, white where it claims nothing (`certificate_states`).

    Returns:
        (values axis, raster axis).
    """
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    grid = fig.add_gridspec(2, 1, height_ratios=(1.4, 0.25 + 0.22 * len(methods)),
                            hspace=0.12)
    ax, rax = fig.add_subplot(grid[0]), None
    rax = fig.add_subplot(grid[1], sharex=ax)
    for k, name in enumerate(methods):
        te, ye = envelope(t, columns[name])
        every = max(1, te.size // 12)
        ax.plot(te, ye, lw=1.2, ls=LINE_STYLES[k % len(LINE_STYLES)],
                marker=MARKERS[k % len(MARKERS)], markevery=(k * every // max(1, len(methods)),
                                                              every), ms=4, label=name)
    ax.axhline(1.0, color="k", ls="--", lw=1.0, label="1")
    ax.set_ylabel("value [-] (u* for u_opt)")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="x-small")
    ax.tick_params(labelbottom=False)
    states = np.array([certificate_states(columns, m) for m in methods])
    dt = float(t[1] - t[0]) if t.size > 1 else 1.0
    stride = max(1, t.size // (2 * BUCKETS))  # the raster as Agg draws it: nearest columns
    rax.imshow(states[:, ::stride], aspect="auto", interpolation="nearest", vmin=0, vmax=2,
               cmap=ListedColormap(CERT_COLOURS),
               extent=(float(t[0]) - dt / 2, float(t[-1]) + dt / 2, len(methods) - 0.5, -0.5))
    rax.set_yticks(range(len(methods)))
    rax.set_yticklabels([f"{m} ({int((s == 0).sum())}/{s.size})"
                         for m, s in zip(methods, states, strict=True)], fontsize="x-small")
    for y in np.arange(len(methods) - 1) + 0.5:
        rax.axhline(y, color="0.5", lw=0.5)
    rax.set_xlabel("time t [s]")
    rax.set_ylabel("method (certified samples)", fontsize="small")
    rax.legend(handles=[Patch(facecolor=c, edgecolor="0.3", label=lab)
                        for c, lab in zip(CERT_COLOURS, CERT_LABELS, strict=True)],
               loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="x-small")
    ax.set_title("which method is certified where", fontsize="small")
    return ax, rax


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
        ax.plot(T[ok], c[ok], marker=MARKERS[k % len(MARKERS)],
                ls=LINE_STYLES[k % len(LINE_STYLES)], color=f"C{k}",
                label=f"{label}: T* = {r.period:.4f} s")
        ax.axvline(r.period, color=f"C{k}", ls=":")
    ax.axhline(1.0, color="0.4", lw=1)
    ax.set_xscale("log")
    ax.set_xlabel("cycle time T [s]")
    ax.set_ylabel("min over the cycle [-]")
    ax.legend(fontsize="small")
    return ax
