"""P6's path: the grid of path points and the team's dynamics along the path (`PathDynamics`).

The path x(s) is the scenario's geometry (`allocator.scene.trajectory.path_points`); each
arm's q_i(s), q_i′, q_i″ come from the study's IK and exact-rate machinery
(`allocator.arms.tracking.track` on the path sampled with ṡ = 1, s̈ = 0), and the stage
quantities from RNEA (`allocator.programs.min_time.PathDynamics`).
"""

from __future__ import annotations

import numpy as np

from ..arms.model import ArmModel
from ..arms.states import load_arms, task_rows, track
from ..errors import AllocatorError, ScenarioError
from ..programs.min_time import PathDynamics
from ..scene.contact import team_contacts
from ..scene.scenario import Scenario
from ..scene.trajectory import ObjectMotion, path_length, path_points
from ..spatial import object_wrench


def path_grid(scenario: Scenario, intervals: int) -> np.ndarray:
    """s_k = k L / K, k = 0 … K, over the scenario's whole path."""
    if intervals < 1:
        raise AllocatorError(f"the path grid needs ≥ 1 interval, got {intervals}")
    return np.linspace(0.0, path_length(scenario.trajectory), intervals + 1)


def path_dynamics(scenario: Scenario, s: np.ndarray,
                  arms: tuple[ArmModel, ...] | None = None) -> PathDynamics:
    """w_a, w_b, w_g, J_i, a_i, b_i, g_i, c_i at the path points ``s`` (`PathDynamics`).

    q_i, q_i′, q_i″ are the study's IK and exact joint rates (`track`) on the path
    run at ṡ = 1, s̈ = 0 (``t`` = s in their messages). Then, with RNEA τ(q, q̇, q̈)
    (`ArmModel.bias_torque`, damping D_i q̇ included): g_i = τ(q, 0, 0; g),
    a_i = τ(q, 0, q′; 0) = M q′, b_i = τ(q, q′, q″; 0) − D q′, c_i = D q′.
    """
    tr = scenario.trajectory
    if tr.kind == "line" and np.any(np.asarray(tr.angular_velocity) != 0):
        raise ScenarioError(scenario.path, "trajectory.angular_velocity",
                            "must be zero for a time law along a line's path")
    arms = arms or load_arms(scenario)
    pp = path_points(tr, np.asarray(s, float))
    P, d, rows = pp.s.size, scenario.d, task_rows(scenario)
    motion = ObjectMotion(pp.s, pp.position, pp.rotation, pp.d1, pp.d2, pp.omega1, pp.omega2)
    Iw = pp.rotation @ scenario.object.inertia @ pp.rotation.transpose(0, 2, 1)
    m, zero = scenario.object.mass, np.zeros((P, 3))
    wa = object_wrench(m, Iw, pp.d1, zero, pp.omega1, np.zeros(3), d)
    wb = object_wrench(m, Iw, pp.d2, pp.omega1, pp.omega2, np.zeros(3), d)
    wg = object_wrench(m, Iw, zero, zero, zero, scenario.gravity, d)
    offsets = np.einsum("sij,nj->sni", pp.rotation, np.array([a.spec.grasp_point for a in arms]))
    out: dict[str, list[np.ndarray]] = {k: [] for k in ("J", "a", "b", "g", "c", "q", "q1", "q2")}
    g0 = np.zeros(3)
    for arm in arms:
        states = track(arm, motion, rows)
        q = np.array([st.q for st in states])
        q1 = np.array([st.dq for st in states])
        q2 = np.array([st.ddq for st in states])
        D = np.asarray(arm.model.damping, float)
        zn = np.zeros(arm.n)
        out["J"].append(np.stack([arm.jacobian_in_world(qk)[list(rows)] for qk in q]))
        out["g"].append(np.stack([arm.bias_torque(qk, zn, zn, scenario.gravity) for qk in q]))
        out["a"].append(np.stack([arm.bias_torque(qk, zn, q1k, g0) for qk, q1k in zip(
            q, q1, strict=True)]))
        out["b"].append(np.stack([arm.bias_torque(qk, q1k, q2k, g0) - D * q1k for qk, q1k, q2k
                                  in zip(q, q1, q2, strict=True)]))
        out["c"].append(D * q1)
        out["q"].append(q)
        out["q1"].append(q1)
        out["q2"].append(q2)
    tup = {k: tuple(v) for k, v in out.items()}
    return PathDynamics(pp.s, wa, wb, wg, offsets, tup["J"], tup["a"], tup["b"], tup["g"],
                        tup["c"], tuple(a.tau_max for a in arms), tuple(a.name for a in arms),
                        tup["q"], tup["q1"], tup["q2"],
                        tuple(np.asarray(a.velocity_max, float) for a in arms),
                        tuple(a.drive for a in arms),
                        contacts=team_contacts(scenario.arms, pp.rotation))
