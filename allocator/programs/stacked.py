"""The team's joints stacked, and P0 and P1 by their closed forms over many samples at once.

Every program's blocks (`allocator.programs.blocks`) read samples in this form, on both
engines (one sample for the reference engine, a chunk of them for the fast engine, one
tick for the monitor). The joints of all arms are stacked: ``Jt`` holds J_iᵀ of every arm
one below the other, shape (S, Σn_i, d), ``bias`` holds τ'_i, (S, Σn_i). P0 and P1 are evaluated by
their closed form (`programs.closed_form`) over all samples at once, the per-arm minimum taken
over joint segments (one call for all arms).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..contacts import ContactModel, Contacts
from ..errors import AllocatorError
from ..sample import Sample, Samples
from .closed_form import DEFAULT_RULE, Rates, joints_self_supporting, rule_coefficients

CHUNK = 2048  # samples whose LP data the fast engine holds at once (bounds memory)
T_DELTA_EPS = 1e-12  # ‖t_Δ‖ [N·m] below which h_Δ = 0 and α has no effect (P2)


@dataclass(frozen=True)
class Team:
    """The shape of a team: joints per arm, task dimension and torque limits.

    Attributes:
        d: task dimension, 3 or 6.
        n_joints: n_i per arm.
        tau_max: (Σn_i,) [N·m], stacked.
        starts: (N,) index of each arm's first joint in the stack.
        arm_of_joint: (Σn_i,) the arm each stacked joint belongs to.
        arm_names: per arm.
        contacts: the grasps' contact kinds and constants (`allocator.contacts`), or None:
            every grasp a weld. The programs on wrenches (P4, P5, P7) add its rows.
    """

    d: int
    n_joints: tuple[int, ...]
    tau_max: np.ndarray
    starts: np.ndarray
    arm_of_joint: np.ndarray
    arm_names: tuple[str, ...]
    contacts: ContactModel | None = None

    @classmethod
    def of(cls, tau_max: Sequence[np.ndarray], d: int,
           arm_names: Sequence[str] | None = None,
           contacts: ContactModel | None = None) -> Team:
        """The team with limits ``tau_max`` (one (n_i,) array per arm) in task dimension d."""
        if d not in (3, 6):
            raise AllocatorError(f"task dimension must be 3 or 6, got {d}")
        tm = [np.asarray(t, float).reshape(-1) for t in tau_max]
        if not tm or any(t.size == 0 for t in tm):
            raise AllocatorError("a team needs at least one arm with at least one joint")
        if any(np.any(~(t > 0)) or not np.all(np.isfinite(t)) for t in tm):
            raise AllocatorError("torque limits τ_max must be finite and positive")
        n = tuple(t.size for t in tm)
        names = tuple(arm_names) if arm_names is not None else tuple(
            f"arm{i + 1}" for i in range(len(n)))
        if len(names) != len(n):
            raise AllocatorError(f"{len(names)} arm names for {len(n)} arms")
        starts = np.concatenate([[0], np.cumsum(n)[:-1]]).astype(np.intp)
        if contacts is not None and len(contacts.kind) != len(n):
            raise AllocatorError(f"{len(contacts.kind)} contacts for {len(n)} arms")
        return cls(d, n, np.concatenate(tm), starts, np.repeat(np.arange(len(n)), n), names,
                   contacts if contacts is not None and contacts.any else None)

    @property
    def n_arms(self) -> int:
        """N."""
        return len(self.n_joints)

    @property
    def n_total(self) -> int:
        """Σ n_i."""
        return int(self.tau_max.size)


@dataclass  # not frozen: built at every tick, and a frozen record sets each field slowly
class Stacked:
    """Samples with the arms' joints stacked (see the module docstring).

    Attributes:
        t: (S,) [s]. wrench_object: (S, d) h_o^d [N, N·m]. grasp_offsets: (S, N, 3) r_i [m].
        Jt: (S, Σn_i, d) J_iᵀ stacked. bias: (S, Σn_i) τ'_i [N·m].
        tau_lower, tau_upper: (S, Σn_i) [N·m] the joint torques' range at each sample, or
            None: the team's −τ_max … τ_max (`torque_range`).
        load: (S, d) [N, N·m] a wrench the arms carry besides λ h_o^d (a failed arm's
            share, `allocator.methods.failure`), or None.
        tau_centre: (S, Σn_i) [N·m] c/σ, the middle of each joint's range in the samples' row
            scale (`allocator.drives`), or None (0): τ' and the range ±τ_max are about it, so
            only a program that scales the range (P5's u) reads it.
        contact_frames: (S, N, 3, 3) each grasp's contact frame (n, t1, t2), world axes
            (`allocator.contacts.Contacts`, `Team.contacts`), or None.
    """

    t: np.ndarray
    wrench_object: np.ndarray
    grasp_offsets: np.ndarray
    Jt: np.ndarray
    bias: np.ndarray
    tau_lower: np.ndarray | None = None
    tau_upper: np.ndarray | None = None
    load: np.ndarray | None = None
    tau_centre: np.ndarray | None = None
    contact_frames: np.ndarray | None = None

    def __len__(self) -> int:
        return self.t.shape[0]

    def rows(self, sl: slice) -> Stacked:
        """The samples ``sl``."""
        def part(a: np.ndarray | None) -> np.ndarray | None:
            return None if a is None else a[sl]
        return Stacked(self.t[sl], self.wrench_object[sl], self.grasp_offsets[sl], self.Jt[sl],
                       self.bias[sl], part(self.tau_lower), part(self.tau_upper),
                       part(self.load), part(self.tau_centre), part(self.contact_frames))

    def torque_range(self, team: Team) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) of every joint's torque [N·m]: (S, Σn_i) or the team's (Σn_i,)."""
        lower = -team.tau_max if self.tau_lower is None else self.tau_lower
        upper = team.tau_max if self.tau_upper is None else self.tau_upper
        return lower, upper


def team_of(samples: Samples | Sample) -> Team:
    """The `Team` of a `Samples` or a `Sample`."""
    names = getattr(samples, "arm_names", None)
    contacts = samples.contacts.model if samples.contacts is not None else None
    return Team.of(samples.tau_max, samples.d, names, contacts)


def stack(samples: Samples) -> Stacked:
    """A `Samples` in stacked form."""
    return Stacked(np.asarray(samples.t, float), np.asarray(samples.wrench_object, float),
                   np.asarray(samples.grasp_offsets, float),
                   np.concatenate([J.transpose(0, 2, 1) for J in samples.jacobians], axis=1),
                   np.concatenate(samples.tau_bias, axis=1),
                   tau_centre=np.concatenate([c / s for c, s in zip(
                       samples.tau_centre, samples.tau_scale, strict=True)], axis=1)
                   if samples.tau_centre else None,
                   contact_frames=None if samples.contacts is None else
                   samples.contacts.frames)


def stack_one(sample: Sample) -> Stacked:
    """One `Sample` as a `Stacked` of length 1."""
    return Stacked(np.array([sample.t], float), np.asarray(sample.wrench_object, float)[None],
                   np.asarray(sample.grasp_offsets, float)[None],
                   np.concatenate([J.T for J in sample.jacobians])[None],
                   np.concatenate(sample.tau_bias)[None],
                   tau_centre=np.concatenate([c / s for c, s in zip(
                       sample.tau_centre, sample.tau_scale, strict=True)])[None]
                   if sample.tau_centre else None,
                   contact_frames=None if sample.contacts is None else
                   sample.contacts.frames[None])


def unstack_one(st: Stacked, team: Team) -> Samples:
    """The first sample of ``st`` as a `Samples` of length 1 (the arms' blocks split again)."""
    ends = np.append(team.starts[1:], team.n_total)
    cuts = list(zip(team.starts, ends, strict=True))
    return Samples(t=st.t[:1].copy(), wrench_object=st.wrench_object[:1].copy(),
                   grasp_offsets=st.grasp_offsets[:1].copy(),
                   jacobians=tuple(st.Jt[:1, a:b].transpose(0, 2, 1).copy() for a, b in cuts),
                   tau_bias=tuple(st.bias[:1, a:b].copy() for a, b in cuts),
                   tau_max=tuple(team.tau_max[a:b].copy() for a, b in cuts),
                   arm_names=team.arm_names,
                   contacts=None if team.contacts is None or st.contact_frames is None else
                   Contacts(team.contacts, st.contact_frames[:1].copy()))


# --- P0, P1: closed forms over joint segments -------------------------------------------


def scale_limit_segments(bias: np.ndarray, rate: np.ndarray, team: Team) -> np.ndarray:
    """`closed_form.scale_limit` per arm over stacked joints: max k ≥ 0, |bias + k rate| ≤ τ_max.

    Args:
        bias: (S, Σn_i) [N·m].
        rate: (S, Σn_i) [N·m per unit k].
        team: the arms' joint segments and τ_max.

    Returns:
        (S, N): the largest k per arm; +inf if unbounded; NaN where no k ≥ 0 is feasible.
    """
    return Rates(rate).limit(bias, team.tau_max, team.starts)


@dataclass  # not frozen, as `Stacked`: made at every tick
class ClosedForms:
    """P0 and P1 at S samples, and the numbers P2 reuses.

    Attributes:
        k0, k1: (S, N) k_i of P0 and of P1 under the rule. alpha, beta: (S, N) the rule's α, β.
        rate: (S, Σn_i) a = J_iᵀ h_o^d. counter: (S, Σn_i) c = J_iᵀ h_Δ [N·m].
        t_delta: (S, 3) t_Δ = (Σ β_i r_i) × f_o [N·m].
        supported: (S, N) bool, arm i moves itself (`arms_self_supporting`).
        t_norm: (S,) ‖t_Δ‖ [N·m] (NaN where β is: K0 = inf).
        counter_unit: (S, Σn_i) c / ‖t_Δ‖, 0 where ‖t_Δ‖ < `T_DELTA_EPS` or is NaN (P2's
            rows in s_i = α_i ‖t_Δ‖, `allocator.programs.blocks.CounterUnit`).
    """

    k0: np.ndarray
    k1: np.ndarray
    alpha: np.ndarray
    beta: np.ndarray
    rate: np.ndarray
    counter: np.ndarray
    t_delta: np.ndarray
    supported: np.ndarray
    t_norm: np.ndarray
    counter_unit: np.ndarray


def arms_self_supporting(st: Stacked, team: Team) -> np.ndarray:
    """(S, N) bool: arm i moves itself, `closed_form.joints_self_supporting` on every joint."""
    ok = joints_self_supporting(st.bias, team.tau_max)
    return np.asarray(np.logical_and.reduceat(ok, team.starts, axis=1))


def closed_forms(st: Stacked, team: Team, rule: str = DEFAULT_RULE,
                 with_k1: bool = True,
                 coefficients: tuple[np.ndarray, np.ndarray] | None = None) -> ClosedForms:
    """k_i of P0 and of P1 (named rule of `closed_form.RULES`) at every sample of ``st``.

    P1's counter-wrench is h_Δ = (0, −t_Δ), t_Δ = (Σ β_i r_i) × f_o. Without
    ``with_k1`` only what P2 needs is computed (``k1`` is then NaN). As in
    programs.closed_form, k_i is NaN where arm i cannot move itself (`arms_self_supporting`).
    ``coefficients`` (α, β), each (S, N), replace the rule's (a program built with a
    given α and β: `programs.joint.build_p1`, `build_p2`).
    """
    with np.errstate(over="ignore", invalid="ignore"):  # absurd inputs: ±inf, not warnings
        return _closed_forms(st, team, rule, with_k1, coefficients)


def _closed_forms(st: Stacked, team: Team, rule: str, with_k1: bool,
                  coefficients: tuple[np.ndarray, np.ndarray] | None) -> ClosedForms:
    h = st.wrench_object
    rate = (st.Jt @ h[:, :, None])[:, :, 0]  # a = J_iᵀ h_o^d [N·m]
    rates = Rates(rate)
    supported = arms_self_supporting(st, team)
    k0 = rates.limit(st.bias, team.tau_max, team.starts, quiet=True)
    if not supported.all():
        k0 = np.where(supported, k0, np.nan)
    alpha, beta = rule_coefficients(rule, k0) if coefficients is None else coefficients
    delta = (beta[:, None, :] @ st.grasp_offsets)[:, 0]  # Σ β_i r_i [m]
    if team.d == 3:  # f_o = (f_x, 0, f_z); only t_y enters the plane
        td = np.zeros((len(st), 3))
        td[:, 0] = delta[:, 1] * h[:, 1]
        td[:, 1] = delta[:, 2] * h[:, 0] - delta[:, 0] * h[:, 1]
        td[:, 2] = -delta[:, 1] * h[:, 0]
        counter = st.Jt[:, :, 2] * -td[:, 1:2]  # c = J_iᵀ (0, 0, −t_y)
    else:
        f = h[:, :3]
        td = np.stack([delta[:, 1] * f[:, 2] - delta[:, 2] * f[:, 1],
                       delta[:, 2] * f[:, 0] - delta[:, 0] * f[:, 2],
                       delta[:, 0] * f[:, 1] - delta[:, 1] * f[:, 0]], axis=1)
        counter = -(st.Jt[:, :, 3:] @ td[:, :, None])[:, :, 0]  # c = J_iᵀ (0, −t_Δ)
    k1 = (rates.limit(st.bias + alpha[:, team.arm_of_joint] * counter, team.tau_max,
                      team.starts, quiet=True) if with_k1
          else np.full_like(k0, np.nan))
    if with_k1 and not supported.all():
        k1 = np.where(supported, k1, np.nan)
    t_norm = np.sqrt((td * td).sum(axis=1))
    active = t_norm >= T_DELTA_EPS
    if active.all():
        unit = counter / t_norm[:, None]
    else:  # α has no effect there (NaN: β undefined where K0 = inf)
        unit = counter * np.divide(1.0, t_norm, out=np.zeros_like(t_norm), where=active)[:, None]
    return ClosedForms(k0, k1, alpha, beta, rate, counter, td, supported, t_norm, unit)

