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


def test_the_polytope_command_imports_no_package_it_does_not_use(tmp_path):
    out = tmp_path / "p.png"
    code = (
        "import sys\nfrom allocator.cli import main\n"
        f"code = main(['polytope', 'paper_omx4', '--t', '0.5', '--out', {str(out)!r}])\n"
        f"print('UNUSED', *[m for m in {UNUSED!r} if m in sys.modules])\n"
        "print('USED', *[m for m in ('matplotlib.figure', 'scipy.spatial', 'highspy', "
        "'pinocchio') if m in sys.modules])\nsys.exit(code)\n")
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    done = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    lines = {ln.split()[0]: ln.split()[1:] for ln in done.stdout.splitlines() if ln.strip()}
    assert lines["UNUSED"] == []
    assert lines["USED"] == ["matplotlib.figure", "scipy.spatial", "highspy", "pinocchio"]
    assert out.stat().st_size > 10_000 and out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
