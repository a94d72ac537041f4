"""Every notebook's jupytext .py runs top to bottom without error, on this checkout.

The kernel is a separate process: PYTHONPATH puts this checkout first, and a first
cell checks that ``allocator`` is imported from it, not from an installed copy.
Notebooks slower than a few seconds are marked slow (``python -m pytest -m slow``).
"""

from __future__ import annotations

import os

import pytest

from .problems import ROOT

NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.py"))
SLOW = {"01_reproduce_paper", "03_design", "06_closed_loop"}  # ~18 s, ~50 s, ~2 min
WHERE = ("import pathlib\nimport allocator\n"
         "print('ALLOCATOR_FROM', pathlib.Path(allocator.__file__).resolve())")


@pytest.mark.parametrize("path", [pytest.param(p, marks=pytest.mark.slow) if p.stem in SLOW
                                  else p for p in NOTEBOOKS], ids=[p.stem for p in NOTEBOOKS])
def test_notebook_executes(path, tmp_path, monkeypatch):
    jupytext = pytest.importorskip("jupytext")
    nbclient = pytest.importorskip("nbclient")
    nbformat = pytest.importorskip("nbformat")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(
        [str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])]))
    nb = jupytext.read(path)
    nb.cells.insert(0, nbformat.v4.new_code_cell(WHERE))
    nbclient.NotebookClient(nb, timeout=600, kernel_name="python3",
                            resources={"metadata": {"path": str(path.parent)}}).execute()
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])
              if o.get("output_type") == "error"]
    assert not errors
    printed = "".join(o.get("text", "") for o in nb.cells[0].get("outputs", []))
    assert printed.strip() == f"ALLOCATOR_FROM {ROOT.resolve() / 'allocator' / '__init__.py'}"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_pair_is_in_sync(path):
    """Each .ipynb holds the same cells as its jupytext .py, compared by source only.

    The committed .ipynb carries its outputs (figures); outputs, execution counts and
    cell metadata are not compared. Regenerate with outputs by executing the .py
    (e.g. `jupytext --to ipynb --execute notebooks/<name>.py`).
    """
    jupytext = pytest.importorskip("jupytext")
    paired = path.with_suffix(".ipynb")
    assert paired.is_file(), f"{paired.name} is missing"
    def sources(nb) -> list[tuple[str, str]]:
        return [(c.cell_type, c.source.strip()) for c in nb.cells]

    assert sources(jupytext.read(paired)) == sources(jupytext.read(path))


DRAWS = ("plt.subplots(", "plt.figure(", "plt.show()")  # a cell that makes a figure


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_committed_notebook_shows_every_figure_it_draws(path):
    """What a reader opening the committed .ipynb sees: every code cell that makes a
    matplotlib figure carries it as an image output (executed with the inline backend, not
    one that shows nothing). Re-execute with the inline backend where this fails.
    """
    import json

    cells = json.loads(path.with_suffix(".ipynb").read_text(encoding="utf-8"))["cells"]
    blank = []
    for i, c in enumerate(cells):
        source = "".join(c.get("source", ""))
        if c["cell_type"] == "code" and any(d in source for d in DRAWS):
            if not any("image/png" in o.get("data", {}) for o in c.get("outputs", [])):
                blank.append(f"cell {i}: {source.strip().splitlines()[0][:60]}")
    assert not blank, f"{path.with_suffix('.ipynb').name}: figures missing: {blank}"
