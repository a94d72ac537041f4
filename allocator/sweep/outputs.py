"""A sweep's files: ``sweep.parquet``, ``sweep.json`` and ``sweep.png``, each written atomically.

- ``sweep.parquet``: one row per point, in the points' order: ``point``, one column per
  axis (named by its key), ``<metric>_min``, ``<metric>_mean``, ``<metric>_t_at_min``
  and ``<metric>_infeasible`` (samples where it is not finite) per metric, ``status``,
  ``reason`` (why a statistic is NaN: which samples, the first time, the cause),
  ``error``, ``seconds``;
- ``sweep.json``: the sweep's definition, the counts by status and, per metric, its
  best and worst point among the points whose status is ``ok``: a point infeasible at
  some samples ranks below every point feasible throughout (more infeasible samples
  rank lower), then by ``<metric>_min``; with the number of such points;
- ``sweep.png``: the minimum of one metric (``lambda_opt`` if swept, else the first)
  over the axes: a line for one axis, a heatmap with its contour at 1 for two, small
  multiples over the first two for more; failed points marked ×.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from .spec import SweepSpec

STATS = ("min", "mean", "t_at_min", "infeasible")


def columns(spec: SweepSpec) -> list[str]:
    """The table's columns, in order."""
    return (["point"] + [a.key for a in spec.axes] +
            [f"{m}_{s}" for m in spec.metrics for s in STATS] +
            ["status", "reason", "error", "seconds"])


def to_arrow(spec: SweepSpec, rows: list[dict[str, Any]]) -> Any:
    """The rows as a `pyarrow.Table` with the schema of `columns` (axis types from values)."""
    import pyarrow as pa

    fields = [pa.field("point", pa.string())]
    for a in spec.axes:
        fields.append(pa.field(a.key, pa.array(list(a.values)).type))
    fields += [pa.field(f"{m}_{s}", pa.int64() if s == "infeasible" else pa.float64())
               for m in spec.metrics for s in STATS]
    fields += [pa.field("status", pa.string()), pa.field("reason", pa.string()),
               pa.field("error", pa.string()), pa.field("seconds", pa.float64())]
    schema = pa.schema(fields)
    return pa.Table.from_pylist([{n: r[n] for n in schema.names} for r in rows], schema=schema)


def read_table(path: str | Path) -> Any:
    """``sweep.parquet`` (or its directory) as a `pyarrow.Table`."""
    import pyarrow.parquet as pq

    path = Path(path)
    return pq.read_table(path / "sweep.parquet" if path.is_dir() else path)


def plotted_metric(spec: SweepSpec) -> str:
    """The metric of ``sweep.png``: ``lambda_opt`` if swept, else the first."""
    return "lambda_opt" if "lambda_opt" in spec.metrics else spec.metrics[0]


def _finite(x: Any) -> bool:
    return isinstance(x, float) and math.isfinite(x)


def summary(spec: SweepSpec, rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The content of ``sweep.json``."""
    counts: dict[str, int] = {}
    for r in rows:
        counts[r["status"]] = counts.get(r["status"], 0) + 1
    best_worst: dict[str, Any] = {}
    for m in spec.metrics:
        ok = [r for r in rows if r["status"] == "ok"]
        infeasible = sum(1 for r in ok if not _finite(r[f"{m}_min"]))
        if not ok:
            best_worst[m] = {"best": None, "worst": None, "infeasible_points": 0}
            continue

        def entry(r: dict[str, Any], m: str = m) -> dict[str, Any]:
            return {"point": r["point"], "values": {a.key: r[a.key] for a in spec.axes},
                    "min": r[f"{m}_min"], "t_at_min": r[f"{m}_t_at_min"],
                    "infeasible_samples": r.get(f"{m}_infeasible"), "reason": r.get("reason")}

        def rank(r: dict[str, Any], m: str = m) -> tuple[float, float]:
            """Larger is better: feasible throughout first, then the minimum."""
            if _finite(r[f"{m}_min"]):
                return (0.0, r[f"{m}_min"])
            return (-float(r.get(f"{m}_infeasible") or 0) - 1.0, -math.inf)

        # ties go to the earlier point, so the choice is as deterministic as the table
        best_worst[m] = {"best": entry(max(ok, key=rank)), "worst": entry(min(ok, key=rank)),
                         "infeasible_points": infeasible}
    return {"definition": spec.definition(), "counts": counts, "metrics": best_worst}


def write_outputs(spec: SweepSpec, rows: list[dict[str, Any]], out: str | Path) -> list[Path]:
    """Write the three files to ``out``; return their paths."""
    import pyarrow.parquet as pq

    from ..report.files import atomic_path, ensure_dir, write_json

    out = ensure_dir(out)
    with atomic_path(out / "sweep.parquet") as tmp:
        pq.write_table(to_arrow(spec, rows), tmp)
    write_json(out / "sweep.json", _json_safe(summary(spec, rows)))
    plot_sweep(spec, rows, out / "sweep.png")
    return [out / "sweep.parquet", out / "sweep.json", out / "sweep.png"]


def _json_safe(x: Any) -> Any:
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _json_safe(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_json_safe(v) for v in x]
    return x


def _coordinate(values: list[Any]) -> tuple[np.ndarray, list[str] | None]:
    """Numbers as they are; other values (lists, strings) by their index, with labels."""
    if all(isinstance(v, float) for v in values):
        return np.array(values, dtype=float), None
    labels = list(dict.fromkeys(str(v) for v in values))
    return np.array([labels.index(str(v)) for v in values], dtype=float), labels


def plot_sweep(spec: SweepSpec, rows: list[dict[str, Any]], path: str | Path,
               metric: str | None = None) -> None:
    """``sweep.png``: the minimum of ``metric`` over the first two axes (see module doc)."""
    from matplotlib.figure import Figure  # no pyplot: the caller's backend is left alone

    from ..report.plots import save_figure

    metric = metric or plotted_metric(spec)
    col = f"{metric}_min"
    keys = [a.key for a in spec.axes]
    if len(keys) == 1:
        fig = Figure(figsize=(6, 4))
        ax = fig.subplots()
        _line(ax, rows, keys[0], col, metric)
    else:
        rest = keys[2:]
        groups: dict[tuple[str, ...], list[dict[str, Any]]] = {}
        for r in rows:
            groups.setdefault(tuple(str(r[k]) for k in rest), []).append(r)
        if spec.mode == "random" and rest:  # no grid over the other axes: one panel
            groups = {(): rows}
        items = list(groups.items())[:12]
        n = len(items)
        ncol = min(n, 3)
        nrow = math.ceil(n / ncol)
        fig = Figure(figsize=(5.2 * ncol, 4.2 * nrow))
        axs = fig.subplots(nrow, ncol, squeeze=False)
        for ax, (label, group) in zip(axs.flat, items):
            title = ", ".join(f"{k} = {v}" for k, v in zip(rest, label))
            _map(fig, ax, spec, group, keys[0], keys[1], col, metric, title)
        for ax in list(axs.flat)[n:]:
            ax.set_visible(False)
    save_figure(fig, str(path))


def _line(ax: Any, rows: list[dict[str, Any]], key: str, col: str, metric: str) -> None:
    x, labels = _coordinate([r[key] for r in rows])
    y = np.array([r[col] for r in rows], dtype=float)
    ok = np.array([r["status"] == "ok" for r in rows])
    order = np.argsort(x, kind="stable")
    ax.plot(x[order][ok[order]], y[order][ok[order]], "k-o", ms=4, label=f"min {metric}")
    if (~ok).any():
        ax.plot(x[~ok], np.full((~ok).sum(), 1.0), "kx", ms=8, label="failed point")
    ax.axhline(1.0, color="0.4", ls="--", lw=1.0, label=f"{metric} = 1")
    if labels:
        ax.set_xticks(range(len(labels)), labels, rotation=30, fontsize="small")
    ax.set_xlabel(key)
    ax.set_ylabel(f"min over the trajectory of {metric} [-]")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize="small")


def _map(fig: Any, ax: Any, spec: SweepSpec, rows: list[dict[str, Any]], kx: str, ky: str,
         col: str, metric: str, title: str) -> None:
    x, xl = _coordinate([r[kx] for r in rows])
    y, yl = _coordinate([r[ky] for r in rows])
    z = np.array([r[col] for r in rows], dtype=float)
    ok = np.array([r["status"] == "ok" for r in rows]) & np.isfinite(z)
    if spec.mode == "grid":
        ux, uy = np.unique(x), np.unique(y)
        grid = np.full((len(uy), len(ux)), np.nan)
        grid[np.searchsorted(uy, y[ok]), np.searchsorted(ux, x[ok])] = z[ok]
        mesh = ax.pcolormesh(ux, uy, grid, shading="nearest", cmap="viridis")
        if len(ux) > 1 and len(uy) > 1 and np.nanmin(grid) < 1 < np.nanmax(grid):
            ax.contour(ux, uy, grid, levels=[1.0], colors="k", linewidths=1.5)
    else:
        mesh = ax.scatter(x[ok], y[ok], c=z[ok], cmap="viridis", s=25)
        if ok.sum() >= 4 and z[ok].min() < 1 < z[ok].max():
            try:
                ax.tricontour(x[ok], y[ok], z[ok], levels=[1.0], colors="k", linewidths=1.5)
            except (ValueError, RuntimeError):  # collinear points: no triangulation
                pass
    fig.colorbar(mesh, ax=ax, label=f"min {metric} [-] (black line: = 1)")
    bad = ~np.array([r["status"] == "ok" for r in rows])
    if bad.any():
        ax.plot(x[bad], y[bad], "x", color="red", mec="k", ms=9, mew=2, ls="none",
                label="failed point")
        ax.legend(loc="best", fontsize="small")
    if xl:
        ax.set_xticks(range(len(xl)), xl, rotation=30, fontsize="small")
    if yl:
        ax.set_yticks(range(len(yl)), yl, fontsize="small")
    ax.set_xlabel(kx)
    ax.set_ylabel(ky)
    if title:
        ax.set_title(title, fontsize="small")
