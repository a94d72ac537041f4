"""One self-contained HTML page of a study (`allocator report`, `study --html`).

The page opens offline: plotly's JavaScript is embedded. It holds

- the capability of every method over time, each drawn solid where its own allocation is
  certified and dotted where it is only claimed, the line 1, and on hover the arm and joint
  that limit the method's allocation there;
- each arm's utilisation over time under a method's allocation (a menu picks the method);
- the certificate table;
- the team at an instant, moved by a time slider (the plane for planar scenarios, 3-D for
  spatial ones): the arms, their joints coloured by utilisation, the object and each arm's
  force; the capability plot marks the slider's instant;
- the single-failure table, and the team's wrench polytope at K1's worst instant as a mesh
  (in space its section at zero moment), with the task ray.

`report_figures` builds the figures from a study (arrays in, plotly figures out);
`report_html` puts them on the page and `write_report` writes it atomically.
"""

from __future__ import annotations

import html
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import AllocatorError
from ..methods.registry import METHODS, series
from ..programs.certify import form_torques
from ..sample import Samples, first_minimum
from ..scene.scenario import Scenario
from ..study import StudyResult
from .files import write_text

FRAMES = 60  # instants the team's slider offers (K1's worst among them)
MAX_SAMPLES = 10_000  # a page holds the study's samples: one chunk (`study.STREAM_CHUNK`)
UTIL_COLOURS = "Viridis"  # joint utilisation 0 … 1.2 (1: at its limit)
FILE = "report.html"


@dataclass(frozen=True, kw_only=True)
class Limiting:
    """Where a method's allocation is tightest at each sample.

    Attributes:
        arm: (S,) index of the arm with the largest utilisation.
        joint: (S,) index of its joint at that utilisation.
        utilisation: (S, N) per arm the largest |τ − c| / r of its joints.
    """

    arm: np.ndarray
    joint: np.ndarray
    utilisation: np.ndarray


def limiting(samples: Samples, wrenches: np.ndarray) -> Limiting:
    """The arm and joint at the largest utilisation of the allocation ``wrenches`` (S, N, d)."""
    use = [np.abs(tau) / tm for tau, tm in zip(form_torques(samples, np.nan_to_num(wrenches)),
                                               samples.tau_max, strict=True)]
    util = np.stack([u.max(axis=1) for u in use], axis=1)  # (S, N)
    arm = np.argmax(util, axis=1)
    joint = np.array([int(np.argmax(use[a][k])) for k, a in enumerate(arm)], dtype=int)
    return Limiting(arm=arm, joint=joint, utilisation=util)


def report_figures(scenario: Scenario, result: StudyResult, samples: Samples,
                   joint_names: tuple[tuple[str, ...], ...], frames: int = FRAMES,
                   polytope: bool = True) -> dict[str, Any]:
    """The page's figures by id: ``capability``, ``utilisation``, ``team`` and ``polytope``.

    Args:
        scenario: the study's scenario.
        result: its study.
        samples: its samples.
        joint_names: per arm, its joints' names (for the hover).
        frames: instants on the team's slider.
        polytope: draw the team's polytope at K1's worst instant (seconds in the plane).
    """
    import plotly.graph_objects as go
    from plotly.colors import qualitative

    palette = qualitative.Plotly
    methods = [m for m in result.metrics if m in METHODS]
    certs = series(samples, methods)
    names = samples.arm_names
    cap = go.Figure()
    limits = {m: limiting(samples, certs[m].wrenches) for m in methods}
    for n, m in enumerate(methods):
        v = np.asarray(result.columns[m], float)
        ok = np.asarray(result.columns[f"certified_{m}"], float) > 0.5
        lim = limits[m]
        hover = np.array([[names[a], joint_names[a][j], float(lim.utilisation[k, a])]
                          for k, (a, j) in enumerate(zip(lim.arm, lim.joint, strict=True))],
                         dtype=object)
        tip = (f"{m} %{{y:.4f}} at t = %{{x:.3f}} s<br>tightest: %{{customdata[0]}}, joint "
               f"%{{customdata[1]}} at %{{customdata[2]:.3f}} of its range<extra></extra>")
        for part, mask, dash in (("certified", ok, "solid"), ("claimed", ~ok, "dot")):
            y = np.where(mask, v, np.nan)
            cap.add_trace(go.Scatter(x=result.t, y=_finite(y), name=f"{m} ({part})",
                                     legendgroup=m, mode="lines",
                                     line={"dash": dash, "color": palette[n % len(palette)]},
                                     customdata=hover, hovertemplate=tip,
                                     meta={"method": m, "part": part}))
    cap.add_hline(y=1.0, line={"color": "black", "width": 1})
    cap.update_layout(title="Capability over time (solid: certified by the method's own "
                            "allocation; dotted: claimed only)",
                      xaxis_title="t [s]", yaxis_title="capability [-]", height=460,
                      shapes=[*cap.layout.shapes, _instant_line(float(result.t[0]))])
    util = go.Figure()
    for n, m in enumerate(methods):
        for i, arm in enumerate(names):
            util.add_trace(go.Scatter(x=result.t, y=_finite(limits[m].utilisation[:, i]),
                                      name=arm, visible=n == 0, mode="lines",
                                      meta={"method": m, "arm": arm}))
    util.add_hline(y=1.0, line={"color": "black", "width": 1})
    util.update_layout(
        title="Each arm's utilisation under a method's allocation at the nominal load",
        xaxis_title="t [s]", yaxis_title="max |τ − c| / r over the arm's joints", height=380,
        updatemenus=[{"buttons": [
            {"label": m, "method": "update",
             "args": [{"visible": [k // len(names) == n for k in range(len(util.data))]}]}
            for n, m in enumerate(methods)], "x": 1.0, "xanchor": "right", "y": 1.15}])
    team, start = team_figure(scenario, samples, frames)
    cap.update_layout(shapes=[s if s.name != "instant" else _instant_line(start)
                              for s in cap.layout.shapes])
    figures = {"capability": cap, "utilisation": util, "team": team}
    if polytope and samples.contacts is None:  # the polytope takes no contacts yet
        figures["polytope"] = polytope_figure(samples)
    return figures


def _finite(y: np.ndarray) -> list[float | None]:
    """JSON-safe values: NaN and ±inf as gaps."""
    return [float(x) if np.isfinite(x) else None for x in np.asarray(y, float)]


def _instant_line(t: float) -> dict[str, Any]:
    return {"type": "line", "xref": "x", "yref": "paper", "x0": t, "x1": t, "y0": 0, "y1": 1,
            "line": {"color": "grey", "width": 1, "dash": "dash"}, "name": "instant"}


def slider_indices(samples: Samples, frames: int) -> list[int]:
    """``frames`` sample indices spread over the run, K1's worst instant among them."""
    from .draw import worst_instant

    S = len(samples)
    picks = set(np.unique(np.linspace(0, S - 1, min(frames, S)).round().astype(int)).tolist())
    picks.add(worst_instant(samples))
    return sorted(picks)


def team_figure(scenario: Scenario, samples: Samples, frames: int = FRAMES
                ) -> tuple[Any, float]:
    """The team at instants moved by a slider (`TeamFrame` per instant, λ*'s allocation).

    Returns the figure and the instant it opens at [s], K1's worst.
    """
    import plotly.graph_objects as go

    from ..scene.trajectory import motion_at
    from .draw import force_scale, team_frames, worst_instant

    indices = slider_indices(samples, frames)
    start = indices.index(worst_instant(samples))
    with np.errstate(all="ignore"):
        motion = motion_at(scenario.trajectory, samples.t)
    shots = team_frames(scenario, samples, motion, indices, "lambda_opt")
    scale = force_scale(shots)
    planar = scenario.d == 3
    reach = np.concatenate([np.concatenate(f.skeletons) for f in shots])
    first = _team_traces(shots[start], scale)
    fig = go.Figure(data=first, frames=[go.Frame(data=_team_traces(f, scale), name=f"{f.t:.4f}")
                                        for f in shots])
    steps = [{"label": f"{f.t:.3f}", "method": "animate",
              "args": [[f"{f.t:.4f}"], {"mode": "immediate", "frame": {"duration": 0,
                                                                     "redraw": True},
                                        "transition": {"duration": 0}}]} for f in shots]
    fig.update_layout(
        title="The team at an instant (λ*'s allocation at the nominal load; joints by "
              "utilisation |τ − c| / r)", height=620, showlegend=False,
        sliders=[{"active": start, "currentvalue": {"prefix": "t = ", "suffix": " s"},
                  "steps": steps, "pad": {"t": 40}}])
    lo, hi = reach.min(axis=0) - 0.1, reach.max(axis=0) + 0.1  # [m]
    if planar:
        fig.update_xaxes(title="x [m]", range=[lo[0], hi[0]])
        fig.update_yaxes(title="z [m]", range=[lo[2], hi[2]], scaleanchor="x", scaleratio=1)
    else:
        fig.update_layout(scene={"xaxis": {"title": "x [m]", "range": [lo[0], hi[0]]},
                                 "yaxis": {"title": "y [m]", "range": [lo[1], hi[1]]},
                                 "zaxis": {"title": "z [m]", "range": [lo[2], hi[2]]},
                                 "aspectmode": "data"})
    return fig, shots[start].t


def _team_traces(frame: Any, scale: float) -> list[Any]:
    """Per arm its links and joints, then the object's outline, then each arm's force."""
    import plotly.graph_objects as go

    planar = frame.planar
    traces = []

    def line(p: np.ndarray, **kw: Any) -> Any:
        if planar:
            return go.Scatter(x=p[:, 0], y=p[:, 2], **kw)
        return go.Scatter3d(x=p[:, 0], y=p[:, 1], z=p[:, 2], **kw)

    for name, sk, use in zip(frame.arm_names, frame.skeletons, frame.utilisation, strict=True):
        colour = np.concatenate([[np.nan], use, [np.nan]])  # base, joints, grasp
        marker = {"size": 9 if planar else 4, "color": np.nan_to_num(colour, nan=0.0),
                  "colorscale": UTIL_COLOURS, "cmin": 0.0, "cmax": 1.2,
                  "line": {"width": 1, "color": "black"}}
        text = ["base", *[f"{name} joint {j + 1}: {u:.3f}" for j, u in enumerate(use)],
                "grasp"]
        traces.append(line(sk, mode="lines+markers", line={"color": "#555", "width": 4},
                           marker=marker, text=text, hoverinfo="text", name=name))
    traces.append(line(_box_outline(frame), mode="lines", line={"color": "#1f77b4"},
                       hoverinfo="skip", name="object"))
    for name, p, h in zip(frame.arm_names, frame.grasp_position, frame.wrenches, strict=True):
        f = np.array([h[0], 0.0, h[1]]) if planar else np.asarray(h[:3], float)
        traces.append(line(np.array([p, p + scale * f]), mode="lines",
                           line={"color": "#d62728", "width": 4},
                           text=[f"{name}: |f| = {np.linalg.norm(f):.2f} N"] * 2,
                           hoverinfo="text", name=f"{name} force"))
    return traces


def _box_outline(frame: Any) -> np.ndarray:
    """The object's edges [m] (its box, or a marker at the CoM), NaN between strokes."""
    c, R = frame.object_position, frame.object_rotation
    if frame.box is None:
        return c[None]
    half = np.asarray(frame.box, float) / 2
    corner = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    pts = c + (corner * half) @ R.T
    edges = [(a, b) for a in range(8) for b in range(a + 1, 8)
             if np.sum(corner[a] != corner[b]) == 1]
    out = []
    for a, b in edges:
        out += [pts[a], pts[b], [np.nan] * 3]
    return np.array(out)


def polytope_figure(samples: Samples) -> Any:
    """The team's wrench polytope at K1's worst instant (in space, at zero moment), a mesh."""
    import plotly.graph_objects as go
    from scipy.spatial import ConvexHull

    from ..polytope.team import team_polytope
    from .draw import worst_instant

    k = worst_instant(samples)
    tp = team_polytope(samples[k])
    body = tp.team if tp.team is not None else tp.sections["forces"]
    V = body.vertices
    planar = samples.d == 3
    task = tp.task if planar else tp.task[:3]
    labels = ("f_x [N]", "f_z [N]", "t_y [N·m]") if planar else ("f_x [N]", "f_y [N]",
                                                                  "f_z [N]")
    hull = ConvexHull(V)
    fig = go.Figure([
        go.Mesh3d(x=V[:, 0], y=V[:, 1], z=V[:, 2], i=hull.simplices[:, 0],
                  j=hull.simplices[:, 1], k=hull.simplices[:, 2], opacity=0.45,
                  color="#9ecae1", name="team set", hoverinfo="skip"),
        go.Scatter3d(x=[0, task[0] * tp.exit_scale], y=[0, task[1] * tp.exit_scale],
                     z=[0, task[2] * tp.exit_scale], mode="lines+markers",
                     line={"color": "#d62728", "width": 5}, name="task ray",
                     text=["0", f"λ* h_o = {tp.exit_scale:.4f} h_o"], hoverinfo="text"),
        go.Scatter3d(x=[task[0]], y=[task[1]], z=[task[2]], mode="markers",
                     marker={"size": 5, "color": "black"}, name="h_o", hoverinfo="name")])
    what = "" if planar else " (its forces at zero moment)"
    fig.update_layout(title=f"The team's wrench set at t = {samples.t[k]:.3f} s{what}: the "
                            f"task ray leaves it at λ* = {tp.exit_scale:.4f}", height=560,
                      scene={"xaxis_title": labels[0], "yaxis_title": labels[1],
                             "zaxis_title": labels[2]})
    return fig


def certificate_rows(result: StudyResult) -> list[dict[str, Any]]:
    """Per method: its minimum and when, where it claims and where its allocation holds."""
    from ..study import certificate_counts

    summary, counts = result.summary(), certificate_counts(result)
    rows = []
    for m, c in counts.items():
        s = summary.get(m, {})
        if c["certified"] == c["claimed"]:
            verdict = "holds wherever it claims"
        elif c["certified"] == 0:
            verdict = "never certified: each value is a claim, not a capability"
        else:
            verdict = f"a claim at {c['claimed'] - c['certified']} samples"
        slips = (result.contacts or {}).get(m)
        if slips:
            verdict += "; its allocation slips at " + ", ".join(
                f"{arm} ({a['samples']} samples)" for arm, a in slips.items())
        rows.append({"method": m, "min": s.get("min"), "t_at_min": s.get("t_at_min"),
                     "claimed": c["claimed"], "certified": c["certified"],
                     "samples": c["samples"], "verdict": verdict})
    return rows


def failure_rows(result: StudyResult) -> list[dict[str, Any]]:
    """Per arm and mode (release, limp): the survivors' min λ* and when (empty without P7)."""
    rows = []
    for arm in (result.samples.arm_names if result.samples is not None else ()):
        for mode in ("release", "limp"):
            v = result.columns.get(f"lambda_{mode}_{arm}")
            if v is None:
                continue
            k = first_minimum(v)
            rows.append({"arm": arm, "mode": mode,
                         "min_lambda": None if k is None else float(v[k]),
                         "t_at_min": None if k is None else float(result.t[k])})
    return rows


def _table(rows: list[dict[str, Any]], columns: dict[str, str], id_: str) -> str:
    def cell(v: Any) -> str:
        if v is None:
            return "—"
        if isinstance(v, float):
            return f"{v:.4g}"
        return html.escape(str(v))
    head = "".join(f"<th>{html.escape(t)}</th>" for t in columns.values())
    body = "".join("<tr>" + "".join(f"<td>{cell(r[k])}</td>" for k in columns) + "</tr>"
                   for r in rows)
    return f'<table id="{id_}"><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>'


_LINK = """
// the slider's instant marked on the capability plot
const team = document.getElementById("team"), cap = document.getElementById("capability");
team.on("plotly_sliderchange", (e) => {
  const t = parseFloat(e.step.label);
  const shapes = cap.layout.shapes.map((s) => s.name === "instant" ? {...s, x0: t, x1: t} : s);
  Plotly.relayout(cap, {shapes: shapes});
  document.getElementById("instant").textContent = t.toFixed(3);
});
"""


def scenario_has_contacts(scenario: Scenario) -> bool:
    """Whether some grasp is a point or soft contact."""
    return any(a.contact is not None for a in scenario.arms)


def _plain(x: Any) -> Any:
    """JSON data with NaN and ±inf as null (as summary.json)."""
    if isinstance(x, dict):
        return {k: _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, (float, np.floating)):
        return float(x) if np.isfinite(x) else None
    if isinstance(x, np.integer):
        return int(x)
    return x


def _opening(figures: dict[str, Any]) -> float:
    """The instant the team's slider opens at [s]."""
    team = figures["team"]
    return float(team.layout.sliders[0].steps[team.layout.sliders[0].active].label)


def report_html(scenario: Scenario, result: StudyResult, figures: dict[str, Any],
                header: str) -> str:
    """The page: ``figures`` (`report_figures`) with the tables, plotly embedded."""
    import plotly.io as pio
    from plotly.offline import get_plotlyjs

    parts = {k: pio.to_html(f, full_html=False, include_plotlyjs=False, div_id=k,
                            auto_play=False,  # the slider opens at its instant, still
                            config={"responsive": True}) for k, f in figures.items()}
    certs = _table(certificate_rows(result), {
        "method": "method", "min": "min", "t_at_min": "t at min [s]", "claimed": "claims at",
        "certified": "certified at", "samples": "of samples", "verdict": "what holds"},
        "certificates")
    fails = failure_rows(result)
    failure = _table(fails, {"arm": "failed arm", "mode": "mode", "min_lambda": "min λ*",
                             "t_at_min": "t at min [s]"}, "failures") if fails else \
        "<p>The single failures were not computed (ask for them with --metrics).</p>"
    poly = parts.get("polytope", "<p>The polytope was not drawn: "
                     "the team's grasps can slip (point or soft contacts), which the polytope "
                     "does not take yet.</p>" if scenario_has_contacts(scenario) else
                     "<p>The polytope was not drawn.</p>")
    title = html.escape(f"{scenario.name}: allocator report")
    summary = json.dumps(_plain(result.summary())).replace("</", "<\\/")  # in a <script>
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{title}</title>
<script>{get_plotlyjs()}</script>
<style>
body {{ font-family: system-ui, sans-serif; margin: 1.5em auto; max-width: 1200px; }}
table {{ border-collapse: collapse; margin: 0.5em 0 1.5em; }}
th, td {{ border: 1px solid #ccc; padding: 0.25em 0.6em; text-align: right; }}
th {{ background: #f3f3f3; }} td:first-child, th:first-child {{ text-align: left; }}
</style></head><body>
<h1>{title}</h1>
<p id="header">{html.escape(header)}</p>
<section>{parts["capability"]}</section>
<section>{parts["utilisation"]}</section>
<h2>Certificates</h2>
<p>A method's value is certified at a sample where its own allocation keeps every joint in
its range and balances the object (to 1e-6).</p>
{certs}
<h2>The team at t = <span id="instant">{_opening(figures):.3f}</span> s</h2>
<section>{parts["team"]}</section>
<h2>One arm fails</h2>
{failure}
<h2>The team's wrench polytope</h2>
<section>{poly}</section>
<script type="application/json" id="summary">{summary}</script>
<script>{_LINK}</script>
</body></html>
"""


def check_page(scenario: Scenario, rate: float | None) -> None:
    """Refuse, before any work, a study too long for one page (naming ``--rate``)."""
    from ..errors import ArgumentError
    from ..scene.scenario import sample_count

    traj = scenario.trajectory
    n = sample_count(traj.duration, rate or traj.sample_rate)
    if n > MAX_SAMPLES:
        raise ArgumentError("--rate", f"{n} samples are more than a report page holds "
                            f"({MAX_SAMPLES}); use a rate of at most "
                            f"{MAX_SAMPLES / traj.duration:.4g} Hz")


def write_report(scenario: Scenario, result: StudyResult, path: str | Path, header: str,
                 frames: int = FRAMES) -> Path:
    """Build the page of ``result`` and write it to ``path`` in one step (nothing half-written).

    Raises:
        AllocatorError: the study kept no samples (it streamed), or too many for a page.
    """
    samples = result.samples
    if samples is None or len(samples) > MAX_SAMPLES:
        n = len(result.t)
        raise AllocatorError(f"a report page holds at most {MAX_SAMPLES} samples, the study "
                             f"has {n}; use a lower --rate")
    from ..arms.cache import cached_arms

    names = tuple(a.joint_names for a in cached_arms(scenario))
    figures = report_figures(scenario, result, samples, names, frames)
    write_text(path, report_html(scenario, result, figures, header))
    return Path(path)
