"""Pictures of the team: the arms, the object, the allocation, and the wrench polytope.

`team_frames` gathers, from the scenario (through Pinocchio, `arms.model`) and the
programs, the arrays one drawing needs (`TeamFrame`); `draw_team` draws one on a
matplotlib axis; `write_draw` and `write_polytope` are the ``allocator draw`` and
``allocator polytope`` commands' files. Every input is checked before anything is drawn.

Notation of FORMULATIONS.md: h_i the wrench arm i applies to the object at its grasp
point [N, N·m], τ_i = τ'_i + J_iᵀ h_i, the utilisation of joint j |τ_ij| / τ_max,ij.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ArgumentError, OutputError
from ..sample import Samples, first_minimum
from ..scene.scenario import Scenario, rpy_matrix

DEFAULT_METHOD = "lambda_opt"
UTIL_CMAP = "viridis"  # monotone in lightness: reads in greyscale
ARM_STYLES = ("-", "--", "-.", ":")
GRASP_AXIS = 0.02  # length of a drawn grasp-frame axis [m]


@dataclass(frozen=True)
class TeamFrame:
    """Everything one picture of the team shows, at one instant (world axes).

    Attributes:
        t: time [s].
        planar: whether the task is planar (drawn in the world x–z plane).
        arm_names: per arm.
        skeletons: per arm (n_i + 2, 3) [m]: base, joint origins, grasp frame.
        utilisation: per arm (n_i,) |τ_ij| / τ_max,ij [-] under ``method``'s allocation.
        grasp_position: (N, 3) [m].
        grasp_rotation: (N, 3, 3) grasp frame to world.
        object_position: (3,) [m], CoM.
        object_rotation: (3, 3) object frame to world.
        box: (l_x, l_y, l_z) [m], or None.
        wrenches: (N, d) h_i [N, N·m] of ``method`` at the nominal load.
        method: the method whose allocation is drawn.
        metrics: name → value at t (K0, K1, λ*, and the method's).
    """

    t: float
    planar: bool
    arm_names: tuple[str, ...]
    skeletons: tuple[np.ndarray, ...]
    utilisation: tuple[np.ndarray, ...]
    grasp_position: np.ndarray
    grasp_rotation: np.ndarray
    object_position: np.ndarray
    object_rotation: np.ndarray
    box: tuple[float, float, float] | None
    wrenches: np.ndarray
    method: str
    metrics: dict[str, float]


# --- checks, before anything is computed or drawn ------------------------------------

def check_method(method: str) -> None:
    """Raise :class:`ArgumentError` naming ``--method`` if ``method`` is not in METHODS."""
    from ..methods.registry import METHODS

    if method not in METHODS:
        raise ArgumentError("--method", f"unknown method '{method}'; methods are "
                            f"{', '.join(METHODS)}")


def check_time(scenario: Scenario, t: float | None) -> None:
    """Raise :class:`ArgumentError` naming ``--t`` unless 0 ≤ t ≤ the trajectory's duration."""
    if t is None:
        return
    duration = scenario.trajectory.duration
    if not (np.isfinite(t) and 0.0 <= t <= duration):
        raise ArgumentError("--t", f"must be in [0, {duration:g}] s for "
                            f"{scenario.path or scenario.name}, got {t}")


def check_output(out: str | Path, suffixes: tuple[str, ...]) -> Path:
    """The output path, if its suffix is one of ``suffixes`` and its folder can be written.

    Creates nothing (the folder appears with the file, when it is written); raises
    :class:`OutputError` otherwise.
    """
    from .files import check_writable

    path = Path(out)
    if path.suffix.lower() not in suffixes:
        raise OutputError(f"cannot write {path}: the file must end in "
                          f"{' or '.join(suffixes)}")
    if path.is_dir():
        raise OutputError(f"cannot write {path}: it is a directory")
    check_writable(path.parent, f"cannot write {path}: ")
    return path


# --- arrays ---------------------------------------------------------------------------

def samples_through(scenario: Scenario, t: float | None = None, rate: float | None = None,
                    arms: tuple | None = None) -> tuple[Samples, Any]:
    """(samples, object motion) over the whole trajectory, or from 0 to t (last sample at t).

    The IK is warm-started from t = 0, so the branch is the study's.
    """
    from ..arms.states import build_samples
    from ..scene.trajectory import object_motion

    if t is None:
        traj = scenario.trajectory
        if rate is not None:
            traj = dataclasses.replace(traj, sample_rate=float(rate))
    else:
        check_time(scenario, t)
        n = max(1, int(np.ceil(t * scenario.trajectory.sample_rate)))
        traj = dataclasses.replace(scenario.trajectory, duration=max(t, 1e-9),
                                   sample_rate=n / max(t, 1e-9))
    scen = dataclasses.replace(scenario, trajectory=traj)
    return build_samples(scen, arms=arms), object_motion(traj)


def closed_form_series(samples: Samples) -> dict[str, np.ndarray]:
    """K0 and K1 (default rule) at every sample."""
    from ..programs.closed_form import capability_k1, capability_p0

    k0 = capability_p0(samples)
    return {"K0": k0.sum(axis=1), "K1": capability_k1(samples, "prop", k0).sum(axis=1)}


def worst_instant(samples: Samples) -> int:
    """Index of the sample where K1 is smallest (NaN counts as worst; `first_minimum`).

    The first of ties within `allocator.sample.TIE_TOL`, as the study's ``t_at_min``.
    """
    k1 = closed_form_series(samples)["K1"]
    k = first_minimum(np.where(np.isnan(k1), -np.inf, k1))
    return 0 if k is None else k


def team_frames(scenario: Scenario, samples: Samples, motion: Any, indices: list[int],
                method: str = DEFAULT_METHOD, arms: tuple | None = None) -> list[TeamFrame]:
    """One `TeamFrame` per sample index, ``method``'s allocation at the nominal load."""
    from ..arms.states import load_arms
    from ..progress import progress_bar

    arms = arms or load_arms(scenario)
    series = closed_form_series(samples)
    frames = []
    with progress_bar(len(indices), "frames", enabled=False) as tick:  # the CLI shows it
        for k in indices:
            frames.append(_team_frame(scenario, samples, motion, k, method, arms, series))
            tick(1)
    return frames


def _team_frame(scenario: Scenario, samples: Samples, motion: Any, k: int, method: str,
                arms: tuple, series: dict[str, np.ndarray]) -> TeamFrame:
    """`team_frames` at sample index ``k``."""
    from ..methods.registry import evaluate

    sample = samples[k]
    values = {"K0": float(series["K0"][k]), "K1": float(series["K1"][k])}
    lam = evaluate(sample, "lambda_opt")
    values["lambda_opt"] = lam.value
    result = lam if method == "lambda_opt" else evaluate(sample, method)
    values[method] = result.value
    R_o, p_o = motion.rotation[k], motion.position[k]
    skeletons, util, g_pos, g_rot = [], [], [], []
    for i, arm in enumerate(arms):
        q = samples.q[i][k]
        skeletons.append(arm.joint_positions_in_world(q))
        tau = sample.tau_bias[i] + sample.jacobians[i].T @ result.wrenches[i]  # [N·m]
        util.append(np.abs(tau) / sample.tau_max[i])
        g_pos.append(p_o + R_o @ arm.spec.grasp_point)
        g_rot.append(R_o @ rpy_matrix(arm.spec.grasp_rpy_deg))
    return TeamFrame(
        t=sample.t, planar=scenario.d == 3, arm_names=samples.arm_names,
        skeletons=tuple(skeletons), utilisation=tuple(util),
        grasp_position=np.array(g_pos), grasp_rotation=np.array(g_rot),
        object_position=p_o, object_rotation=R_o, box=scenario.object.size,
        wrenches=np.asarray(result.wrenches, float), method=method, metrics=values)


# --- drawing --------------------------------------------------------------------------

METRIC_LABELS = {"K0": "K0", "K1": "K1", "lambda_opt": "λ*", "u_opt": "u*"}


def frame_title(name: str, frame: TeamFrame) -> str:
    """``<scenario> at t = …: K0 = …, K1 = …, λ* = …`` (and the drawn method's value)."""
    parts = [f"{METRIC_LABELS.get(m, m)} = {v:.4f}" for m, v in frame.metrics.items()]
    return f"{name} at t = {frame.t:.3f} s: " + ", ".join(parts) + \
        f"\narrows: {METRIC_LABELS.get(frame.method, frame.method)}'s allocation at the " \
        "nominal load"


def _box_edges(frame: TeamFrame) -> list[np.ndarray]:
    if frame.box is None:
        return []
    half = np.asarray(frame.box) / 2
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    world = frame.object_position + (corners * half) @ frame.object_rotation.T
    edges = [(a, b) for a in range(8) for b in range(a + 1, 8)
             if np.sum(corners[a] != corners[b]) == 1]
    return [world[[a, b]] for a, b in edges]


def force_scale(frames: list[TeamFrame]) -> float:
    """Arrow length per newton [m/N]: the largest force over ``frames`` drawn 12 cm long."""
    rows = slice(0, 2) if frames[0].planar else slice(0, 3)
    biggest = max(float(np.linalg.norm(f.wrenches[:, rows], axis=1).max()) for f in frames)
    return 0.12 / biggest if biggest > 0 else 1.0


def draw_team(ax: Any, frame: TeamFrame, scale: float, name: str = "",
              colorbar: bool = True) -> Any:
    """Arms, object, grasp frames, allocation and joint utilisation of one `TeamFrame`.

    Planar frames go on a 2-D axis (world x–z), spatial ones on a 3-D axis. ``scale``
    is the arrow length per newton [m/N] (`force_scale`); moments are drawn as arcs
    (planar) or dashed arrows (spatial, 1 N·m drawn as ``10·scale`` m).
    """
    import matplotlib.pyplot as plt
    from matplotlib.colors import Normalize
    from matplotlib.lines import Line2D

    planar = frame.planar
    cols = [0, 2] if planar else [0, 1, 2]
    cmap, norm = plt.get_cmap(UTIL_CMAP), Normalize(0.0, 1.0)
    P = lambda x: np.asarray(x)[..., cols]  # noqa: E731 - world → drawn coordinates
    for edge in _box_edges(frame):
        ax.plot(*P(edge).T, color="0.35", lw=1.4)
    handles = [Line2D([], [], color="0.35", lw=1.4, label="object box")]
    for i, (arm_name, sk) in enumerate(zip(frame.arm_names, frame.skeletons, strict=True)):
        ls = ARM_STYLES[i % len(ARM_STYLES)]
        ax.plot(*P(sk).T, color="0.15", lw=2.2, ls=ls, zorder=2)
        handles.append(Line2D([], [], color="0.15", lw=2.2, ls=ls, label=f"{arm_name} links"))
        ax.scatter(*P(sk[1:-1]).T, c=frame.utilisation[i], cmap=cmap, norm=norm, s=70,
                   edgecolors=np.where(frame.utilisation[i] > 1.0 + 1e-9, "red", "black")
                   .tolist(), linewidths=np.where(frame.utilisation[i] > 1.0 + 1e-9, 2.5,
                                                  0.8).tolist(), zorder=4)
        ax.scatter(*P(sk[:1]).T, marker="s", color="0.5", s=40, zorder=3)
    handles.append(Line2D([], [], marker="o", ls="", mfc="0.7", mec="black",
                          label="joint (fill: |τ|/τ_max)"))
    handles.append(Line2D([], [], marker="s", ls="", color="0.5", label="arm base"))
    # grasp frames: x axis solid, z axis dotted
    for pos, R in zip(frame.grasp_position, frame.grasp_rotation, strict=True):
        for axis, ls in ((0, "-"), (2, ":")):
            ax.plot(*P(np.array([pos, pos + GRASP_AXIS * R[:, axis]])).T, color="black",
                    lw=1.0, ls=ls)
    handles.append(Line2D([], [], color="black", lw=1.0, label="grasp frame x (z dotted)"))
    # the allocation: forces as arrows, moments as arcs (plane) or dashed arrows (space)
    d = frame.wrenches.shape[1]
    force = frame.wrenches[:, [0, 1]] if d == 3 else frame.wrenches[:, :3]
    moment = frame.wrenches[:, 2] if d == 3 else frame.wrenches[:, 3:]
    if planar:
        from matplotlib.patches import Arc

        for pos, f, m in zip(frame.grasp_position, force, moment, strict=True):
            ax.annotate("", xy=P(pos) + scale * f, xytext=P(pos),
                        arrowprops=dict(arrowstyle="-|>", color="black", lw=1.6))
            if abs(m) > 1e-9:
                # world y points into the x–z page, so t_y > 0 turns z toward x: clockwise
                # on the page. The arc runs 270° in that sense and ends in an arrowhead.
                r = 0.015 + 0.03 * min(1.0, abs(m) / 1.0)  # [m], 1 N·m or more at 4.5 cm
                start, stop = (180.0, 450.0) if m > 0 else (90.0, 360.0)
                centre = (float(P(pos)[0]), float(P(pos)[1]))
                ax.add_patch(Arc(centre, 2 * r, 2 * r, theta1=start, theta2=stop,
                                 color="0.25", lw=1.2, ls="--"))
                end = np.deg2rad(180.0 if m > 0 else 0.0)
                ax.plot(centre[0] + r * np.cos(end), centre[1] + r * np.sin(end), marker="^",
                        color="0.25", ms=6)
        handles.append(Line2D([], [], color="black", lw=1.6, marker=">",
                              label=f"force h_i (1 cm = {0.01 / scale:.3g} N)"))
        handles.append(Line2D([], [], color="0.25", lw=1.2, ls="--",
                              label="moment t_y (arc, radius ∝ |t_y|)"))
        ax.set_xlabel("world x [m]")
        ax.set_ylabel("world z [m]")
        ax.set_aspect("equal")
        ax.grid(True, alpha=0.3)
    else:
        pos = frame.grasp_position
        ax.quiver(*pos.T, *(scale * force).T, color="black", lw=1.6)
        ax.quiver(*pos.T, *(10 * scale * moment).T, color="0.4", lw=1.2, linestyle="--")
        handles.append(Line2D([], [], color="black", lw=1.6,
                              label=f"force h_i (1 cm = {0.01 / scale:.3g} N)"))
        handles.append(Line2D([], [], color="0.4", lw=1.2, ls="--",
                              label=f"moment (1 cm = {0.001 / scale:.3g} N·m)"))
        ax.set_xlabel("world x [m]")
        ax.set_ylabel("world y [m]")
        ax.set_zlabel("world z [m]")
        pts = np.vstack(list(frame.skeletons) + [frame.grasp_position])
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        mid, half = (lo + hi) / 2, (hi - lo).max() / 2 + 0.05
        ax.set_xlim(mid[0] - half, mid[0] + half)
        ax.set_ylim(mid[1] - half, mid[1] + half)
        ax.set_zlim(max(0.0, mid[2] - half), mid[2] + half)
    _legend_below(ax, handles)
    if colorbar:
        from matplotlib.cm import ScalarMappable

        cb = ax.figure.colorbar(ScalarMappable(norm=norm, cmap=cmap), ax=ax, shrink=0.8,
                                extend="max", pad=0.02 if planar else 0.1)
        cb.set_label("joint utilisation |τ| / τ_max [-] (red ring: > 1)")
    if name:
        ax.set_title(frame_title(name, frame), fontsize="small")
    return ax


def team_figure(frame: TeamFrame, scale: float, name: str) -> Any:
    """A new figure with `draw_team` on it (2-D axis if planar, 3-D otherwise)."""
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(8, 7.5))
    ax = fig.add_subplot(111, projection=None if frame.planar else "3d")
    draw_team(ax, frame, scale, name)
    return fig


def frame_at(scenario: Scenario, t: float | None = None,
             method: str = DEFAULT_METHOD) -> TeamFrame:
    """The `TeamFrame` at t [s] (default: the worst instant of K1), ``method``'s allocation."""
    from ..arms.states import load_arms

    check_method(method)
    arms = load_arms(scenario)
    samples, motion = samples_through(scenario, t, arms=arms)
    k = len(samples) - 1 if t is not None else worst_instant(samples)
    return team_frames(scenario, samples, motion, [k], method, arms)[0]


def write_draw(scenario: Scenario, out: str | Path, t: float | None = None,
               method: str = DEFAULT_METHOD) -> TeamFrame:
    """``allocator draw``: the team at t (default: K1's worst instant) as a PNG at ``out``.

    Checks ``method``, ``t`` and ``out`` before computing anything; returns the frame.
    """
    check_method(method)
    check_time(scenario, t)
    path = check_output(out, (".png",))
    frame = frame_at(scenario, t, method)
    _use_agg()
    import matplotlib.pyplot as plt

    from .plots import save_figure

    fig = team_figure(frame, force_scale([frame]), scenario.name)
    save_figure(fig, str(path))
    plt.close(fig)
    return frame


def _legend_below(ax: Any, handles: list) -> Any:
    """The legend centred under the axes, below the x-axis' tick labels and label.

    Placed from the x axis' drawn extent (not a fixed offset), so it never hides the
    label whatever the figure's size, fonts or tick labels.
    """
    renderer = ax.figure.canvas.get_renderer()
    box = ax.xaxis.get_tightbbox(renderer)
    bottom = ax.get_window_extent(renderer).y0 if box is None else box.y0
    pad = 4.0  # [px] between the label and the legend
    y = ax.transAxes.inverted().transform((0.0, bottom - pad))[1]
    return ax.legend(handles=handles, fontsize="x-small", loc="upper center", ncol=3,
                     bbox_to_anchor=(0.5, y), bbox_transform=ax.transAxes)


def _use_agg() -> None:
    """The non-interactive backend, unless pyplot is already in use (a notebook)."""
    import sys

    import matplotlib

    if "matplotlib.pyplot" not in sys.modules:
        matplotlib.use("Agg")


# --- the wrench polytope --------------------------------------------------------------

def _polygon(ax: Any, poly: Any, **style: Any) -> None:
    from scipy.spatial import ConvexHull

    v = poly.vertices[ConvexHull(poly.vertices).vertices]
    ax.fill(*np.vstack([v, v[:1]]).T, **style)


def plot_polytope(fig: Any, tp: Any, k1: float, planar: bool, name: str = "",
                  t: float | None = None) -> Any:
    """The team polytope in 3-D with the task ray, λ* (its exit) and K1's point, and a 2-D slice.

    Planar: T in (f_x, f_z, t_y); the slice is the plane through the ray and the t_y
    axis. Spatial (three panels): the forces at zero moment and the moments at zero
    force in 3-D, and the forces' f_x–f_z slice at f_y = 0.
    """
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    from ..polytope import coordinate_section

    u, lam = tp.task, tp.exit_scale
    panels = 2 if planar else 3
    if planar:
        bodies = [(tp.team, u, ("f_x [N]", "f_z [N]", "t_y [N·m]"),
                   "team wrench set T = ⊕ G_i W_i")]
    else:
        bodies = [(tp.sections["forces"], u[:3],
                   ("f_x [N]", "f_y [N]", "f_z [N]"), "team forces at zero moment")]
        if "moments" in tp.sections:  # flat where point contacts cannot make every moment
            bodies.append((tp.sections["moments"], u[3:],
                           ("t_x [N·m]", "t_y [N·m]", "t_z [N·m]"),
                           "team moments at zero force"))
        panels = len(bodies) + 1
    for p, (body, ray, labels, title) in enumerate(bodies):
        ax = fig.add_subplot(1, panels, p + 1, projection="3d")
        ax.add_collection3d(Poly3DCollection(body.faces(), facecolor="0.8", edgecolor="0.45",
                                             lw=0.3, alpha=0.35, label="team set"))
        if np.linalg.norm(ray) > 0 and np.isfinite(lam):
            ends = np.array([np.zeros(3), 1.25 * lam * ray])
            ax.plot(*ends.T, color="black", lw=1.4, label="task ray s·h_o^d")
            ax.scatter(*ray, marker="s", color="0.4", s=30, label="h_o^d (s = 1)")
            ax.scatter(*(lam * ray), marker="*", color="black", s=120,
                       label=f"exit: λ* = {lam:.4f}")
            if np.isfinite(k1):
                ax.scatter(*(k1 * ray), marker="o", facecolor="white", edgecolor="black",
                           s=45, label=f"K1 = {k1:.4f}")
        lo, hi = body.vertices.min(axis=0), body.vertices.max(axis=0)
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_zlim(lo[2], hi[2])
        ax.set_xlabel(labels[0])
        ax.set_ylabel(labels[1])
        ax.set_zlabel(labels[2])
        ax.set_title(title, fontsize="small")
        ax.legend(fontsize="x-small", loc="upper left")
    body = bodies[0][0]
    ax2 = fig.add_subplot(1, panels, panels)
    if planar:
        f = np.array([u[0], u[1], 0.0])
        e1 = f / np.linalg.norm(f) if np.linalg.norm(f) > 0 else np.array([1.0, 0.0, 0.0])
        basis = np.column_stack([e1, [0.0, 0.0, 1.0]])
        sl = tp.team.section(np.zeros(3), basis)
        ray2 = basis.T @ u
        ax2.set_xlabel("force along f_o [N]")
        ax2.set_ylabel("moment t_y [N·m]")
        ax2.set_title("slice through the task ray and the t_y axis", fontsize="small")
    else:
        sl = coordinate_section(body, (0, 2))
        ray2 = u[[0, 2]]
        ax2.set_xlabel("f_x [N]")
        ax2.set_ylabel("f_z [N]")
        ax2.set_title("forces at zero moment, f_y = 0", fontsize="small")
    _polygon(ax2, sl, facecolor="0.85", edgecolor="0.3", hatch="//", lw=1.0,
             label="slice of T")
    if np.linalg.norm(ray2) > 0 and np.isfinite(lam):  # h_o^d = 0 (λ* = inf): no ray
        s_max = 1.25 * lam
        ax2.plot([0, s_max * ray2[0]], [0, s_max * ray2[1]], color="black", lw=1.4,
                 label="task ray")
        ax2.plot(*(lam * ray2), marker="*", color="black", ms=13, ls="", label="exit (λ*)")
        ax2.plot(*ray2, marker="s", color="0.4", ms=8, ls="", label="h_o^d (s = 1)")
    if np.isfinite(k1) and np.linalg.norm(ray2) > 0:
        ax2.plot(*(k1 * ray2), marker="o", mfc="white", mec="black", ls="", ms=6,
                 label=f"K1 = {k1:.4f}")
    ax2.grid(True, alpha=0.3)
    ax2.legend(fontsize="x-small", loc="best")
    if name:
        fig.suptitle(f"{name} at t = {t:.3f} s: λ* = {lam:.4f} (ray exit), K1 = {k1:.4f}",
                     fontsize="small")
    return fig


def polytope_at(scenario: Scenario, t: float | None = None) -> tuple[Any, float, float]:
    """(`TeamPolytope`, K1, t [s]) at t (default: the worst instant of K1)."""
    from ..polytope import team_polytope

    samples, _ = samples_through(scenario, t)
    k = len(samples) - 1 if t is not None else worst_instant(samples)
    k1 = float(closed_form_series(samples)["K1"][k])
    return team_polytope(samples[k]), k1, float(samples.t[k])


def write_polytope(scenario: Scenario, out: str | Path, t: float | None = None) -> Any:
    """``allocator polytope``: the team's wrench polytope at t (default: K1's worst instant).

    Returns the `TeamPolytope`. Checks ``t`` and ``out`` before computing anything.
    """
    check_time(scenario, t)
    path = check_output(out, (".png",))
    tp, k1, t_drawn = polytope_at(scenario, t)
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from .plots import save_figure

    fig = Figure(figsize=(12 if scenario.d == 3 else 17, 5))  # Agg, without pyplot's state
    FigureCanvasAgg(fig)
    fig.subplots_adjust(wspace=0.35)
    plot_polytope(fig, tp, k1, scenario.d == 3, scenario.name, t_drawn)
    save_figure(fig, str(path))
    return tp
