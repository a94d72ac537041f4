"""A sweep's files: ``sweep.parquet``, ``sweep.json`` and ``sweep.png``, each written atomically.

- ``sweep.parquet``: one row per point, in the points' order: ``point``, one column per
  axis (named by its key), then per metric its value at its worst sample, ``<metric>_min``
  for a capability (K0, K1, λ*, …: larger is better) and ``<metric>_max`` for u*
  (smaller is better, `worst_stat`), ``<metric>_mean`` (over the finite samples),
  ``<metric>_t_at_min`` (or ``_t_at_max``) and ``<metric>_infeasible`` (samples where
  it is NaN: no allocation within the limits); then ``status``, ``reason`` (why a
  statistic is NaN or infinite: which samples, the first time, the cause), ``error``,
  ``seconds``. A metric that is +inf (nothing limits the load) at every sample has
  ``<metric>_min`` = +inf; +inf samples never lower a minimum;
- ``sweep.json``: the sweep's definition, the counts by status and, per metric, its
  best and worst point among the points whose status is ``ok``: a point infeasible at
  some samples ranks below every point feasible throughout (more infeasible samples
  rank lower), then by its worst value (`worst_stat`); with the number of such points;
- ``sweep.png``: the worst value of one metric (``lambda_opt`` if swept, else the first)
  over the axes: a line for one axis, a heatmap with its contour at 1 for two, small
  multiples over the first two for more; failed points marked ×.

The three are made in one pass over the table's rows in order, a chunk of at most
`CHUNK_ROWS` rows at a time (`write_outputs` of an iterator of Arrow tables): the
Parquet file is written a row group per chunk, ``sweep.json``'s counts, best and worst
are kept as they go (`Summary`), and the picture keeps the few numbers per point it
draws (`Picture`: the coordinates, the plotted minimum, ok or not). Nothing holds the
whole table, in Arrow or in Python.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .spec import SweepSpec

CHUNK_ROWS = 2048  # rows of the table in memory at once while its files are written
MAX_PANELS = 12  # small multiples of sweep.png at most


def worst_stat(metric: str) -> str:
    """``"max"`` for a metric that claims the task when at most 1 (u*), else ``"min"``.

    A sweep reports each metric at its worst sample: the least capability, the largest
    utilisation (`allocator.methods.method.Method.claim`).
    """
    from ..methods.registry import METHODS

    method = METHODS.get(metric)
    return "max" if method is not None and method.claim == "at_most_one" else "min"


def stats(metric: str) -> tuple[str, str, str, str]:
    """The statistics of one metric, in column order: worst, mean, its time, infeasible."""
    w = worst_stat(metric)
    return (w, "mean", f"t_at_{w}", "infeasible")


def columns(spec: SweepSpec) -> list[str]:
    """The table's columns, in order."""
    return (["point"] + [a.key for a in spec.axes] +
            [f"{m}_{s}" for m in spec.metrics for s in stats(m)] +
            ["status", "reason", "error", "seconds"])


def schema(spec: SweepSpec) -> Any:
    """The table's `pyarrow.Schema`: the columns of `columns` (axis types from their values)."""
    import pyarrow as pa

    fields = [pa.field("point", pa.string())]
    for a in spec.axes:
        fields.append(pa.field(a.key, pa.array(list(a.values)).type))
    fields += [pa.field(f"{m}_{s}", pa.int64() if s == "infeasible" else pa.float64())
               for m in spec.metrics for s in stats(m)]
    fields += [pa.field("status", pa.string()), pa.field("reason", pa.string()),
               pa.field("error", pa.string()), pa.field("seconds", pa.float64())]
    return pa.schema(fields)


def to_arrow(spec: SweepSpec, rows: Sequence[dict[str, Any]]) -> Any:
    """The rows as a `pyarrow.Table` with the sweep's `schema`."""
    import pyarrow as pa

    sch = schema(spec)
    return pa.Table.from_pylist([{n: r[n] for n in sch.names} for r in rows], schema=sch)


def read_table(path: str | Path) -> Any:
    """``sweep.parquet`` (or its directory) as a `pyarrow.Table`."""
    import pyarrow.parquet as pq

    path = Path(path)
    return pq.read_table(path / "sweep.parquet" if path.is_dir() else path)


def plotted_metric(spec: SweepSpec) -> str:
    """The metric of ``sweep.png``: ``lambda_opt`` if swept, else the first."""
    return "lambda_opt" if "lambda_opt" in spec.metrics else spec.metrics[0]


def chunks(spec: SweepSpec, rows: Any) -> Iterator[Any]:
    """The rows as Arrow tables of at most `CHUNK_ROWS` rows, in order.

    ``rows``: a `pyarrow.Table`, a `Rows` view, a list of row dicts, or an iterator of
    Arrow tables (passed on as they come: `allocator.sweep.run.PartStore.ordered`).
    """
    import pyarrow as pa

    if isinstance(rows, Rows):
        yield from rows.chunks()
    elif isinstance(rows, pa.Table):
        yield from _table_chunks(rows)
    elif isinstance(rows, Sequence):
        for start in range(0, len(rows), CHUNK_ROWS):
            yield to_arrow(spec, rows[start:start + CHUNK_ROWS])
    else:
        yield from rows


def _table_chunks(table: Any) -> Iterator[Any]:
    import pyarrow as pa

    for b in table.to_batches(max_chunksize=CHUNK_ROWS):
        yield pa.Table.from_batches([b], schema=table.schema)


class Rows(Sequence[dict[str, Any]]):
    """A table's rows as dicts, made when read: the rows of a large sweep cost no memory.

    Over a `pyarrow.Table`, or over a Parquet file (``sweep.parquet``), read a row group
    at a time when asked. The file is opened once: a later run that replaces it does
    not change the rows of this one. Each read makes new dicts, so editing one changes
    nothing stored; ``list(rows)`` gives dicts to edit.
    """

    def __init__(self, source: Any) -> None:
        import pyarrow as pa
        import pyarrow.parquet as pq

        if isinstance(source, pa.Table):
            self._table, self._file = source, None
        else:
            self._table, self._file = None, pq.ParquetFile(pa.OSFile(str(source)))

    @property
    def table(self) -> Any:
        """The whole table as a `pyarrow.Table` (read from the file when over one)."""
        return self._table if self._file is None else self._file.read()

    def column(self, name: str) -> Any:
        """One column (a `pyarrow.ChunkedArray`), read alone."""
        if self._file is None:
            return self._table.column(name)
        return self._file.read(columns=[name]).column(name)

    def chunks(self) -> Iterator[Any]:
        """The rows as Arrow tables of at most `CHUNK_ROWS` rows, in order."""
        import pyarrow as pa

        if self._file is None:
            yield from _table_chunks(self._table)
            return
        for b in self._file.iter_batches(batch_size=CHUNK_ROWS):
            yield pa.Table.from_batches([b])

    def __len__(self) -> int:
        if self._file is None:
            return int(self._table.num_rows)
        return int(self._file.metadata.num_rows)

    def __getitem__(self, i: Any) -> Any:
        if isinstance(i, slice):
            return [self[k] for k in range(*i.indices(len(self)))]
        n = len(self)
        if not -n <= i < n:
            raise IndexError(i)
        i %= n
        if self._file is None:
            return self._table.slice(i, 1).to_pylist()[0]
        meta = self._file.metadata
        for g in range(meta.num_row_groups):  # the row group that holds row i
            rows = meta.row_group(g).num_rows
            if i < rows:
                return self._file.read_row_group(g).slice(i, 1).to_pylist()[0]
            i -= rows
        raise IndexError(i)  # pragma: no cover - the row groups add up to len(self)

    def __iter__(self) -> Iterator[dict[str, Any]]:
        for chunk in self.chunks():
            for batch in chunk.to_batches(max_chunksize=4096):
                yield from batch.to_pylist()

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Sequence) and list(self) == list(other)

    def __repr__(self) -> str:
        return f"Rows({len(self)} rows)"


def _column(table: Any, name: str) -> np.ndarray:
    """A numeric column as floats (None as NaN)."""
    return np.asarray(table.column(name).to_numpy(zero_copy_only=False), dtype=float)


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


def _ok(table: Any) -> np.ndarray:
    """Per row: its status is ``ok``."""
    names, codes = statuses(table)
    return codes == (names.index("ok") if "ok" in names else -1)


class Summary:
    """The content of ``sweep.json``, kept a chunk of rows at a time (`add`, then `result`).

    Per metric, among the ``ok`` points: the best and the worst by the rank of the module
    doc (ties: the earlier point), each with its row's entry, and the number of points
    with no minimum. What it keeps does not grow with the rows.
    """

    def __init__(self, spec: SweepSpec) -> None:
        self.spec, self.n = spec, 0
        self.counts: dict[str, int] = {}
        self.best: dict[str, tuple[tuple[float, float, int], dict[str, Any]]] = {}
        self.worst: dict[str, tuple[tuple[float, float, int], dict[str, Any]]] = {}
        self.no_min = dict.fromkeys(spec.metrics, 0)

    def add(self, table: Any) -> None:
        """Count and rank the rows of one chunk (the rows after those already added)."""
        names, codes = statuses(table)
        for k, c in zip(names, np.bincount(codes, minlength=len(names))):
            self.counts[k] = self.counts.get(k, 0) + int(c)
        ok = codes == (names.index("ok") if "ok" in names else -1)
        idx = np.flatnonzero(ok)
        for m in self.spec.metrics if idx.size else ():
            stat = worst_stat(m)
            low = _column(table, f"{m}_{stat}")
            bad = _column(table, f"{m}_infeasible") if f"{m}_infeasible" in \
                table.column_names else np.zeros(len(low))
            has = ~np.isnan(low)  # +inf (nothing limits the load) is a value, the best
            # rank, larger is better: feasible throughout by its worst value (u*: the
            # smaller the better); a point infeasible at some samples below all of them,
            # the more such samples the lower
            major = np.where(has, 0.0, -np.nan_to_num(bad, nan=0.0) - 1.0)
            minor = np.where(has, low if stat == "min" else -low, -np.inf)
            b = int(idx[np.lexsort((idx, -minor[idx], -major[idx]))[0]])  # best, ties: earlier
            w = int(idx[np.lexsort((idx, minor[idx], major[idx]))[0]])  # worst, ties: earlier
            key_b = (-float(major[b]), -float(minor[b]), self.n + b)  # smaller is better
            key_w = (float(major[w]), float(minor[w]), self.n + w)  # smaller is worse
            if m not in self.best or key_b < self.best[m][0]:
                self.best[m] = (key_b, self._entry(table, b, m))
            if m not in self.worst or key_w < self.worst[m][0]:
                self.worst[m] = (key_w, self._entry(table, w, m))
            self.no_min[m] += int((ok & ~has).sum())
        self.n += int(table.num_rows)

    def _entry(self, table: Any, k: int, m: str) -> dict[str, Any]:
        r = table.slice(k, 1).to_pylist()[0]
        w = worst_stat(m)
        return {"point": r["point"], "values": {a.key: r[a.key] for a in self.spec.axes},
                w: r[f"{m}_{w}"], f"t_at_{w}": r[f"{m}_t_at_{w}"],
                "infeasible_samples": r.get(f"{m}_infeasible"), "reason": r.get("reason")}

    def result(self) -> dict[str, Any]:
        """``sweep.json``: the definition, the counts by status, each metric's best and worst."""
        best_worst: dict[str, Any] = {}
        for m in self.spec.metrics:
            if m not in self.best:
                best_worst[m] = {"best": None, "worst": None, "infeasible_points": 0}
            else:
                best_worst[m] = {"best": self.best[m][1], "worst": self.worst[m][1],
                                 "infeasible_points": self.no_min[m]}
        return {"definition": self.spec.definition(), "counts": dict(self.counts),
                "metrics": best_worst}


def summary(spec: SweepSpec, rows: Any) -> dict[str, Any]:
    """The content of ``sweep.json`` (``rows``: as for `chunks`)."""
    s = Summary(spec)
    for chunk in chunks(spec, rows):
        s.add(chunk)
    return s.result()


def write_outputs(spec: SweepSpec, rows: Any, out: str | Path) -> list[Path]:
    """Write the three files to ``out`` in one pass over ``rows`` (as for `chunks`); their paths."""
    return write_streamed(spec, rows, out)[0]


def write_streamed(spec: SweepSpec, rows: Any, out: str | Path
                   ) -> tuple[list[Path], dict[str, Any]]:
    """`write_outputs`, and the content of ``sweep.json`` (its counts for the caller).

    ``sweep.parquet`` is written a row group per chunk; ``sweep.json`` and ``sweep.png``
    from what `Summary` and `Picture` kept of the chunks. Each file is atomic.
    """
    import pyarrow.parquet as pq

    from ..report.files import atomic_path, ensure_dir, write_json

    out = ensure_dir(out)
    digest, picture, sch = Summary(spec), Picture(spec), schema(spec)
    with atomic_path(out / "sweep.parquet") as tmp, pq.ParquetWriter(tmp, sch) as writer:
        for chunk in chunks(spec, rows):
            chunk = chunk.select(sch.names).cast(sch)
            writer.write_table(chunk, row_group_size=CHUNK_ROWS)
            digest.add(chunk)
            picture.add(chunk)
    content = digest.result()
    write_json(out / "sweep.json", _json_safe(content))
    picture.draw(out / "sweep.png")
    return [out / "sweep.parquet", out / "sweep.json", out / "sweep.png"], content


def _json_safe(x: Any) -> Any:
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _json_safe(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_json_safe(v) for v in x]
    return x


class Picture:
    """What ``sweep.png`` draws, kept a chunk of rows at a time (`add`, then `draw`).

    Per row: the first two axes as coordinates (floats as they are; other values, such
    as lists or strings, by their index among the distinct values in order of first
    appearance), the minimum of the plotted metric, ok or not, and its panel (by the
    values of the other axes, the first `MAX_PANELS` of them; one panel for a random
    design). A few numbers per point: no row, no Python object per point.
    """

    def __init__(self, spec: SweepSpec, metric: str | None = None) -> None:
        self.spec = spec
        self.metric = metric or plotted_metric(spec)
        self.col = f"{self.metric}_{worst_stat(self.metric)}"
        self.keys = [a.key for a in spec.axes]
        self.shown = self.keys[:2]
        self.rest = self.keys[2:] if spec.mode != "random" else []
        self.labels: dict[str, dict[str, int] | None] = {}  # None: a numeric axis
        self.coords: dict[str, list[np.ndarray]] = {k: [] for k in self.shown}
        self.z: list[np.ndarray] = []
        self.ok: list[np.ndarray] = []
        self.panel: list[np.ndarray] = []
        self.panels: dict[tuple[str, ...], int] = {}  # panel label: its position

    def add(self, table: Any) -> None:
        """Keep one chunk's coordinates, minima, statuses and panels."""
        import pyarrow as pa

        for k in self.shown:
            col = table.column(k)
            if k not in self.labels:
                self.labels[k] = None if pa.types.is_floating(col.type) else {}
            codes = self.labels[k]
            if codes is None:
                self.coords[k].append(_column(table, k))
            else:
                self.coords[k].append(np.array(
                    [codes.setdefault(str(v), len(codes)) for v in col.to_pylist()], dtype=float))
        self.z.append(_column(table, self.col))
        self.ok.append(_ok(table))
        if self.rest:
            values = [[str(v) for v in (_column(table, k) if pa.types.is_floating(
                table.column(k).type) else table.column(k).to_pylist())] for k in self.rest]
            at = np.full(table.num_rows, -1, dtype=np.int16)
            for i, label in enumerate(zip(*values)):
                if label not in self.panels and len(self.panels) < MAX_PANELS:
                    self.panels[label] = len(self.panels)
                at[i] = self.panels.get(label, -1)
        else:
            self.panels.setdefault((), 0)
            at = np.zeros(table.num_rows, dtype=np.int16)
        self.panel.append(at)

    def draw(self, path: str | Path) -> None:
        """Write the picture (see the module doc)."""
        from matplotlib.figure import Figure  # no pyplot: the caller's backend is left alone

        from ..report.plots import save_figure

        def cat(parts: list[np.ndarray], dtype: Any = float) -> np.ndarray:
            return np.concatenate(parts) if parts else np.zeros(0, dtype=dtype)

        def labels(k: str) -> list[str] | None:
            codes = self.labels.get(k)
            return None if codes is None else list(codes)

        z, ok, panel = cat(self.z), cat(self.ok, bool), cat(self.panel, np.int16)
        coords = {k: (cat(self.coords[k]), labels(k)) for k in self.shown}
        if len(self.keys) == 1:
            fig = Figure(figsize=(6, 4))
            ax = fig.subplots()
            _line(ax, *coords[self.keys[0]], z, ok, self.keys[0], self.metric)
        else:
            kx, ky = self.shown
            n = max(1, len(self.panels))
            ncol = min(n, 3)
            nrow = math.ceil(n / ncol)
            fig = Figure(figsize=(5.2 * ncol, 4.2 * nrow))
            axs = fig.subplots(nrow, ncol, squeeze=False)
            (x, xl), (y, yl) = coords[kx], coords[ky]
            for ax, (label, j) in zip(axs.flat, self.panels.items()):
                ix = slice(None) if len(self.panels) == 1 and not (panel < 0).any() \
                    else panel == j  # one panel of every point: no copies
                title = ", ".join(f"{k} = {v}" for k, v in zip(self.rest, label))
                _map(fig, ax, self.spec, x[ix], xl, y[ix], yl, z[ix], ok[ix], kx, ky,
                     self.metric, title)
            for ax in list(axs.flat)[len(self.panels):]:
                ax.set_visible(False)
        save_figure(fig, str(path))


def plot_sweep(spec: SweepSpec, rows: Any, path: str | Path,
               metric: str | None = None) -> None:
    """``sweep.png``: the minimum of ``metric`` over the first two axes (see module doc)."""
    picture = Picture(spec, metric)
    for chunk in chunks(spec, rows):
        picture.add(chunk)
    picture.draw(path)


def _line(ax: Any, x: np.ndarray, labels: list[str] | None, y: np.ndarray, ok: np.ndarray,
          key: str, metric: str) -> None:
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


def _edges(u: np.ndarray) -> tuple[float, float]:
    """The outer edges of cells centred on the sorted values ``u`` (half a step beyond)."""
    if u.size == 1:
        return float(u[0]) - 0.5, float(u[0]) + 0.5
    return float(u[0] - (u[1] - u[0]) / 2), float(u[-1] + (u[-1] - u[-2]) / 2)


def _heatmap(ax: Any, ux: np.ndarray, uy: np.ndarray, grid: np.ndarray) -> Any:
    """``grid`` (rows over ``uy``, columns over ``ux``) as an image of nearest cells.

    The cells of ``pcolormesh(..., shading="nearest")`` (edges half-way between values),
    drawn as one image of the axes' pixels rather than one quadrilateral per point: the
    picture of 10⁵ points costs what that of 10³ does. NaN cells are left blank.
    """
    from matplotlib.image import NonUniformImage

    (x0, x1), (y0, y1) = _edges(ux), _edges(uy)
    image = NonUniformImage(ax, interpolation="nearest", cmap="viridis",
                            extent=(x0, x1, y0, y1))
    image.set_data(ux, uy, np.ma.masked_invalid(grid))
    ax.add_image(image)
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    return image


def _map(fig: Any, ax: Any, spec: SweepSpec, x: np.ndarray, xl: list[str] | None,
         y: np.ndarray, yl: list[str] | None, z: np.ndarray, is_ok: np.ndarray, kx: str,
         ky: str, metric: str, title: str) -> None:
    failed = ~is_ok
    ok = is_ok & np.isfinite(z)
    if spec.mode == "grid":
        ux, uy = np.unique(x), np.unique(y)
        grid = np.full((len(uy), len(ux)), np.nan)
        grid[np.searchsorted(uy, y[ok]), np.searchsorted(ux, x[ok])] = z[ok]
        mesh = _heatmap(ax, ux, uy, grid)
        finite = grid[np.isfinite(grid)]
        if len(ux) > 1 and len(uy) > 1 and finite.size and finite.min() < 1 < finite.max():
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


def nan_reason(metric: str, values: np.ndarray, t: np.ndarray, samples: Any) -> str:
    """Where a metric is not finite, by kind: how many samples, the first time, the cause.

    ``infeasible`` (NaN) is no allocation within the torque limits at that sample; where
    an arm cannot even move itself (|τ'| > τ_max) the cause names the arm and joint.
    ``unbounded`` (+inf) is a sample where nothing limits the load.
    """
    parts = []
    for kind, at in (("infeasible", np.isnan(values)), ("unbounded", np.isinf(values))):
        if not at.any():
            continue
        k = int(np.argmax(at))
        why = "no allocation within the torque limits" if kind == "infeasible" else \
            "the task wrench loads no joint"
        if samples is not None and kind == "infeasible":
            from ..programs.closed_form import SelfSupport

            sup = SelfSupport.of(samples)
            if (sup.ratio[k] > 1.0).any():
                i = int(np.argmax(sup.ratio[k]))
                why = (f"arm '{sup.arm_names[i]}' cannot move itself: joint "
                       f"{int(sup.joint[k, i])} needs {sup.need[k, i]:.4g} N·m, limit "
                       f"{sup.limit[k, i]:.4g} N·m")
        parts.append(f"{kind} at {int(at.sum())} of {values.size} samples, first at "
                     f"t = {float(t[k]):.4g} s ({why})")
    return f"{metric}: {'; '.join(parts)}" if parts else ""
