"""The README's Python examples run as written."""

from __future__ import annotations

import re

from .problems import ROOT


def test_readme_examples_run(monkeypatch, capsys):
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert len(blocks) >= 2
    monkeypatch.chdir(ROOT)
    for block in blocks:
        exec(compile(block, "README.md", "exec"), {})
    out = capsys.readouterr().out
    assert "'min': 0.98" in out  # the first example prints K0's summary
