"""Regression pins: the toolkit's headline figures (docs/reproduction.md) and the spatial minima.

A CHANGE TO ANY NUMBER BELOW MUST BE DELIBERATE. If a change to the code moves one of
these figures, find out why first; if the new value is right, regenerate
docs/reproduction.md (`allocator reproduce problems/paper_omx4.toml --out
docs/reproduction.md`), update the pin here, and explain the change in CHANGELOG.md.

The values are computed here by running the study (or its batch path), never read
from the report. They were measured at full precision; docs/reproduction.md prints
them rounded to four places. K_beta_consistent (P3′, IPOPT) is not pinned: its values
depend on the NLP's starts and are expected to change.

Two tiers: the closed forms and LPs over the paper trajectory through the batch path
run by default (well under a second once the paper's samples are built); the whole
study (every method's certificate counts) and the spatial studies are marked slow.
"""

from __future__ import annotations

import numpy as np
import pytest

from allocator.arms.states import build_samples
from allocator.fast.batch import batch_metrics
from allocator.programs.certify import certify_k0, certify_k1
from allocator.report.reproduction import certificate_counts
from allocator.study import run_study

from .problems import load_spatial

REL = 1e-6  # relative tolerance of a pinned value (solvers agree to ~1e-9)
T_TOL = 1e-9  # [s] a pinned time is the time of one sample

# paper_omx4, 1001 samples at 100 Hz: (min, t at min [s], mean); t is the first cycle's,
# as the summary reports it (`allocator.sample.first_minimum`)
PAPER = {
    "K0": (0.9898448637478203, 0.65, 1.1253954637935113),
    "K1": (0.9791736198217809, 0.45, 1.0950651289911217),  # β ∝ k, α = β
    "K_alpha": (1.0334240166940691, 0.89, 1.179642472987665),
    "lambda_opt": (2.6738492417093185, 0.51, 2.9697728709797735),
    "u_opt": (0.40148704112547623, 2.32, 0.45466561795922666),  # its max: 0.5185431880813564
}
PAPER_STUDY_ONLY = {
    "K1_prop_alpha_uniform": (0.9868752813058612, 0.60, 1.11572160590605),
    "K1_uniform": (0.9898448637478203, 0.65, 1.1253954637935113),
    "K_alpha_free": (2.56158245513485, 0.02, 2.8545101084874704),
    "K_alpha_beta": (1.6158329154366688, 0.28, 1.7799264009627058),
}
# (samples claiming, samples certified) of 1001
PAPER_CERTIFICATES = {
    "K0": (911, 0), "K1": (835, 636), "K_alpha": (1001, 911), "K_alpha_free": (1001, 0),
    "K_alpha_beta": (1001, 0), "lambda_opt": (1001, 1001), "u_opt": (1001, 1001),
}
PAPER_K1_BELOW_K0 = 883  # samples where K1 (prop) < K0

SPATIAL_RATE = 10.0  # [Hz]: 21 samples over each spatial trajectory
SPATIAL = {  # scenario -> metric -> (min, t at min [s]) at SPATIAL_RATE
    "dual_panda_box": {
        "K0": (1.4145014503424909, 1.5), "K1": (1.4145014501870476, 1.5),
        "K_alpha": (1.414511977449862, 1.5), "lambda_opt": (2.024964589412488, 1.8),
        "u_opt": (0.41212751363455596, 0.8), "K_alpha_beta": (2.012880910313593, 1.8),
    },
    "tri_panda_tray": {
        "K0": (1.9487065010799913, 2.0), "K1": (1.882791973729685, 2.0),
        "K_alpha": (1.9891164445354055, 2.0), "lambda_opt": (3.7068691288912907, 0.4),
        "u_opt": (0.35729247341412446, 1.9), "K_alpha_beta": (3.0872821672879835, 0.4),
    },
}
SPATIAL_CERTIFICATES = {  # (claiming, certified) of 21
    "dual_panda_box": {"K0": (21, 5), "K1": (21, 21), "K_alpha": (21, 21),
                       "K_alpha_beta": (21, 0), "lambda_opt": (21, 21), "u_opt": (21, 21)},
    "tri_panda_tray": {"K0": (21, 0), "K1": (21, 21), "K_alpha": (21, 21),
                       "K_alpha_beta": (21, 0), "lambda_opt": (21, 21), "u_opt": (21, 21)},
}


def check_pin(name: str, t: np.ndarray, values: np.ndarray, pin: tuple[float, ...]) -> None:
    """min, where it is reached, and mean. The trajectories are periodic, so the minimum
    can be (nearly) tied between cycles: the value at the pinned time must be the minimum.
    """
    assert float(np.min(values)) == pytest.approx(pin[0], rel=REL), f"{name} min"
    at = np.flatnonzero(np.abs(t - pin[1]) < T_TOL)
    assert at.size == 1 and values[at[0]] == pytest.approx(pin[0], rel=REL), f"{name} t at min"
    if len(pin) > 2:
        assert float(np.mean(values)) == pytest.approx(pin[2], rel=REL), f"{name} mean"


# --- default tier: the batch path over the paper trajectory ---------------------------


@pytest.fixture(scope="module")
def paper_batch(paper_samples):
    return batch_metrics(paper_samples)


@pytest.mark.parametrize("name", sorted(PAPER))
def test_paper_headline_figures(paper_samples, paper_batch, name):
    assert len(paper_samples) == 1001
    check_pin(name, paper_samples.t, getattr(paper_batch, name), PAPER[name])


def test_paper_k0_k1_certificates_and_k1_below_k0(paper_samples, paper_batch):
    for name, cert in (("K0", certify_k0(paper_samples)), ("K1", certify_k1(paper_samples))):
        assert (int(cert.claimed.sum()), int(cert.certified.sum())) == PAPER_CERTIFICATES[name]
    assert int(np.sum(paper_batch.K1 < paper_batch.K0)) == PAPER_K1_BELOW_K0


# --- slow tier: the whole study ------------------------------------------------------


@pytest.fixture(scope="module")
def paper_study(paper_scenario, paper_samples):
    return run_study(paper_scenario, samples=paper_samples)


@pytest.mark.slow
def test_paper_study_figures_and_certificate_counts(paper_study):
    r = paper_study
    for name, pin in {**PAPER, **PAPER_STUDY_ONLY}.items():
        check_pin(name, r.t, r.columns[name], pin)
    counts = certificate_counts(r)
    for name, (claimed, certified) in PAPER_CERTIFICATES.items():
        assert (counts[name]["claimed"], counts[name]["certified"]) == (claimed, certified), name
    assert int(np.sum(r.columns["K1"] < r.columns["K0"])) == PAPER_K1_BELOW_K0


@pytest.mark.slow
@pytest.mark.parametrize("scenario", sorted(SPATIAL))
def test_spatial_minima_and_certificate_counts(scenario):
    s = load_spatial(scenario)
    r = run_study(s, samples=build_samples(s, rate=SPATIAL_RATE))
    assert r.t.size == 21
    for name, pin in SPATIAL[scenario].items():
        check_pin(name, r.t, r.columns[name], pin)
    counts = certificate_counts(r)
    for name, (claimed, certified) in SPATIAL_CERTIFICATES[scenario].items():
        assert (counts[name]["claimed"], counts[name]["certified"]) == (claimed, certified), \
            (scenario, name)
