"""Symbolic backend ``pinocchio``: Pinocchio's own algorithms on CasADi SX scalars.

The arm's reduced numeric model (locked joints removed, massless links and
damping as in :class:`ArmModel`) is copied, given the gravity in the base
frame, and cast to SX with ``pinocchio.casadi.Model``. The expressions are then
Pinocchio's, so they agree with the numeric model by construction:

    p, R = oMf[ee] after framesForwardKinematics(q)
    J    = computeFrameJacobian(q, ee, LOCAL_WORLD_ALIGNED)
    M    = crba(q), upper triangle mirrored
    τ    = rnea(q, q̇, q̈)   (armature included, damping not)

Importing this module raises ImportError where ``pinocchio.casadi`` is absent
(the PyPI ``pin`` wheels).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import casadi as cs
import numpy as np
import pinocchio as pin
import pinocchio.casadi as cpin

if TYPE_CHECKING:
    from .model import ArmModel


def build_raw(arm: ArmModel, gravity_in_base: np.ndarray, q: cs.SX, dq: cs.SX,
              ddq: cs.SX) -> tuple[cs.SX, cs.SX, cs.SX, cs.SX, cs.SX]:
    """(position_in_base, rotation_to_base, jacobian_in_base, M, τ_rnea) as SX."""
    model = pin.Model(arm.model)  # a copy: the arm's own gravity stays untouched
    model.gravity.linear = np.asarray(gravity_in_base, float)  # [m/s²]
    cmodel = cpin.Model(model)
    cdata = cmodel.createData()
    cpin.framesForwardKinematics(cmodel, cdata, q)
    placement = cdata.oMf[arm.frame_id]
    position = _sx(placement.translation)
    rotation = _sx(placement.rotation)
    J = _sx(cpin.computeFrameJacobian(cmodel, cdata, q, arm.frame_id, pin.LOCAL_WORLD_ALIGNED))
    M_upper = _sx(cpin.crba(cmodel, cdata, q))
    M = cs.triu(M_upper) + cs.triu(M_upper, False).T
    tau = _sx(cpin.rnea(cmodel, cdata, q, dq, ddq))  # [N·m]
    return position, rotation, J, M, tau


def _sx(x: object) -> cs.SX:
    """An SX matrix from what the bindings return: SX, or an array of SX scalars."""
    if isinstance(x, cs.SX):
        return x
    a = np.asarray(x, dtype=object)
    if a.ndim == 1:
        return cs.vertcat(*[cs.SX(v) for v in a])
    return cs.vertcat(*[cs.horzcat(*[cs.SX(v) for v in row]) for row in a])
