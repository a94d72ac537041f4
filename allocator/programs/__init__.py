"""The programs P0–P5 as data, their closed forms, the NLPs, and what each allocation proves.

Every program is a `Program` in one minimisation form (`form`): build once, then hand to
any backend of :mod:`allocator.solvers`. Members:

- `form`: `Program`, `Residuals`, `LPArrays` (the two-sided form the warm engines solve);
- `stacked`: the samples with the team's joints stacked, and P0, P1 over them (closed forms);
- `blocks`: the constraint blocks, each kind of constraint written once (torques, balance,
  sharing rules, grasp box, friction cones);
- `lp`: `BlockLP`, a program as its variables, blocks and objective, for both engines;
- `joint`: P0–P3 as block programs (the joint α program P2, P3's exact LP reformulation);
- `load`: P4 (λ*) and P5 (u*, and the torque-minimal QP), with optional friction cones;
- `contact`: the rows of grasps that can slip (`ContactRows`) and their check (`contact_slip`);
- `nlp`: P3 and P3′ as CasADi NLPs for IPOPT;
- `certify`: the allocation a method implies at the nominal load, checked honestly.

May import: `allocator.errors`, `allocator.sample`, `allocator.spatial`, `allocator.drives`,
`allocator.contacts`, numpy and casadi.
Never the solvers, the arms, the scene or anything above them: the backends import this.
"""

from .blocks import Friction
from .certify import (
    Certificate,
    Certification,
    allocation_from_coefficients,
    certify_coefficients,
    certify_k0,
    certify_k1,
    certify_wrenches,
    joint_torques,
    net_wrench,
    scale_to_nominal,
)
from .closed_form import (
    DEFAULT_RULE,
    RULES,
    Rule,
    capability_k1,
    capability_p0,
    capability_p1,
    disturbance_moment,
    rule_coefficients,
    self_support_report,
    self_supporting,
    torque_rates,
)
from .form import LPArrays, Program, Residuals, variable_layout
from .joint import (
    P0Data,
    P1Data,
    P2Data,
    P3Data,
    as_samples,
    build_p0,
    build_p1,
    build_p2,
    build_p3_lp,
    p2_alpha,
    rule_beta,
    t_delta,
)
from .load import P4Data, P5Data, build_p4, build_p5_lp, build_p5_qp
from .lp import BlockLP

__all__ = [
    "DEFAULT_RULE", "RULES", "BlockLP", "Certificate", "LPArrays", "P0Data", "P1Data", "P2Data",
    "P3Data", "P4Data", "P5Data", "Certification", "Friction", "Program", "Residuals",
    "Rule", "allocation_from_coefficients", "as_samples", "build_p0", "build_p1", "build_p2",
    "build_p3_lp", "build_p4", "build_p5_lp", "build_p5_qp", "capability_k1", "capability_p0",
    "capability_p1", "certify_coefficients", "certify_k0", "certify_k1", "certify_wrenches",
    "disturbance_moment", "joint_torques", "net_wrench", "p2_alpha",
    "rule_beta", "rule_coefficients", "scale_to_nominal", "self_support_report",
    "self_supporting", "t_delta",
    "torque_rates", "variable_layout",
]
