"""Grasps that can slip: point and soft contacts in the programs and the certificates.

λ* and u* with contacts are checked against LPs written here from the arms' own τ', J and
the contact normals (scipy's HiGHS); in space the fast LP's pyramid is bracketed by the
exact cone (an SOCP through cvxpy and Clarabel) at μ and at μ cos(π/m).
"""

from __future__ import annotations

import tomllib

import cvxpy as cp
import numpy as np
import pytest
from scipy.optimize import linprog

from allocator.arms.states import build_samples, load_arms
from allocator.cli import main
from allocator.errors import AllocatorError, ScenarioError
from allocator.programs.contact import contact_slip
from allocator.scene.scenario import parse_scenario
from allocator.spatial import grasp_matrix
from allocator.study import run_study

from .problems import PAPER, PROBLEMS, assert_engines_agree

DUAL = PROBLEMS / "dual_panda_box.toml"
MU, FMAX = 0.6, 30.0  # [-], [N]


def _with(path, **grasp):
    data = tomllib.loads(path.read_text(encoding="utf-8"))
    for a in data["arms"]:
        a["grasp"].update(grasp)
    return parse_scenario(data, path.parent, str(path))


@pytest.fixture(scope="module")
def pads():
    return _with(PAPER, contact="point", mu=MU, normal_force_max=FMAX)


def test_a_rigid_contact_changes_nothing():
    plain = run_study(_with(PAPER), 5.0)
    rigid = run_study(_with(PAPER, contact="rigid"), 5.0)
    assert plain.columns.keys() == rigid.columns.keys()
    for k, v in plain.columns.items():
        np.testing.assert_array_equal(np.asarray(rigid.columns[k]), np.asarray(v), err_msg=k)
    assert rigid.contacts is None


def test_the_default_normals_are_the_box_faces(pads):
    normals = [a.contact.normal.tolist() for a in pads.arms]
    assert normals == [[-1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]]


def _point_contact_rows(samples, k, i, n, A_ub, b_ub, A_eq, b_eq):
    """Arm i's point contact in the plane over x of length n (its h at i·3): no moment,
    0 ≤ n·f ≤ FMAX and the cone's two rays, written out from the normal.
    """
    d = 3
    nrm = samples.contacts.normals[k, i][[0, 2]]
    tan = np.array([-nrm[1], nrm[0]])
    for coef, rhs in ((-nrm, 0.0), (nrm, FMAX), (tan - MU * nrm, 0.0), (-tan - MU * nrm, 0.0)):
        r = np.zeros(n)
        r[i * d:i * d + 2] = coef
        A_ub.append(r[None])
        b_ub.append([rhs])
    r = np.zeros(n)
    r[i * d + 2] = 1.0  # no moment at a point contact
    A_eq.append(r[None])
    b_eq.append([0.0])


def _plane_lp(samples, k, scale_u=False):
    """λ* (or u*) at sample k with point contacts, written out: x = [h_1 … h_N, s]."""
    N, d = samples.n_arms, 3
    n = N * d + 1
    A_eq, b_eq, A_ub, b_ub = [], [], [], []
    G = np.zeros((d, n))
    for i in range(N):
        G[:, i * d:(i + 1) * d] = grasp_matrix(samples.grasp_offsets[k, i], d)
    if scale_u:
        A_eq.append(G)
        b_eq.append(samples.wrench_object[k])
    else:
        G[:, -1] = -samples.wrench_object[k]
        A_eq.append(G)
        b_eq.append(np.zeros(d))
    for i in range(N):
        Jt, b = samples.jacobians[i][k].T, samples.tau_bias[i][k]
        tm = samples.tau_max[i]
        row = np.zeros((Jt.shape[0], n))
        row[:, i * d:(i + 1) * d] = Jt
        if scale_u:  # |τ' + Jᵀh| ≤ u τ_max
            row_u = row.copy()
            row_u[:, -1] = -tm
            A_ub += [row_u, -row - np.c_[np.zeros((Jt.shape[0], n - 1)), tm]]
            b_ub += [-b, b]
        else:
            A_ub += [row, -row]
            b_ub += [tm - b, tm + b]
        _point_contact_rows(samples, k, i, n, A_ub, b_ub, A_eq, b_eq)
    c = np.zeros(n)
    c[-1] = 1.0 if scale_u else -1.0
    res = linprog(c, A_ub=np.vstack(A_ub), b_ub=np.concatenate(b_ub), A_eq=np.vstack(A_eq),
                  b_eq=np.concatenate(b_eq), bounds=[(None, None)] * (n - 1) + [(0, None)],
                  method="highs")
    return res.x[-1] if res.status == 0 else np.nan


def test_plane_lambda_and_u_equal_an_lp_written_out(pads):
    samples = build_samples(pads, 5.0)
    out = run_study(pads, 5.0, metrics="lambda_opt,u_opt", samples=samples)
    lam, u = out.columns["lambda_opt"], out.columns["u_opt"]
    weld = run_study(_with(PAPER), 5.0, metrics="lambda_opt").columns["lambda_opt"]
    for k in range(len(samples)):
        assert lam[k] == pytest.approx(_plane_lp(samples, k), rel=1e-8)
        assert u[k] == pytest.approx(_plane_lp(samples, k, True), rel=1e-8)
    assert np.all(lam <= weld + 1e-9) and np.min(lam) < 0.5 * np.min(weld)  # friction costs


def test_fast_and_reference_engines_agree_with_contacts(pads):
    fast, ref = assert_engines_agree(pads, 5.0)
    assert fast.contacts == ref.contacts


def test_certificates_check_the_exact_cone(pads):
    out = run_study(pads, 5.0)
    samples = build_samples(pads, 5.0)
    from allocator.methods.registry import series

    certs = series(samples, ["lambda_opt", "K1"])
    lam = certs["lambda_opt"]
    assert not lam.slip[lam.certified].any()  # a certified allocation keeps every contact
    # written out here: n·f ≥ 0, |t·f| ≤ μ n·f, n·f ≤ f_max, no moment
    h = certs["K1"].wrenches
    nrm = samples.contacts.normals  # (S, N, 3), in the x–z plane
    fn = h[..., 0] * nrm[..., 0] + h[..., 1] * nrm[..., 2]
    ft = np.abs(-h[..., 0] * nrm[..., 2] + h[..., 1] * nrm[..., 0])
    outside = (fn < -1e-7) | (ft > MU * fn + 1e-6) | (fn > FMAX + 1e-6) | \
        (np.abs(h[..., 2]) > 1e-7)
    np.testing.assert_array_equal(contact_slip(samples.contacts, h, 3), outside)
    assert out.columns["certified_K1"].sum() == 0 and "K1" in out.contacts


def _space_socp(samples, k, mu, fmax):
    """λ* at sample k with point contacts and the exact cone (Clarabel)."""
    N, d = samples.n_arms, 6
    h, lam = cp.Variable((N, d)), cp.Variable()
    cons = [sum(grasp_matrix(samples.grasp_offsets[k, i], d) @ h[i] for i in range(N))
            == lam * samples.wrench_object[k], lam >= 0]
    for i in range(N):
        tau = samples.tau_bias[i][k] + samples.jacobians[i][k].T @ h[i]
        cons += [cp.abs(tau) <= samples.tau_max[i]]
        n_, t1, t2 = samples.contacts.frames[k, i]
        f = h[i, :3]
        cons += [h[i, 3:] == 0, n_ @ f <= fmax,
                 cp.SOC(mu * (n_ @ f), cp.hstack([t1 @ f, t2 @ f]))]
    cp.Problem(cp.Maximize(lam), cons).solve(solver=cp.CLARABEL)
    return float(lam.value)


def test_space_pyramid_is_bracketed_by_the_exact_cone():
    fmax = 400.0  # [N]
    sc = _with(DUAL, contact="point", mu=MU, normal_force_max=fmax)
    samples = build_samples(sc, 5.0)
    lam = run_study(sc, 5.0, metrics="lambda_opt", samples=samples).columns["lambda_opt"]
    shrink = np.cos(np.pi / 8)  # the inscribed pyramid holds the cone of μ cos(π/8)
    for k in range(0, len(samples), 3):
        outer = _space_socp(samples, k, MU, fmax)
        inner = _space_socp(samples, k, MU * shrink, fmax)
        assert inner - 1e-6 * max(1, inner) <= lam[k] <= outer + 1e-6 * max(1, outer)
        assert outer > inner  # the bracket is not empty: the cone binds
    assert np.all(np.isfinite(lam))


def _parse_arm(path, **grasp):
    data = tomllib.loads(path.read_text(encoding="utf-8"))
    data["arms"][1]["grasp"].update(grasp)
    return parse_scenario(data, path.parent, str(path))


@pytest.mark.parametrize("grasp, words", [
    (dict(contact="point"), "grasp.mu: missing"),
    (dict(mu=0.5), "is for a contact that can slip"),
    (dict(contact="point", mu=0.5, torsion=0.01), "is for a soft contact"),
    (dict(contact="point", mu=-1.0), "must be > 0"),
    (dict(contact="point", mu=0.5, cone_sides=2), "3 … 64"),
    (dict(contact="point", mu=0.5, point=[0.05, 0.0, 0.0]), "lies on no face"),
    (dict(contact="point", mu=0.5, point=[0.1, 0.0, -0.075]), "on an edge"),
    (dict(contact="point", mu=0.5, normal=[0.0, 1.0, 0.0]), "x–z plane"),
    (dict(contact="slide", mu=0.5), "must be one of"),
])
def test_bad_contacts_are_errors_naming_the_key(grasp, words):
    with pytest.raises(ScenarioError) as e:
        _parse_arm(PAPER, **grasp)
    assert "arms[1]" in str(e.value) and words in str(e.value)


def test_the_cli_names_the_grasps_that_slip_and_set_changes_mu(tmp_path, capsys):
    import tomli_w

    data = tomllib.loads(PAPER.read_text(encoding="utf-8"))
    for a in data["arms"]:
        a["grasp"].update(contact="point", mu=MU, normal_force_max=FMAX)
    path = tmp_path / "pads.toml"
    path.write_text(tomli_w.dumps(data), encoding="utf-8")
    (tmp_path / "robots").symlink_to(PROBLEMS / "robots")
    assert main(["study", str(path), "--rate", "5", "--metrics", "K1,lambda_opt",
                 "--out", str(tmp_path / "a")]) == 0
    text = capsys.readouterr().out
    assert "point contacts" in text.splitlines()[0]
    assert "K1: its allocation leaves a contact (slips): arm1 at t = " in text
    assert main(["study", str(path), "--rate", "5", "--metrics", "lambda_opt",
                 "--set", "arms.*.grasp.mu=1.5", "--out", str(tmp_path / "b")]) == 0
    import json

    a = json.loads((tmp_path / "a" / "summary.json").read_text())
    b = json.loads((tmp_path / "b" / "summary.json").read_text())
    assert b["metrics"]["lambda_opt"]["min"] > a["metrics"]["lambda_opt"]["min"]  # more grip
    assert a["contacts"]["kinds"] == {f"arm{i}": "point" for i in range(1, 5)}
    arms = load_arms(parse_scenario(data, PROBLEMS, str(PAPER)))
    assert len(arms) == 4


def test_the_monitor_keeps_the_contacts_tick_by_tick(pads):
    from allocator.fast.monitor import CapabilityMonitor
    from allocator.scene.trajectory import ObjectState, object_motion

    samples = build_samples(pads, 5.0)
    study = run_study(pads, 5.0, metrics="lambda_opt,u_opt", samples=samples)
    bare = CapabilityMonitor(samples.tau_max, samples.d)  # takes the contacts of its ticks
    robots = CapabilityMonitor.from_scenario(pads)
    motion = object_motion(pads.trajectory, 5.0)
    for k in range(0, len(samples), 5):
        a = bare.tick(samples[k])
        b = robots.tick_joints([q[k] for q in samples.q], [v[k] for v in samples.dq],
                               [x[k] for x in samples.ddq], ObjectState.from_motion(motion, k),
                               float(samples.t[k]))
        for m in (a, b):
            assert m.lambda_opt == pytest.approx(study.columns["lambda_opt"][k], rel=1e-7)
            assert m.u_opt == pytest.approx(study.columns["u_opt"][k], rel=1e-7)
            assert bool(m.allocation_lambda.certified) == bool(
                study.columns["certified_lambda_opt"][k])


def test_a_soft_contact_lies_between_a_point_contact_and_a_weld():
    def lam(**grasp):
        sc = _with(DUAL, **grasp) if grasp else _with(DUAL)
        return run_study(sc, 5.0, metrics="lambda_opt").columns["lambda_opt"]

    point = lam(contact="point", mu=MU)
    no_torsion = lam(contact="soft", mu=MU, torsion=0.0)
    soft = lam(contact="soft", mu=MU, torsion=0.02)
    weld = lam()
    np.testing.assert_allclose(no_torsion, point, rtol=1e-7)  # γ = 0: a point contact
    assert np.all(point <= soft + 1e-9) and np.all(soft <= weld + 1e-9)
    assert np.any(weld > soft * 1.01)  # the welds' moments are worth something here


def test_the_report_page_says_where_each_rule_slips(pads):
    from allocator.report.page import certificate_rows

    out = run_study(pads, 5.0, metrics="K1,lambda_opt")
    rows = {r["method"]: r["verdict"] for r in certificate_rows(out)}
    assert "its allocation slips at arm1" in rows["K1"]
    assert "slips" not in rows["lambda_opt"]  # λ* keeps every contact


def test_a_limp_arm_whose_grasp_would_slip_comes_off(pads):
    from allocator.programs.contact import contact_slip
    from allocator.programs.failure import limp_load

    samples = build_samples(pads, 5.0)
    cols = run_study(pads, 5.0, metrics="failure", samples=samples).columns
    for j, arm in enumerate(samples.arm_names):
        limp = limp_load(samples, j)
        off = np.all(limp.wrench == 0, axis=1)
        kept = limp.defined & ~off
        assert not contact_slip(samples.contacts.subset([j]), limp.wrench[:, None],
                                3)[kept, 0].any()  # what it still applies, its contact holds
        lam_l, lam_r = cols[f"lambda_limp_{arm}"], cols[f"lambda_release_{arm}"]
        np.testing.assert_allclose(lam_l[off], lam_r[off], rtol=1e-9)  # off: a release


def test_min_time_keeps_every_contact_and_takes_longer_than_welds(pads):
    """P6 with contacts: the fastest law's wrenches stay inside every cone at both ends.

    The contact rows are the study's (`ContactRows` on both ends' wrenches); whatever the
    LP says, each interval's h_a, h_b are checked against the exact cone with the contact
    frames at its points, and a welded team (a superset of allocations) is never slower.
    Torque limits of 2 N·m: at 1 N·m the pads cannot even hold the plate everywhere.
    """
    import dataclasses

    from allocator.design.min_time import path_dynamics, path_grid, reachability

    strong = dataclasses.replace(pads, arms=tuple(
        dataclasses.replace(a, torque_limit=2.0, damping=False) for a in pads.arms))
    welded = dataclasses.replace(strong, arms=tuple(
        dataclasses.replace(a, contact=None) for a in strong.arms))
    dyn = path_dynamics(strong, path_grid(strong, 40))
    assert dyn.contacts is not None and dyn.contacts.model.any
    law = reachability(dyn)
    K, N = law.wrenches.shape[0], len(strong.arms)
    assert law.wrenches.shape == (K, 2, N, 3)
    for end in (0, 1):  # h_a at the interval's start point, h_b at its end point
        slip = contact_slip(dyn.contacts.rows(slice(end, K + end)), law.wrenches[:, end], 3)
        assert not slip.any(), np.argwhere(slip)
    free = reachability(path_dynamics(welded, path_grid(welded, 40)))
    assert law.duration > 1.5 * free.duration  # friction and no moments: slower here


def _plane_support(samples, k, c):
    """Max c·Σ G_i h_i over the arms' torque limits and point contacts, written out."""
    N, d = samples.n_arms, 3
    G = np.hstack([grasp_matrix(samples.grasp_offsets[k, i], d) for i in range(N)])
    A_ub, b_ub, A_eq, b_eq = [], [], [], []
    for i in range(N):
        Jt, b, tm = samples.jacobians[i][k].T, samples.tau_bias[i][k], samples.tau_max[i]
        row = np.zeros((Jt.shape[0], N * d))
        row[:, i * d:(i + 1) * d] = Jt
        A_ub += [row, -row]
        b_ub += [tm - b, tm + b]
        _point_contact_rows(samples, k, i, N * d, A_ub, b_ub, A_eq, b_eq)
    res = linprog(-(c @ G), A_ub=np.vstack(A_ub), b_ub=np.concatenate(b_ub),
                  A_eq=np.vstack(A_eq), b_eq=np.concatenate(b_eq),
                  bounds=[(None, None)] * (N * d), method="highs")
    assert res.status == 0
    return -res.fun


def test_the_team_polytope_with_contacts_is_the_set_written_out(pads):
    """T with point contacts (flat W_i): its exit is λ*, its support the set's own.

    T comes from the lifted set's support LPs; its vertices must give, in random
    directions, the support of the set written out from τ', J and the normals, and the
    task ray must leave it at λ* (the LP written out).
    """
    from allocator.polytope import team_polytope

    samples = build_samples(pads, 5.0)
    rng = np.random.default_rng(4)
    for k in (0, 20):
        tp = team_polytope(samples[k])
        assert tp.exit_scale == pytest.approx(_plane_lp(samples, k), rel=1e-8)
        V = tp.team.vertices
        for c in rng.normal(size=(6, 3)):
            assert (V @ c).max() == pytest.approx(_plane_support(samples, k, c), rel=1e-7,
                                                  abs=1e-9)
        with pytest.raises(AllocatorError, match="flat"):
            tp.arms  # noqa: B018 - a point contact's own set has no volume


@pytest.mark.parametrize("grasp", [dict(contact="point", mu=0.8, normal_force_max=200.0),
                                   dict(contact="soft", mu=0.8, torsion=0.02)])
def test_the_spatial_polytope_with_contacts_leaves_at_lambda(grasp):
    """In space the ray leaves T (the pyramid's rows) at λ*; two point contacts make no
    moment about the line through them, so that section is flat and left out, a soft
    contact's torsion makes it whole.
    """
    from allocator.polytope import team_polytope

    sc = _with(DUAL, **grasp)
    samples = build_samples(sc, 2.0)
    lam = run_study(sc, 2.0, samples=samples, metrics="lambda_opt").columns["lambda_opt"]
    for k in (0, 3):
        tp = team_polytope(samples[k])
        assert tp.exit_scale == pytest.approx(lam[k], rel=1e-7)
        assert set(tp.sections) == ({"forces"} if grasp["contact"] == "point"
                                    else {"forces", "moments"})
        assert tp.flat == (("moments",) if grasp["contact"] == "point" else ())


def test_the_exact_cone_is_clarabels_socp_and_the_pyramids_converge_to_it():
    """In space ``lambda_cone`` (the second-order cones, Clarabel) is the cone's λ* written
    in cvxpy (1e-6), and the pyramids of 4, 8 and 32 faces (nested: each inscribed polygon's
    vertices are the next one's) rise towards it from below.
    """
    fmax = 400.0  # [N]
    lam = {}
    for m in (4, 8, 32):
        sc = _with(DUAL, contact="point", mu=MU, normal_force_max=fmax, cone_sides=m)
        samples = build_samples(sc, 5.0)
        out = run_study(sc, 5.0, metrics="lambda_opt", samples=samples).columns
        lam[m] = out["lambda_opt"]
    cone = out["lambda_cone"]
    for k in range(0, len(samples), 3):
        assert cone[k] == pytest.approx(_space_socp(samples, k, MU, fmax), rel=1e-6)
    tol = 1e-7 * np.maximum(1.0, cone)
    assert np.all(lam[4] <= lam[8] + tol) and np.all(lam[8] <= lam[32] + tol)
    assert np.all(lam[32] <= cone + tol)
    gap = {m: cone - lam[m] for m in lam}
    binds = gap[4] > 1e-4  # where the cone limits λ*
    assert binds.any()
    assert np.all(gap[32][binds] < gap[8][binds]) and np.all(gap[8][binds] < gap[4][binds])
    assert np.max(gap[32] / cone) < 5e-3  # within (1 − cos(π/32)) μ's effect


def test_lambda_cone_is_written_only_where_the_pyramid_is_not_exact(pads, tmp_path):
    """The plane's two rays are the cone: no ``lambda_cone`` there, nor without contacts;
    in space the summary says both, the cone's at least the pyramid's.
    """
    import json

    assert "lambda_cone" not in run_study(pads, 2.0, metrics="lambda_opt").columns
    assert "lambda_cone" not in run_study(_with(DUAL), 2.0, metrics="lambda_opt").columns
    path = tmp_path / "dual_pts.toml"
    text = DUAL.read_text(encoding="utf-8").replace(
        "grasp = {", 'grasp = { contact = "point", mu = 0.6, normal_force_max = 400.0,')
    path.write_text(text, encoding="utf-8")  # its URDFs are package:// paths
    assert main(["study", str(path), "--rate", "2", "--metrics", "lambda_opt",
                 "--out", str(tmp_path / "out")]) == 0
    cones = json.loads((tmp_path / "out" / "summary.json").read_text())["exact_cone"]
    assert cones["cone"]["min"] >= cones["pyramid"]["min"] - 1e-7
    assert cones["largest_gap"] > 0
