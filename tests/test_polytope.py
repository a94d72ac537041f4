"""The team's wrench polytope: λ* is the task ray's exit, pycapacity agrees, LPs agree."""

from __future__ import annotations

from math import comb

import numpy as np
import pytest
from scipy.optimize import linprog
from scipy.spatial import ConvexHull

from allocator.errors import Infeasible
from allocator.methods.registry import LP_METHODS, evaluate, series
from allocator.polytope import (
    Polytope,
    TeamSet,
    arm_polytope,
    coordinate_section,
    from_halfspaces,
    from_vertices,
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


def assert_h_representation(p: Polytope, tol: float = 1e-9) -> None:
    """Every row a facet, every vertex a vertex, no row twice (scaled coordinates)."""
    V, A, b = p.vertices, p.A, p.b
    k = p.dim
    scale = np.abs(V).max(axis=0)
    gap = (b[None, :] - V @ A.T) / np.linalg.norm(A * scale, axis=1)  # (V, F), scaled
    assert gap.min() > -tol  # every vertex satisfies every row
    on = gap < tol
    for f in range(A.shape[0]):  # a facet touches k affinely independent vertices
        pts = V[on[:, f]] / scale
        assert pts.shape[0] >= k, f
        assert np.linalg.matrix_rank(pts[1:] - pts[0], tol=1e-7) == k - 1, f
    for v in range(V.shape[0]):  # a vertex: the facets through it fix it
        assert np.linalg.matrix_rank(A[on[v]], tol=1e-7) == k, v
    # no two rows the same: neither the same vertex set nor the same (unit) hyperplane
    sets = {np.packbits(on[:, f]).tobytes() for f in range(A.shape[0])}
    assert len(sets) == A.shape[0]
    rows = np.hstack([A, (b / np.abs(b).max())[:, None]])
    dist = np.linalg.norm(rows[:, None] - rows[None], axis=2) + np.eye(len(rows))
    assert dist.min() > 1e-6


def parallelepiped(rng: np.random.Generator, k: int) -> Polytope:
    corners = np.array(np.meshgrid(*[[-1.0, 1.0]] * k, indexing="ij")).reshape(k, -1).T
    return from_vertices(corners @ rng.normal(size=(k, k)).T + rng.normal(size=k))


@pytest.mark.parametrize(("k", "arms"), [(3, 2), (3, 4), (4, 2), (5, 2)])
def test_a_sum_of_parallelepipeds_has_the_zonotope_counts_and_only_facets(k, arms):
    """A zonotope of g generators in k-D: 2 C(g, k−1) facets, 2 Σ_{i<k} C(g−1, i) vertices."""
    rng = np.random.default_rng(10 * k + arms)
    z = minkowski_sum([parallelepiped(rng, k) for _ in range(arms)])
    g = k * arms
    assert z.A.shape[0] == 2 * comb(g, k - 1)
    assert z.vertices.shape[0] == 2 * sum(comb(g - 1, i) for i in range(k))
    assert_h_representation(z)


@pytest.mark.parametrize("seed", range(3))
def test_planar_team_polytope_rows_are_facets(seed):
    tp = team_polytope(random_sample(np.random.default_rng(200 + seed), 3, (3, 4, 5)))
    assert tp.team is not None
    assert_h_representation(tp.team)
    for a in tp.arms:
        assert_h_representation(a)


def one_redundant_arm(task: list[float]) -> Sample:
    """One arm, J = [I | e_1], τ' = (0, 0, 0, 1.5), τ_max = 1: H = [−1, −0.5] × [−1, 1]²."""
    J = np.hstack([np.eye(3), np.eye(3)[:, :1]])
    return Sample(wrench_object=np.array(task), grasp_offsets=np.zeros((1, 3)), jacobians=(J,),
                  tau_bias=(np.array([0.0, 0.0, 0.0, 1.5]),), tau_max=(np.ones(4),), t=0.0)


@pytest.mark.parametrize("full", [True, False])
def test_a_task_ray_that_misses_the_polytope_is_nan(full):
    """0 ∉ T (the arm holds itself only by pushing), so the ray along +f_x misses T."""
    miss = team_polytope(one_redundant_arm([1.0, 0.0, 0.0]), full=full)
    assert np.isnan(miss.exit_scale)
    assert np.isnan(miss.lifted.ray_exit(np.array([1.0, 0.0, 0.0])))
    assert np.isnan(evaluate(one_redundant_arm([1.0, 0.0, 0.0]), "lambda_opt").value)
    # a ray that enters T at s = 0.5 leaves it at s = 1; one off the box's face misses it
    hit = team_polytope(one_redundant_arm([-1.0, 0.0, 0.0]), full=full)
    assert hit.exit_scale == pytest.approx(1.0, abs=1e-9)
    # s·(−1, 1.5, 0): f_x needs s ∈ [0.5, 1], f_y needs s ≤ 2/3; (−1, 3, 0) needs s ≤ 1/3
    assert hit.lifted.ray_exit(np.array([-1.0, 1.5, 0.0])) == pytest.approx(2 / 3, abs=1e-9)
    assert np.isnan(hit.lifted.ray_exit(np.array([-1.0, 3.0, 0.0])))
    if full:
        assert hit.team is not None
        assert hit.team.ray_exit(np.array([-1.0, 1.5, 0.0])) == pytest.approx(2 / 3, abs=1e-9)
        assert np.isnan(hit.team.ray_exit(np.array([-1.0, 3.0, 0.0])))


def hausdorff(p: Polytope, q: Polytope) -> float:
    dist = np.linalg.norm(p.vertices[:, None] - q.vertices[None], axis=2)
    return float(max(dist.min(axis=1).max(), dist.min(axis=0).max()))


@pytest.mark.parametrize("seed", range(4))
def test_sections_from_support_lps_equal_the_sections_of_the_full_polytope(seed):
    rng = np.random.default_rng(300 + seed)
    s = random_sample(rng, 3, (3, 4, 3))
    tp = team_polytope(s)
    assert tp.team is not None
    lifted = TeamSet.of(s)
    whole = lifted.section(np.zeros(3), np.eye(3))  # the 3-D "section" is T itself
    assert whole.vertices.shape == tp.team.vertices.shape
    assert hausdorff(whole, tp.team) < 1e-8
    assert_h_representation(whole)
    origin = 0.2 * tp.team.vertices.mean(axis=0)
    basis = np.linalg.qr(rng.normal(size=(3, 2)))[0]
    ours, ref = lifted.section(origin, basis), tp.team.section(origin, basis)
    assert hausdorff(ours, ref) < 1e-8
    for c in rng.normal(size=(10, 3)):
        assert lifted.support(c)[0] == pytest.approx(support_lp(s, c), rel=1e-9, abs=1e-9)


@pytest.mark.parametrize("seed", range(3))
def test_a_section_from_support_lps_matches_pycapacity_force_polytope_sum(seed):
    robot = pytest.importorskip("pycapacity.robot")
    rng = np.random.default_rng(400 + seed)
    s = random_sample(rng, 3, (4, 5))
    s = Sample(wrench_object=s.wrench_object, grasp_offsets=np.zeros((2, 3)),
               jacobians=s.jacobians, tau_bias=s.tau_bias, tau_max=s.tau_max, t=0.0)
    ours = TeamSet.of(s).section(np.zeros(3), np.eye(3))
    (J1, J2), (m1, m2), (b1, b2) = s.jacobians, s.tau_max, s.tau_bias
    V = np.asarray(robot.force_polytope_sum(J1, J2, m1, -m1, m2, -m2, b1, b2).vertices).T
    dist = np.linalg.norm(ours.vertices[:, None] - V[None], axis=2)
    assert dist.min(axis=1).max() < 1e-5 and dist.min(axis=0).max() < 1e-5


@pytest.fixture(scope="module")
def panda_sample():
    from allocator.arms.states import build_samples
    from allocator.scene.scenario import load_scenario

    sc = load_scenario(PAPER.parent / "dual_panda_box.toml")
    return build_samples(sc, rate=5.0)[5]


def check_spatial_sections(s: Sample) -> None:
    """In space (d = 6) without T's vertices: one LP for the exit, sections from LPs."""
    lam = evaluate(s, "lambda_opt").value
    tp = team_polytope(s)
    assert tp.team is None
    assert tp.exit_scale == pytest.approx(lam, rel=1e-8)
    forces, moments = tp.sections["forces"], tp.sections["moments"]
    assert_h_representation(forces)
    assert_h_representation(moments)
    assert np.allclose(s.wrench_object[3:], 0.0)  # the task has no moment: its ray is in the slice
    assert forces.ray_exit(s.wrench_object[:3]) == pytest.approx(lam, rel=1e-8)
    # pycapacity's iterative convex hull of the same slice, to its tolerance
    algorithms = pytest.importorskip("pycapacity.algorithms")
    ts = tp.lifted
    pinv = np.linalg.pinv(ts.rows)  # h = rows⁺ (τ − τ'), τ − τ' in the range of rows
    bias = -(ts.upper + ts.lower) / 2  # τ', which pycapacity subtracts: rows h = τ − τ'
    tmax = (ts.upper - ts.lower) / 2
    M = ts.G[3:] @ pinv  # zero moment, in terms of τ
    tol = 1.0
    out = algorithms.iterative_convex_hull_method(
        ts.rows, np.eye(ts.rows.shape[0]), -tmax, tmax, tol, P=ts.G[:3], bias=bias,
        G_eq=M, h_eq=M @ bias, max_iter=3000)
    theirs = np.asarray(out[0]).T
    assert forces.contains(theirs, tol=1e-6).all()
    for c in np.random.default_rng(5).normal(size=(40, 3)):
        assert (theirs @ c).max() <= (forces.vertices @ c).max() + 1e-6
        assert (theirs @ c).max() >= (forces.vertices @ c).max() - tol * np.linalg.norm(c)


@pytest.mark.parametrize("seed", range(2))
def test_spatial_sections_of_random_teams(seed):
    s = random_sample(np.random.default_rng(500 + seed), 6, (7, 6))
    task = np.concatenate([s.wrench_object[:3], np.zeros(3)])  # a pure force: in the slice
    check_spatial_sections(Sample(wrench_object=task, grasp_offsets=s.grasp_offsets,
                                  jacobians=s.jacobians, tau_bias=s.tau_bias, tau_max=s.tau_max,
                                  t=0.0))


@pytest.mark.slow
def test_spatial_sections_of_two_pandas(panda_sample):
    check_spatial_sections(panda_sample)


@pytest.fixture(scope="module")
def panda_full(panda_sample):
    return team_polytope(panda_sample, full=True)


@pytest.mark.slow
def test_spatial_two_pandas_exit_equals_lambda_star(panda_sample, panda_full):
    """The full H-representation of two Pandas' team set in 6-D (Qhull, a minute or more)."""
    s = panda_sample
    tp = panda_full
    assert tp.team is not None
    assert tp.exit_scale == pytest.approx(evaluate(s, "lambda_opt").value, rel=1e-8)
    V, A, b = tp.team.vertices, tp.team.A, tp.team.b
    scale = np.abs(V).max(axis=0)
    gap = (b[None, :] - V @ A.T) / np.linalg.norm(A * scale, axis=1)
    assert gap.min() > -1e-9  # every row holds at every vertex: T ⊆ {A w ≤ b}
    on = gap < 1e-9
    assert len({np.packbits(on[:, f]).tobytes() for f in range(A.shape[0])}) == A.shape[0]
    forces = coordinate_section(tp.team, (0, 1, 2))
    assert forces.ray_exit(s.wrench_object[:3]) == pytest.approx(tp.exit_scale, rel=1e-8)


@pytest.mark.slow
def test_spatial_two_pandas_rows_are_facets(panda_full):
    assert panda_full.team is not None
    forces = coordinate_section(panda_full.team, (0, 1, 2))  # the LP section agrees with pycapacity
    assert hausdorff(forces, panda_full.sections["forces"]) < 1e-6 * np.abs(forces.vertices).max()
    assert_h_representation(panda_full.team)


@pytest.mark.slow
def test_a_6d_sum_of_parallelepipeds_has_the_zonotope_counts():
    rng = np.random.default_rng(66)
    z = minkowski_sum([parallelepiped(rng, 6) for _ in range(2)])
    assert z.A.shape[0] == 2 * comb(12, 5) and z.vertices.shape[0] == 2 * sum(
        comb(11, i) for i in range(6))
    assert_h_representation(z)


def test_a_6d_box_with_points_on_its_faces_has_only_its_corners_and_facets():
    """Points inside faces, on edges, inside, and repeated 1e-15 apart are no vertices."""
    rng = np.random.default_rng(61)
    size = np.array([1.0, 2.0, 3.0, 40.0, 50.0, 60.0])  # forces and moments differ in size
    corners = np.array(np.meshgrid(*[[-1.0, 1.0]] * 6, indexing="ij")).reshape(6, -1).T * size
    on_faces = corners[:20] * np.where(np.arange(6) < 3, 1.0, 0.5)
    on_edges = (corners[:10] + corners[1:11]) / 2
    inside = rng.uniform(-0.9, 0.9, size=(50, 6)) * size
    box = from_vertices(np.vstack([corners, on_faces, on_edges, corners[:5] + 1e-15, inside]))
    assert box.vertices.shape == (64, 6) and box.A.shape == (12, 6)
    assert np.allclose(np.abs(box.A).max(axis=1), 1.0)  # the axis-aligned facets, exactly
    assert np.allclose(np.sort(box.b), np.sort(np.concatenate([size, size])), rtol=1e-12)
    assert_h_representation(box)


@pytest.mark.parametrize("k", [5, 6])
def test_points_in_general_position_give_qhulls_simplicial_facets(k):
    points = np.random.default_rng(70 + k).normal(size=(60, k))
    hull = ConvexHull(points)  # no degeneracy: Qhull's facets are the simplices, exactly
    p = from_vertices(points)
    assert p.vertices.shape[0] == hull.vertices.size and p.A.shape[0] == hull.simplices.shape[0]
    assert np.allclose(np.sort(p.b), np.sort(-hull.equations[:, -1]), atol=1e-12)
    assert_h_representation(p)


def test_a_cross_polytope_and_a_redundant_6d_arm():
    cross = from_vertices(np.vstack([np.eye(6), -np.eye(6)]))  # 2^6 facets ±1/√6
    assert cross.A.shape == (64, 6) and np.allclose(cross.b, 1 / np.sqrt(6))
    assert_h_representation(cross)
    # J = [I | e_1]: |h_1| ≤ 1 twice, so every vertex of the box is degenerate
    arm = arm_polytope(np.hstack([np.eye(6), np.eye(6)[:, :1]]), np.zeros(7), np.ones(7))
    assert arm.vertices.shape == (64, 6) and arm.A.shape == (12, 6)
    assert_h_representation(arm)


def test_flat_points_in_6d_are_no_polytope():
    rng = np.random.default_rng(80)
    with pytest.raises(Infeasible, match="flat"):
        from_vertices(np.hstack([rng.normal(size=(50, 5)), np.zeros((50, 1))]))
    with pytest.raises(Infeasible, match="flat"):
        from_vertices(rng.normal(size=(6, 6)))  # 6 points span 5 dimensions at most


def test_a_missed_facet_in_6d_is_an_error_not_a_smaller_polytope(monkeypatch):
    from allocator.errors import SolverFailed
    from allocator.polytope import hull as polytope

    exact = polytope._exact_facets

    def one_short(X, hull):
        A, on = exact(X, hull)
        return A[1:], on[:, 1:]

    monkeypatch.setattr(polytope, "_exact_facets", one_short)
    corners = np.array(np.meshgrid(*[[-1.0, 1.0]] * 6, indexing="ij")).reshape(6, -1).T
    with pytest.raises(SolverFailed, match="facet of the hull is missing"):
        from_vertices(corners)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_faces_are_the_facets_as_convex_polygons_that_close_the_surface(seed):
    """One polygon per facet (what the picture draws): its vertices on its plane, in convex
    order counter-clockwise seen from outside, the areas summing to Qhull's surface area,
    and every vertex on at least three faces.
    """
    rng = np.random.default_rng(seed)
    sample = random_sample(rng, 3, (3, 3, 4))
    tp = team_polytope(sample)
    p = tp.team
    assert p is not None
    faces = p.faces()
    assert len(faces) == p.A.shape[0]
    area = 0.0
    for a, b, P in zip(p.A, p.b, faces, strict=True):
        assert P.shape[0] >= 3
        assert np.abs(P @ a - b).max() <= 1e-6 * max(1.0, abs(b))
        edges = np.roll(P, -1, axis=0) - P
        turns = np.cross(edges, np.roll(edges, -1, axis=0)) @ a
        assert np.all(turns > 0)  # convex, counter-clockwise about the outward normal
        area += 0.5 * np.cross(P - P[0], np.roll(P, -1, axis=0) - P[0]).sum(axis=0) @ a
    assert area == pytest.approx(ConvexHull(p.vertices).area, rel=1e-9)
    counts = np.zeros(p.vertices.shape[0], int)
    for P in faces:
        counts[[int(np.flatnonzero(np.all(p.vertices == v, axis=1))[0]) for v in P]] += 1
    assert counts.min() >= 3
    with pytest.raises(ValueError):
        from_vertices(rng.normal(size=(30, 4))).faces()


def test_spatial_arm_sets_wait_for_first_use_but_their_errors_do_not(monkeypatch):
    """In 6-D without ``full`` no W_i is enumerated until asked for; then they are
    `arm_polytope`'s, and an arm that cannot hold itself is still an error at once.
    """
    import allocator.polytope.team as poly

    s = random_sample(np.random.default_rng(501), 6, (7, 6))
    calls = []
    real = poly.from_halfspaces
    monkeypatch.setattr(poly, "from_halfspaces", lambda A, b: calls.append(1) or real(A, b))
    tp = team_polytope(s)
    assert calls == []
    arms = tp.arms
    assert len(calls) == 1 and tp.arms is arms  # the 7-joint arm by half-spaces, built once
    for W, J, b, m, r in zip(arms, s.jacobians, s.tau_bias, s.tau_max, s.grasp_offsets,
                             strict=True):
        ref = arm_polytope(J, b, m, r)
        assert np.allclose(np.sort(W.vertices, axis=0), np.sort(ref.vertices, axis=0))
    weak = Sample(wrench_object=s.wrench_object, grasp_offsets=s.grasp_offsets,
                  jacobians=s.jacobians, tau_bias=(s.tau_bias[0] + 50.0, s.tau_bias[1]),
                  tau_max=s.tau_max, t=0.25)
    with pytest.raises(Infeasible, match=r"arm 0 at t = 0\.2500 s"):
        team_polytope(weak)
