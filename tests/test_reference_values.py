"""The bundled studies' numbers against those of commit 5ba84f9, stored in tests/data.

Every column of the whole study that is a function of the task alone (each method's value,
the per-arm k of P0 and P1, P7's λ of each failure mode, and each certificate's verdict) at
10 Hz on the four bundled scenarios, as 5ba84f9 computed them
(``tests/data/reference_5ba84f9.npz``, keys ``<scenario>/<column>``). A refactor of the
programs or the engines must leave them where they were.

Left out: utilisations and residuals, which belong to an allocation, and an LP's optimal
allocation need not be unique (two solvers, or two versions of one, may return different
vertices of the same optimal face).

Tolerance: 1e-9 relative, and 1e-9 absolute for the global searches (P3′ certifies its
value to a gap of 1e-9 on Σk, `allocator.methods.consistent.GAP`). The verdicts are
compared exactly: on these samples every certified quantity lies at least ~1e-5 from its
threshold.
"""

from __future__ import annotations

import numpy as np
import pytest

from allocator import load_scenario, run_study

from .problems import PROBLEMS, ROOT

REFERENCE = ROOT / "tests" / "data" / "reference_5ba84f9.npz"
RATE = 10.0  # [Hz]
SCENARIOS = ("paper_omx4", "paper_omx4_line", "dual_panda_box", "tri_panda_tray")
REL = ABS = 1e-9


@pytest.fixture(scope="module")
def reference() -> dict[str, dict[str, np.ndarray]]:
    with np.load(REFERENCE) as data:
        out: dict[str, dict[str, np.ndarray]] = {}
        for key in data.files:
            scenario, column = key.split("/", 1)
            out.setdefault(scenario, {})[column] = data[key]
    return out


def test_the_reference_covers_every_bundled_scenario(reference):
    assert set(reference) == set(SCENARIOS)
    for scenario, cols in reference.items():
        assert {"t", "K0", "K1", "lambda_opt", "u_opt", "K_beta_consistent"} <= set(cols), \
            scenario
        assert any(c.startswith("lambda_release_") for c in cols), scenario


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_study_equals_the_reference(scenario, reference):
    want = reference[scenario]
    got = run_study(load_scenario(PROBLEMS / f"{scenario}.toml"), rate=RATE)
    np.testing.assert_array_equal(got.t, want["t"])
    missing = set(want) - set(got.columns) - {"t"}
    assert not missing, f"{scenario}: columns gone: {sorted(missing)}"
    for column, values in want.items():
        if column == "t":
            continue
        have = np.asarray(got.columns[column], float)
        if column.startswith("certified_"):
            np.testing.assert_array_equal(have, values, err_msg=f"{scenario}: {column}")
        else:
            np.testing.assert_allclose(have, values, rtol=REL, atol=ABS,
                                       err_msg=f"{scenario}: {column}")
