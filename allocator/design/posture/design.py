"""Posture design for redundant arms: the postures that maximise λ* (P4).

With 7-DoF arms the grasp pose does not fix q. Each arm follows the posture
rule of :mod:`allocator.arms.posture` (q = argmin ‖q − q_ref,i‖² on the grasp pose,
q_ref,i the scenario's ``ik_seed``), which decides q, q̇, q̈ and with them τ'_i
and J_i. The design chooses each arm's posture at the first design sample s0,
and that posture becomes its reference: q_ref,i = q_{s0,i}. So the new
``ik_seed`` is a posture the arm really takes, and IK pulled toward it lands on
it exactly at s0. With one sample it maximises λ* at t; over several,
min_s λ*_s along the trajectory.

The parts:

- :mod:`allocator.design.posture.pipeline`: the design path (design samples and the
  bridge samples between them, `posture_case`) and the numeric pipeline on it
  (IK with the pull, the rule's exact rates, Pinocchio's τ' and J, then P4 by
  `programs.load.build_p4` and HiGHS: `evaluate`);
- :mod:`allocator.design.posture.nlp`: the smooth non-convex NLP (the program is stated
  there), solved by IPOPT (CasADi, exact Hessian);
- :mod:`allocator.design.posture.search`: random admissible postures, screened for the
  IPOPT starts, and the brute-force baseline;
- here: `design_posture`, which runs IPOPT from several starts (the scenario's
  own posture and the best of the screen), re-evaluates every IPOPT posture by
  the same pipeline and confirms a design only where the two agree.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass, field
from time import perf_counter

import numpy as np

from ...errors import AllocatorError, ScenarioError
from ...methods.nlp import ACCEPTED
from ...sample import first_minimum
from ...scene.scenario import Scenario
from ...scene.trajectory import object_motion
from ..nlp import run_ipopt
from .nlp import SMOOTH_WEIGHT, PostureNlp, build_posture_nlp, initial_point
from .pipeline import (
    BRIDGE_DT,
    PostureCase,
    PostureEvaluation,
    evaluate,
    posture_case,
    postures_at_anchor,
    try_evaluate,
)
from .search import Baseline, brute_force, screen_postures

__all__ = [  # the design, and the names of its parts that its users and tests reach here
    "ACCEPTED", "AGREE_TOL", "PostureDesign", "StartResult", "before_postures",
    "design_posture", "evaluate", "initial_point", "posture_case", "postures_at_anchor",
]

AGREE_TOL = 1e-6  # |λ_IPOPT − λ_numeric| accepted at a re-evaluated design
DIVERSE_GAP = 0.3  # [rad] least anchor-posture difference between two IPOPT starts
POLISH_ROUNDS = 4  # IPOPT runs per start at most (see `_run`)


@dataclass(frozen=True)
class StartResult:
    """One multi-start run (see `_run`).

    Attributes:
        name: the start. status: IPOPT's status at its last run.
        q_ref: the run's design (anchor postures). lam_numeric: λ*_s there by the
            numeric pipeline. lam_ipopt: IPOPT's λ_s at its last run.
        confirmed: IPOPT's optimum is ``q_ref`` and the pipeline agrees (`_agree`).
        start_value: min λ* of the start. rounds: IPOPT runs. runtime: [s].
    """

    name: str
    status: str
    q_ref: tuple[np.ndarray, ...]
    lam_ipopt: np.ndarray
    lam_numeric: np.ndarray
    confirmed: bool
    start_value: float
    rounds: int
    runtime: float

    @property
    def agrees(self) -> bool:
        """IPOPT converged and the pipeline confirms it (`_agree`)."""
        return self.confirmed


def _agree(lam_ipopt: np.ndarray, lam_numeric: np.ndarray) -> bool:
    """min_s λ agrees to AGREE_TOL, and λ*_s ≥ IPOPT's λ_s − AGREE_TOL at every sample.

    IPOPT maximises min_s λ_s only, so at a sample that does not bind its λ_s is a
    feasible value, not the maximum; the pipeline's λ*_s must be at least that.
    """
    return abs(float(lam_numeric.min() - lam_ipopt.min())) <= AGREE_TOL and \
        bool(np.all(lam_numeric >= lam_ipopt - AGREE_TOL))


@dataclass(frozen=True)
class PostureDesign:
    """Before/after of a posture design.

    Attributes:
        scenario: the input scenario.
        times: (S,) the design samples [s].
        q_ref_before, q_ref_after: per arm (n,) [rad]; ``after`` is the new ik_seed,
            the designed posture at ``times[0]``.
        lam_before, lam_after: (S,) λ* by the numeric pipeline at the two postures.
        lam_ipopt: (S,) λ_s at IPOPT's optimum: if ``confirmed``, their minimum agrees
            with min lam_after to AGREE_TOL (at a sample that does not bind, λ_s is
            only a feasible value).
        confirmed: the chosen design is an IPOPT optimum that the pipeline confirms;
            False only if no run was confirmed (then the best pipeline value is kept).
        starts: every IPOPT run, the chosen one is ``starts[best]``.
        baseline: the brute-force result, or None if not run.
        smooth_weight: w [1/rad²].
        runtime: [s] per phase: "build", "starts", "ipopt", "baseline".
        case, nlp: the targets and the built NLP, for checks.
    """

    scenario: Scenario
    times: np.ndarray
    q_ref_before: tuple[np.ndarray, ...]
    q_ref_after: tuple[np.ndarray, ...]
    lam_before: np.ndarray
    lam_after: np.ndarray
    lam_ipopt: np.ndarray
    confirmed: bool
    starts: tuple[StartResult, ...]
    best: int
    baseline: Baseline | None
    smooth_weight: float
    runtime: dict[str, float]
    case: PostureCase = field(repr=False, compare=False)
    nlp: PostureNlp = field(repr=False, compare=False)

    @property
    def before(self) -> float:
        """min_s λ*_s at the scenario's ik_seed."""
        return float(self.lam_before.min())

    @property
    def after(self) -> float:
        """min_s λ*_s at the designed ik_seed (numeric pipeline)."""
        return float(self.lam_after.min())

    def optimised_scenario(self, name: str | None = None) -> Scenario:
        """The scenario with every arm's ik_seed replaced by its designed q_ref."""
        arms = tuple(dataclasses.replace(a, ik_seed=np.array(q, float))
                     for a, q in zip(self.scenario.arms, self.q_ref_after, strict=True))
        return dataclasses.replace(self.scenario, arms=arms, path="",
                                   name=name or f"{self.scenario.name}_posture")

    def summary(self) -> dict[str, object]:
        """Plain numbers for a report: min λ* before/after, baseline, runtimes, seeds."""
        return {
            "times": self.times.tolist(),
            "lambda_before": self.before, "lambda_after": self.after,
            "lambda_ipopt": float(self.lam_ipopt.min()), "confirmed": self.confirmed,
            "baseline_best": None if self.baseline is None else self.baseline.best,
            "baseline_count": None if self.baseline is None else int(self.baseline.values.size),
            "starts": [{"name": r.name, "status": r.status, "rounds": r.rounds,
                        "confirmed": r.confirmed, "lambda_start": r.start_value,
                        "lambda_ipopt": float(r.lam_ipopt.min()),
                        "lambda_numeric": float(r.lam_numeric.min())} for r in self.starts],
            "ik_seed_after": {a.name: q.tolist() for a, q in
                              zip(self.scenario.arms, self.q_ref_after, strict=True)},
            "runtime_s": dict(self.runtime),
        }


def _diverse(ranked: list[PostureEvaluation], count: int) -> list[PostureEvaluation]:
    """The best ``count`` of ``ranked``, spread out.

    A design within DIVERSE_GAP (every joint of every arm, at the anchor) of one
    already taken is skipped; the rest refill the list if it is short.
    """
    taken: list[PostureEvaluation] = []
    for ev in ranked:
        if len(taken) == count:
            break
        if all(max(float(np.abs(a.q[0] - b.q[0]).max()) for a, b in
                   zip(ev.arms, t.arms, strict=True))
               > DIVERSE_GAP for t in taken):
            taken.append(ev)
    rest = [ev for ev in ranked if all(ev is not t for t in taken)]
    return taken + rest[:count - len(taken)]


def _seeds(scenario: Scenario) -> list[np.ndarray]:
    out = []
    for i, a in enumerate(scenario.arms):
        if a.ik_seed is None:
            raise ScenarioError(scenario.path, f"arms[{i}].ik_seed",
                                f"arm '{a.name}' needs an ik_seed: it is the reference "
                                f"posture q_ref that the posture design replaces")
        out.append(np.asarray(a.ik_seed, float))
    return out


def before_postures(case: PostureCase, seeds: Sequence[np.ndarray]) -> list[np.ndarray] | None:
    """The scenario's postures at the anchor sample (IK pulled toward its ik_seed), or None."""
    try:
        return postures_at_anchor(case, seeds)
    except AllocatorError:
        return None


def _anchored(case: PostureCase, q_from: Sequence[np.ndarray], q_to: Sequence[np.ndarray],
              alpha: float) -> PostureEvaluation | None:
    """The admissible design with anchors q_from + α (q_to − q_from), or None.

    The mixed anchors are put back on the anchor poses by IK with the pull.
    """
    mix = [a + alpha * (b - a) for a, b in zip(q_from, q_to, strict=True)]
    try:
        return try_evaluate(case, postures_at_anchor(case, mix))
    except AllocatorError:
        return None


def _run(nlp: PostureNlp, case: PostureCase, name: str, ev: PostureEvaluation) -> StartResult:
    """IPOPT from ``ev``, checked and, where needed, repaired by the numeric pipeline.

    Each IPOPT run starts from the best design so far (its pipeline states). Its
    optimum is confirmed when the pipeline at its anchors gives the same min λ*
    (`_agree`) and the run ends. Otherwise IPOPT ended some sample on another
    minimum of the rule than IK's continuation from the sample before; then the
    anchors are moved from the best design toward IPOPT's by a backtracking step
    (α = 1, ½, ¼, ⅛), the first one that raises the pipeline's min λ* is taken,
    and IPOPT runs again (at most POLISH_ROUNDS runs). So the run's value never
    falls below its start.

    Raises:
        SolverFailed: IPOPT raised a runtime error (`design.nlp.run_ipopt`).
    """
    t0 = perf_counter()
    start_value, best = ev.worst, ev
    status, lam_ipopt, confirmed, rounds = "", np.empty(0), False, 0
    while rounds < POLISH_ROUNDS:
        rounds += 1
        x, status, _ = run_ipopt(nlp.solver, initial_point(nlp, best), nlp.lbx, nlp.ubx,
                                 nlp.lbg, nlp.ubg)
        lam_ipopt = x[nlp.lam_rows]
        q_new = [x[nlp.layout[f"q0,{i}"]] for i in range(len(case.arms))]
        q_old = [st.q[0] for st in best.arms]
        step = _anchored(case, q_old, q_new, 1.0) if status in ACCEPTED else None
        if step is not None and _agree(lam_ipopt, step.lam) and \
                step.worst >= best.worst - AGREE_TOL:
            best, confirmed = step, True
            break
        for alpha in (1.0, 0.5, 0.25, 0.125):
            step = _anchored(case, q_old, q_new, alpha)
            if step is not None and step.worst > best.worst + AGREE_TOL:
                best = step
                break
        else:
            break  # no step improves the pipeline's value: keep the best design
    return StartResult(name, status, tuple(st.q[0] for st in best.arms), lam_ipopt, best.lam,
                       confirmed, start_value, rounds, perf_counter() - t0)


def design_posture(scenario: Scenario, t: float | Sequence[float] | None = None,
                   samples: int = 1, starts: int = 4, pool: int = 24, screen: int = 64,
                   baseline: int = 0, bridge_dt: float = BRIDGE_DT,
                   smooth_weight: float = SMOOTH_WEIGHT, seed: int = 0,
                   backend: str | None = None) -> PostureDesign:
    """Design every arm's reference posture (ik_seed) to maximise λ* (`posture_nlp`'s NLP).

    Args:
        scenario: a spatial scenario whose arms all have an ik_seed.
        t: the instant(s) [s]; None with ``samples = 1`` is the sample where λ* is
            lowest at the current ik_seed among 11 evenly spaced ones, and None with
            ``samples > 1`` is ``samples`` evenly spaced instants over the trajectory.
        samples: number of design samples when ``t`` is None.
        bridge_dt: spacing of the bridge samples between design samples [s].
        starts: IPOPT runs from random postures, in addition to the scenario's own:
            the best ``starts`` of the screened designs by the numeric pipeline's
            min λ*, no two within DIVERSE_GAP of each other.
        pool: random admissible postures drawn per arm for the screen.
        screen: random combinations of the arms' pooled postures screened (all if
            there are fewer), before coordinate sweeps over the pool (`screen_postures`).
        baseline: number of random self-motion postures for the brute-force
            baseline (0: none).
        smooth_weight: w of Σ‖q_{s+1} − q_s‖² [1/rad²].
        seed: of the random starts (the baseline uses ``seed + 1``).
        backend: the symbolic backend (default: the first available).

    Raises:
        AllocatorError: no start could be evaluated, or the scenario's own ik_seed
            cannot be evaluated.
        SolverFailed: IPOPT raised a runtime error.
    """
    seeds = _seeds(scenario)
    t_all = object_motion(scenario.trajectory).t
    if t is not None:
        times = np.atleast_1d(np.asarray(t, float))
    elif samples > 1:
        times = np.linspace(t_all[0], t_all[-1], samples)
    else:
        probe = posture_case(scenario, np.linspace(t_all[0], t_all[-1], 11), backend=backend)
        lam = evaluate(probe, seeds).lam  # its worst instant: the first at min λ, NaN worst
        times = probe.times[[first_minimum(np.where(np.isnan(lam), -np.inf, lam)) or 0]]
    timer: dict[str, float] = {}
    t0 = perf_counter()
    case = posture_case(scenario, times, backend=backend, bridge_dt=bridge_dt)
    nlp = build_posture_nlp(case, smooth_weight)
    timer["build"] = perf_counter() - t0
    t0 = perf_counter()
    before = evaluate(case, seeds)
    candidates = []
    own = before_postures(case, seeds)
    if own is not None and (ev := try_evaluate(case, own)) is not None:
        candidates.append(("ik_seed", ev))
    if starts:
        screened = screen_postures(case, pool, max(screen, starts), np.random.default_rng(seed))
        candidates += [(f"random{m + 1}", ev) for m, ev in
                       enumerate(_diverse(screened, starts))]
    timer["starts"] = perf_counter() - t0
    t0 = perf_counter()
    runs = tuple(_run(nlp, case, name, ev) for name, ev in candidates)
    timer["ipopt"] = perf_counter() - t0
    if not runs:
        raise AllocatorError("posture design: no start could be evaluated (the scenario's "
                             "posture and every screened one failed the numeric pipeline)")
    confirmed = [k for k, r in enumerate(runs) if r.confirmed]
    best = max(confirmed or range(len(runs)), key=lambda k: runs[k].lam_numeric.min())
    base = None
    if baseline:
        base = brute_force(case, baseline, seed + 1)
        timer["baseline"] = base.runtime
    win = runs[best]
    return PostureDesign(scenario, case.times, tuple(seeds), win.q_ref, before.lam,
                         win.lam_numeric, win.lam_ipopt, win.confirmed, runs, best, base,
                         smooth_weight, timer, case, nlp)
