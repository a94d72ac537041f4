"""Every backend on the same programs: agreement, feasibility, forced failures, errors."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from allocator import programs as pr
from allocator import solvers
from allocator.errors import SolverFailed, SolverNotFound
from allocator.sample import Sample
from allocator.solvers.dispatch import backend, installed_solvers, solve, solve_all

from .problems import (
    infeasible_dual_panda_shaped_sample,
    load_spatial,
    random_sample,
)

PAPER_STEPS = (0, 137, 250, 611, 873)  # five samples of the paper trajectory


@dataclasses.dataclass(frozen=True)
class Tol:
    """What one backend must meet, and how to force it to stop."""

    objective: float = 1e-6  # relative agreement with every other backend
    residual: float = 1e-7  # largest constraint violation [row units: N·m, N]
    iteration_limit: dict = dataclasses.field(default_factory=dict)  # options forcing a stop
    time_limit: bool = True  # stops on a 1e-9 s limit (small dense solvers finish first)
    reported: float | None = 1e-7  # |own objective − value at x|, relative; None: not checked


TOLERANCES = {  # one table for every backend
    "highs": Tol(iteration_limit={"max_iter": 0, "presolve": "off"}),
    "clarabel": Tol(iteration_limit={"max_iter": 1}),
    "daqp": Tol(iteration_limit={"max_iter": 1}, time_limit=False),
    "cvxpy": Tol(iteration_limit={"max_iter": 1}),
    # qpOASES regularises LPs and reports the regularised cost
    "casadi": Tol(iteration_limit={"max_iter": 1}, time_limit=False, reported=None),
}
INFEASIBLE_WORDS = ("infeasib",)  # every backend's raw status for an infeasible LP says so


def moment_box(d: int, t_max: float) -> np.ndarray:
    """A grasp box that limits only the moment, |t| ≤ t_max [N·m]."""
    forces = 2 if d == 3 else 3
    return np.r_[np.full(forces, np.inf), np.full(d - forces, t_max)]


def programs_of(sample: Sample) -> list[pr.Program]:
    beta = pr.rule_beta(sample)
    progs = [pr.build_p2(sample, beta, True), pr.build_p2(sample, beta, False),
             pr.build_p3_lp(sample, False), pr.build_p4(sample), pr.build_p5_lp(sample),
             pr.build_p5_qp(sample), pr.build_p5_qp(sample, limits=False),
             pr.build_p4(sample, grasp_box=moment_box(sample.d, 0.05))]
    if sample.d == 3:
        progs += [pr.build_p3_lp(sample, True, s) for s in (1, -1)]
    normals = -sample.grasp_offsets / np.linalg.norm(sample.grasp_offsets, axis=1)[:, None]
    progs.append(pr.build_p4(sample, friction=pr.Friction(normals, 0.6)))  # SOCP in space
    return progs


def outcomes(program: pr.Program) -> dict[str, object]:
    """Each installed backend's Solution, or its SolverFailed."""
    out: dict[str, object] = {}
    for name in installed_solvers(program.kind):
        try:
            out[name] = solve(program, name)
        except SolverFailed as e:
            out[name] = e
    return out


def check_agreement(program: pr.Program) -> None:
    res = outcomes(program)
    solved = {k: v for k, v in res.items() if not isinstance(v, SolverFailed)}
    failed = {k: v.status for k, v in res.items() if isinstance(v, SolverFailed)}
    assert not (solved and failed), f"{program.name}: solved by {list(solved)}, failed {failed}"
    for name, sol in solved.items():
        assert sol.max_violation() <= TOLERANCES[name].residual, (name, sol.residuals())
        if TOLERANCES[name].reported is not None:
            assert sol.extras["solver_objective"] == pytest.approx(
                sol.objective, rel=TOLERANCES[name].reported, abs=1e-9), name
    values = {k: v.objective for k, v in solved.items()}
    for a in values:
        for b in values:
            tol = max(TOLERANCES[a].objective, TOLERANCES[b].objective)
            # relative, with a floor of 1: capabilities are O(1), and λ* = 0 is common
            assert abs(values[a] - values[b]) <= tol * max(1.0, abs(values[a]),
                                                           abs(values[b])), (program.name, values)


def test_backends_registered():
    assert set(installed_solvers()) <= set(solvers.INSTALL)
    assert set(TOLERANCES) >= set(installed_solvers())
    assert installed_solvers("SOCP") == [n for n in installed_solvers()
                                         if "SOCP" in solvers.BACKENDS[n].kinds]


@pytest.mark.parametrize("step", PAPER_STEPS)
def test_backends_agree_on_paper_samples(paper_samples, step):
    for program in programs_of(paper_samples[step]):
        check_agreement(program)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31 - 1), n_arms=st.integers(1, 4), d=st.sampled_from([3, 6]))
def test_backends_agree_on_random_instances(seed, n_arms, d):
    for program in programs_of(random_sample(seed, n_arms, d)):
        check_agreement(program)


@pytest.mark.parametrize("name", installed_solvers("SOCP"))
def test_socp_cone_is_active_and_met(name):
    s = random_sample(3, 3, 6)
    normals = np.random.default_rng(1).normal(size=(3, 3))
    free, cone = solve(pr.build_p4(s), name), solve(pr.build_p4(s, friction=pr.Friction(normals,
                                                                                        0.3)), name)
    assert cone.program.kind == "SOCP"
    assert cone.objective < free.objective - 1e-6  # the cones bind
    assert cone.residuals().cones <= TOLERANCES[name].residual


def test_solution_fields(paper_samples):
    sol = solve(pr.build_p4(paper_samples[0]), "highs")
    assert sol.found and sol.solver == "highs" and sol.status == "Optimal"
    assert sol.build_time >= 0 and sol.solve_time >= 0 and "iterations" in sol.extras
    h, lam = sol.part("h"), sol.part("lam")
    assert h.shape == (4, 3) and float(lam) == pytest.approx(sol.objective)


def test_casadi_plugins_agree(paper_samples):
    pytest.importorskip("casadi")
    prog = pr.build_p5_lp(paper_samples[0])
    a, b = solve(prog, "casadi", plugin="qpoases"), solve(prog, "casadi", plugin="highs")
    assert a.objective == pytest.approx(b.objective, rel=1e-6)
    assert a.extras["plugin"] == "qpoases" and b.extras["plugin"] == "highs"


def test_casadi_solves_a_good_program_after_a_failing_one_of_the_same_shape():
    """A qpOASES failure does not leak into the next program (no solver shared between calls).

    The infeasible P2 has the shape of dual_panda_box's P2 (2 arms, 7 + 7 joints, d = 6);
    with one solver per shape kept for the process, every later solve of that shape
    failed ("Abnormal termination due to TQ factorisation", then "Unable to perform
    homotopy as previous QP is not solved").
    """
    pytest.importorskip("casadi")
    from allocator.arms.states import build_samples

    bad = pr.build_p2(infeasible_dual_panda_shaped_sample())
    samples = build_samples(load_spatial("dual_panda_box"), rate=2.0)
    good = [pr.build_p2(samples[k]) for k in range(len(samples))]
    assert all((g.n, g.b_eq.size, g.b_ub.size) == (bad.n, bad.b_eq.size, bad.b_ub.size)
               for g in good)
    with pytest.raises(SolverFailed):
        solve(bad, "highs")  # infeasible for the reference too
    for _ in range(2):
        with pytest.raises(SolverFailed):
            solve(bad, "casadi")
        for g in good:
            ref = solve(g, "highs").objective
            assert solve(g, "casadi").objective == pytest.approx(ref, rel=1e-7, abs=1e-9)


def test_casadi_result_does_not_depend_on_the_previous_program():
    """Solving A, B, A gives A's value both times, and each equals a fresh process's value."""
    pytest.importorskip("casadi")
    a, b = pr.build_p4(random_sample(21, 3, 6)), pr.build_p4(random_sample(23, 3, 6))
    assert (a.n, a.b_ub.size) == (b.n, b.b_ub.size)
    first, _, again = (solve(p, "casadi") for p in (a, b, a))
    ref = solve(a, "highs").objective
    assert first.objective == pytest.approx(ref, rel=1e-7)
    assert again.objective == pytest.approx(ref, rel=1e-7)
    np.testing.assert_allclose(again.x, first.x, atol=1e-9)


# --- forced failures ------------------------------------------------------------------


@pytest.fixture
def infeasible_p0(paper_samples):
    s = paper_samples[0]
    return pr.build_p0(dataclasses.replace(s, tau_bias=(s.tau_bias[0] + [2.0, 0, 0],
                                                        *s.tau_bias[1:])), 0)


@pytest.mark.parametrize("name", installed_solvers("LP"))
def test_infeasible_raises_with_raw_status(infeasible_p0, name):
    with pytest.raises(SolverFailed) as err:
        solve(infeasible_p0, name)
    assert err.value.solver == name and err.value.program is infeasible_p0
    assert any(w in err.value.status.lower() for w in INFEASIBLE_WORDS), err.value.status


@pytest.mark.parametrize("name", installed_solvers())
@pytest.mark.parametrize("build", [pr.build_p4, pr.build_p5_qp])
def test_iteration_limit_raises(paper_samples, name, build):
    prog = build(paper_samples[0])
    with pytest.raises(SolverFailed) as err:
        solve(prog, name, **TOLERANCES[name].iteration_limit)
    assert err.value.status and err.value.status.lower() not in ("optimal", "solved")
    assert solve(prog, name).found  # the same program solves without the limit


@pytest.mark.parametrize("name", [n for n in installed_solvers() if TOLERANCES[n].time_limit])
def test_time_limit_raises(paper_samples, name):
    opts = {"presolve": "off"} if name == "highs" else {}
    with pytest.raises(SolverFailed):
        solve(pr.build_p4(paper_samples[0]), name, time_limit=1e-9, **opts)


def test_unknown_solver_lists_installed(paper_samples):
    with pytest.raises(SolverNotFound) as err:
        solve(pr.build_p4(paper_samples[0]), "no_such_solver")
    assert err.value.installed == installed_solvers()
    assert all(name in str(err.value) for name in installed_solvers())


def test_missing_solver_names_package(monkeypatch, paper_samples):
    monkeypatch.delitem(solvers.BACKENDS, "daqp")
    with pytest.raises(SolverNotFound) as err:
        solve(pr.build_p4(paper_samples[0]), "daqp")
    assert "pip install daqp" in str(err.value) and "daqp" not in err.value.installed


def test_backend_refuses_a_class_it_cannot_solve():
    s = random_sample(0, 2, 6)
    prog = pr.build_p4(s, friction=pr.Friction(np.eye(3)[:2], 0.5))
    assert prog.kind == "SOCP"
    with pytest.raises(SolverNotFound) as err:
        solve(prog, "highs")
    assert err.value.installed == installed_solvers("SOCP") and "SOCP" in str(err.value)
    assert backend("clarabel", "SOCP").name == "clarabel"


def test_solve_all_uses_every_capable_backend(paper_samples):
    sols = solve_all(pr.build_p5_qp(paper_samples[0]))
    assert list(sols) == installed_solvers("QP")
