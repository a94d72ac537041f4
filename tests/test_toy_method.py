"""A new method is one file: its program from blocks and its `Method` entry.

The toy is λ* with a 10 % torque margin (P4 with every τ_max scaled by 0.9), written here
as a `BlockLP` of the project's blocks and one `Method` with ``lp=``: no engine's internals.
Registered in `METHODS` alone, it is found by `run_study` on both engines, `compare`,
`allocator solve`, a sweep, the batch path and the monitor, and its numbers equal λ* of the
scenario whose torque limits were scaled by 0.9 by hand.
"""

from __future__ import annotations

import dataclasses
import tomllib

import numpy as np
import pytest
import tomli_w

from allocator.arms.states import build_samples
from allocator.cli import main
from allocator.fast import CapabilityMonitor, batch_metrics
from allocator.methods.compare import compare
from allocator.methods.method import LPMethod, Method
from allocator.methods.registry import METHODS
from allocator.programs.blocks import Balance, Torque, Variable, Wrench
from allocator.programs.lp import BlockLP
from allocator.programs.stacked import Team
from allocator.scene.scenario import load_scenario
from allocator.study import known_metrics, run_study
from allocator.sweep import load_sweep, read_table, run_sweep

from .problems import PAPER

MARGIN = 0.9
NAME = "lambda_margin"


# --- the toy method: its program from blocks and its Method entry, nothing else ---------------

class MarginP4(BlockLP):
    """max λ s.t. Σ G_i h_i = λ h_o^d and |τ' + J_iᵀ h_i| ≤ 0.9 τ_max: P4 with a 10 % margin."""

    def __init__(self, team: Team, size: int = 1) -> None:
        N, d = team.n_arms, team.d
        super().__init__(dataclasses.replace(team, tau_max=MARGIN * team.tau_max), size,
                         [Variable("h", (N, d)), Variable("lam", (), 0.0)],
                         [Balance("h", scale="lam"), Torque(Wrench("h"))],
                         {"lam": -1.0}, maximise=True, name="P4_margin")


def _read(lp: BlockLP, x: np.ndarray, value: np.ndarray) -> np.ndarray:
    """h*/λ*: the allocation at the nominal load."""
    return lp.part(x, "h") / value[:, None, None]


TOY = Method(name=NAME, program="P4", doc="P4 with a 10 % torque margin", solved_by="LP",
             lp=LPMethod(build=MarginP4, read=_read))


# --- the tests ---------------------------------------------------------------------------------

@pytest.fixture
def toy(monkeypatch):
    monkeypatch.setitem(METHODS, NAME, TOY)
    return TOY


def _text(path) -> str:
    text = path.read_text(encoding="utf-8")
    return text.replace('urdf = "robots/', f'urdf = "{(path.parent / "robots").as_posix()}/')


@pytest.fixture(scope="module")
def scaled_path(tmp_path_factory):
    """The paper scenario with every torque limit scaled by 0.9, by hand."""
    data = tomllib.loads(_text(PAPER))
    for arm in data["arms"]:
        arm["torque_limit"] = (MARGIN * np.asarray(arm["torque_limit"], float)).tolist()
    path = tmp_path_factory.mktemp("scaled") / "scaled.toml"
    path.write_text(tomli_w.dumps(data))
    return path


@pytest.fixture(scope="module")
def by_hand(scaled_path):
    """λ* of the hand-scaled scenario at 5 Hz."""
    return run_study(load_scenario(scaled_path), rate=5.0, metrics=["lambda_opt"])


def test_the_scaled_scenario_is_not_the_paper(by_hand):
    plain = run_study(load_scenario(PAPER), rate=5.0, metrics=["lambda_opt"])
    ratio = by_hand.columns["lambda_opt"] / plain.columns["lambda_opt"]
    assert np.all(ratio < 0.95)  # the margin matters (not a scaled copy: τ' stays)


@pytest.mark.parametrize("engine", ["fast", "reference"])
def test_the_toy_is_in_the_study(toy, by_hand, engine):
    assert NAME in known_metrics()
    res = run_study(load_scenario(PAPER), rate=5.0, metrics=[NAME], engine=engine)
    assert NAME in res.metrics and NAME in res.summary()
    assert {f"certified_{NAME}", f"util_{NAME}", f"residual_{NAME}"} <= set(res.columns)
    np.testing.assert_allclose(res.columns[NAME], by_hand.columns["lambda_opt"], rtol=1e-7)
    full = run_study(load_scenario(PAPER), rate=2.0, engine=engine)  # the default study too
    assert NAME in full.metrics


def test_the_toy_is_compared_on_every_backend_and_the_fast_engine(toy, by_hand, scaled_path):
    samples = build_samples(load_scenario(PAPER), rate=5.0)
    out = compare(samples, methods=(NAME,), nlp=False)
    mc = out[NAME]
    assert {"highs", "fast"} <= set(mc.values)
    for solver, v in mc.values.items():
        np.testing.assert_allclose(v, by_hand.columns["lambda_opt"], rtol=1e-7, err_msg=solver)


def test_the_toy_is_solved_at_one_instant(toy, capsys, scaled_path):
    assert main(["solve", str(PAPER), "--t", "5.0", "--method", NAME]) == 0
    row = next(x.split() for x in capsys.readouterr().out.splitlines()
               if x.split()[:1] == [NAME])
    assert main(["solve", str(scaled_path), "--t", "5.0", "--method", "lambda_opt"]) == 0
    want = next(x.split() for x in capsys.readouterr().out.splitlines()
                if x.split()[:1] == ["lambda_opt"])
    assert row[1] == want[1] and float(row[1]) > 1
    assert main(["solve", str(PAPER), "--t", "5.0"]) == 0  # and among all methods
    assert any(x.split()[:2] == [NAME, want[1]] for x in capsys.readouterr().out.splitlines())


def test_the_toy_is_swept(toy, tmp_path, by_hand):
    text = _text(PAPER)
    (tmp_path / "paper.toml").write_text(text)
    (tmp_path / "s.toml").write_text(
        f'scenario = "paper.toml"\nmetrics = ["{NAME}", "lambda_opt"]\nrate = 5.0\n'
        '[[axes]]\nkey = "object.mass"\nvalues = [2.0]\n')
    spec = load_sweep(tmp_path / "s.toml")
    run_sweep(spec, tmp_path / "out", workers=0)
    row = read_table(tmp_path / "out").to_pylist()[0]
    assert row["status"] == "ok"
    assert row[f"{NAME}_min"] == pytest.approx(float(by_hand.columns["lambda_opt"].min()),
                                               rel=1e-7)
    assert row[f"{NAME}_min"] < row["lambda_opt_min"]


def test_the_toy_is_in_the_batch_path_and_the_monitor(toy, by_hand):
    samples = build_samples(load_scenario(PAPER), rate=5.0)
    batch = batch_metrics(samples, methods=[toy])
    np.testing.assert_allclose(batch.columns()[NAME], by_hand.columns["lambda_opt"], rtol=1e-7)
    assert batch.certifications[NAME].certified.any()
    monitor = CapabilityMonitor(samples.tau_max, samples.d, samples.arm_names, methods=[toy])
    ticks = [monitor.tick(samples[k]) for k in range(len(samples))]
    got = np.array([m.methods[NAME].value for m in ticks])
    np.testing.assert_allclose(got, by_hand.columns["lambda_opt"], rtol=1e-7)
    # a certificate of its own allocation, the same as the batch path's
    np.testing.assert_array_equal([m.methods[NAME].certified for m in ticks],
                                  batch.certifications[NAME].certified)
