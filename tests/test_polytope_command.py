"""`allocator polytope` imports only what it uses (its start-up is most of its cost)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# packages the polytope command never needs: the solver registry's backends (cvxpy,
# clarabel; the warm layer is highspy and daqp), sweeps, the simulator, pyplot's state
UNUSED = ("cvxpy", "clarabel", "dask", "distributed", "mujoco", "matplotlib.pyplot",
          "allocator.solvers.backends", "allocator.solvers.dispatch", "allocator.sweep",
          "allocator.study", "allocator.design")


def _probe(code: str, where: Path, keys: tuple[str, ...]) -> dict[str, list[str]]:
    """Run ``code`` in a fresh interpreter in ``where``; its printed lines ``KEY word …``."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    done = subprocess.run([sys.executable, "-c", code], cwd=where, env=env,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    return {ln.split()[0]: ln.split()[1:] for ln in done.stdout.splitlines()
            if ln.split() and ln.split()[0] in keys}


def test_the_polytope_command_imports_no_package_it_does_not_use(tmp_path):
    out = tmp_path / "p.png"
    code = (
        "import sys\nfrom allocator.cli import main\n"
        f"code = main(['polytope', 'paper_omx4', '--t', '0.5', '--out', {str(out)!r}])\n"
        f"print('UNUSED', *[m for m in {UNUSED!r} if m in sys.modules])\n"
        "print('USED', *[m for m in ('matplotlib.figure', 'scipy.spatial', 'highspy', "
        "'pinocchio') if m in sys.modules])\nsys.exit(code)\n")
    lines = _probe(code, tmp_path, ("UNUSED", "USED"))
    assert lines["UNUSED"] == []
    assert lines["USED"] == ["matplotlib.figure", "scipy.spatial", "highspy", "pinocchio"]
    assert out.stat().st_size > 10_000 and out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_committed_timing_is_of_the_command_as_a_user_runs_it():
    """bench/results/polytope.json: ≥ 3 runs of the console script, with their spread, and
    the exit it printed is the λ* of the same sample.
    """
    import json
    import re

    data = json.loads((ROOT / "bench" / "results" / "polytope.json").read_text())
    wall, cpu = data["command_wall_s"]["command"], data["command_cpu_s"]["command"]
    assert wall["n"] >= 3 and cpu["n"] == wall["n"]
    assert wall["min"] <= wall["q1"] <= wall["median"] <= wall["q3"] <= wall["max"]
    assert "console script" in data["command_how"] and data["load_average"]["before"]
    printed = float(re.search(r"λ\* = ([0-9.]+)", data["command_output"]).group(1))
    assert abs(printed - data["spatial"]["lambda_opt"]) <= 5e-7
    assert abs(data["spatial"]["exit"] - data["spatial"]["lambda_opt"]) <= 1e-8 * printed


def test_a_study_imports_only_the_backends_it_solves_with(tmp_path):
    """The solver registry imports a backend's package on first look-up (`solvers.backends`):
    a study solves on the warm layer (HiGHS, DAQP) and never imports cvxpy or clarabel,
    while listing the installed backends still finds every one.
    """
    code = (
        "import sys\nfrom allocator.cli import main\n"
        f"code = main(['study', 'paper_omx4', '--rate', '2', '--out', {str(tmp_path)!r}])\n"
        "print('AFTER_STUDY', *[m for m in ('cvxpy', 'clarabel') if m in sys.modules])\n"
        "from allocator.solvers import installed_solvers\n"
        "print('LISTED', *installed_solvers())\nsys.exit(code)\n")
    lines = _probe(code, tmp_path, ("AFTER_STUDY", "LISTED"))
    assert lines["AFTER_STUDY"] == []
    assert lines["LISTED"] == ["highs", "clarabel", "daqp", "cvxpy", "casadi"]
