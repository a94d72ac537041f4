"""The CLI: `allocator study` writes its three files; bad input is one line and exit 2."""

from __future__ import annotations

import json

import numpy as np

from allocator.cli import main
from allocator.report.files import read_csv

from .problems import PAPER


def test_study_writes_timeseries_summary_and_figure(tmp_path, capsys):
    assert main(["study", str(PAPER), "--out", str(tmp_path), "--rate", "50"]) == 0
    printed = capsys.readouterr().out
    assert "K0" in printed and "K1" in printed
    cols = read_csv(tmp_path / "timeseries.csv")
    arms = ["arm1", "arm2", "arm3", "arm4"]
    for name in ["t", "K0", "K1"] + [f"k0_{a}" for a in arms] + [f"k1_{a}" for a in arms]:
        assert name in cols, name
    assert len(cols["t"]) == 501 and np.isclose(cols["t"][-1], 10.0)
    assert np.allclose(cols["K0"], sum(cols[f"k0_{a}"] for a in arms), atol=1e-12)
    assert np.allclose(cols["K1"], sum(cols[f"k1_{a}"] for a in arms), atol=1e-12)
    summary = json.loads((tmp_path / "summary.json").read_text())
    for name in ("K0", "K1"):
        m = summary["metrics"][name]
        assert set(m) == {"min", "mean", "max", "t_at_min", "infeasible", "unbounded"}
        assert m["infeasible"] == m["unbounded"] == 0
        assert m["min"] == cols[name].min() and m["max"] == cols[name].max()
        # the circle runs twice: its minimum occurs once a cycle, equal to a rounding, and
        # t_at_min is the first sample within 1e-9 (relative) of it, whichever is lower
        tie = cols[name] <= m["min"] + 1e-9 * max(1.0, abs(m["min"]))
        assert m["t_at_min"] == cols["t"][np.flatnonzero(tie)[0]]
        assert m["t_at_min"] < 5.0  # the first cycle's (the circle's period is 5 s)
    png = (tmp_path / "capability.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000
    assert not list(tmp_path.glob(".*.part"))


def test_paper_k0_within_one_percent_of_published(paper_samples):
    """The foundation's acceptance figure: min K0 within 1 % of the paper's 0.9955."""
    from allocator.programs.closed_form import capability_p0

    k0_min = capability_p0(paper_samples).sum(axis=1).min()
    assert abs(k0_min - 0.9955) / 0.9955 < 0.01


def test_bad_scenario_is_one_line_and_exit_2(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(PAPER.read_text().replace("mass = 2.0", "mass = -2.0"))
    out = tmp_path / "out"
    assert main(["study", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "object.mass" in err and "Traceback" not in err
    assert not out.exists()


def test_non_finite_values_come_with_a_status_column():
    from allocator.study import status_columns

    cols = {"K0": np.array([1.0, np.nan, np.inf]), "K1": np.array([1.0, 2.0, 3.0])}
    status = status_columns(cols)
    assert list(status) == ["status_K0"]
    assert status["status_K0"].tolist() == ["ok", "infeasible", "unbounded"]


def test_a_run_with_set_writes_to_a_folder_of_its_own(tmp_path, monkeypatch, capsys):
    """Without --out the plain study writes out/<name>/; one with --set writes elsewhere
    (out/<name>-set-<8 hex>), the same settings to the same folder, other settings to
    another, and the plain run's files are left as they were.
    """
    import hashlib

    monkeypatch.chdir(tmp_path)
    assert main(["study", str(PAPER), "--rate", "5", "--metrics", "K0"]) == 0
    plain = tmp_path / "out" / "paper_omx4" / "summary.json"
    before = plain.read_bytes()
    runs = [["object.mass=2.5"], ["object.mass=2.5"], ["object.mass=3.0"]]
    for settings in runs:
        argv = ["study", str(PAPER), "--rate", "5", "--metrics", "K0"]
        for s in settings:
            argv += ["--set", s]
        assert main(argv) == 0
    capsys.readouterr()
    folders = sorted(p.name for p in (tmp_path / "out").iterdir())
    want = {f"paper_omx4-set-{hashlib.sha256(s[0].encode()).hexdigest()[:8]}" for s in runs}
    assert set(folders) == {"paper_omx4"} | want and len(want) == 2
    assert plain.read_bytes() == before
    heavy = json.loads((tmp_path / "out" / sorted(want)[0] / "summary.json").read_text())
    assert heavy["metrics"]["K0"]["min"] != json.loads(before)["metrics"]["K0"]["min"]


def test_tables_say_which_values_are_claims(tmp_path, capsys):
    """The study table names every method certified at no sample (from summary.json's own
    counts); `solve` names every method that claims but is not certified at its instant,
    with the worst utilisation of its own allocation from its row.
    """
    assert main(["study", str(PAPER), "--rate", "5", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out.splitlines()
    certs = json.loads((tmp_path / "summary.json").read_text())["certificates"]
    never = [m for m, c in certs.items() if c["certified"] == 0]
    assert never and len(never) < len(certs)  # some claims only, some proven
    lines = [ln for ln in out if ln.startswith("never certified: ")]
    assert len(lines) == 1
    assert lines[0].split(": ")[1].split(", ") == never
    assert main(["solve", str(PAPER), "--t", "5.45", "--method", "all"]) == 0
    out = capsys.readouterr().out.splitlines()
    head = out.index(next(ln for ln in out if ln.startswith("method ")))
    rows = [ln.split() for ln in out[head + 1:] if ln and not ln.startswith("not ")][:8]
    claims = {r[0]: r[2] for r in rows if r[4:6] == ["yes", "no"]}
    note = next(ln for ln in out if ln.startswith("not certified here: "))
    assert claims and all(f"{m} (its own allocation loads a joint to {u}×" in note
                          for m, u in claims.items() if float(u) > 1)
    assert all(m not in note for m in {r[0] for r in rows} - set(claims))
