"""The team's wrench polytope: λ* is the task ray's exit, pycapacity agrees, LPs agree."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import linprog

from allocator.errors import Infeasible
from allocator.methods.registry import LP_METHODS, evaluate, series
from allocator.programs.polytope import (
    Polytope,
    arm_polytope,
    coordinate_section,
    from_halfspaces,
    minkowski_sum,
    team_polytope,
)
from allocator.sample import Sample
from allocator.spatial import grasp_matrix, net_wrench

from .problems import PAPER


@pytest.fixture(scope="module")
def paper_coarse(paper_scenario):
    from allocator.arms.states import build_samples

    return build_samples(paper_scenario, rate=2.0)  # 21 samples over the two cycles


def random_sample(rng: np.random.Generator, d: int, joints: tuple[int, ...]) -> Sample:
    """A team whose arms can hold themselves (|τ'| < τ_max) with a task h_o^d."""
    jac = tuple(rng.normal(size=(d, n)) for n in joints)
    tau_max = tuple(rng.uniform(1.0, 3.0, size=n) for n in joints)
    bias = tuple(rng.uniform(-0.6, 0.6, size=n) * tm for n, tm in zip(joints, tau_max,
                                                                        strict=True))
    return Sample(wrench_object=rng.normal(size=d), grasp_offsets=rng.normal(scale=0.2,
                                                                             size=(len(joints), 3)),
                  jacobians=jac, tau_bias=bias, tau_max=tau_max, t=0.0)


def support_lp(sample: Sample, c: np.ndarray) -> float:
    """The support function of T, max c·Σ G_i h_i over |τ'_i + J_iᵀ h_i| ≤ τ_max,i (HiGHS)."""
    d, N = sample.d, sample.n_arms
    obj = np.concatenate([grasp_matrix(r, d).T @ c for r in sample.grasp_offsets])
    A, b = [], []
    for i, (J, tb, tm) in enumerate(zip(sample.jacobians, sample.tau_bias, sample.tau_max,
                                        strict=True)):
        block = np.zeros((J.shape[1], N * d))
        block[:, i * d:(i + 1) * d] = J.T
        A += [block, -block]
        b += [tm - tb, tm + tb]
    res = linprog(-obj, A_ub=np.vstack(A), b_ub=np.concatenate(b),
                  bounds=[(None, None)] * (N * d), method="highs")
    assert res.status == 0
    return -res.fun


def support(p: Polytope, c: np.ndarray) -> float:
    return float((p.vertices @ c).max())


def test_lambda_star_is_the_ray_exit_on_the_paper_trajectory(paper_coarse):
    for k in range(len(paper_coarse)):
        s = paper_coarse[k]
        lam = evaluate(s, "lambda_opt").value
        assert team_polytope(s).exit_scale == pytest.approx(lam, abs=1e-8, rel=1e-8)


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("joints", [(3, 3, 3), (4, 3), (3, 5, 4)])
def test_lambda_star_is_the_ray_exit_on_random_planar_teams(seed, joints):
    s = random_sample(np.random.default_rng(seed), 3, joints)
    tp = team_polytope(s)
    assert tp.exit_scale == pytest.approx(evaluate(s, "lambda_opt").value, rel=1e-8, abs=1e-8)
    assert tp.team.contains(tp.exit_point, tol=1e-9)
    assert not tp.team.contains((1 + 1e-6) * tp.exit_point, tol=0.0)


@pytest.mark.parametrize("seed", range(4))
def test_facets_and_vertices_agree_with_the_support_function_lp(seed):
    """Σ_i of each arm's support = the team's = an LP over every h_i, in random directions."""
    rng = np.random.default_rng(100 + seed)
    s = random_sample(rng, 3, (3, 4, 3))
    tp = team_polytope(s)
    for c in rng.normal(size=(20, 3)):
        exact = support_lp(s, c)
        assert support(tp.team, c) == pytest.approx(exact, rel=1e-9, abs=1e-9)
        assert sum(support(a, c) for a in tp.arms) == pytest.approx(exact, rel=1e-9, abs=1e-9)
    # every vertex satisfies every facet, and each facet holds at least d vertices
    slack = tp.team.b[None, :] - tp.team.vertices @ tp.team.A.T
    assert slack.min() > -1e-9
    assert np.all((np.abs(slack) < 1e-9).sum(axis=0) >= 3)


def test_square_jacobian_gives_a_parallelepiped_with_the_box_corners_as_torques():
    rng = np.random.default_rng(7)
    J, tm = rng.normal(size=(3, 3)), np.array([1.0, 2.0, 0.5])
    bias = np.array([0.2, -0.3, 0.1])
    p = arm_polytope(J, bias, tm)
    assert p.vertices.shape == (8, 3) and p.A.shape == (6, 3)
    tau = bias + p.vertices @ J  # τ = τ' + Jᵀ h at each vertex
    assert np.allclose(np.abs(tau), tm, atol=1e-12)


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("joints", [(3, 3), (4, 5)])
def test_two_arms_at_a_common_point_match_pycapacity_force_polytope_sum(seed, joints):
    robot = pytest.importorskip("pycapacity.robot")
    rng = np.random.default_rng(seed)
    J1, J2 = (rng.normal(size=(3, n)) for n in joints)
    m1, m2 = (rng.uniform(1, 3, size=n) for n in joints)
    b1, b2 = rng.uniform(-0.5, 0.5, size=joints[0]), rng.uniform(-0.5, 0.5, size=joints[1])
    ours = minkowski_sum([arm_polytope(J1, b1, m1), arm_polytope(J2, b2, m2)])
    theirs = robot.force_polytope_sum(J1, J2, m1, -m1, m2, -m2, b1, b2)
    V = np.asarray(theirs.vertices).T
    # the same vertex sets (pycapacity rounds its torque vertices to 1e-7 and joggles)
    dist = np.linalg.norm(ours.vertices[:, None] - V[None], axis=2)
    assert dist.min(axis=1).max() < 1e-5 and dist.min(axis=0).max() < 1e-5
    assert ours.contains(V, tol=1e-5).all()


def test_every_certified_allocation_lies_inside(paper_coarse):
    certs = series(paper_coarse, methods=LP_METHODS)
    checked = 0
    for k in range(len(paper_coarse)):
        s = paper_coarse[k]
        tp = team_polytope(s)
        for m, c in certs.items():
            if not c.certified[k]:
                continue
            h = c.wrenches[k]
            w = net_wrench(s.grasp_offsets, h)
            assert tp.team.contains(w, tol=1e-7), (m, k)
            for a, r_i, h_i in zip(tp.arms, s.grasp_offsets, h, strict=True):
                assert a.contains(grasp_matrix(r_i, 3) @ h_i, tol=1e-7), (m, k)
            checked += 1
    assert checked >= len(paper_coarse)  # λ* and u* at least, wherever feasible


def test_coordinate_section_matches_the_lp_with_the_other_coordinates_fixed(paper_coarse):
    s = paper_coarse[3]
    tp = team_polytope(s)
    sl = coordinate_section(tp.team, (0, 1))  # forces at zero moment
    for ang in np.linspace(0, 2 * np.pi, 9)[:-1]:
        c = np.array([np.cos(ang), np.sin(ang)])
        # LP: max c·f s.t. (f, 0) ∈ T, i.e. the moment row of Σ G_i h_i is zero
        d, N = 3, s.n_arms
        G = np.hstack([grasp_matrix(r, d) for r in s.grasp_offsets])
        T = np.zeros((0, N * d))
        b = []
        for i, (J, tb, tm) in enumerate(zip(s.jacobians, s.tau_bias, s.tau_max, strict=True)):
            block = np.zeros((J.shape[1], N * d))
            block[:, i * d:(i + 1) * d] = J.T
            T = np.vstack([T, block, -block])
            b += [tm - tb, tm + tb]
        res = linprog(-(c @ G[:2]), A_ub=T, b_ub=np.concatenate(b), A_eq=G[2:], b_eq=[0.0],
                      bounds=[(None, None)] * (N * d), method="highs")
        assert support(sl, c) == pytest.approx(-res.fun, rel=1e-9)


def test_an_arm_that_cannot_hold_itself_has_no_polytope():
    J = np.eye(3)
    with pytest.raises(Infeasible):
        arm_polytope(np.hstack([J, J[:, :1]]), np.array([2.0, 0, 0, -2.0]), np.ones(4))
    with pytest.raises(Infeasible, match="singular"):
        arm_polytope(np.diag([1.0, 1.0, 0.0]), np.zeros(3), np.ones(3))
    with pytest.raises(Infeasible):
        from_halfspaces(np.array([[1.0, 0], [-1.0, 0], [0, 1.0], [0, -1.0]]),
                        np.array([-1.0, 0.0, 1.0, 1.0]))


@pytest.mark.slow
def test_spatial_two_pandas_exit_equals_lambda_star():
    """In space (d = 6): the H-representation of two Pandas' team set (Qhull, ~15–60 s)."""
    from allocator.arms.states import build_samples
    from allocator.scene.scenario import load_scenario

    sc = load_scenario(PAPER.parent / "dual_panda_box.toml")
    s = build_samples(sc, rate=5.0)[5]
    tp = team_polytope(s)
    assert tp.exit_scale == pytest.approx(evaluate(s, "lambda_opt").value, rel=1e-8)
    forces = coordinate_section(tp.team, (0, 1, 2))
    assert forces.ray_exit(s.wrench_object[:3]) == pytest.approx(tp.exit_scale, rel=1e-8)
