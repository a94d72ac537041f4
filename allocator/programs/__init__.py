"""The programs P0–P5 as data, their closed forms, the NLPs, and what each allocation proves.

Every program is a `Program` in one minimisation form (`form`): build once, then hand to
any backend of :mod:`allocator.solvers`. Members:

- `form`: `Program`, `Residuals`, the variable layout and the torque rows every program shares;
- `closed_form`: P0 and P1 (K0, K1) vectorised over samples, and the α/β rules;
- `joint`: P1–P3 as programs (the joint α program P2, P3's exact LP reformulation);
- `load`: P4 (λ*) and P5 (u*, and the torque-minimal QP), with optional friction cones;
- `nlp`: P3 and P3′ as CasADi NLPs for IPOPT;
- `certify`: the allocation a method implies at the nominal load, checked honestly.

May import: `allocator.errors`, `allocator.sample`, `allocator.spatial`, numpy and casadi.
Never the solvers, the arms, the scene or anything above them: the backends import this.
"""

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
from .form import Program, Residuals, stacked_limits, torque_rows, variable_layout
from .joint import (
    as_samples,
    build_p0,
    build_p1,
    build_p2,
    build_p3_lp,
    p2_alpha,
    rule_beta,
    t_delta,
)
from .load import Friction, build_p4, build_p5_lp, build_p5_qp

__all__ = [
    "DEFAULT_RULE", "RULES", "Certificate", "Certification", "Friction", "Program", "Residuals",
    "Rule", "allocation_from_coefficients", "as_samples", "build_p0", "build_p1", "build_p2",
    "build_p3_lp", "build_p4", "build_p5_lp", "build_p5_qp", "capability_k1", "capability_p0",
    "capability_p1", "certify_coefficients", "certify_k0", "certify_k1", "certify_wrenches",
    "disturbance_moment", "joint_torques", "net_wrench", "p2_alpha",
    "rule_beta", "rule_coefficients", "scale_to_nominal", "self_support_report",
    "self_supporting", "stacked_limits", "t_delta",
    "torque_rates", "torque_rows", "variable_layout",
]
