"""The load-distribution programs P4 and P5 as plain data (`Program`).

P4 is the optimal load distribution λ* = max λ, P5 the minimum utilisation u*
(LP) and the torque-minimal distribution at the nominal load (QP). All three
share the variables h (N, d) [N, N·m], the balance Σ_i G_i h_i = λ h_o^d (P4)
or = h_o^d (P5), the joint-torque rows in τ'_i + J_iᵀ h_i, and optional grasp
limits: a box |h_i| ≤ h_max and Coulomb friction cones (`Friction`). The builders take a
`Sample` (arrays only); the notation is FORMULATIONS.md's.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from ..errors import AllocatorError
from ..sample import Sample
from ..spatial import grasp_matrix
from .form import Program, stacked_limits, torque_rows, variable_layout


@dataclass(frozen=True)
class Friction:
    """Coulomb friction at every grasp, for P4 and P5.

    f_i, the force arm i applies to the object, with normal component
    f_n,i = n_i·f_i and tangential part f_t,i = f_i − f_n,i n_i, must satisfy
    ‖f_t,i‖ ≤ μ_i f_n,i (so f_n,i ≥ 0: the arm pushes along n_i). Moments are not
    limited by friction; bound them with a grasp box. In the plane the cone is
    |f_t| ≤ μ f_n with f = (f_x, f_z), i.e. two linear rows (the program stays
    an LP); in space it is a second-order cone (SOCP).

    Attributes:
        normals: (N, 3) n_i, world axes, pointing into the object (normalised here).
        mu: (N,) or scalar μ_i > 0.
    """

    normals: np.ndarray
    mu: np.ndarray | float


def _tangents(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    e = np.eye(3)[np.argmin(np.abs(n))]
    t1 = np.cross(n, e)
    t1 /= np.linalg.norm(t1)
    return t1, np.cross(n, t1)


def _wrench_program(sample: Sample, scalar: str | None, grasp_box: np.ndarray | None,
                    friction: Friction | None) -> dict[str, Any]:
    """Structure shared by P4 and P5: variables h (N, d) [, scalar] [, z (N, 3) in space]."""
    N, d = sample.n_arms, sample.d
    space_cone = friction is not None and d == 6
    blocks = [("h", (N, d))] + ([(scalar, ())] if scalar else [])
    layout, n = variable_layout(*blocks, *([("z", (N, 3))] if space_cone else []))
    bias, tmax, rows = stacked_limits(sample)
    T = np.zeros((bias.size, n))
    for i, (J, sl) in enumerate(zip(sample.jacobians, rows, strict=True)):
        T[sl, i * d:(i + 1) * d] = J.T
    A_eq = np.zeros((d, n))
    A_eq[:, :N * d] = np.hstack([grasp_matrix(r, d) for r in sample.grasp_offsets])
    lb, ub = np.full(n, -np.inf), np.full(n, np.inf)
    if grasp_box is not None:
        box = np.asarray(grasp_box, float)
        if box.shape not in ((), (d,), (N, d)) or np.any(box < 0) or np.any(np.isnan(box)):
            raise AllocatorError(f"grasp box must be non-negative magnitudes of shape (), "
                                 f"({d},) or ({N}, {d}), got {box}")
        box = np.broadcast_to(box, (N, d)).reshape(-1)
        lb[:N * d], ub[:N * d] = -box, box
    fr_A, fr_eq = np.zeros((0, n)), np.zeros((0, n))
    cones: list[np.ndarray] = []
    if friction is not None:
        fr_A, fr_eq, cones = _friction_rows(sample, friction, n, layout)
    return dict(layout=layout, n=n, T=T, bias=bias, tmax=tmax, A_eq=A_eq, lb=lb, ub=ub,
                fr_A=fr_A, fr_eq=fr_eq, cones=tuple(cones))


def _friction_rows(sample: Sample, fr: Friction, n: int, layout: dict
                   ) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
    N, d = sample.n_arms, sample.d
    normals = np.asarray(fr.normals, float).reshape(N, 3)
    mu = np.broadcast_to(np.asarray(fr.mu, float), (N,))
    if np.any(mu <= 0) or not np.all(np.isfinite(mu)):
        raise AllocatorError(f"friction coefficients must be finite and > 0, got {mu}")
    rows, eq, cones = [], [], []
    for i in range(N):
        nv = normals[i] if d == 6 else normals[i][[0, 2]]
        if np.linalg.norm(nv) == 0:
            raise AllocatorError(f"friction normal of arm {i} has no component in the task space")
        nv = nv / np.linalg.norm(nv)
        if d == 3:  # |t·f| ≤ μ n·f with f = (f_x, f_z), t ⟂ n
            tv = np.array([-nv[1], nv[0]])
            for s in (1.0, -1.0):
                row = np.zeros(n)
                row[i * d:i * d + 2] = s * tv - mu[i] * nv
                rows.append(row)
        else:  # z_i = (μ n·f, t1·f, t2·f) in the second-order cone
            zsl = layout["z"][0].start + 3 * i
            C = np.vstack([mu[i] * nv, *_tangents(nv)])
            block = np.zeros((3, n))
            block[:, i * d:i * d + 3] = -C
            block[:, zsl:zsl + 3] = np.eye(3)
            eq.append(block)
            cones.append(np.arange(zsl, zsl + 3))
    return (np.array(rows).reshape(-1, n), (np.vstack(eq) if eq else np.zeros((0, n))),
            cones)


def build_p4(sample: Sample, grasp_box: np.ndarray | None = None,
             friction: Friction | None = None) -> Program:
    """P4, the optimal load distribution: λ* = max λ over λ ≥ 0 and h_i.

    s.t. Σ G_i h_i = λ h_o^d, |τ'_i + J_iᵀ h_i| ≤ τ_max,i for every arm,
    optionally |h_i| ≤ grasp_box elementwise ((d,) or (N, d) [N, N·m], inf allowed)
    and friction cones (`Friction`; an SOCP in space).
    Variables: ``h`` (N, d) [N, N·m], ``lam``, and ``z`` (N, 3) with friction in space.
    """
    w = _wrench_program(sample, "lam", grasp_box, friction)
    n, lam = w["n"], w["layout"]["lam"][0].start
    A_ub, b_ub = torque_rows(w["T"], w["bias"], w["tmax"])
    A_eq = w["A_eq"]
    A_eq[:, lam] = -sample.wrench_object
    w["lb"][lam] = 0.0
    c = np.zeros(n)
    c[lam] = -1.0
    return _finish("P4", "max", c, w, A_eq, np.zeros(sample.d), A_ub, b_ub)


def build_p5_lp(sample: Sample, grasp_box: np.ndarray | None = None,
                friction: Friction | None = None) -> Program:
    """P5 LP, minimum utilisation u*.

    u* = min u s.t. Σ G_i h_i = h_o^d, |τ'_i + J_iᵀ h_i| ≤ u τ_max,i, u ≥ 0, with
    grasp limits as in `build_p4`. Variables: ``h`` (N, d), ``u``, and ``z`` with friction in space.
    """
    w = _wrench_program(sample, "u", grasp_box, friction)
    n, u = w["n"], w["layout"]["u"][0].start
    A_ub, b_ub = torque_rows(w["T"], w["bias"], w["tmax"], scale=u)
    w["lb"][u] = 0.0
    c = np.zeros(n)
    c[u] = 1.0
    return _finish("P5", "min", c, w, w["A_eq"], sample.wrench_object.copy(), A_ub, b_ub)


def build_p5_qp(sample: Sample, limits: bool = True, grasp_box: np.ndarray | None = None,
                friction: Friction | None = None) -> Program:
    """P5 QP, the torque-minimal distribution at the nominal load.

    min Σ_i ‖(τ'_i + J_iᵀ h_i) / τ_max,i‖² s.t. Σ G_i h_i = h_o^d and, if ``limits``,
    |τ'_i + J_iᵀ h_i| ≤ τ_max,i (grasp limits as in `build_p4`).

    Stored as ½ xᵀ P x + cᵀ x + c0 with P = 2 Tᵀ W² T, c = 2 Tᵀ W² τ', c0 = ‖W τ'‖²,
    W = diag(1/τ_max). Variables: ``h`` (N, d) [, ``z``].
    """
    w = _wrench_program(sample, None, grasp_box, friction)
    T, bias, W2 = w["T"], w["bias"], 1.0 / w["tmax"] ** 2
    A_ub, b_ub = torque_rows(T, bias, w["tmax"]) if limits else (np.zeros((0, w["n"])),
                                                                  np.zeros(0))
    P = 2.0 * T.T @ (W2[:, None] * T)
    prog = _finish("P5_qp", "min", 2.0 * T.T @ (W2 * bias), w, w["A_eq"],
                   sample.wrench_object.copy(), A_ub, b_ub)
    return dataclasses.replace(prog, P=0.5 * (P + P.T), c0=float(bias @ (W2 * bias)))


def _finish(name: str, sense: Literal["max", "min"], c: np.ndarray, w: dict, A_eq: np.ndarray,
            b_eq: np.ndarray, A_ub: np.ndarray, b_ub: np.ndarray) -> Program:
    A_eq = np.vstack([A_eq, w["fr_eq"]])
    b_eq = np.concatenate([b_eq, np.zeros(w["fr_eq"].shape[0])])
    A_ub = np.vstack([A_ub, w["fr_A"]])
    b_ub = np.concatenate([b_ub, np.zeros(w["fr_A"].shape[0])])
    return Program(name=name, sense=sense, c=c, A_eq=A_eq, b_eq=b_eq, A_ub=A_ub, b_ub=b_ub,
                   lb=w["lb"], ub=w["ub"], layout=w["layout"], cones=w["cones"])
