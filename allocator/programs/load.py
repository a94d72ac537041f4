"""The load-distribution programs P4 and P5, each defined once as the blocks it stacks.

P4 is the optimal load distribution λ* = max λ, P5 the minimum utilisation u*
(LP) and the torque-minimal distribution at the nominal load (QP). All three
share the variables h (N, d) [N, N·m], the balance Σ_i G_i h_i = λ h_o^d (P4)
or = h_o^d (P5) (`Balance`), the joint torques τ'_i + J_iᵀ h_i (`Torque`), and
optional grasp limits: a box |h_i| ≤ h_max (`GraspBox`) and Coulomb friction cones
(`Friction`, `FrictionCone`). `P4Data` and `P5Data` are the programs (`BlockLP`: the
fast engine fills chunks of samples); the ``build_*`` functions fill one `Sample` and
return a `Program` for any backend. The notation is FORMULATIONS.md's.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..sample import Sample
from .blocks import Balance, Block, Friction, FrictionCone, GraspBox, Torque, Variable, Wrench
from .contact import ContactRows
from .form import Program
from .lp import BlockLP
from .stacked import Team, stack_one, team_of

__all__ = ["Friction", "P4Data", "P5Data", "build_p4", "build_p5_lp", "build_p5_qp"]


def _wrench_program(team: Team, scalar: str | None, grasp_box: np.ndarray | float | None,
                    friction: Friction | None, exact_cones: bool = False
                    ) -> tuple[list[Variable], list[Block]]:
    """The variables and grasp blocks P4 and P5 share.

    Variables h (N, d) [, the scalar ≥ 0] [, z (N, 3) with friction in space] [, zc (N, 3)
    with the contacts' exact cones in space]; blocks: the grasp box and the friction cones,
    where asked for, and the team's contacts (the pyramid, or with ``exact_cones`` in space
    the second-order cones, an SOCP).
    """
    N, d = team.n_arms, team.d
    variables = [Variable("h", (N, d))] + ([Variable(scalar, (), 0.0)] if scalar else [])
    if friction is not None and d == 6:
        variables.append(Variable("z", (N, 3)))
    exact = exact_cones and team.contacts is not None and d == 6
    if exact:
        variables.append(Variable("zc", (N, 3)))
    grasp: list[Block] = [] if grasp_box is None else [GraspBox("h", grasp_box)]
    if friction is not None:
        grasp.append(FrictionCone("h", friction))
    if team.contacts is not None:  # the grasps that can slip (`allocator.programs.contact`)
        grasp.append(ContactRows("h", cone="zc" if exact else None))
    return variables, grasp


class P4Data(BlockLP):
    """P4, the optimal load distribution λ*: x = [h (N·d), λ (, z)].

    max λ s.t. Σ G_i h_i − λ h_o^d = 0 (`Balance`; = the carried load where the samples
    have one), τ_lower ≤ τ'_i + J_iᵀ h_i ≤ τ_upper (`Torque`), λ ≥ 0, and optionally
    |h_i| ≤ grasp_box and friction cones (an SOCP in space).
    """

    def __init__(self, team: Team, size: int = 1, grasp_box: np.ndarray | float | None = None,
                 friction: Friction | None = None, exact_cones: bool = False) -> None:
        variables, grasp = _wrench_program(team, "lam", grasp_box, friction, exact_cones)
        super().__init__(team, size, variables,
                         [Balance("h", scale="lam"), Torque(Wrench("h")), *grasp],
                         {"lam": -1.0}, maximise=True, name="P4")


class P5Data(BlockLP):
    """P5 LP, the minimum utilisation u* at the nominal load: x = [h (N·d), u (, z)].

    min u s.t. Σ G_i h_i = h_o^d (`Balance`), u τ_lower ≤ τ'_i + J_iᵀ h_i ≤ u τ_upper
    (`Torque` scaled by u), u ≥ 0, with grasp limits as in `P4Data`.
    """

    def __init__(self, team: Team, size: int = 1, grasp_box: np.ndarray | float | None = None,
                 friction: Friction | None = None) -> None:
        variables, grasp = _wrench_program(team, "u", grasp_box, friction)
        super().__init__(team, size, variables,
                         [Balance("h"), Torque(Wrench("h"), scale="u"), *grasp],
                         {"u": 1.0}, maximise=False, name="P5")


class _P5Torques(BlockLP):
    """The rows of P5's QP: Σ G_i h_i = h_o^d, τ_lower ≤ τ' + J_iᵀ h_i ≤ τ_upper, grasp limits."""

    def __init__(self, team: Team, grasp_box: np.ndarray | float | None,
                 friction: Friction | None) -> None:
        variables, grasp = _wrench_program(team, None, grasp_box, friction)
        super().__init__(team, 1, variables, [Balance("h"), Torque(Wrench("h")), *grasp], {},
                         maximise=False, name="P5_qp")


def build_p4(sample: Sample, grasp_box: np.ndarray | float | None = None,
             friction: Friction | None = None, exact_cones: bool = False) -> Program:
    """P4 (`P4Data`) at one sample: λ* = max λ over λ ≥ 0 and h_i.

    Variables: ``h`` (N, d) [N, N·m], ``lam``, ``z`` (N, 3) with friction in space, ``zc``
    (N, 3) with ``exact_cones`` (the contacts' second-order cones in space: an SOCP).
    """
    lp = P4Data(team_of(sample), 1, grasp_box, friction, exact_cones)
    lp.fill(stack_one(sample))
    return lp.program()


def build_p5_lp(sample: Sample, grasp_box: np.ndarray | float | None = None,
                friction: Friction | None = None) -> Program:
    """P5 LP (`P5Data`) at one sample, the minimum utilisation u*.

    Variables: ``h`` (N, d), ``u``, and ``z`` with friction in space.
    """
    lp = P5Data(team_of(sample), 1, grasp_box, friction)
    lp.fill(stack_one(sample))
    return lp.program()


def build_p5_qp(sample: Sample, limits: bool = True,
                grasp_box: np.ndarray | float | None = None,
                friction: Friction | None = None) -> Program:
    """P5 QP, the torque-minimal distribution at the nominal load.

    min Σ_i ‖(τ'_i + J_iᵀ h_i) / τ_max,i‖² s.t. Σ G_i h_i = h_o^d and, if ``limits``,
    the joint-torque range (grasp limits as in `build_p4`).

    Stored as ½ xᵀ P x + cᵀ x + c0 with P = 2 Tᵀ W² T, c = 2 Tᵀ W² τ', c0 = ‖W τ'‖²,
    W = diag(1/τ_max), T and τ' the `Torque` block's map. Variables: ``h`` (N, d) [, ``z``].
    """
    lp = _P5Torques(team_of(sample), grasp_box, friction)
    lp.fill(stack_one(sample))
    torque = lp.block(Torque)
    T, bias = torque.torque_map(lp)
    W2 = 1.0 / lp.team.tau_max ** 2
    P = 2.0 * T.T @ (W2[:, None] * T)
    prog = lp.program(without=() if limits else (torque,))
    return dataclasses.replace(prog, c=2.0 * T.T @ (W2 * bias), P=0.5 * (P + P.T),
                               c0=float(bias @ (W2 * bias)))
