"""Closed loop in MuJoCo: the team carries the object along the whole trajectory (P9).

The team and the object are the MuJoCo model of :mod:`allocator.check.model`, the one
`validate` checks, welded at the grasps (a scenario with grasps that can slip runs in
:mod:`allocator.check.contact_sim` instead). Arm i's joints get

    τ_i = clip(τ_ff,i(t) + K_p (q_i^d(t) − q_i) + K_d (q̇_i^d(t) − q̇_i), ±τ_max,i),
    τ_ff,i = τ'_i + J_iᵀ h_i,

with h_i method M's allocation at the nominal load (FORMULATIONS.md, P9). M is
``P5_qp`` (P5's torque-minimal QP, the default) or any method of `METHODS`: each
implies an allocation at scale 1. The torque limits are the scenario's times
``scale``; the plan (q^d, q̇^d, τ'_i, h_i) is computed at those limits.

Physics. The welds are held rigidly: at every state the accelerations are those of
MuJoCo's own M, bias and passive forces and weld Jacobian J with J q̈ = a_ref,

    q̈ = q̈_u + M⁻¹ Jᵀ f,  (J M⁻¹ Jᵀ) f = a_ref − J q̈_u,

solved by LU with 1e-12 of the largest diagonal added and two passes of iterative
refinement (the welds of planar arms repeat rows, so J M⁻¹ Jᵀ is singular; the
regularisation moves f only along null(Jᵀ), and q̈ is unique). It is the rigid limit
that `validate`'s refined solve converges to (the tests compare the two).
The state is integrated by classical Runge–Kutta 4 on MuJoCo's configuration space
(``mj_integratePos``, the object's quaternion included), the control law evaluated at
every stage. The plan is sampled at ``rate``; between samples the feed-forward is the
cubic spline through its samples and q^d, q̇^d are cubic Hermite from (q, q̇) and (q̇,
q̈), so a coarse plan adds its interpolation error to the tracking error (on the paper
circle and on the two Pandas at 20 Hz, P5's run stays within 2 µm). The integrator step
is the sample interval divided into ⌈1 / (rate · step)⌉ equal steps, so at most
``step``. The step must resolve the fastest closed-loop mode: ρ, the largest
|eigenvalue| of the loop linearised on the welds (M, K_p, K_d and the URDF damping
reduced to the null space of the weld Jacobian), is evaluated at a few samples and step
· ρ ≤ 2.5 is required (RK4 is stable to 2.78 on the real axis); a larger step is refused
with the largest one allowed. At the defaults (``step`` = 2 ms, K_p = 20 N·m/rad, K_d =
0.5 N·m·s/rad on every joint) halving the step changes the peak object position error on
the paper circle by less than 1e-7 m (``tests/test_simulate.py``, ``CONVERGENCE``).

Outputs per plan sample: the object's position error ‖p − p^d‖ [m] and orientation
error ∠(R^dᵀ R) [rad], each arm's worst utilisation max_j |τ_j| / τ_max,j before and
after clipping, the number of saturated joints (|τ_j| > τ_max,j (1 + 1e-9) before
clipping) and the largest weld gap [m] (the integration's drift off the grasps). The
saturated time counts the integrator steps that start with a saturated joint.
"""

from __future__ import annotations

import numpy as np

from ..drives import range_use
from ..errors import ScenarioError
from ..progress import progress_bar
from ..scene.scenario import Scenario
from ..scene.trajectory import object_motion
from .closed_loop import (
    DEFAULT_GAINS,
    DEFAULT_METHOD,
    DEFAULT_STEP,
    MAX_STEPS,
    REFINE,
    REGULARISATION,
    RK4,
    RK4_LIMIT,
    SATURATION_TOL,
    STABILITY_SAMPLES,
    FeedForward,
    Gains,
    SimulationResult,
    _finite_number,
    _hermite_coefficients,
    _object_errors,
    _Plan,
    _substeps,
    _Team,
    check_method,
    check_scale,
    check_step,
    feed_forward,
    methods,
    parse_gains,
    parse_number,
    plan_run,
    scale_limits,
)
from .contact_sim import simulate_contacts
from .model import MujocoSettings, build_model
from .validate import set_state

__all__ = [
    "DEFAULT_GAINS", "DEFAULT_METHOD", "DEFAULT_STEP", "MAX_STEPS", "REFINE", "REGULARISATION",
    "RK4", "RK4_LIMIT", "SATURATION_TOL", "STABILITY_SAMPLES", "FeedForward", "Gains",
    "SimulationResult", "_Plan", "_Team", "_finite_number", "_hermite_coefficients",
    "_object_errors", "_substeps", "check_method", "check_scale", "check_step", "feed_forward",
    "methods", "parse_gains", "parse_number", "scale_limits", "simulate"]


def simulate(scenario: Scenario, method: str = DEFAULT_METHOD, scale: float = 1.0,
             gains: Gains | None = None, rate: float | None = None,
             step: float = DEFAULT_STEP, settings: MujocoSettings | None = None,
             ) -> SimulationResult:
    """Run the team in closed loop along the whole trajectory (see the module docstring).

    A scenario with a grasp that can slip runs `simulate_contacts` instead (MuJoCo's
    contacts at its default `ContactSettings`; ``settings`` is for welds only) and
    returns its `ContactSimulationResult`, the slips included.

    Args:
        scenario: the study.
        method: ``P5_qp`` (default) or a name in `METHODS`: the feed-forward allocation.
        scale: torque limits × ``scale`` (> 0), in the plan and in the drives.
        gains: joint PD gains (default `DEFAULT_GAINS`).
        rate: plan sample rate [Hz] (default the scenario's); outputs are per sample.
        step: largest integrator step [s].
        settings: MuJoCo options of the model (`validate`'s by default).

    Raises:
        ScenarioError: unknown method, scale ≤ 0, bad gains, rate or step.
    """
    if any(a.contact is not None for a in scenario.arms):  # MuJoCo's own contacts
        return simulate_contacts(scenario, method, scale, gains, rate, step)
    run = plan_run(scenario, method, scale, gains, rate, step)
    scaled, gains, arms, plan, step = run.scaled, run.gains, run.arms, run.plan, run.step
    S, n_sub = len(plan), run.substeps
    ff = feed_forward(plan, method)
    motion = object_motion(scaled.trajectory, rate)
    team = build_model(scaled, arms, settings)
    between = _Plan.build(plan.t, np.hstack(plan.q), np.hstack(plan.dq), np.hstack(plan.ddq),
                          np.hstack(ff.torques))
    sim = _Team(team, between, gains, [a.drive for a in arms])
    rho = 0.0
    for k in np.unique(np.linspace(0, S - 1, STABILITY_SAMPLES).round().astype(int)):
        set_state(team, sim.data, tuple(x[k] for x in plan.q), tuple(x[k] for x in plan.dq),
                  motion, int(k))
        rho = max(rho, sim.loop_rate())
    h_used = float(np.max(np.diff(plan.t))) / n_sub if S > 1 else step
    if h_used * rho > RK4_LIMIT:
        raise ScenarioError(scenario.path, "step", f"{h_used:.3g} s is too long for the gains "
                            f"K_p = {gains.kp:g}, K_d = {gains.kd:g}: the loop's fastest rate is "
                            f"{rho:.4g} /s, so RK4 needs a step ≤ {RK4_LIMIT / rho:.3g} s")
    set_state(team, sim.data, tuple(x[0] for x in plan.q), tuple(x[0] for x in plan.dq),
              motion, 0)
    rows = []
    with progress_bar((S - 1) * n_sub, "closed loop (RK4 steps)", enabled=False) as tick:
        for k in range(S - 1):
            rows.append(sim.record(k, motion))
            h = float(plan.t[k + 1] - plan.t[k]) / n_sub
            for j in range(n_sub):
                sim.step(k, j / n_sub, 1 / n_sub, h)
            tick(n_sub)
    rows.append(sim.record(S - 1, motion))
    dp, dR, before, after, sat, gap = (np.array(c) for c in zip(*rows, strict=True))
    tau_ff = range_use(np.hstack(ff.torques), *sim.drive.bounds(np.hstack(plan.dq)))
    return SimulationResult(
        scenario=scenario.name, method=method, scale=float(scale), gains=gains,
        step=h_used, loop_rate=rho, t=plan.t.copy(),
        position_error=dp, orientation_error=dR, utilisation_before=before,
        utilisation_after=after, saturated=sat.astype(int), weld_gap=gap,
        capability=ff.capability, capability_label=ff.capability_label,
        feedforward_utilisation=np.max(np.abs(tau_ff), axis=1),
        saturated_time=sim.saturated_time, peak_utilisation=sim.peak, missing=ff.missing,
        fallback=ff.fallback, arm_names=tuple(a.name for a in arms),
        settings=team.settings.as_dict())
