"""A sweep's atlas as one HTML page (`allocator sweep --html`): ``atlas.html``.

The plotted metric of ``sweep.png`` (`outputs.plotted_metric`, at its worst sample) over the
sweep's axes, drawn by plotly with its JavaScript embedded, so the page opens offline:

- one axis: a line over its values;
- a grid over two or more axes: a heat map over the first two, each cell the worst point
  over the other axes;
- random points: a scatter over the first two axes, coloured by the metric.

Clicking a point (a cell) opens that point's numbers: its axes' values, every metric's
statistics, its status and reason. The numbers are read back from ``sweep.parquet``.
"""

from __future__ import annotations

import html
import json
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ArgumentError
from .outputs import plotted_metric, read_table, worst_stat
from .spec import SweepSpec

FILE = "atlas.html"
MAX_POINTS = 200_000  # the page holds every point's numbers


def check_atlas(spec: SweepSpec) -> None:
    """Refuse, before any work, a sweep with more points than a page holds."""
    if len(spec.points) > MAX_POINTS:
        raise ArgumentError("--html", f"{len(spec.points)} points are more than an atlas "
                            f"page holds ({MAX_POINTS})")


def _label(v: Any) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)


def _json_value(v: Any) -> Any:
    if isinstance(v, float) and not np.isfinite(v):
        return None if np.isnan(v) else ("inf" if v > 0 else "-inf")
    return v


def atlas_figure(spec: SweepSpec, table: dict[str, list[Any]]) -> Any:
    """The atlas (see the module docstring); each point's customdata is its row index."""
    import plotly.graph_objects as go

    metric = plotted_metric(spec)
    stat = worst_stat(metric)
    col = f"{metric}_{stat}"
    z = np.array([np.nan if v is None else float(v) for v in table[col]])
    worse = (lambda a, b: a < b) if stat == "min" else (lambda a, b: a > b)
    keys = [a.key for a in spec.axes]
    title = f"{metric} at its worst sample ({stat} over the run), per point; click for its numbers"
    n = z.size
    if len(keys) == 1 or spec.mode == "random" and len(keys) == 1:
        x = [_label(v) for v in table[keys[0]]]
        fig = go.Figure(go.Scatter(x=x, y=[_json_value(v) for v in z], mode="lines+markers",
                                   customdata=np.arange(n), name=metric,
                                   hovertemplate=f"{keys[0]} = %{{x}}<br>{col} = %{{y:.4g}}"
                                                 f"<extra></extra>"))
        fig.update_layout(xaxis_title=keys[0], yaxis_title=col)
    elif spec.mode == "random":
        fig = go.Figure(go.Scatter(
            x=table[keys[0]], y=table[keys[1]], mode="markers", customdata=np.arange(n),
            marker={"color": np.nan_to_num(z, nan=0.0, posinf=0.0), "colorscale": "Viridis",
                    "showscale": True, "colorbar": {"title": col}, "size": 8},
            hovertemplate=f"{keys[0]} = %{{x:.4g}}<br>{keys[1]} = %{{y:.4g}}<extra></extra>"))
        fig.update_layout(xaxis_title=keys[0], yaxis_title=keys[1])
    else:
        xs = [_label(v) for v in spec.axes[0].values]
        ys = [_label(v) for v in spec.axes[1].values]
        grid = np.full((len(ys), len(xs)), np.nan)
        pick = np.full((len(ys), len(xs)), -1, dtype=int)
        for k in range(n):
            i = ys.index(_label(table[keys[1]][k]))
            j = xs.index(_label(table[keys[0]][k]))
            if pick[i, j] < 0 or worse(z[k], grid[i, j]) or np.isnan(grid[i, j]):
                grid[i, j], pick[i, j] = z[k], k
        fig = go.Figure(go.Heatmap(
            x=xs, y=ys, z=[[_json_value(v) for v in row] for row in grid], customdata=pick,
            colorscale="Viridis", colorbar={"title": col},
            hovertemplate=f"{keys[0]} = %{{x}}<br>{keys[1]} = %{{y}}<br>{col} = %{{z:.4g}}"
                          f"<extra></extra>"))
        if len(keys) > 2:
            title += f" (the worst over {', '.join(keys[2:])})"
        fig.update_layout(xaxis_title=keys[0], yaxis_title=keys[1])
    fig.update_layout(title=title, height=560)
    return fig


_CLICK = """
const atlas = document.getElementById("atlas");
const table = JSON.parse(document.getElementById("points").textContent);
atlas.on("plotly_click", (e) => {
  const k = e.points[0].customdata;
  if (k === undefined || k < 0) return;
  const tab = document.createElement("table");
  for (const c of Object.keys(table)) {
    const tr = tab.insertRow(), th = document.createElement("th");
    th.textContent = c;
    tr.appendChild(th);
    tr.insertCell().textContent = table[c][k] === null ? "—" : String(table[c][k]);
  }
  document.getElementById("point").replaceChildren(tab);
});
"""


def atlas_html(spec: SweepSpec, table: dict[str, list[Any]]) -> str:
    """The page: the atlas and, on a click, the point's numbers."""
    import plotly.io as pio
    from plotly.offline import get_plotlyjs

    fig = pio.to_html(atlas_figure(spec, table), full_html=False, include_plotlyjs=False,
                      div_id="atlas")
    points = json.dumps({c: [_json_value(v) for v in vs] for c, vs in table.items()}
                        ).replace("</", "<\\/")  # JSON inside <script>: no end tag
    title = html.escape(f"{Path(spec.path).name}: {len(spec.points)} points")
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{title}</title>
<script>{get_plotlyjs()}</script>
<style>
body {{ font-family: system-ui, sans-serif; margin: 1.5em auto; max-width: 1200px; }}
table {{ border-collapse: collapse; }} th, td {{ border: 1px solid #ccc; padding: 0.2em 0.6em; }}
th {{ text-align: left; background: #f3f3f3; }}
</style></head><body>
<h1>{title}</h1>
<section>{fig}</section>
<h2>The point clicked</h2>
<div id="point"><p>Click a point of the atlas.</p></div>
<script type="application/json" id="points">{points}</script>
<script>{_CLICK}</script>
</body></html>
"""


def write_atlas(spec: SweepSpec, out: str | Path) -> Path:
    """``out/atlas.html`` from ``out/sweep.parquet``, written in one step."""
    from ..report.files import write_text

    table = read_table(Path(out) / "sweep.parquet").to_pydict()
    path = Path(out) / FILE
    write_text(path, atlas_html(spec, table))
    return path
