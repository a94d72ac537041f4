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
from collections.abc import Iterator, Sequence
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


def as_table(spec: SweepSpec, rows: Any) -> Any:
    """The rows as a `pyarrow.Table` (a table as it is; a `Rows` view as its table)."""
    import pyarrow as pa

    if isinstance(rows, pa.Table):
        return rows
    if isinstance(rows, Rows):
        return rows.table
    return to_arrow(spec, list(rows))


class Rows(Sequence[dict[str, Any]]):
    """A table's rows as dicts, made when read: the rows of a large sweep cost no memory.

    Each read makes new dicts, so editing one changes nothing stored; ``list(rows)``
    gives dicts to edit.
    """

    def __init__(self, table: Any) -> None:
        self.table = table

    def __len__(self) -> int:
        return int(self.table.num_rows)

    def __getitem__(self, i: Any) -> Any:
        if isinstance(i, slice):
            return [self[k] for k in range(*i.indices(len(self)))]
        n = len(self)
        if not -n <= i < n:
            raise IndexError(i)
        return self.table.slice(i % n, 1).to_pylist()[0]

    def __iter__(self) -> Iterator[dict[str, Any]]:
        for batch in self.table.to_batches(max_chunksize=4096):
            yield from batch.to_pylist()

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Sequence) and list(self) == list(other)

    def __repr__(self) -> str:
        return f"Rows({len(self)} rows)"


def _column(table: Any, name: str) -> np.ndarray:
    """A numeric column as floats (None as NaN)."""
    return np.asarray(table.column(name).to_numpy(zero_copy_only=False), dtype=float)


def _values(table: Any, name: str) -> list[Any]:
    """An axis column as Python values (numbers as floats)."""
    import pyarrow as pa

    col = table.column(name)
    if pa.types.is_floating(col.type):
        return list(_column(table, name))
    return col.to_pylist()


def statuses(table: Any) -> tuple[list[str], np.ndarray]:
    """The distinct statuses in order of first appearance, and each row's as its position.

    In Arrow (a dictionary encoding): no Python string per row.
    """
    import pyarrow as pa

    enc = table.column("status").combine_chunks().dictionary_encode()
    if isinstance(enc, pa.ChunkedArray):
        enc = enc.chunk(0) if enc.num_chunks else pa.array([], pa.string()).dictionary_encode()
    codes = np.asarray(enc.indices.to_numpy(zero_copy_only=False), dtype=np.int64)
    return [str(x) for x in enc.dictionary.to_pylist()], codes


def summary(spec: SweepSpec, rows: Any) -> dict[str, Any]:
    """The content of ``sweep.json`` (``rows``: a list of rows or the table)."""
    table = as_table(spec, rows)
    names, codes = statuses(table)
    counts = {k: int(c) for k, c in zip(names, np.bincount(codes, minlength=len(names)))}
    ok = codes == (names.index("ok") if "ok" in names else -1)
    best_worst: dict[str, Any] = {}
    for m in spec.metrics:
        low = _column(table, f"{m}_min")
        bad = _column(table, f"{m}_infeasible") if f"{m}_infeasible" in table.column_names \
            else np.zeros(len(low))
        finite = np.isfinite(low)
        if not ok.any():
            best_worst[m] = {"best": None, "worst": None, "infeasible_points": 0}
            continue
        # rank, larger is better: feasible throughout by its minimum; a point infeasible
        # at some samples below all of them, the more such samples the lower
        rank_major = np.where(finite, 0.0, -np.nan_to_num(bad, nan=0.0) - 1.0)
        rank_minor = np.where(finite, low, -np.inf)
        idx = np.flatnonzero(ok)
        keys = np.lexsort((idx, -rank_minor[idx], -rank_major[idx]))  # best first, ties: earlier
        best = int(idx[keys[0]])
        keys_w = np.lexsort((idx, rank_minor[idx], rank_major[idx]))  # worst first
        worst = int(idx[keys_w[0]])

        def entry(k: int, m: str = m) -> dict[str, Any]:
            r = table.slice(k, 1).to_pylist()[0]
            return {"point": r["point"], "values": {a.key: r[a.key] for a in spec.axes},
                    "min": r[f"{m}_min"], "t_at_min": r[f"{m}_t_at_min"],
                    "infeasible_samples": r.get(f"{m}_infeasible"), "reason": r.get("reason")}

        best_worst[m] = {"best": entry(best), "worst": entry(worst),
                         "infeasible_points": int((ok & ~finite).sum())}
    return {"definition": spec.definition(), "counts": counts, "metrics": best_worst}


def write_outputs(spec: SweepSpec, rows: Any, out: str | Path) -> list[Path]:
    """Write the three files to ``out`` (``rows``: a list of rows or the table); their paths."""
    import pyarrow.parquet as pq

    from ..report.files import atomic_path, ensure_dir, write_json

    table = as_table(spec, rows)
    out = ensure_dir(out)
    with atomic_path(out / "sweep.parquet") as tmp:
        pq.write_table(table, tmp)
    write_json(out / "sweep.json", _json_safe(summary(spec, table)))
    plot_sweep(spec, table, out / "sweep.png")
    return [out / "sweep.parquet", out / "sweep.json", out / "sweep.png"]


def _json_safe(x: Any) -> Any:
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _json_safe(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_json_safe(v) for v in x]
    return x


def _coordinate(values: Any) -> tuple[np.ndarray, list[str] | None]:
    """Numbers as they are; other values (lists, strings) by their index, with labels."""
    if isinstance(values, np.ndarray) or all(isinstance(v, float) for v in values):
        return np.array(values, dtype=float), None
    labels = list(dict.fromkeys(str(v) for v in values))
    return np.array([labels.index(str(v)) for v in values], dtype=float), labels


def plot_sweep(spec: SweepSpec, rows: Any, path: str | Path,
               metric: str | None = None) -> None:
    """``sweep.png``: the minimum of ``metric`` over the first two axes (see module doc)."""
    from matplotlib.figure import Figure  # no pyplot: the caller's backend is left alone

    from ..report.plots import save_figure

    table = as_table(spec, rows)
    metric = metric or plotted_metric(spec)
    col = f"{metric}_min"
    keys = [a.key for a in spec.axes]
    cols: dict[str, Any] = {k: _values(table, k) for k in keys}
    cols[col] = _column(table, col)
    names, codes = statuses(table)
    cols["ok"] = codes == (names.index("ok") if "ok" in names else -1)
    if len(keys) == 1:
        fig = Figure(figsize=(6, 4))
        ax = fig.subplots()
        _line(ax, cols, keys[0], col, metric)
    else:
        rest = keys[2:]
        members: dict[tuple[str, ...], list[int]] = {}
        for i in range(len(cols["ok"])):
            members.setdefault(tuple(str(cols[k][i]) for k in rest), []).append(i)
        if spec.mode == "random" and rest:  # no grid over the other axes: one panel
            members = {(): list(range(len(cols["ok"])))}
        groups = {label: {k: ([v[i] for i in ix] if isinstance(v, list) else v[ix])
                          for k, v in cols.items()} for label, ix in members.items()}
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


def _line(ax: Any, cols: dict[str, Any], key: str, col: str, metric: str) -> None:
    x, labels = _coordinate(cols[key])
    y = np.asarray(cols[col], dtype=float)
    ok = np.asarray(cols["ok"], dtype=bool)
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


# The contour "= 1": white, outlined in black, so it stands out on every colour of viridis.
ONE_LINE: dict[str, Any] = {"colors": "white", "linewidths": 2.5}


def _one_line(ax: Any, contour: Any) -> None:
    """Outline the contour at 1 in black and label it "= 1" on the line."""
    from matplotlib import patheffects

    outline = [patheffects.withStroke(linewidth=4.5, foreground="black")]
    contour.set(path_effects=outline)
    for text in ax.clabel(contour, fmt={1.0: "= 1"}, fontsize="small", colors="white"):
        text.set_path_effects(outline)


def _map(fig: Any, ax: Any, spec: SweepSpec, cols: dict[str, Any], kx: str, ky: str,
         col: str, metric: str, title: str) -> None:
    x, xl = _coordinate(cols[kx])
    y, yl = _coordinate(cols[ky])
    z = np.asarray(cols[col], dtype=float)
    failed = ~np.asarray(cols["ok"], dtype=bool)
    ok = ~failed & np.isfinite(z)
    if spec.mode == "grid":
        ux, uy = np.unique(x), np.unique(y)
        grid = np.full((len(uy), len(ux)), np.nan)
        grid[np.searchsorted(uy, y[ok]), np.searchsorted(ux, x[ok])] = z[ok]
        mesh = ax.pcolormesh(ux, uy, grid, shading="nearest", cmap="viridis")
        if len(ux) > 1 and len(uy) > 1 and np.nanmin(grid) < 1 < np.nanmax(grid):
            _one_line(ax, ax.contour(ux, uy, grid, levels=[1.0], **ONE_LINE))
    else:
        mesh = ax.scatter(x[ok], y[ok], c=z[ok], cmap="viridis", s=25)
        if ok.sum() >= 4 and z[ok].min() < 1 < z[ok].max():
            try:
                _one_line(ax, ax.tricontour(x[ok], y[ok], z[ok], levels=[1.0], **ONE_LINE))
            except (ValueError, RuntimeError):  # collinear points: no triangulation
                pass
    fig.colorbar(mesh, ax=ax, label=f"min {metric} [-] (white line: = 1)")
    bad = failed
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
