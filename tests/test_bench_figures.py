"""The figures of README.md and bench/README.md are their JSON files' (bench/render.py)."""

from __future__ import annotations

import importlib.util
import json
import shutil
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def load(name: str, path: Path):
    """A bench/ script as a module (bench/ is not a package)."""
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def render():
    return load("bench_render", ROOT / "bench" / "render.py")


def test_every_figure_in_both_readmes_is_its_json(render):
    assert render.differences(ROOT / "bench" / "results") == []


@pytest.mark.parametrize("readme", ["README.md", "bench/README.md"])
def test_both_readmes_carry_figures_and_every_json_is_used(render, readme):
    text = (ROOT / readme).read_text()
    assert len(render.REGION.findall(text)) >= 5
    # no marker left half-open: as many openings as regions
    assert text.count("<!-- bench:") == len(render.REGION.findall(text))


def test_the_bench_readme_draws_on_every_script_run_all_runs(render):
    run_all = load("bench_run_all", ROOT / "bench" / "run_all.py")
    files = {m["file"] for path in render.READMES for m in render.REGION.finditer(path.read_text())}
    for name in files:  # every file a README cites is written by a script run_all runs
        assert (ROOT / "bench" / "results" / f"{name}.json").is_file(), name
        assert any(name in run_all.writes(script) for script in run_all.SCRIPTS), name


@pytest.fixture()
def copy(tmp_path, render):
    """A results directory and a README with two regions, in tmp_path."""
    results = tmp_path / "results"
    results.mkdir()
    (results / "x.json").write_text(json.dumps({"ratio": {"median": 168.04}, "rows": [1, 2.5],
                                                "figures": {"headline": "**168×**"}}))
    readme = tmp_path / "README.md"
    readme.write_text("a <!-- bench:x:ratio.median|.0f -->168<!-- /bench -->× b\n"
                      "c <!-- bench:x:headline -->**168×**<!-- /bench --> d "
                      "<!-- bench:x:rows.1 -->2.5<!-- /bench -->\n")
    return results, readme


def test_the_check_passes_on_agreement_and_fails_on_each_kind_of_drift(render, copy, tmp_path):
    results, readme = copy
    assert render.differences(results, (readme,)) == []
    text = readme.read_text()
    # a figure edited by hand in the README
    readme.write_text(text.replace("168<!--", "25.3<!--"))
    assert len(render.differences(results, (readme,))) == 1
    # the JSON re-measured, the README not regenerated
    readme.write_text(text)
    data = json.loads((results / "x.json").read_text())
    data["ratio"]["median"] = 20.0
    (results / "x.json").write_text(json.dumps(data))
    diffs = render.differences(results, (readme,))
    assert len(diffs) == 1 and "'20'" in diffs[0]
    # rendering repairs it, and then the check passes
    new, problems = render.render(text, results)
    assert problems == [] and "20<!-- /bench -->×" in new
    readme.write_text(new)
    assert render.differences(results, (readme,)) == []
    # a key or a file that does not exist is an error, not a blank
    readme.write_text(new + "<!-- bench:x:nothing -->?<!-- /bench -->\n"
                      "<!-- bench:nofile:a -->?<!-- /bench -->\n")
    diffs = render.differences(results, (readme,))
    assert len(diffs) == 2 and "no 'nothing'" in diffs[0] and "nofile" in diffs[1]


def test_render_rewrites_a_copy_of_the_readmes_to_their_json(render, tmp_path, monkeypatch):
    for path in render.READMES:
        shutil.copy(path, tmp_path / path.relative_to(ROOT).as_posix().replace("/", "_"))
    copies = tuple(tmp_path / p.relative_to(ROOT).as_posix().replace("/", "_")
                   for p in render.READMES)
    monkeypatch.setattr(render, "READMES", copies)
    for c in copies:  # spoil every region
        c.write_text(render.REGION.sub(lambda m: m.group(0).replace(m["text"] + "<!-- /bench",
                                                                    "?<!-- /bench"), c.read_text()))
    assert len(render.differences(ROOT / "bench" / "results", copies)) > 10
    assert render.main(["--results", str(ROOT / "bench" / "results")]) == 0
    assert render.differences(ROOT / "bench" / "results", copies) == []
