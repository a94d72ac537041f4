"""Outputs: never half-written, the same bit for bit, Ctrl-C clean, a bar on a TTY only.

Files are written under a temporary name and renamed into place; the same inputs
give the same bytes in one process and in a fresh one; a Ctrl-C stops with one
line and code 130; the progress bar is drawn on a terminal and nowhere else.
"""

from __future__ import annotations

import io
import json
import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest

from allocator.arms.states import build_samples
from allocator.cli import main
from allocator.errors import OutputError
from allocator.progress import bar_wanted, progress_bar
from allocator.report.files import (
    atomic_path,
    ensure_dir,
    read_csv,
    write_csv,
    write_json,
    write_text,
)
from allocator.scene.scenario import load_scenario

from .problems import PAPER, ROOT

RATE = 5.0  # [Hz]
FILES = ("timeseries.csv", "summary.json", "capability.png")


@pytest.fixture(scope="module")
def short_paper(tmp_path_factory) -> pathlib.Path:
    """The paper's scenario over 1 s (6 samples at 5 Hz), URDF path made absolute."""
    text = PAPER.read_text(encoding="utf-8")
    text = text.replace("duration = 10.0 ", "duration = 1.0 ").replace(
        'urdf = "robots/', f'urdf = "{(PAPER.parent / "robots").as_posix()}/')
    path = tmp_path_factory.mktemp("short") / "short_paper.toml"
    path.write_text(text, encoding="utf-8")
    return path


def _leftovers(directory: pathlib.Path) -> list[str]:
    return [p.name for p in directory.rglob("*") if p.name.endswith(".part")]


# --- atomic writes -----------------------------------------------------------------

@pytest.mark.parametrize("interrupt", [RuntimeError, KeyboardInterrupt, ValueError])
def test_failed_write_leaves_no_file_and_keeps_the_old_one(tmp_path, interrupt):
    new, old = tmp_path / "new.csv", tmp_path / "old.csv"
    old.write_text("t,K0\n0.0,1.0\n")
    for target in (new, old):
        with pytest.raises(interrupt):
            with atomic_path(target) as tmp:
                tmp.write_text("t,K0\n0.0,")  # half a file
                assert tmp.parent == target.parent and tmp.name.endswith(".part")
                raise interrupt("stopped mid-write")
    assert not new.exists()
    assert old.read_text() == "t,K0\n0.0,1.0\n"
    assert _leftovers(tmp_path) == []


def test_write_csv_failing_inside_the_write_leaves_nothing(tmp_path, monkeypatch):
    """The disk fills after some blocks of rows are written: no file, no .part left."""
    import allocator.report.files as files

    real, calls = files._column_text, []

    def full_after_two_blocks(values):
        calls.append(1)
        if len(calls) > 4:  # two columns a block: the third block fails
            raise OSError(28, "No space left on device")
        return real(values)

    monkeypatch.setattr(files, "CSV_BLOCK", 10)
    monkeypatch.setattr(files, "_column_text", full_after_two_blocks)
    with pytest.raises(OutputError, match="timeseries.csv: No space left on device"):
        write_csv(tmp_path / "timeseries.csv", {"t": np.arange(100.0), "K0": np.ones(100)})
    monkeypatch.undo()
    assert len(calls) == 5 and list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("rows", [0, 1, 9, 10, 11, 35])
def test_write_csv_in_blocks_is_the_whole_table(tmp_path, monkeypatch, rows):
    """Rows written a block at a time read back as the columns, whatever the block size."""
    import allocator.report.files as files

    monkeypatch.setattr(files, "CSV_BLOCK", 10)
    rng = np.random.default_rng(rows)
    cols = {"t": np.arange(rows) * 0.1, "K0": rng.normal(size=rows),
            "status_K0": np.array(["ok", "infeasible"] * rows, dtype=object)[:rows]}
    write_csv(tmp_path / "x.csv", cols)
    text = (tmp_path / "x.csv").read_text()
    assert text.count("\n") == rows + 1 and text.splitlines()[0] == "t,K0,status_K0"
    if rows:
        back = files.read_csv(tmp_path / "x.csv")
        np.testing.assert_array_equal(back["K0"], cols["K0"])  # repr round-trips exactly
        assert list(back["status_K0"]) == list(cols["status_K0"])


def test_unwritable_place_is_an_output_error(tmp_path):
    (tmp_path / "afile").write_text("")
    with pytest.raises(OutputError, match="cannot write"):
        ensure_dir(tmp_path / "afile" / "out")
    with pytest.raises(OutputError, match="cannot write"):
        write_text(tmp_path / "afile" / "x.txt", "x")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"]


def test_csv_numbers_round_trip_bit_for_bit(tmp_path):
    rng = np.random.default_rng(1)
    x = np.concatenate([rng.normal(size=200) * 10.0 ** rng.integers(-300, 300, 200),
                        [0.0, -0.0, 5e-324, np.nan, np.inf, -np.inf, 1 / 3]])
    write_csv(tmp_path / "x.csv", {"x": x, "y": x[::-1]})
    back = read_csv(tmp_path / "x.csv")
    assert back["x"].tobytes() == x.tobytes() or (
        np.array_equal(back["x"], x, equal_nan=True)
        and np.array_equal(np.signbit(back["x"]), np.signbit(x)))
    assert np.array_equal(back["y"], x[::-1], equal_nan=True)


def test_csv_text_is_each_value_by_format_number(tmp_path):
    """Columns formatted at once give the text of one `format_number` per value (or the word)."""
    from allocator.report.files import format_number

    rng = np.random.default_rng(2)
    S = 60
    x = rng.normal(size=S) * 10.0 ** rng.integers(-300, 300, S)
    x[::7], x[::11], x[5] = np.nan, -np.inf, -0.0
    cols = {"x": x, "i": np.arange(S), "b": rng.random(S) < 0.5,
            "f32": rng.normal(size=S).astype(np.float32),
            "word": np.array(["optimal", "infeasible", "unbounded"] * (S // 3)),
            "mixed": np.array(["failed", 2.5] * (S // 2), dtype=object)}
    write_csv(tmp_path / "x.csv", cols)
    lines = (tmp_path / "x.csv").read_text().splitlines()
    assert lines[0] == ",".join(cols)
    for k, line in enumerate(lines[1:]):
        want = [v if isinstance(v, str) else format_number(v)
                for v in (np.asarray(c)[k] for c in cols.values())]
        assert line.split(",") == want


def test_json_with_nan_is_refused_before_anything_is_written(tmp_path):
    with pytest.raises(ValueError):
        write_json(tmp_path / "summary.json", {"K0": float("nan")})
    assert list(tmp_path.iterdir()) == []
    write_text(tmp_path / "a.txt", "é\n")
    assert (tmp_path / "a.txt").read_bytes() == "é\n".encode()


# --- determinism ---------------------------------------------------------------------

def test_same_inputs_give_the_same_bytes(short_paper, tmp_path):
    """Twice in this process, once in a fresh one (the CLI): identical CSV, JSON and PNG."""
    from allocator.report.reproduction import write_study
    from allocator.study import run_study

    scenario = load_scenario(short_paper)
    for run in ("a", "b"):
        write_study(run_study(scenario, rate=RATE), tmp_path / run, scenario)
    env = dict(os.environ, PYTHONHASHSEED="12345")
    done = subprocess.run([sys.executable, "-m", "allocator.cli", "study", str(short_paper),
                           "--out", str(tmp_path / "c"), "--rate", str(RATE)],
                          capture_output=True, text=True, env=env, cwd=ROOT, timeout=300)
    assert done.returncode == 0, done.stderr
    for name in FILES:
        a = (tmp_path / "a" / name).read_bytes()
        for other in ("b", "c"):
            assert a == (tmp_path / other / name).read_bytes(), (name, other, _differing(
                tmp_path / "a" / name, tmp_path / other / name))
    cols = read_csv(tmp_path / "a" / "timeseries.csv")
    assert len(cols["t"]) == 6 and np.all(np.isfinite(cols["K0"]))
    assert json.loads((tmp_path / "a" / "summary.json").read_text())["n_samples"] == 6


def _differing(a: pathlib.Path, b: pathlib.Path) -> dict[str, float]:
    """Largest |difference| of each CSV column that is not the same (for the message)."""
    if a.suffix != ".csv":
        return {}
    ca, cb = read_csv(a), read_csv(b)
    return {k: float(np.nanmax(np.abs(ca[k] - cb[k]))) for k in ca
            if not np.array_equal(ca[k], cb[k], equal_nan=True)}


# --- Ctrl-C --------------------------------------------------------------------------

def test_ctrl_c_while_building_arm_states(short_paper, tmp_path, capfd, monkeypatch):
    from allocator.arms.model import ArmModel

    calls = {"n": 0}
    real = ArmModel.bias_torque

    def interrupted(self, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        return real(self, *args, **kwargs)

    monkeypatch.setattr(ArmModel, "bias_torque", interrupted)
    out = tmp_path / "out"
    assert main(["study", str(short_paper), "--out", str(out), "--rate", str(RATE)]) == 130
    err = capfd.readouterr().err.splitlines()
    assert calls["n"] == 3
    assert len(err) == 1 and err[0].startswith(
        "allocator: interrupted; no output was left half-written")
    assert not out.exists()


def test_ctrl_c_while_writing_leaves_only_whole_files(short_paper, tmp_path, capfd,
                                                      monkeypatch):
    import allocator.report.reproduction as report

    def interrupted_json(path, data):
        with atomic_path(path) as tmp:
            tmp.write_text(json.dumps(data)[:20])
            raise KeyboardInterrupt

    monkeypatch.setattr(report, "write_json", interrupted_json)
    out = tmp_path / "out"
    assert main(["study", str(short_paper), "--out", str(out), "--rate", str(RATE)]) == 130
    assert "interrupted" in capfd.readouterr().err
    # timeseries.csv was written whole before the interrupt, but into the staging
    # directory: a run's files appear together or not at all.
    assert not out.exists() and not list(tmp_path.iterdir())


# --- progress bar --------------------------------------------------------------------

class FakeTerminal(io.StringIO):
    """A text stream that says it is a terminal."""

    def isatty(self) -> bool:  # noqa: D102
        return True


def test_progress_bar_draws_on_a_terminal_only():
    tty, pipe = FakeTerminal(), io.StringIO()
    for stream in (tty, pipe):
        with progress_bar(10, "arm states", stream=stream) as tick:
            for _ in range(10):
                tick(1)
    assert "arm states" in tty.getvalue() and "0/10" in tty.getvalue()
    assert tty.getvalue().endswith("\r")  # removed when done (leave=False)
    assert pipe.getvalue() == ""
    assert bar_wanted(True, tty) and not bar_wanted(False, tty) and not bar_wanted(True, pipe)


def test_progress_bar_without_tqdm_is_silent(monkeypatch):
    monkeypatch.setitem(sys.modules, "tqdm", None)  # import tqdm now raises ImportError
    tty = FakeTerminal()
    assert not bar_wanted(True, tty)
    with progress_bar(5, "arm states", stream=tty) as tick:
        tick(1)
    assert tty.getvalue() == ""


def test_build_samples_progress_changes_nothing_but_stderr(short_paper, monkeypatch, capsys):
    scenario = load_scenario(short_paper)
    quiet = build_samples(scenario, rate=RATE, progress=True)  # stderr captured: not a TTY
    assert capsys.readouterr().err == ""
    tty = FakeTerminal()
    monkeypatch.setattr(sys, "stderr", tty)
    shown = build_samples(scenario, rate=RATE, progress=True)
    monkeypatch.undo()
    assert "arm states" in tty.getvalue() and f"0/{4 * 6}" in tty.getvalue()  # arms × samples
    for a, b in zip((*quiet.tau_bias, *quiet.jacobians), (*shown.tau_bias, *shown.jacobians),
                    strict=True):
        assert a.tobytes() == b.tobytes()


def test_a_long_series_is_drawn_by_its_envelope_extremes_and_gaps_kept():
    from allocator.report.plots import envelope

    rng = np.random.default_rng(5)
    t = np.arange(200_001) / 1e4
    y = np.cumsum(rng.normal(size=t.size))
    y[1234:1300] = np.nan  # a gap
    te, ye = envelope(t, y, buckets=500)
    assert te.size <= 2 * 500 + 2 and np.all(np.diff(te) >= 0)
    assert np.nanmin(ye) == np.nanmin(y) and np.nanmax(ye) == np.nanmax(y)
    gap = np.flatnonzero(np.isnan(ye))
    assert gap.size >= 1 and np.all((te[gap] >= t[1234]) & (te[gap] < t[1300]))
    for k in np.flatnonzero(~np.isnan(ye)):  # every point drawn is a sample
        assert y[int(round(te[k] * 1e4))] == ye[k]
    short_t, short_y = envelope(t[:800], y[:800], buckets=500)
    assert short_t is not None and np.array_equal(short_y, y[:800], equal_nan=True)
