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

The LPs run on the fast path's warm-started engines (`allocator.fast.lp`): P4's
and P5's data for the survivors, with the failed arm's −G_j h_j written into the
balance rows.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..fast.lp import P4Data, P5Data, make_engine, solve_samples
from ..fast.stacked import stack, team_of
from ..programs.certify import Certification, certify_wrenches
from ..programs.failure import drop_arm, limp_balance, limp_load
from ..sample import Samples

MODES = ("release", "limp")
SURVIVE_TOL = 1e-9  # λ* ≥ 1 − this counts as surviving (LP round-off)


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
    """

    t: np.ndarray
    arm_names: tuple[str, ...]
    columns: dict[str, np.ndarray]
    reasons: dict[str, str]
    certifications: dict[str, Certification]
    wrenches: dict[str, np.ndarray]


def failure_study(samples: Samples, backend: str = "auto") -> FailureStudy:
    """λ*_release,j and λ*_limp,j for every arm j, certified (see the module).

    Args:
        samples: the trajectory, the full team (N ≥ 2).
        backend: the LP engine, ``"auto"``, ``"daqp"`` or ``"highs"`` (`make_engine`).
    """
    S, N, d = len(samples), samples.n_arms, samples.d
    cols: dict[str, np.ndarray] = {}
    reasons: dict[str, str] = {}
    certs: dict[str, Certification] = {}
    wrenches: dict[str, np.ndarray] = {}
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
            p4, p5 = P4Data(team, S), P5Data(team, S)
            p4.fill(st)
            p5.fill(st)
            n4, n5 = p4.n, p5.n
            p4.bu[:, n4:n4 + d] = p4.bl[:, n4:n4 + d] = rhs
            p5.bu[:, n5:n5 + d] = p5.bl[:, n5:n5 + d] = samples.wrench_object + rhs
            x4 = solve_samples(make_engine(p4, backend), samples.t, skip)  # NaN: infeasible
            x5 = solve_samples(make_engine(p5, backend), samples.t, skip)
            lam, u = x4[:, -1], x5[:, -1]
            h_nom = np.nan_to_num(x5[:, :(N - 1) * d].reshape(S, N - 1, d))
            target = dataclasses.replace(survivors, wrench_object=samples.wrench_object + rhs)
            cert = certify_wrenches(target, h_nom, lam, f"lambda_{key}",
                                    claimed=lam >= 1.0 - SURVIVE_TOL)
            ok = cert.certified & np.isfinite(u) & ~skip
            certs[key] = dataclasses.replace(cert, certified=ok)
            wrenches[key] = x4[:, :(N - 1) * d].reshape(S, N - 1, d)
            cols[f"lambda_{key}"] = lam
            cols[f"certified_{key}"] = ok.astype(float)
            cols[f"util_{key}"] = np.where(skip, np.nan, u)
    return FailureStudy(np.asarray(samples.t, float), tuple(samples.arm_names), cols, reasons,
                        certs, wrenches)


def failure_summary(study: FailureStudy) -> dict[str, Any]:
    """Per mode, the worst single failure and whether the task survives it.

    Returns ``{mode: {"worst_arm", "min_lambda", "t_at_min", "survives",
    "arms": {arm: {"min_lambda", "t_at_min", "infeasible", "survives", "reason"}}}}``;
    ``min_lambda`` is None where P7 is infeasible at some sample (``infeasible`` counts
    them: the task does not survive that failure there). An arm
    survives a mode if at every sample λ ≥ 1 (to `SURVIVE_TOL`) with a certified
    allocation; an arm whose mode is refused everywhere (``reason``) has
    ``min_lambda`` None and is left out of the worst. The task survives a mode
    if it survives the failure of every arm for which the mode is defined.
    """
    out: dict[str, Any] = {}
    for mode in MODES:
        arms: dict[str, Any] = {}
        for name in study.arm_names:
            lam = study.columns[f"lambda_{mode}_{name}"]
            cert = study.columns[f"certified_{mode}_{name}"].astype(bool)
            reason = study.reasons.get(f"lambda_{mode}_{name}", "")
            undefined = np.isnan(lam) & bool(reason)
            if undefined.all():
                arms[name] = {"min_lambda": None, "t_at_min": None, "survives": None,
                              "reason": reason}
                continue
            v = np.where(np.isnan(lam) & ~undefined, -np.inf, lam)  # NaN there: infeasible
            v = np.where(undefined, np.inf, v)
            k = int(np.argmin(v))
            infeasible = int((np.isnan(lam) & ~undefined).sum())
            arms[name] = {"min_lambda": float(v[k]) if np.isfinite(v[k]) else None,
                          "t_at_min": float(study.t[k]), "infeasible": infeasible,
                          "survives": bool(np.all(cert | undefined)), "reason": reason}
        rated = {a: r for a, r in arms.items() if r["survives"] is not None}
        worst = min(rated, key=lambda a: (rated[a]["min_lambda"] is not None,
                                          rated[a]["min_lambda"] or 0.0)) if rated else None
        out[mode] = {"worst_arm": worst,
                     "min_lambda": None if worst is None else rated[worst]["min_lambda"],
                     "t_at_min": None if worst is None else rated[worst]["t_at_min"],
                     "survives": bool(rated) and all(r["survives"] for r in rated.values()),
                     "arms": arms}
    return out
