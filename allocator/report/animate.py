"""``allocator animate``: the team along its trajectory, with K0, K1 and λ* over time.

One frame per sample at ``rate`` [Hz]; the top panel is `draw.draw_team` at that
sample, the strip below the three capabilities over time with a cursor at the
frame's t. GIF through Pillow (always available with matplotlib); MP4 through ffmpeg
where it is installed.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import OutputError
from ..scene.scenario import Scenario
from .draw import (
    DEFAULT_METHOD,
    check_method,
    check_output,
    draw_team,
    force_scale,
    samples_through,
    team_frames,
)

DEFAULT_RATE = 10.0  # frames per second of trajectory [Hz]
DEFAULT_FPS = 10  # frames per second of the file
STRIP_STYLE: dict[str, dict[str, Any]] = {
    "K0": dict(color="0.55", ls="--", lw=1.4), "K1": dict(color="0.25", ls="-.", lw=1.4),
    "lambda_opt": dict(color="black", ls="-", lw=1.8)}
STRIP_LABEL = {"K0": "K0", "K1": "K1", "lambda_opt": "λ*"}


def check_writer(path: Path) -> str:
    """The matplotlib writer for ``path``'s suffix; :class:`OutputError` if it is missing."""
    from matplotlib import animation

    if path.suffix.lower() == ".gif":
        return "pillow"
    if not animation.writers.is_available("ffmpeg"):
        raise OutputError(f"cannot write {path}: MP4 needs ffmpeg, which is not installed; "
                          "write a .gif instead")
    return "ffmpeg"


def write_animation(scenario: Scenario, out: str | Path, fps: int = DEFAULT_FPS,
                    rate: float | None = None, method: str = DEFAULT_METHOD) -> int:
    """Write the animation to ``out`` (.gif or .mp4); return the number of frames.

    ``rate`` [Hz] sets the instants drawn, one frame each (default `DEFAULT_RATE`, at
    most the scenario's); ``fps`` the playback speed. The strip below shows K0, K1
    and λ* at every sample of the scenario's rate. Inputs are checked before anything is
    computed; the file appears complete or not at all.
    """
    import sys

    import matplotlib

    from .files import atomic_path

    check_method(method)
    if isinstance(fps, bool) or not isinstance(fps, int) or fps <= 0:
        raise OutputError(f"--fps must be a whole number > 0, got {fps!r}")
    from ..arms.states import check_rate

    check_rate(rate)
    path = check_output(out, (".gif", ".mp4"))
    if "matplotlib.pyplot" not in sys.modules:
        matplotlib.use("Agg")
    writer = check_writer(path)
    rate = min(DEFAULT_RATE, scenario.trajectory.sample_rate) if rate is None else float(rate)

    import matplotlib.pyplot as plt
    from matplotlib import animation

    from ..arms.states import load_arms
    from ..methods.registry import lambda_series
    from ..scene.trajectory import sample_times
    from .draw import closed_form_series

    arms = load_arms(scenario)
    # The IK follows the trajectory at the scenario's rate (or finer), so its branch is
    # the study's whatever the frame rate; each frame is the sample nearest its time.
    samples, motion = samples_through(
        scenario, rate=max(rate, scenario.trajectory.sample_rate), arms=arms)
    times = sample_times(scenario.trajectory.duration, rate)
    indices = [int(np.argmin(np.abs(samples.t - t))) for t in times]
    frames = team_frames(scenario, samples, motion, indices, method, arms)
    series = {**closed_form_series(samples), "lambda_opt": lambda_series(samples)}
    planar = frames[0].planar
    scale = force_scale(frames)
    fig = plt.figure(figsize=(9, 10.5))
    grid = fig.add_gridspec(2, 1, height_ratios=(3.2, 1.0), hspace=0.5)
    ax = fig.add_subplot(grid[0], projection=None if planar else "3d")
    strip = fig.add_subplot(grid[1])
    for m, v in series.items():
        strip.plot(samples.t, v, label=STRIP_LABEL[m], **STRIP_STYLE[m])
    strip.axhline(1.0, color="black", lw=0.8, ls=":", label="1")
    cursor = strip.axvline(samples.t[0], color="black", lw=1.0)
    strip.set_xlim(samples.t[0], samples.t[-1])
    strip.set_xlabel("time t [s]")
    strip.set_ylabel("capability [-]")
    strip.grid(True, alpha=0.3)
    strip.legend(fontsize="x-small", ncol=4, loc="upper right")
    view = _team_limits(frames) if planar else None
    drawn: list[int] = []

    def update(k: int) -> list:
        ax.clear()
        draw_team(ax, frames[k], scale, scenario.name, colorbar=not drawn)  # one colour bar
        drawn.append(k)
        if view is not None:  # one view for every frame
            ax.set_xlim(view[0])
            ax.set_ylim(view[1])
        cursor.set_xdata([frames[k].t, frames[k].t])
        return [ax, cursor]

    from ..progress import progress_bar

    anim = animation.FuncAnimation(fig, update, frames=len(frames), blit=False)
    with atomic_path(path) as tmp, \
            progress_bar(len(frames), "drawing frames", enabled=False) as tick:  # the CLI's
        named = tmp.with_name(tmp.name + path.suffix)  # the writer picks its format by suffix
        try:
            anim.save(str(named), writer=writer, fps=fps, dpi=80,
                      progress_callback=lambda i, n: tick(1))
            os.replace(named, tmp)
        finally:
            named.unlink(missing_ok=True)
    plt.close(fig)
    return len(frames)


def _team_limits(frames: list) -> tuple[tuple[float, float], tuple[float, float]]:
    """x–z limits [m] that hold every frame's arms and object."""
    pts = np.vstack([np.vstack(list(f.skeletons) + [f.grasp_position]) for f in frames])
    lo, hi = pts[:, [0, 2]].min(axis=0) - 0.06, pts[:, [0, 2]].max(axis=0) + 0.06
    return (float(lo[0]), float(hi[0])), (float(lo[1]), float(hi[1]))
