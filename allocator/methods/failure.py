"""P7 over a trajectory: λ* of the survivors when one arm fails, certified.

For every arm j and both failure modes of FORMULATIONS.md, P7 (see
:mod:`allocator.programs.failure`):

- ``lambda_release_<arm>``: arm j lets go (h_j = 0); λ* of the others (P4 on the
  reduced team);
- ``lambda_limp_<arm>``: arm j keeps its grasp with τ_j = 0, so it loads the
  object with h_j = −J_j^{−T} τ'_j (not scaled by λ); λ* of the others carrying
  h_o^d plus that load. NaN where J_j is not square or is singular, with the
  one-line reason in `FailureStudy.reasons`.

Each value comes with the survivors' allocation at the nominal load, by P5
(min u s.t. Σ_{i≠j} G_i h_i = h_o^d − G_j h_j, |τ'_i + J_iᵀ h_i| ≤ u τ_max,i),
certified by `certify_wrenches` against the object's wrench plus the failed
arm's load: ``certified_<mode>_<arm>`` is 1 where λ ≥ 1 and that allocation is
within every survivor's limits and balances the object. ``util_<mode>_<arm>``
is its worst utilisation u*.

The LPs run on the one loop over samples (`allocator.fast.loop.lp_series`, on the
warm layer `allocator.solvers.warm`): P4's and P5's data for the survivors, with the
failed arm's −G_j h_j written into the balance rows. They follow its policy: +inf
(``unbounded``) where nothing limits the survivors' load, NaN (``infeasible``) where
they cannot carry it at all. A failure that leaves nothing to carry (h_o^d − G_j h_j
= 0 and every survivor holds itself) has λ = +inf and P5's allocation h = 0: it is
survived.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..fast.loop import lp_series, stacked_fill
from ..programs.certify import Certification, certify_wrenches
from ..programs.failure import drop_arm, limp_balance, limp_load
from ..programs.load import P4Data, P5Data
from ..programs.stacked import stack, team_of
from ..sample import Samples, first_minimum
from ..solvers.warm import OPTIMAL, outcome_names

MODES = ("release", "limp")
SURVIVE_TOL = 1e-9  # λ* ≥ 1 − this counts as surviving (LP round-off)
CHUNK = 2048  # samples whose LP data are held at once


@dataclass(frozen=True)
class FailureStudy:
    """P7 for every arm and mode over S samples.

    Attributes:
        t: (S,) [s]. arm_names: per arm.
        columns: ``lambda_<mode>_<arm>``, ``certified_<mode>_<arm>`` (1.0/0.0),
            ``util_<mode>_<arm>`` (S,) each.
        reasons: column → one line why it is NaN at samples where it is undefined
            (limp of a non-square or singular J_j).
        certifications: ``<mode>_<arm>`` → the survivors' `Certification`.
        wrenches: ``<mode>_<arm>`` → (S, N − 1, d) the survivors' h_i at λ* [N, N·m].
        status: ``lambda_<mode>_<arm>`` → (S,) P7's outcome per sample
            (`allocator.solvers.base.OUTCOMES`), ``undefined`` where the mode is refused.
    """

    t: np.ndarray
    arm_names: tuple[str, ...]
    columns: dict[str, np.ndarray]
    reasons: dict[str, str]
    certifications: dict[str, Certification]
    wrenches: dict[str, np.ndarray]
    status: dict[str, np.ndarray] = dataclasses.field(default_factory=dict)


def failure_study(samples: Samples, backend: str = "auto") -> FailureStudy:
    """λ*_release,j and λ*_limp,j for every arm j, certified (see the module).

    Args:
        samples: the trajectory, the full team (N ≥ 2).
        backend: the LP engine, ``"auto"``, ``"daqp"`` or ``"highs"`` (`make_engine`).
    """
    S, N, d = len(samples), samples.n_arms, samples.d
    size = max(1, min(CHUNK, S))
    cols: dict[str, np.ndarray] = {}
    reasons: dict[str, str] = {}
    certs: dict[str, Certification] = {}
    wrenches: dict[str, np.ndarray] = {}
    status: dict[str, np.ndarray] = {}
    for j, name in enumerate(samples.arm_names):
        survivors = drop_arm(samples, j)
        team, st = team_of(survivors), stack(survivors)
        for mode in MODES:
            key = f"{mode}_{name}"
            if mode == "release":
                rhs, skip = np.zeros((S, d)), np.zeros(S, bool)
            else:
                limp = limp_load(samples, j)
                rhs = -limp_balance(samples, j, np.nan_to_num(limp.wrench))
                skip = ~limp.defined
                if limp.reason:
                    for c in ("lambda", "certified", "util"):
                        reasons[f"{c}_{key}"] = limp.reason
            carried = dataclasses.replace(st, load=rhs)  # the failed arm's load moved right
            p4, p5 = P4Data(team, size), P5Data(team, size)
            lam_run = lp_series(p4, stacked_fill(p4, carried), S, backend, skip=skip)
            u_run = lp_series(p5, stacked_fill(p5, carried), S, backend, skip=skip)
            lam, u = lam_run.value, u_run.value
            h_nom = u_run.x[:, :(N - 1) * d].reshape(S, N - 1, d)  # NaN where P5 has none
            target = dataclasses.replace(survivors, wrench_object=samples.wrench_object + rhs)
            cert = certify_wrenches(target, h_nom, lam, f"lambda_{key}",
                                    claimed=lam >= 1.0 - SURVIVE_TOL)
            ok = cert.certified & (u_run.code == OPTIMAL) & ~skip
            certs[key] = dataclasses.replace(cert, certified=ok)
            wrenches[key] = lam_run.x[:, :(N - 1) * d].reshape(S, N - 1, d)
            cols[f"lambda_{key}"] = lam
            cols[f"certified_{key}"] = ok.astype(float)
            cols[f"util_{key}"] = np.where(skip, np.nan, u)
            words = outcome_names(lam_run.code)
            words[skip] = "undefined"
            status[f"lambda_{key}"] = words
    return FailureStudy(t=np.asarray(samples.t, float), arm_names=tuple(samples.arm_names),
                        columns=cols, reasons=reasons, certifications=certs, wrenches=wrenches,
                        status=status)


def failure_summary(study: FailureStudy) -> dict[str, Any]:
    """Per mode, the worst single failure and whether the task survives it.

    Returns ``{mode: {"worst_arm", "min_lambda", "t_at_min", "status", "survives",
    "arms": {arm: {"min_lambda", "t_at_min", "status", "infeasible", "unbounded",
    "survives", "reason"}}}}``. Per arm, over the samples where the mode is defined:
    ``status`` is ``infeasible`` if P7 is infeasible at some sample (``infeasible``
    counts them: the task does not survive that failure there; ``min_lambda`` None),
    ``unbounded`` if λ = +inf at every sample (nothing limits the survivors' load;
    ``min_lambda`` None), else ``ok`` with ``min_lambda`` the smallest λ and
    ``unbounded`` counting the +inf samples. An arm survives a mode if at EVERY sample
    λ ≥ 1 (to `SURVIVE_TOL`) with a certified allocation; an arm whose mode is refused
    everywhere (``reason``) has ``min_lambda`` and ``survives`` None and is left out of
    the worst. The task survives a mode if it survives the failure of every arm for
    which the mode is defined; the worst arm is an infeasible one, else the smallest λ
    (the first of ties within `allocator.sample.TIE_TOL`, as ``t_at_min`` is the first
    sample at the minimum: `allocator.sample.first_minimum`).
    """
    out: dict[str, Any] = {}
    for mode in MODES:
        arms: dict[str, Any] = {}
        rank: dict[str, float] = {}
        for name in study.arm_names:
            lam = study.columns[f"lambda_{mode}_{name}"]
            cert = study.columns[f"certified_{mode}_{name}"].astype(bool)
            reason = study.reasons.get(f"lambda_{mode}_{name}", "")
            undefined = np.isnan(lam) & bool(reason)
            if undefined.all():
                arms[name] = {"min_lambda": None, "t_at_min": None, "status": "undefined",
                              "survives": None, "reason": reason}
                continue
            infeasible = np.isnan(lam) & ~undefined
            v = np.where(infeasible, -np.inf, np.where(undefined, np.inf, lam))
            k = first_minimum(v)  # the first infeasible sample, else the first at min λ
            assert k is not None
            status = ("infeasible" if infeasible.any() else
                      "unbounded" if np.isposinf(v[k]) else "ok")
            rank[name] = float(v[k])
            arms[name] = {"min_lambda": float(v[k]) if status == "ok" else None,
                          "t_at_min": float(study.t[k]), "status": status,
                          "infeasible": int(infeasible.sum()),
                          "unbounded": int(np.isposinf(lam).sum()),
                          "survives": bool(np.all(cert | undefined)), "reason": reason}
        # the first arm (in the team's order) at the smallest λ, ties within `TIE_TOL`
        at = first_minimum(np.array(list(rank.values()))) if rank else None
        worst = None if at is None else list(rank)[at]
        out[mode] = {"worst_arm": worst,
                     "min_lambda": None if worst is None else arms[worst]["min_lambda"],
                     "t_at_min": None if worst is None else arms[worst]["t_at_min"],
                     "status": None if worst is None else arms[worst]["status"],
                     "survives": bool(rank) and all(arms[a]["survives"] for a in rank),
                     "arms": arms}
    return out
