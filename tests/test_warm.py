"""The warm LP layer (`allocator.solvers.warm`): outcomes, values, duals and its one policy.

Checked against closed forms, against scipy's HiGHS on the same LPs (an independent
front end), between the two engines, and with a DAQP that reports false optima (its
answers must be checked: every bound and every row).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import linprog

from allocator.errors import SolverNotFound
from allocator.solvers.warm import (
    FAILED,
    FEAS_TOL,
    INFEASIBLE,
    OPTIMAL,
    UNBOUNDED,
    X_SUSPECT,
    DaqpEngine,
    HighsEngine,
    LPArrays,
    make_engine,
    outcome_names,
    solve_rows,
)

BACKENDS = ("daqp", "highs")
TOL = {"value": 1e-8, "dual": 1e-6}  # against closed forms / scipy, relative to max(1, |v|)


def three_cases() -> LPArrays:
    """Three LPs: max x0 + x1 s.t. x ≥ 0 and each instance's rows.

    (0) x0 + 2 x1 ≤ 4, x1 ≤ 1: 4 at (4, 0); (1) x ≤ 1, x0 + 2 x1 ≥ 5: infeasible
    (x0 + 2 x1 ≤ 3); (2) x0 − x1 ≤ 1: unbounded.
    """
    d = LPArrays(2, 1, size=3, maximise=True)
    d.f[:] = -1.0
    d.A[:2, 0] = [1.0, 2.0]
    d.A[2, 0] = [1.0, -1.0]
    d.bl[:, :2] = 0.0
    d.bu[0, 1], d.bu[0, 2] = 1.0, 4.0
    d.bu[1, :2], d.bl[1, 2] = 1.0, 5.0
    d.bu[2, 2] = 1.0
    return d


@pytest.mark.parametrize("backend", BACKENDS)
def test_each_outcome_and_its_value(backend):
    eng = make_engine(three_cases(), backend)
    x, value, code = solve_rows(eng)
    np.testing.assert_array_equal(code, [OPTIMAL, INFEASIBLE, UNBOUNDED])
    assert list(outcome_names(code)) == ["optimal", "infeasible", "unbounded"]
    assert value[0] == pytest.approx(4.0, abs=TOL["value"]) and np.isnan(value[1])
    assert value[2] == np.inf  # an unbounded maximisation
    np.testing.assert_allclose(x[0], [4.0, 0.0], atol=1e-8)
    assert np.isnan(x[1:]).all()


@pytest.mark.parametrize("backend", BACKENDS)
def test_an_unbounded_minimisation_is_minus_inf(backend):
    d = LPArrays(2, 1)  # min −x0 s.t. x0 − x1 ≤ 1, x ≥ 0
    d.f[:] = [-1.0, 0.0]
    d.A[0, 0] = [1.0, -1.0]
    d.bl[0, :2], d.bu[0, 2] = 0.0, 1.0
    eng = make_engine(d, backend)
    assert eng.solve() == "unbounded" and eng.value == -np.inf and eng.code == UNBOUNDED


@pytest.mark.parametrize("backend", BACKENDS)
def test_infeasible_and_dual_infeasible_is_infeasible(backend):
    """Minimising −x0 with x0 free and rows x1 = 1, x1 = 2: both primal and dual infeasible."""
    d = LPArrays(2, 2)
    d.f[:] = [-1.0, 0.0]
    d.A[0, :, 1] = 1.0
    d.bl[0, 2:] = d.bu[0, 2:] = [1.0, 2.0]
    d.equalities(slice(0, 2))
    assert make_engine(d, backend).solve() == "infeasible"


def random_lp(rng, n=6, m=5, size=12) -> LPArrays:
    """Bounded feasible LPs (x in a box, rows around a feasible point), slowly varying."""
    d = LPArrays(n, m, size=size, maximise=True)
    d.f[:] = -rng.uniform(0.2, 1.0, n)
    A0 = rng.normal(size=(m, n))
    x0 = rng.uniform(0.1, 0.9, n)
    for k in range(size):
        d.A[k] = A0 + 0.05 * k * rng.normal(size=(m, n))
        r = d.A[k] @ x0
        d.bl[k, n:] = r - rng.uniform(0.1, 1.0, m)
        d.bu[k, n:] = r + rng.uniform(0.1, 1.0, m)
    d.bl[:, :n], d.bu[:, :n] = 0.0, 1.0
    return d


def scipy_answer(d: LPArrays, k: int) -> tuple[float, np.ndarray]:
    """(−min fᵀx, row duals) by scipy's HiGHS on the same LP, rows as two one-sided sets."""
    n = d.n
    A, lo, hi = d.A[k], d.bl[k, n:], d.bu[k, n:]
    res = linprog(d.f, A_ub=np.vstack([A, -A]), b_ub=np.concatenate([hi, -lo]),
                  bounds=list(zip(d.bl[k, :n], d.bu[k, :n], strict=True)), method="highs")
    assert res.status == 0
    m = A.shape[0]
    y = res.ineqlin.marginals[:m] - res.ineqlin.marginals[m:]  # d(min)/d(row bound)
    return -res.fun, y


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_warm_sequence_equals_scipy_value_and_duals(backend, seed):
    d = random_lp(np.random.default_rng(seed))
    eng = make_engine(d, backend)
    for k in range(d.size):
        assert eng.solve(k) == "optimal"
        value, y = scipy_answer(d, k)
        assert eng.value == pytest.approx(value, rel=TOL["value"], abs=TOL["value"])
        assert eng.admits(eng.x, k)
        # the row multipliers: f − Aᵀy are the reduced costs, and y is scipy's sensitivity
        np.testing.assert_allclose(eng.y, y, atol=TOL["dual"] * max(1.0, np.abs(y).max()))
    assert eng.fallbacks == 0  # every warm answer was a point of its LP


def test_admits_checks_every_bound_and_every_row():
    d = random_lp(np.random.default_rng(4), size=1)
    eng = HighsEngine(d)
    assert eng.solve() == "optimal"
    x = eng.x.copy()
    assert eng.admits(x)
    j = int(np.argmax(x))  # push one variable past its upper bound 1
    bad = x.copy()
    bad[j] = 1.0 + 1e-4
    assert not eng.admits(bad)
    tiny = x.copy()
    tiny[j] = min(x[j], 1.0) + 0.5 * FEAS_TOL  # inside the tolerance
    assert eng.admits(tiny)
    for v in (np.nan, X_SUSPECT * 10):
        odd = x.copy()
        odd[0] = v
        assert not eng.admits(odd)


def test_admits_checks_the_rows_too():
    """Inside every bound but 5e-4 over row 0 (x0 + 2 x1 ≤ 4): not a point of the LP."""
    eng = HighsEngine(three_cases())
    assert eng.admits(np.array([4.0, 0.0]))
    assert eng.admits(np.array([4.0, 0.25 * FEAS_TOL]))  # within the row's tolerance
    assert not eng.admits(np.array([4.0, 1e-3]))
    assert not eng.admits(np.array([4.0, 2e-5]))  # 1e-5 relative: a tolerance of 1e-2 is wrong


class FalseOptimum:
    """A DAQP model that reports an optimum (flag 1) at a given point, whatever the LP."""

    def __init__(self, x: np.ndarray, m: int) -> None:
        self.x, self.m = x, m

    def update(self, **data):
        """Ignore the new data."""

    def solve(self):
        """The fixed point, flagged optimal."""
        return self.x.copy(), 0.0, 1, {"iterations": 1, "lam": np.zeros(self.x.size + self.m)}


def _false_daqp(d: LPArrays, x: np.ndarray) -> DaqpEngine:
    eng = DaqpEngine(d)
    eng.solve(0)  # set up
    eng._model = FalseOptimum(x, d.m)
    return eng


def test_a_false_optimum_outside_a_bound_is_settled_by_highs():
    d = three_cases()
    x = np.array([4.0, 1e-4])  # every bound holds; x0 + 2 x1 = 4.0002 breaks row 0 by 5e-5
    eng = _false_daqp(d, np.array([4.0 + 1e-3, -1e-4]))  # x1 < 0: a bound broken by 1e-4
    assert eng.solve(0) == "optimal" and eng.fallbacks == 1
    assert eng.value == pytest.approx(4.0, abs=1e-9)
    eng = _false_daqp(d, x)
    assert eng.solve(0) == "optimal" and eng.fallbacks == 1  # the row part of the check
    np.testing.assert_allclose(eng.x, [4.0, 0.0], atol=1e-9)


def test_a_false_optimum_of_an_infeasible_or_unbounded_lp_is_settled():
    d = three_cases()
    eng = _false_daqp(d, np.array([1.0, 1.0]))  # within the box of LP 1, its row broken
    assert eng.solve(1) == "infeasible" and np.isnan(eng.value)
    eng = _false_daqp(d, np.array([1e12, 1e12 - 1.0]))  # DAQP's "optimum at infinity"
    assert eng.solve(2) == "unbounded" and eng.value == np.inf


def test_daqp_on_a_real_trajectory_needs_no_fallback(paper_samples):
    """DAQP's own answers are points of their LPs to FEAS_TOL (its primal tolerance 1e-9)."""
    from allocator.fast.lp import P4Data, P5Data
    from allocator.fast.stacked import stack, team_of

    idx = np.arange(0, len(paper_samples), 20)
    st = stack(paper_samples).rows(slice(None))
    team = team_of(paper_samples)
    for D in (P4Data, P5Data):
        data = D(team, len(paper_samples))
        data.fill(st)
        daqp_eng, highs_eng = DaqpEngine(data), HighsEngine(data)
        for k in idx:
            assert daqp_eng.solve(int(k)) == "optimal" == highs_eng.solve(int(k))
            assert daqp_eng.value == pytest.approx(highs_eng.value, rel=1e-8)
        assert daqp_eng.fallbacks == 0, D.name


def test_solve_rows_writes_into_given_outputs_and_skips():
    d = three_cases()
    x, value = np.zeros((5, 2)), np.zeros(5)
    code = np.zeros(5, np.int8)
    solve_rows(make_engine(d, "daqp"), 3, start=2, skip=np.array([False, True, False]),
               x=x, value=value, code=code)
    np.testing.assert_array_equal(code, [0, 0, OPTIMAL, FAILED, UNBOUNDED])
    assert value[2] == pytest.approx(4.0) and np.isnan(value[3]) and value[4] == np.inf
    assert (x[:2] == 0).all() and np.isnan(x[3]).all()


def test_engine_choice():
    small = three_cases()
    assert make_engine(small).backend == "daqp"  # dense is cheaper for small programs
    big = LPArrays(400, 300)
    big.A[0] = np.eye(300, 400)
    assert make_engine(big).backend == "highs"
    with pytest.raises(SolverNotFound, match="daqp"):
        make_engine(small, "simplex")


def test_the_loop_over_instances_checks_every_answer_too():
    """`solve_rows` checks the warm answers all at once: a false optimum is still settled."""
    eng = _false_daqp(three_cases(), np.array([4.0, 1e-4]))  # breaks row 0 by 5e-5 only
    x, value, code = solve_rows(eng)
    np.testing.assert_array_equal(code, [OPTIMAL, INFEASIBLE, UNBOUNDED])
    assert value[0] == pytest.approx(4.0, abs=1e-9) and value[2] == np.inf
    np.testing.assert_allclose(x[0], [4.0, 0.0], atol=1e-9)
    assert eng.fallbacks == 3  # the false optimum, then the infeasible and unbounded LPs


def test_the_one_instance_check_is_the_stacked_check():
    """`WarmEngine.admits` (buffers, one matvec) and `points_of` give the same verdict."""
    from allocator.solvers.warm import points_of

    rng = np.random.default_rng(7)
    d = random_lp(rng, size=4)
    eng = DaqpEngine(d)
    verdicts = set()
    for trial in range(400):
        k = trial % d.size
        assert eng.solve(k) == "optimal"
        x = eng.x.copy()
        scale = 10.0 ** rng.uniform(-9, -2)  # from inside the tolerance to far outside
        x += scale * rng.normal(size=x.size) * (rng.random(x.size) < 0.5)
        if trial % 50 == 7:
            x[rng.integers(x.size)] = rng.choice([np.nan, np.inf, -np.inf, 2 * X_SUSPECT])
        exact = bool(points_of(x[None], d.A[k:k + 1], d.bl[k:k + 1], d.bu[k:k + 1])[0])
        assert eng.admits(x, k) == exact, (trial, x)
        np.copyto(eng.x, x)  # the engine's own buffer: the solve's path
        assert eng.admits(eng.x, k) == exact
        verdicts.add(exact)
    assert verdicts == {True, False}  # both verdicts were exercised


@pytest.mark.parametrize("bad", ["bound", "row", "nan", "huge"])
def test_a_planted_false_optimum_is_caught_on_the_one_instance_path(bad):
    """`WarmEngine.solve` (the monitor's and every single solve's path) checks each answer."""
    d = three_cases()
    x = {"bound": [4.0 + 1e-3, -1e-4], "row": [4.0, 1e-4], "nan": [np.nan, 0.0],
         "huge": [2 * X_SUSPECT, 0.0]}[bad]
    eng = _false_daqp(d, np.array(x))
    assert eng.solve(0) == "optimal" and eng.fallbacks == 1  # settled by the cold HiGHS
    np.testing.assert_allclose(eng.x, [4.0, 0.0], atol=1e-9)
    assert eng.value == pytest.approx(4.0, abs=1e-9)
    eng._model = FalseOptimum(np.array([4.0, 0.0]), d.m)  # a true optimum is kept
    assert eng.solve(0) == "optimal" and eng.fallbacks == 1


class CountingHighs(HighsEngine):
    """A HiGHS engine that counts the calls that change its model."""

    def __init__(self, data):
        super().__init__(data)
        self.calls: dict[str, int] = {}
        self._h = _Spy(self._h, self.calls)


class _Spy:
    """Forwards to a ``highspy.Highs``, counting each method fetched."""

    def __init__(self, h, calls):
        self._h, self._calls = h, calls

    def __getattr__(self, name):
        self._calls[name] = self._calls.get(name, 0) + 1
        return getattr(self._h, name)


def _fresh_value(d: LPArrays, k: int) -> float:
    eng = HighsEngine(d)
    assert eng.solve(k) == "optimal"
    return eng.value


@pytest.mark.parametrize("change", ["cost", "col_bounds", "row_bounds", "few_coeffs",
                                    "many_coeffs"])
def test_highs_is_changed_in_place_and_agrees_with_a_fresh_model(change):
    """Each kind of change reaches HiGHS (values equal a fresh model's); few are passed whole."""
    rng = np.random.default_rng(11)
    base = random_lp(rng, n=8, m=6, size=1)
    size = 6
    d = LPArrays(8, 6, size=size, maximise=True)
    d.A[:] = base.A[0]
    d.bl[:], d.bu[:] = base.bl[0], base.bu[0]
    d.f[:] = base.f
    eng = CountingHighs(d)
    for k in range(size):
        if k:
            if change == "cost":
                d.f[:] = -rng.uniform(0.2, 1.0, d.n)
            elif change == "col_bounds":
                d.bu[k, :d.n] = rng.uniform(0.5, 1.0, d.n)
            elif change == "row_bounds":
                d.bu[k, d.n:] += rng.uniform(0.0, 0.3, d.m)
            elif change == "few_coeffs":
                d.A[k, rng.integers(d.m), rng.integers(d.n)] *= 1.1
            else:
                d.A[k] *= 1.0 + 0.01 * rng.normal(size=d.A[k].shape)
                d.bl[k, d.n:] = np.minimum(d.bl[k, d.n:], d.A[k] @ np.full(d.n, 0.5) - 0.1)
                d.bu[k, d.n:] = np.maximum(d.bu[k, d.n:], d.A[k] @ np.full(d.n, 0.5) + 0.1)
        assert eng.solve(k) == "optimal"
        assert eng.value == pytest.approx(_fresh_value(d, k), rel=1e-9, abs=1e-9)
        value, _ = scipy_answer(d, k)
        assert eng.value == pytest.approx(value, rel=1e-8, abs=1e-8)
    passes = eng.calls.get("passModel", 0)
    if change == "many_coeffs":
        assert passes == size  # every entry changed: the model passed whole each time
    else:
        assert passes == 1  # only the first; the rest changed in place
        key = {"cost": "changeColsCost", "col_bounds": "changeColsBounds",
               "row_bounds": "changeRowsBounds", "few_coeffs": "changeCoeff"}[change]
        assert eng.calls.get(key, 0) >= size - 1
    assert eng.fallbacks == 0


def test_highs_in_place_after_bad_numbers_recovers():
    """A NaN entry or bound is ``failed`` (never a number); the next clean instance is right."""
    d = random_lp(np.random.default_rng(12), size=4)
    d.A[1, 2, 3] = np.nan
    d.bu[2, d.n + 1] = np.nan
    eng = HighsEngine(d)
    outcomes = [eng.solve(k) for k in range(4)]
    assert outcomes == ["optimal", "failed", "failed", "optimal"]
    assert eng.value == pytest.approx(scipy_answer(d, 3)[0], rel=1e-9)
