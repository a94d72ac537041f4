"""The posture design's NLP: the postures that maximise λ* (P4), in CasADi for IPOPT.

With 7-DoF arms the grasp pose does not fix q. Each arm follows the posture
rule of :mod:`allocator.arms.posture` (q = argmin ‖q − q_ref,i‖² on the grasp pose),
and the design (:mod:`allocator.design.posture.design`) chooses each arm's posture at
the first design sample s0, which becomes its reference: q_ref,i = q_{s0,i}.
Along the design path p = s0, … of `posture.pipeline.posture_case` (the design
samples 𝒮 and bridge samples between them, where only the rule is kept)::

    max   z − w Σ_{p > 0, i} ‖q_{p,i} − q_{p−1,i}‖²
    over  per (p, i): q, μ, z_null; per (s ∈ 𝒮, i): q̇, μ̇, q̈, μ̈, h; per s: λ_s; z
    s.t.  fk_i(q_{p,i}) = grasp target_{p,i}                 (IK as equality, symbolic fk)
          q_{p,i} − q_{s0,i} = J_i(q_{p,i})ᵀ μ_{p,i}          (the rule's stationarity)
          z_nullᵀ (I − g_q) z_null ≥ c,  J_i z_null = 0,  ‖z_null‖ = 1
                                   (q_{p,i} a strict minimum of the rule, as IK finds)
          |q_{p,i} − q_{p−1,i}| ≤ v_max,i Δt_p               (URDF velocity limits)
          at s ∈ 𝒮: the rule's velocity and acceleration equations (exact q̇, q̈:
          posture.PostureRule.residuals), and P4:
          Σ_i G_i h_{s,i} = λ_s h_o^d(s),  |τ'_i(q, q̇, q̈) + J_i(q)ᵀ h_{s,i}| ≤ τ_max,i
          z ≤ λ_s,  λ_s ≥ 0,  q_lower ≤ q_{p,i} ≤ q_upper.

c is MIN_CURVATURE. With one sample this is the instant design, max λ* at t;
over several it maximises min_s λ*_s, the capability along the trajectory. The
bridges, the velocity limits and the smoothness term keep each arm on the branch
of the rule that IK's continuation follows from sample to sample. It is a
smooth non-convex NLP, solved by IPOPT (CasADi, exact Hessian); `initial_point`
puts a numeric evaluation (`posture.pipeline.evaluate`) into its x.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as cs
import numpy as np

from ...arms.posture import PostureRule
from ...arms.symbolic import SymbolicArm
from ...drives import Drive
from ...errors import AllocatorError
from ...programs.form import variable_layout
from ...solvers.ipopt import POSTURE_OPTIONS
from ...spatial import grasp_matrix
from ..nlp import vee
from .pipeline import MIN_CURVATURE, PostureCase, PostureEvaluation

IPOPT_OPTIONS: dict[str, Any] = POSTURE_OPTIONS
SMOOTH_WEIGHT = 1e-3  # w of the smoothness term [1/rad²]
ROT_TRACE_MIN = 1.0  # trace(R_targetᵀ R) ≥ 1: grasp rotation error below 90°


def _target_part(target: tuple, k: int) -> np.ndarray:
    """Of a target (pose, twist, accel): 0 position, 1 rotation, 2 twist, 3 accel."""
    pose, twist, accel = target
    return (pose.translation, pose.rotation, twist, accel)[k]


def _arm_block(sym: SymbolicArm, rule: PostureRule, drive: Drive) -> cs.Function:
    """The rows of one arm at one sample, as a CasADi function.

    (q, q_ref, μ, q̇, μ̇, q̈, μ̈, h, z, p_t, R_t, v, a) -> (equalities,
    (τ' + Jᵀh − c)/r (the drive's middle and half-range), trace(R_tᵀ R), zᵀ(I − g_q)z).

    z is a unit vector of the null space of J (J z = 0, zᵀz = 1); zᵀ(I − g_q)z is
    the curvature of ½‖q − q_ref‖² along the self-motion. For n = 6 there is no
    self-motion: z is unused and the curvature output is 1.

    Raises:
        AllocatorError: n > 7 (more than one degree of redundancy).
    """
    n = sym.n
    if n > 7:
        raise AllocatorError(f"arm '{sym.name}' has {n} joints: posture design handles one "
                             f"degree of redundancy (n ≤ 7)")
    redundant = n == 7
    q, q_ref, dq, ddq, z = (cs.SX.sym(s, n) for s in ("q", "q_ref", "dq", "ddq", "z"))
    mu, dmu, ddmu, h = (cs.SX.sym(s, 6) for s in ("mu", "dmu", "ddmu", "h"))
    p_t, R_t = cs.SX.sym("p_target", 3), cs.SX.sym("R_target", 3, 3)
    v, a = cs.SX.sym("twist", 6), cs.SX.sym("accel", 6)
    p, R = sym.fk(q)
    J = sym.jacobian(q)
    E = cs.mtimes(R_t.T, R)
    A = rule.kkt(q, mu)[:n, :n]  # I − g_q
    eq = [p - p_t, vee(E), rule.residuals(q, q_ref, mu, dq, dmu, ddq, ddmu, v, a)]
    if redundant:
        eq += [cs.mtimes(J, z), cs.sumsqr(z) - 1.0]
    tau = sym.tau_bias(q, dq, ddq) + cs.mtimes(J.T, h)  # [N·m]
    curvature = cs.mtimes([z.T, A, z]) if redundant else cs.SX(1.0)
    return cs.Function(f"{sym.name}_posture_block",
                       [q, q_ref, mu, dq, dmu, ddq, ddmu, h, z, p_t, R_t, v, a],
                       [cs.vertcat(*eq), (tau - cs.DM(drive.centre)) / cs.DM(drive.half_range),
                        cs.trace(E), curvature],
                       {"cse": True})


def _bridge_block(sym: SymbolicArm, rule: PostureRule) -> cs.Function:
    """The rows of one arm at a bridge sample: the rule without its rates.

    (q, q_ref, μ, z, p_t, R_t) -> (equalities: pose, q − q_ref − Jᵀμ, [J z, zᵀz − 1];
    trace(R_tᵀ R); zᵀ(I − g_q)z).
    """
    n = sym.n
    q, q_ref, z = cs.SX.sym("q", n), cs.SX.sym("q_ref", n), cs.SX.sym("z", n)
    mu = cs.SX.sym("mu", 6)
    p_t, R_t = cs.SX.sym("p_target", 3), cs.SX.sym("R_target", 3, 3)
    p, R = sym.fk(q)
    J = sym.jacobian(q)
    E = cs.mtimes(R_t.T, R)
    eq = [p - p_t, vee(E), q - q_ref - cs.mtimes(J.T, mu)]
    redundant = n == 7
    if redundant:
        eq += [cs.mtimes(J, z), cs.sumsqr(z) - 1.0]
    A = rule.kkt(q, mu)[:n, :n]  # I − g_q
    curvature = cs.mtimes([z.T, A, z]) if redundant else cs.SX(1.0)
    return cs.Function(f"{sym.name}_posture_bridge", [q, q_ref, mu, z, p_t, R_t],
                       [cs.vertcat(*eq), cs.trace(E), curvature], {"cse": True})


@dataclass(frozen=True, eq=False)
class PostureNlp:
    """The built NLP: IPOPT over x, its bounds, and where each variable sits in x.

    Attributes:
        solver: the ``nlpsol``. constraints: x -> g, the same rows, for checks.
        layout: variable name (``q{s},{i}``, ``h{s},{i}``, ``lam{s}``, ``worst``, ...)
            -> slice of x.
        lbx, ubx, lbg, ubg: bounds. lam_rows: indices of λ_s in x.
        torque_rows: indices of the rows (τ' + Jᵀh)/τ_max in g.
        design_at: positions of the design samples in the path.
    """

    solver: cs.Function
    constraints: cs.Function
    layout: dict[str, slice]
    lbx: np.ndarray
    ubx: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray
    lam_rows: np.ndarray
    torque_rows: np.ndarray
    design_at: np.ndarray


def build_posture_nlp(case: PostureCase, smooth_weight: float = SMOOTH_WEIGHT) -> PostureNlp:
    """The program of the module docstring, as a CasADi ``nlpsol`` (IPOPT).

    Variables are named by path sample p and arm i: ``q{p},{i}``, ``mu``, ``z`` at
    every path sample (not μ, z at the anchor p = 0), ``dq``, ``dmu``, ``ddq``,
    ``ddmu``, ``h`` at the design samples; ``lam{s}`` per design sample; ``worst``.
    Between consecutive path samples every joint moves at most v_max Δt (its URDF
    velocity limit): with the bridges this keeps each arm on the rule's branch.
    """
    P, design = len(case.path), {int(p): s for s, p in enumerate(case.design_at)}
    blocks: list[tuple[str, tuple[int, ...]]] = []
    for p in range(P):
        for i, arm in enumerate(case.arms):
            keys = ["q"] + ([] if p == 0 else ["mu"] + (["z"] if arm.n > 6 else []))
            keys += ["dq", "dmu", "ddq", "ddmu", "h"] if p in design else []
            blocks += [(f"{key}{p},{i}", (6 if key in ("mu", "dmu", "ddmu", "h") else arm.n,))
                       for key in keys]
        if p in design:
            blocks.append((f"lam{design[p]}", ()))
    blocks.append(("worst", ()))
    layout, n_x = variable_layout(*blocks)
    slices = {name: sl for name, (sl, _) in layout.items()}
    worst = slices["worst"]
    x = cs.MX.sym("x", n_x)
    part = {name: x[sl] for name, sl in slices.items()}
    where = [[p for p in range(P) if p in design], [p for p in range(P) if p not in design]]
    column = {p: k for group in where for k, p in enumerate(group)}
    calls: list[list[tuple | None]] = []  # per arm: (full outputs, bridge outputs), mapped
    for i, (sy, ru, arm) in enumerate(zip(case.sym, case.rules, case.arms, strict=True)):
        n = arm.n

        def stack(key: str, size: int, ps: list[int], i: int = i) -> cs.MX:
            return cs.horzcat(*(part.get(f"{key}{p},{i}", cs.DM.zeros(size)) for p in ps))

        def targets(ps: list[int], k: int, i: int = i) -> cs.DM:
            return cs.horzcat(*(cs.DM(_target_part(case.targets[p][i], k)) for p in ps))

        out: list[tuple | None] = [None, None]
        for g_i, (ps, block) in enumerate(((where[0], _arm_block(sy, ru, arm.drive)),
                                           (where[1], _bridge_block(sy, ru)))):
            if not ps:
                continue
            common = [stack("q", n, ps), cs.repmat(part[f"q0,{i}"], 1, len(ps)),
                      stack("mu", 6, ps)]
            args: list[Any] = list(common)
            if g_i == 0:
                args += [stack(k, 6 if k in ("dmu", "ddmu", "h") else n, ps)
                         for k in ("dq", "dmu", "ddq", "ddmu", "h")]
                args += [stack("z", n, ps)] + [targets(ps, k) for k in range(4)]
            else:
                args += [stack("z", n, ps), targets(ps, 0), targets(ps, 1)]
            out[g_i] = tuple(block.map(len(ps))(*args))
        calls.append(out)
    g: list[cs.MX] = []
    lbg: list[np.ndarray] = []
    ubg: list[np.ndarray] = []
    torque_rows: list[np.ndarray] = []

    def rows(expr: cs.MX, lo: float | np.ndarray, hi: float | np.ndarray) -> np.ndarray:
        start = sum(e.shape[0] for e in g)
        g.append(expr)
        lbg.append(np.broadcast_to(lo, (expr.shape[0],)))
        ubg.append(np.broadcast_to(hi, (expr.shape[0],)))
        return np.arange(start, start + expr.shape[0])

    smooth: cs.MX | float = 0.0
    dt = np.diff(case.path_times)  # [s]
    for p in range(P):
        s = design.get(p)
        net: Any = None if s is None else -part[f"lam{s}"] * cs.DM(case.wrench_object[s])
        for i, arm in enumerate(case.arms):
            n, k = arm.n, column[p]
            q = part[f"q{p},{i}"]
            if s is None:
                eq, trace, curvature = (o[:, k] for o in calls[i][1])  # type: ignore[union-attr]
            else:
                eq, tau, trace, curvature = (o[:, k] for o in calls[i][0])  # type: ignore[union-attr]
                torque_rows.append(rows(tau, -1.0, 1.0))
                net = net + cs.mtimes(cs.DM(grasp_matrix(case.grasp_offsets[s, i], 6)),
                                      part[f"h{p},{i}"])
            if p == 0:  # q_ref = q: μ = 0, stationarity holds identically (LICQ needs it out)
                eq = cs.vertcat(eq[:6], eq[6 + n:6 + n + 2 * (n + 6)])
            rows(eq, 0.0, 0.0)
            rows(trace, ROT_TRACE_MIN, np.inf)
            if f"z{p},{i}" in part:
                rows(curvature, MIN_CURVATURE, np.inf)
            if p:
                step = q - part[f"q{p - 1},{i}"]
                bound = case.velocity_limit[i] * dt[p - 1]  # [rad]
                rows(step, -bound, bound)
                smooth = smooth + cs.sumsqr(step)
        if s is not None:
            rows(net, 0.0, 0.0)
            rows(x[worst] - part[f"lam{s}"], -np.inf, 0.0)
    f = -x[worst] + (smooth_weight * smooth if len(design) > 1 else 0)
    lbx, ubx = np.full(n_x, -np.inf), np.full(n_x, np.inf)
    for i, arm in enumerate(case.arms):
        for p in range(P):
            lbx[slices[f"q{p},{i}"]], ubx[slices[f"q{p},{i}"]] = arm.lower, arm.upper
    lam_rows = np.array([slices[f"lam{s}"].start for s in range(len(design))])
    lbx[lam_rows] = 0.0
    g_all = cs.vertcat(*g)
    problem: dict[str, Any] = {"x": x, "f": f, "g": g_all}
    solver = cs.nlpsol("allocator_posture", "ipopt", problem, dict(IPOPT_OPTIONS))
    return PostureNlp(solver, cs.Function("allocator_posture_g", [x], [g_all]),
                      slices, lbx, ubx, np.concatenate(lbg), np.concatenate(ubg),
                      lam_rows, np.concatenate(torque_rows), case.design_at.copy())


def initial_point(nlp: PostureNlp, ev: PostureEvaluation) -> np.ndarray:
    """The NLP's x from a numeric evaluation at anchored postures: a feasible start."""
    x = np.zeros(nlp.lbx.shape[0])
    sl = nlp.layout
    for i, st in enumerate(ev.arms):
        for p in range(st.q.shape[0]):
            for key in ("q", "mu", "dq", "dmu", "ddq", "ddmu", "z"):
                if f"{key}{p},{i}" in sl:
                    x[sl[f"{key}{p},{i}"]] = getattr(st, key)[p]
    for s, p in enumerate(nlp.design_at):
        for i in range(len(ev.arms)):
            x[sl[f"h{p},{i}"]] = ev.h[s, i]
        x[sl[f"lam{s}"]] = ev.lam[s]
    x[sl["worst"]] = ev.lam.min()
    return x

