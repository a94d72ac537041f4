"""The README's Python examples run as written and print what the README says they print."""

from __future__ import annotations

import ast
import re

import pytest

from .problems import ROOT


@pytest.mark.slow  # ~19 s: the whole paper study, then the monitor on the paper trajectory
def test_readme_examples_run(monkeypatch, capsys):
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert len(blocks) == 4  # the study, the polytope, the monitor, a sweep
    monkeypatch.chdir(ROOT)
    for block in blocks:
        exec(compile(block, "README.md", "exec"), {})
    lines = [ln for ln in capsys.readouterr().out.splitlines() if not ln.startswith(
        ("Running HiGHS", "Includes third-party"))]  # a banner native code may print
    assert len(lines) == 4, lines
    # 1: K0's summary, "{'min': 0.9898…, 'mean': …, 'max': …, 't_at_min': 0.65}"
    k0 = ast.literal_eval(lines[0])
    assert set(k0) == {"min", "mean", "max", "t_at_min", "infeasible", "unbounded"}
    assert round(k0["min"], 4) == 0.9898 and k0["t_at_min"] == 0.65  # first cycle
    assert k0["min"] < k0["mean"] < k0["max"]
    # 2: the team polytope at one instant: its vertices' shape, and exit = λ* to 1e-8
    shape, exit_is_lambda = lines[1].rsplit(" ", 1)
    assert ast.literal_eval(shape)[1] == 3 and exit_is_lambda == "True"
    # 3: the monitor at t = 5.65 s, K0's minimum: K0, K1, λ*, certified
    K0, K1, lam, certified = lines[2].split()
    assert float(K0) == pytest.approx(k0["min"], rel=1e-12)
    assert float(K1) < float(K0) and float(lam) > 1 and certified == "True"
    # 4: a sweep over the payload: two points, both ok, K1 falls as the mass grows
    counts, k1 = (ast.literal_eval(x) for x in re.fullmatch(r"(\{.*\}) (\[.*\])",
                                                            lines[3]).groups())
    assert counts == {"ok": 2} and len(k1) == 2 and k1[0] > k1[1]
