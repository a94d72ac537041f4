"""What each number proves: the allocation a method implies, evaluated honestly.

Every method implies wrenches h_i at the nominal load (scale 1)
(FORMULATIONS.md, "What each number proves"):

- K0: h_i = β_i h_o^d with β_i = k_i / K0 (P0's k);
- K1 (any rule), P2, P3, P3′: h_i = β_i h_o^d + α_i h_Δ(β), h_Δ = (0, −t_Δ(β));
- λ*, u*: the h_i of the LP (`scale_to_nominal` turns P4's h at λ* into scale 1).

Evaluated are the joint torques τ_i = τ'_i + J_iᵀ h_i, the utilisation
|τ_ij| / τ_max,ij (worst per arm and overall), and the net object-wrench residual
‖Σ_i G_i h_i − h_o^d‖ (the Euclidean norm over the task wrench, [N] and [N·m]
mixed as they come). A method's "≥ 1" is a certificate when the value is ≥ 1,
the worst utilisation is ≤ 1 + `UTIL_TOL`, and the residual is
≤ `RESIDUAL_TOL`·max(1, ‖h_o^d‖).

Everything here is vectorised over samples with numpy; `Certification[s]` gives
one sample's `Certificate`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..drives import arm_torques
from ..errors import AllocatorError
from ..sample import Samples
from ..spatial import moment_wrench
from ..spatial import net_wrench as spatial_net_wrench
from .closed_form import (
    DEFAULT_RULE,
    capability_p0,
    capability_p1,
    disturbance_moment,
    rule_coefficients,
)
from .contact import contact_slip

UTIL_TOL = 1e-6  # accepted worst utilisation above 1 (torque limits hold to 1e-6 τ_max)
RESIDUAL_TOL = 1e-6  # accepted ‖Σ G_i h_i − h_o^d‖, relative to max(1, ‖h_o^d‖)


@dataclass(frozen=True, kw_only=True)
class Certificate:
    """One method's allocation at one sample, evaluated.

    Attributes:
        method: e.g. ``"K0"``, ``"K1[prop]"``, ``"P3"``, ``"lambda_opt"``.
        t: [s].
        value: the method's number (K0, K1, Σk, λ*, or u* for ``"u_opt"``).
        wrenches: (N, d) h_i [N, N·m], applied by arm i to the object at its grasp.
        torques: per arm (n_i,) τ_i = τ'_i + J_iᵀ h_i [N·m].
        utilisation: (N,) max_j |τ_ij| / τ_max,ij per arm.
        worst_utilisation: max over arms.
        residual: ‖Σ_i G_i h_i − h_o^d‖ [N, N·m].
        claimed: the method claims the task is feasible (value ≥ 1; u* ≤ 1).
        certified: claimed, torques within limits, the object wrench balanced and every
            contact inside its cone (`slip`).
        slip: (N,) bool, where the grasps can slip: arm i's h_i leaves its contact
            (`allocator.programs.contact.contact_slip`); None: every grasp a weld.
    """

    method: str
    t: float
    value: float
    wrenches: np.ndarray
    torques: tuple[np.ndarray, ...]
    utilisation: np.ndarray
    worst_utilisation: float
    residual: float
    claimed: bool
    certified: bool
    slip: np.ndarray | None = None


@dataclass(frozen=True, kw_only=True)
class Certification:
    """`Certificate` of one method at every sample, as arrays over S samples.

    Attributes:
        method: as in `Certificate`.
        t: (S,) [s]. value: (S,). wrenches: (S, N, d) [N, N·m].
        torques: per arm (S, n_i) [N·m], the joints' torques (`joint_torques`).
        utilisation: (S, N) max_j |τ_ij − c_ij| / r_ij, of each joint's range (|τ|/τ_max for
        a symmetric range). worst_utilisation: (S,).
        residual: (S,) [N, N·m]. claimed, certified: (S,) bool.
        status: (S,) the method's own outcome per sample where it reports one (P3′:
            ``ok``, ``infeasible``, ``unbounded`` or ``gap_not_reached``); None otherwise.
        slip: (S, N) bool where arm i's allocation leaves its contact, or None (welds).
    """

    method: str
    t: np.ndarray
    value: np.ndarray
    wrenches: np.ndarray
    torques: tuple[np.ndarray, ...]
    utilisation: np.ndarray
    worst_utilisation: np.ndarray
    residual: np.ndarray
    claimed: np.ndarray
    certified: np.ndarray
    status: np.ndarray | None = None
    slip: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.t.shape[0])

    def __getitem__(self, s: int) -> Certificate:
        return Certificate(method=self.method, t=float(self.t[s]), value=float(self.value[s]),
                           wrenches=self.wrenches[s],
                           torques=tuple(tau[s] for tau in self.torques),
                           utilisation=self.utilisation[s],
                           worst_utilisation=float(self.worst_utilisation[s]),
                           residual=float(self.residual[s]), claimed=bool(self.claimed[s]),
                           certified=bool(self.certified[s]),
                           slip=None if self.slip is None else self.slip[s])

    @property
    def n_claimed(self) -> int:
        """Number of samples where the method claims feasibility."""
        return int(self.claimed.sum())

    @property
    def n_certified(self) -> int:
        """Number of samples where the claim is a certificate."""
        return int(self.certified.sum())

    @property
    def uncertified_claims(self) -> np.ndarray:
        """Indices of the samples where the method claims ≥ 1 without a certificate."""
        return np.flatnonzero(self.claimed & ~self.certified)


def net_wrench(samples: Samples, wrenches: np.ndarray) -> np.ndarray:
    """Σ_i G_i h_i at every sample, shape (S, d), for wrenches (S, N, d) (`spatial.net_wrench`)."""
    return spatial_net_wrench(samples.grasp_offsets, wrenches)


def joint_torques(samples: Samples, wrenches: np.ndarray) -> tuple[np.ndarray, ...]:
    """τ_i = τ'_i + J_iᵀ h_i per arm, each (S, n_i) [N·m], for wrenches (S, N, d).

    The torques the drives give, whatever form `allocator.drives` wrote the samples in.
    """
    return tuple(arm_torques(samples, i, wrenches[:, i]) for i in range(samples.n_arms))


def form_torques(samples: Samples, wrenches: np.ndarray) -> tuple[np.ndarray, ...]:
    """τ'_i + J_iᵀ h_i as the samples hold them, each (S, n_i): what ±τ_max bounds.

    About the ranges' middles, rows scaled (`allocator.drives`).
    """
    return tuple(b + np.einsum("sdn,sd->sn", J, wrenches[:, i])
                 for i, (J, b) in enumerate(zip(samples.jacobians, samples.tau_bias, strict=True)))


def allocation_from_coefficients(samples: Samples, alpha: np.ndarray | None,
                                 beta: np.ndarray) -> np.ndarray:
    """h_i = β_i h_o^d + α_i h_Δ(β), shape (S, N, d); ``alpha=None`` gives K0's β_i h_o^d.

    h_Δ(β) = (0, −t_Δ(β)), t_Δ(β) = (Σ_i β_i r_i) × f_o.
    """
    beta = np.asarray(beta, float)
    h = beta[:, :, None] * samples.wrench_object[:, None, :]
    if alpha is None:
        return h
    h_delta = moment_wrench(-disturbance_moment(samples, beta), samples.d)  # (S, d)
    return h + np.asarray(alpha, float)[:, :, None] * h_delta[:, None, :]


def allocation_from_moments(samples: Samples, beta: np.ndarray, m: np.ndarray) -> np.ndarray:
    """h_i = β_i h_o^d + (0, m_i), shape (S, N, d): P3's allocation by its exact LP.

    β (S, N); m (S, N, p) the moment arm i adds [N·m], p = 1 (about y) in the plane, 3
    in space.
    """
    S, N = beta.shape
    m = np.asarray(m, float).reshape(S, N, -1)
    moments = np.zeros((S, N, 3))
    if samples.d == 3:
        moments[:, :, 1] = m[:, :, 0]
    else:
        moments[:] = m
    return (np.asarray(beta, float)[:, :, None] * samples.wrench_object[:, None, :]
            + moment_wrench(moments, samples.d))


def certify_wrenches(samples: Samples, wrenches: np.ndarray, value: np.ndarray,
                     method: str = "", claimed: np.ndarray | None = None) -> Certification:
    """Evaluate the allocation ``wrenches`` (S, N, d) at the nominal load.

    Args:
        samples: the instants.
        wrenches: h_i [N, N·m] each arm applies to the object, at scale 1.
        value: (S,) the method's number.
        method: a label.
        claimed: (S,) bool, what the method claims; default ``value ≥ 1``.
    """
    S, N, d = len(samples), samples.n_arms, samples.d
    wrenches = np.asarray(wrenches, float)
    if wrenches.shape != (S, N, d):
        raise AllocatorError(f"wrenches must have shape ({S}, {N}, {d}), got {wrenches.shape}")
    value = np.broadcast_to(np.asarray(value, float), (S,))
    if any(np.any(tm <= 0) for tm in samples.tau_max):
        raise AllocatorError("torque limits τ_max must be positive")
    torques = form_torques(samples, wrenches)
    util = np.stack([np.max(np.abs(tau) / tm, axis=1)
                     for tau, tm in zip(torques, samples.tau_max, strict=True)], axis=1)  # (S, N)
    worst = util.max(axis=1)
    residual = np.linalg.norm(net_wrench(samples, wrenches) - samples.wrench_object, axis=1)
    scale = np.maximum(1.0, np.linalg.norm(samples.wrench_object, axis=1))
    claim = (value >= 1.0) if claimed is None else np.broadcast_to(np.asarray(claimed, bool), (S,))
    ok = (worst <= 1.0 + UTIL_TOL) & (residual <= RESIDUAL_TOL * scale)
    slip = None
    if samples.contacts is not None and samples.contacts.model.any:
        slip = contact_slip(samples.contacts, wrenches, d)
        ok &= ~slip.any(axis=1)
    # an unbounded value (+inf: nothing limits the load) is certified by its allocation too
    return Certification(method=method, t=samples.t, value=value.copy(), wrenches=wrenches,
                         torques=joint_torques(samples, wrenches) if samples.tau_centre
                         else torques, utilisation=util, worst_utilisation=worst,
                         residual=residual, claimed=claim.copy(),
                         certified=claim & ok & ~np.isnan(value), slip=slip)


def certify_coefficients(samples: Samples, alpha: np.ndarray | None, beta: np.ndarray,
                         value: np.ndarray, method: str = "") -> Certification:
    """Certify the coefficient methods (K0 with ``alpha=None``, K1, P2, P3, P3′).

    α, β are (S, N); the allocation is `allocation_from_coefficients`.
    """
    return certify_wrenches(samples, allocation_from_coefficients(samples, alpha, beta),
                            value, method)


def certify_k0(samples: Samples, k0: np.ndarray | None = None) -> Certification:
    """K0 = Σ k_i of P0, with h_i = β_i h_o^d, β_i = k_i / K0 (β uniform where K0 = 0)."""
    k0 = capability_p0(samples) if k0 is None else k0
    _, beta = rule_coefficients("prop", k0)
    return certify_coefficients(samples, None, beta, k0.sum(axis=1), "K0")


def certify_k1(samples: Samples, rule: str = DEFAULT_RULE,
               k0: np.ndarray | None = None) -> Certification:
    """K1 under a named rule of `closed_form.RULES`, with h_i = β_i h_o^d + α_i h_Δ."""
    k0 = capability_p0(samples) if k0 is None else k0
    alpha, beta = rule_coefficients(rule, k0)
    value = capability_p1(samples, alpha, beta).sum(axis=1)
    return certify_coefficients(samples, alpha, beta, value, f"K1[{rule}]")


def scale_to_nominal(wrenches: np.ndarray, lam: np.ndarray) -> np.ndarray:
    """P4's h at λ* (S, N, d) divided by λ*: an allocation at scale 1.

    Σ G_i h_i / λ* = h_o^d. When λ* ≥ 1 and |τ'_i| ≤ τ_max,i, the torques
    τ'_i + J_iᵀ h_i / λ* = (1 − 1/λ*) τ'_i + (1/λ*)(τ'_i + J_iᵀ h_i) are a convex
    combination of two torques within the limits, so they are within them too.
    """
    lam = np.asarray(lam, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.asarray(wrenches, float) / lam[:, None, None]
