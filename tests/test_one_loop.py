"""One loop over samples, one policy: the study, the batch path, the monitor and min-time agree.

Every trajectory path runs its LPs on the warm layer (`allocator.solvers.warm`) through
`allocator.fast.loop` and follows one policy: +inf with status ``unbounded`` where an LP
is unbounded, NaN with ``infeasible`` where it is infeasible, the per-arm methods
infeasible where an arm cannot move itself, and λ*'s certificate by P5's allocation there
(and where P4 is unbounded). Checked on a test set holding each case, against the
reference path (`methods.registry`, one `Program` per sample), and on a still object in
zero gravity, where there is nothing to carry.
"""

from __future__ import annotations

import dataclasses
import tomllib
import warnings
from pathlib import Path

import numpy as np
import pytest
import tomli_w

from allocator.arms.states import build_samples
from allocator.cli import main
from allocator.design.min_time import lambda_allocation
from allocator.errors import SelfSupportWarning
from allocator.fast.batch import batch_metrics
from allocator.fast.monitor import CapabilityMonitor
from allocator.methods.failure import SURVIVE_TOL, failure_study, failure_summary
from allocator.methods.registry import METHODS
from allocator.programs.certify import certify_wrenches
from allocator.sample import Samples
from allocator.scene.scenario import parse_scenario
from allocator.study import run_study

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "problems" / "paper_omx4.toml"
TOL = 1e-7  # values of one path against another, relative to max(1, |value|)
COLUMNS = ("K0", "K1", "K_alpha", "lambda_opt", "u_opt")
INFEASIBLE, UNBOUNDED, OVER = 2, 5, 8  # the test set's special samples (see `mixed`)
OVER_BY = 1.02  # the arm that cannot move itself is 2 % over its limit


def subset(s: Samples, idx: np.ndarray) -> Samples:
    return Samples(s.t[idx], s.wrench_object[idx].copy(), s.grasp_offsets[idx].copy(),
                   tuple(J[idx].copy() for J in s.jacobians),
                   tuple(b[idx].copy() for b in s.tau_bias), s.tau_max, s.arm_names)


@pytest.fixture(scope="module")
def mixed(paper_scenario) -> Samples:
    """12 samples of the paper's circle with an infeasible, an unbounded and an over sample.

    At OVER an arm cannot move itself (2 % over a limit, helped by the task wrench).
    """
    s = subset(build_samples(paper_scenario, 10.0), np.arange(20, 32))
    s.jacobians[1][INFEASIBLE, :, 0] = 0.0  # a joint that carries no wrench, over its limit
    s.tau_bias[1][INFEASIBLE, 0] = 2.0 * s.tau_max[1][0]
    s.wrench_object[UNBOUNDED] = 0.0  # no task wrench: λ* is unbounded
    j = int(np.argmax(np.abs(s.tau_bias[2][OVER]) / s.tau_max[2]))
    s.tau_bias[2][OVER, j] = OVER_BY * s.tau_max[2][j] * np.sign(s.tau_bias[2][OVER, j])
    return s


@pytest.fixture(scope="module")
def study(paper_scenario, mixed):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = run_study(paper_scenario, samples=mixed)
    return result, [str(w.message) for w in caught if issubclass(w.category, SelfSupportWarning)]


def _status(v: np.ndarray) -> np.ndarray:
    """The study's status words for a column's values ("ok" where finite)."""
    out = np.full(v.shape, "optimal", dtype=object)
    out[np.isnan(v)] = "infeasible"
    out[np.isinf(v)] = "unbounded"
    return out


def _same(got: np.ndarray, want: np.ndarray, what: str) -> None:
    got, want = np.asarray(got, float), np.asarray(want, float)
    np.testing.assert_array_equal(np.isnan(got), np.isnan(want), err_msg=what)
    np.testing.assert_array_equal(np.isposinf(got), np.isposinf(want), err_msg=what)
    ok = np.isfinite(want)
    err = np.abs(got[ok] - want[ok]) / np.maximum(1.0, np.abs(want[ok]))
    assert err.size == 0 or err.max() <= TOL, (what, float(err.max()))


def test_the_test_set_holds_every_case(study, mixed):
    result, _ = study
    c = result.columns
    assert np.isnan(c["lambda_opt"][INFEASIBLE]) and np.isnan(c["K_alpha"][INFEASIBLE])
    assert c["lambda_opt"][UNBOUNDED] == np.inf
    assert np.isnan(c["K0"][OVER]) and np.isfinite(c["lambda_opt"][OVER])  # per-arm only
    assert c["lambda_opt"][OVER] >= 1 and c["certified_lambda_opt"][OVER] == 1.0
    assert c["status_lambda_opt"][INFEASIBLE] == "infeasible"
    assert c["status_lambda_opt"][UNBOUNDED] == "unbounded"
    assert c["status_K_alpha"][OVER] == "infeasible"
    normal = np.setdiff1d(np.arange(len(mixed)), [INFEASIBLE, UNBOUNDED, OVER])
    assert np.isfinite(np.column_stack([c[m][normal] for m in COLUMNS])).all()


def test_study_equals_the_reference_path(study, mixed):
    """The common answer is right: values and outcomes of the registry, sample by sample."""
    result, _ = study
    for name in ("K_alpha", "lambda_opt", "u_opt"):
        # the reference cannot build P2 without a task wrench (β = k/K0 is inf/inf there)
        idx = [k for k in range(len(mixed)) if not (name == "K_alpha" and k == UNBOUNDED)]
        want = [METHODS[name].evaluate(mixed[k]) for k in idx]
        _same(result.columns[name][idx], [r.value for r in want], name)
        np.testing.assert_array_equal(_status(result.columns[name][idx]),
                                      [r.outcome for r in want], err_msg=name)


def test_batch_and_monitor_equal_the_study(study, mixed):
    """Values, statuses and certificates: the same on every path, on every sample."""
    result, _ = study
    c = result.columns
    b = batch_metrics(mixed)
    mon = CapabilityMonitor(mixed.tau_max, mixed.d, mixed.arm_names)
    ticks = [mon.tick(mixed[k]) for k in range(len(mixed))]
    for name in COLUMNS:
        _same(getattr(b, name), c[name], f"batch {name}")
        _same([getattr(m, name) for m in ticks], c[name], f"monitor {name}")
    for name in ("K_alpha", "lambda_opt", "u_opt"):
        want = _status(c[name])
        np.testing.assert_array_equal(b.status[name], want, err_msg=f"batch {name}")
        np.testing.assert_array_equal([m.status[name] for m in ticks], want,
                                      err_msg=f"monitor {name}")
    for name, cert, tick_cert in (("lambda_opt", b.certification_lambda, "allocation_lambda"),
                                  ("u_opt", b.certification_u, "allocation")):
        want = c[f"certified_{name}"].astype(bool)
        np.testing.assert_array_equal(cert.certified, want, err_msg=f"batch {name}")
        np.testing.assert_array_equal([getattr(m, tick_cert).certified for m in ticks], want,
                                      err_msg=f"monitor {name}")
    # min-time's λ* and its allocation: the same loop, the same certificate
    lam, h = lambda_allocation(mixed)
    _same(lam, c["lambda_opt"], "min_time lambda")
    cert = certify_wrenches(mixed, h, lam, claimed=lam >= 1)
    np.testing.assert_array_equal(cert.certified, c["certified_lambda_opt"].astype(bool))


def test_every_backend_gives_the_same_values_and_statuses(study, mixed):
    result, _ = study
    for backend in ("daqp", "highs"):
        b = batch_metrics(mixed, backend=backend)
        mon = CapabilityMonitor(mixed.tau_max, mixed.d, backend=backend)
        ticks = [mon.tick(mixed[k]) for k in range(len(mixed))]
        for name in ("K_alpha", "lambda_opt", "u_opt"):
            _same(getattr(b, name), result.columns[name], f"{backend} batch {name}")
            _same([getattr(m, name) for m in ticks], result.columns[name], f"{backend} {name}")
            np.testing.assert_array_equal(b.status[name], _status(result.columns[name]))


def test_an_arm_just_over_its_limit_is_reported(study, mixed):
    """2 % over at one sample: one warning line for that arm, counting that one sample."""
    _, caught = study
    over = [line for line in caught if "'arm3'" in line]
    assert len(over) == 1 and "at 1 of 12 samples" in over[0], caught
    assert not any("'arm1'" in line or "'arm4'" in line for line in caught)


def test_lambda_certificate_uses_p5_where_an_arm_cannot_move_itself(mixed):
    """h*/λ* would put the arm over its limit alone; P5's allocation carries the task."""
    b = batch_metrics(mixed)
    h = b.certification_lambda.wrenches[OVER]
    assert b.certification_lambda.certified[OVER]
    np.testing.assert_allclose(h, b.wrenches_u[OVER], atol=1e-12)


# --- a still object in zero gravity: nothing to carry ----------------------------------------


def _zero_gravity(tmp_path: Path | None = None):
    data = tomllib.loads(PAPER.read_text())
    data["gravity"] = [0.0, 0.0, 0.0]
    data["trajectory"].update(angular_rate=0.0, duration=1.0, sample_rate=5.0)
    data["name"] = "still_zero_gravity"
    for arm in data["arms"]:
        arm["urdf"] = str(PAPER.parent / arm["urdf"])
    path = PAPER if tmp_path is None else tmp_path / "still.toml"
    if tmp_path is not None:
        path.write_text(tomli_w.dumps(data))
    return parse_scenario(data, base_dir=PAPER.parent, path=str(path)), path


def test_still_object_in_zero_gravity_every_failure_is_survived():
    sc, _ = _zero_gravity()
    result = run_study(sc)
    c = result.columns
    assert np.all(c["lambda_opt"] == np.inf) and np.all(c["status_lambda_opt"] == "unbounded")
    lam_cols = [k for k in c if k.startswith(("lambda_release_", "lambda_limp_"))]
    assert len(lam_cols) == 2 * len(sc.arms)
    for k in lam_cols:
        assert np.all(c[k] == np.inf), k
        assert np.all(c[f"status_{k}"] == "unbounded"), k
        assert np.all(c[k.replace("lambda_", "certified_", 1)] == 1.0), k
    for mode, worst in result.failure.items():
        assert worst["survives"] is True and worst["status"] == "unbounded", mode
        assert all(a["survives"] for a in worst["arms"].values()), mode
    b = batch_metrics(result.samples)
    assert np.all(b.lambda_opt == np.inf) and np.all(b.status["lambda_opt"] == "unbounded")
    assert b.certification_lambda.certified.all()
    m = CapabilityMonitor.from_scenario(sc).tick(result.samples[0])
    assert m.lambda_opt == np.inf and m.status["lambda_opt"] == "unbounded"
    assert m.allocation_lambda.certified


def test_still_object_in_zero_gravity_study_command(tmp_path, capsys):
    _, path = _zero_gravity(tmp_path)
    assert main(["study", str(path), "--out", str(tmp_path / "out")]) == 0
    lines = [ln for ln in capsys.readouterr().out.splitlines() if "worst single failure" in ln]
    assert len(lines) == 2
    for line in lines:
        assert "the task survives" in line and "NOT" not in line and "infeasible" not in line


# --- survival: at every sample, to the LP's round-off -------------------------------------------


@pytest.fixture(scope="module")
def coarse(paper_scenario) -> Samples:
    return subset(build_samples(paper_scenario, 10.0), np.arange(0, 101, 5))


def _scaled(s: Samples, scale: float) -> Samples:
    """The same samples with the task wrench × scale: λ*_release scales by 1/scale exactly."""
    return dataclasses.replace(s, wrench_object=s.wrench_object * scale)


def test_a_failure_survived_at_some_samples_only_is_not_survived(coarse):
    base = failure_study(coarse).columns["lambda_release_arm1"]
    v = np.unique(np.round(base, 6))
    scale = float(0.5 * (v[v.size // 2] + v[v.size // 2 + 1]))  # about half now have λ < 1
    st = failure_study(_scaled(coarse, scale))
    lam = st.columns["lambda_release_arm1"]
    np.testing.assert_allclose(lam, base / scale, rtol=1e-7)
    cert = st.columns["certified_release_arm1"].astype(bool)
    assert cert.any() and not cert.all()
    np.testing.assert_array_equal(cert, lam >= 1)
    summary = failure_summary(st)["release"]
    assert summary["arms"]["arm1"]["survives"] is False
    assert summary["survives"] is False


def test_a_failure_just_short_of_one_is_neither_claimed_nor_survived(coarse):
    """A minimum λ_release of 0.999: a 0.1 % shortfall is no round-off (SURVIVE_TOL is 1e-9)."""
    base = failure_study(coarse).columns["lambda_release_arm2"]
    k = int(np.argmin(base))
    st = failure_study(_scaled(coarse, float(base[k]) / 0.999))
    lam = st.columns["lambda_release_arm2"]
    assert lam[k] == pytest.approx(0.999, rel=1e-7) == lam.min()  # (a cycle repeats it)
    cert = st.certifications["release_arm2"]
    assert not cert.claimed[k] and not cert.certified[k]
    np.testing.assert_array_equal(cert.claimed, lam >= 1 - SURVIVE_TOL)
    assert failure_summary(st)["release"]["arms"]["arm2"]["survives"] is False


# --- the fast engine against the reference path, on every bundled scenario -------------------

BUNDLED = sorted(p.stem for p in (ROOT / "problems").glob("*.toml") if ".sweep" not in p.name)
SPATIAL = {"dual_panda_box", "tri_panda_tray"}  # Panda samples take seconds to build


@pytest.mark.parametrize("name", [pytest.param(n, marks=pytest.mark.slow) if n in SPATIAL
                                  else n for n in BUNDLED])
def test_every_path_equals_the_reference_on_every_bundled_scenario(name):
    """λ*, u*, K_alpha (and the rest of the LP methods) to 1e-7 on each path and backend."""
    from allocator.fast.series import fast_series
    from allocator.methods.registry import LP_METHODS, METHODS, series
    from allocator.scene.scenario import load_scenario

    s = build_samples(load_scenario(ROOT / "problems" / f"{name}.toml"), 5.0)
    want = series(s, methods=LP_METHODS)
    for backend in ("daqp", "highs"):
        got = fast_series(s, [METHODS[m] for m in LP_METHODS], backend).certifications
        for m in LP_METHODS:
            _same(got[m].value, want[m].value, f"{name} {backend} {m}")
            np.testing.assert_array_equal(got[m].certified, want[m].certified,
                                          err_msg=f"{name} {backend} {m}")
        b = batch_metrics(s, backend=backend)
        mon = CapabilityMonitor(s.tau_max, s.d, backend=backend)
        ticks = [mon.tick(s[k]) for k in range(len(s))]
        for m in ("K_alpha", "lambda_opt", "u_opt"):
            _same(getattr(b, m), want[m].value, f"{name} {backend} batch {m}")
            _same([getattr(t, m) for t in ticks], want[m].value, f"{name} {backend} tick {m}")
        np.testing.assert_array_equal(b.certification_lambda.certified,
                                      want["lambda_opt"].certified)


def test_the_one_sample_lambda_allocation_is_the_stacked_policy():
    """`lambda_allocation_at` (the monitor's) equals `lambda_allocation` in every case."""
    import itertools

    from allocator.fast.loop import lambda_allocation as stacked
    from allocator.fast.loop import lambda_allocation_at
    from allocator.solvers.warm import FAILED, INFEASIBLE, OPTIMAL, UNBOUNDED

    rng = np.random.default_rng(3)
    N, d = 3, 3
    seen = set()
    for code, supported, lam in itertools.product(
            (OPTIMAL, INFEASIBLE, UNBOUNDED, FAILED), (True, False), (0.0, 0.7, 2.5)):
        x4, x5 = rng.normal(size=N * d + 1), rng.normal(size=N * d + 1)
        value = np.inf if code == UNBOUNDED else lam
        want = stacked(x4[None], np.array([value]), np.array([code], np.int8), x5[None],
                       np.array([supported]), N, d).reshape(-1)
        got = lambda_allocation_at(x4, value, code, x5, supported, N * d)
        np.testing.assert_array_equal(got, want)
        seen.add("nan" if np.isnan(got).all() else "p5" if np.array_equal(got, x5[:-1])
                 else "scaled" if lam and code == OPTIMAL else "h")
    assert seen == {"nan", "p5", "scaled", "h"}
