"""`allocator draw`, `animate` and `polytope`: each writes its picture; bad input is one line."""

from __future__ import annotations

import numpy as np
import pytest

from allocator.cli import main

from .problems import PAPER, ROOT


def distinct_colours(path) -> tuple[int, int]:
    """(distinct RGB colours, distinct grey levels) of an image."""
    from PIL import Image

    with Image.open(path) as im:
        rgb = im.convert("RGB")
        return len(rgb.getcolors(maxcolors=1 << 20)), len(rgb.convert("L").getcolors(256))


@pytest.fixture(scope="module")
def short_paper(tmp_path_factory):
    """The paper's scenario over its first second (the same arms and circle)."""
    text = PAPER.read_text().replace('urdf = "robots/', f'urdf = "{ROOT}/problems/robots/')
    text = text.replace("duration = 10.0", "duration = 1.0")
    path = tmp_path_factory.mktemp("scen") / "paper_short.toml"
    path.write_text(text)
    return path


def test_draw_writes_a_png_with_the_metrics_at_t(tmp_path, capsys, paper_samples):
    out = tmp_path / "draw.png"
    assert main(["draw", str(PAPER), "--t", "0.5", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    colours, greys = distinct_colours(out)
    assert colours > 200 and greys > 30
    from allocator.programs.closed_form import capability_k1, capability_p0

    k0 = capability_p0(paper_samples)
    k1 = capability_k1(paper_samples, "prop", k0).sum(axis=1)
    assert f"K1 = {k1[50]:.4f}" in printed and f"K0 = {k0.sum(axis=1)[50]:.4f}" in printed
    assert not list(tmp_path.glob(".*.part"))


def test_team_frame_is_the_study_at_t_and_lambda_star_within_limits(paper_scenario,
                                                                    paper_samples):
    from allocator.methods.registry import evaluate
    from allocator.report.draw import samples_through, team_frames

    samples, motion = samples_through(paper_scenario, 0.5)
    frame = team_frames(paper_scenario, samples, motion, [len(samples) - 1])[0]
    assert frame.t == pytest.approx(0.5)
    ref = evaluate(paper_samples[50], "lambda_opt")
    assert frame.metrics["lambda_opt"] == pytest.approx(ref.value, rel=1e-9)
    assert np.allclose(frame.wrenches, ref.wrenches, atol=1e-6)
    # λ* ≥ 1: its allocation at the nominal load keeps every joint within its limit
    assert ref.value > 1 and max(u.max() for u in frame.utilisation) <= 1 + 1e-9
    for sk, q_ref in zip(frame.skeletons, paper_samples.q, strict=True):
        assert sk.shape == (q_ref.shape[1] + 2, 3)
    # the grasp frame drawn is where the object carries it
    assert np.allclose([sk[-1] for sk in frame.skeletons], frame.grasp_position, atol=1e-8)


def test_draw_default_t_is_the_worst_instant_of_k1(short_paper, tmp_path, capsys):
    from allocator.programs.closed_form import capability_k1
    from allocator.report.draw import samples_through
    from allocator.scene.scenario import load_scenario

    samples, _ = samples_through(load_scenario(short_paper))
    k1 = capability_k1(samples).sum(axis=1)
    assert main(["draw", str(short_paper), "--method", "K1", "--out",
                 str(tmp_path / "d.png")]) == 0
    printed = capsys.readouterr().out
    # the first sample within 1e-9 (relative) of K1's minimum, as every time at a minimum
    first = np.flatnonzero(k1 <= k1.min() + 1e-9 * max(1.0, abs(k1.min())))[0]
    assert f"at t = {samples.t[first]:.4f} s" in printed
    assert f"K1 = {k1.min():.4f}" in printed


def test_animate_writes_a_gif_with_one_frame_per_sample(short_paper, tmp_path, capsys):
    from PIL import Image

    from allocator.scene.trajectory import sample_times

    out = tmp_path / "team.gif"
    assert main(["animate", str(short_paper), "--rate", "2", "--fps", "4",
                 "--out", str(out)]) == 0
    n = len(sample_times(1.0, 2.0))
    assert f"({n} frames)" in capsys.readouterr().out
    with Image.open(out) as im:
        assert im.n_frames == n
        im.seek(n - 1)
        assert len(im.convert("RGB").getcolors(maxcolors=1 << 20)) > 30
    assert not list(tmp_path.glob(".*"))


def test_polytope_writes_a_png(tmp_path, capsys):
    out = tmp_path / "poly.png"
    assert main(["polytope", str(PAPER), "--t", "0.5", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "λ* =" in printed
    colours, greys = distinct_colours(out)
    assert colours > 100 and greys > 20


@pytest.mark.parametrize("argv, says", [
    (["draw", str(PAPER), "--t", "10.5"], "--t: must be in [0, 10] s"),
    (["draw", str(PAPER), "--t", "-0.1"], "--t: must be in [0, 10] s"),
    (["draw", str(PAPER), "--method", "K9"], "unknown method 'K9'"),
    (["polytope", str(PAPER), "--t", "11"], "--t: must be in [0, 10] s"),
    (["animate", str(PAPER), "--method", "nope"], "unknown method 'nope'"),
    (["animate", str(PAPER), "--fps", "0"], "--fps: must be a whole number in 1 … 120"),
    (["animate", str(PAPER), "--rate", "-1"], "rate: must be a finite number > 0"),
])
def test_bad_input_is_one_line_before_any_drawing(argv, says, tmp_path, capsys, monkeypatch):
    import allocator.report.draw as draw

    def never(*a, **k):
        raise AssertionError("computed or drew before checking the input")

    import allocator.report.animate as animate

    for module in (draw, animate):
        monkeypatch.setattr(module, "samples_through", never)
        monkeypatch.setattr(module, "draw_team", never)
    suffix = ".gif" if argv[0] == "animate" else ".png"
    out = tmp_path / f"x{suffix}"
    assert main(argv + ["--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("allocator: error: ") and says in err[0]
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("command, name", [("draw", "a.png"), ("polytope", "a.png"),
                                           ("animate", "a.gif")])
def test_an_output_that_cannot_be_written_is_one_line(command, name, tmp_path, capsys):
    blocked = tmp_path / "file"
    blocked.write_text("not a directory")
    for out in (blocked / name, tmp_path / "a.txt", tmp_path):
        assert main([command, str(PAPER), "--out", str(out)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith(f"allocator: error: cannot write {out}")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]


def test_mp4_without_ffmpeg_is_one_line(tmp_path, capsys):
    from matplotlib import animation

    if animation.writers.is_available("ffmpeg"):
        pytest.skip("ffmpeg is installed here")
    assert main(["animate", str(PAPER), "--out", str(tmp_path / "a.mp4")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "MP4 needs ffmpeg" in err[0]
    assert not list(tmp_path.iterdir())


@pytest.mark.slow
def test_draw_spatial_team_in_3d(tmp_path):
    out = tmp_path / "panda.png"
    assert main(["draw", str(PAPER.parent / "dual_panda_box.toml"), "--t", "0.5",
                 "--out", str(out)]) == 0
    assert distinct_colours(out)[0] > 200


def test_certificate_raster_states_and_figure(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from allocator.report.plots import certificate_states, plot_certificates, save_figure

    t = np.linspace(0.0, 1.0, 5)
    cols = {"K1": np.array([0.9, 1.1, 1.2, 1.0, 0.5]),
            "certified_K1": np.array([0.0, 1.0, 0.0, 1.0, 0.0]),
            "u_opt": np.array([0.8, 1.2, 1.0, 0.4, 0.9]),
            "certified_u_opt": np.array([1.0, 0.0, 1.0, 1.0, 0.0])}
    assert certificate_states(cols, "K1").tolist() == [2, 0, 1, 0, 2]
    assert certificate_states(cols, "u_opt").tolist() == [0, 2, 0, 0, 1]
    fig = plt.figure(figsize=(6, 4))
    ax, rax = plot_certificates(fig, t, cols, ("K1", "u_opt"))
    assert [x.get_text() for x in rax.get_yticklabels()] == ["K1 (2/5)", "u_opt (3/5)"]
    assert rax.get_xlabel() == "time t [s]" and ax.get_legend() and rax.get_legend()
    save_figure(fig, str(tmp_path / "c.png"))
    plt.close(fig)
    assert distinct_colours(tmp_path / "c.png")[1] > 20
