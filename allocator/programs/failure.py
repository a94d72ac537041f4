"""P7, the team after one arm fails, as arrays (FORMULATIONS.md, P7).

Two failure modes of arm j:

- release: arm j lets go, h_j = 0. The survivors carry the task alone:
  λ*_release,j = P4 over the team without arm j (`drop_arm`).
- limp: arm j loses power but keeps its grasp, τ_j = 0, so τ'_j + J_jᵀ h_j = 0.
  Where J_j is square and invertible, h_j = −J_j^{−T} τ'_j (`limp_load`) is a
  fixed wrench on the object, not scaled by λ:

      λ*_limp,j = max λ  s.t.  Σ_{i≠j} G_i h_i + G_j h_j = λ h_o^d,
                               |τ'_i + J_iᵀ h_i| ≤ τ_max,i  (i ≠ j).

  So the survivors' balance has the right-hand side λ h_o^d − G_j h_j
  (`limp_balance`), and at the nominal load h_o^d − G_j h_j.

Both are P4 with a constant added to the balance row; `build_p7` builds it as a
`Program` for any backend, the fast path (`allocator.methods.failure`) fills
the same numbers into the P4/P5 engines.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from ..errors import AllocatorError
from ..sample import Sample, Samples
from ..spatial import grasp_matrix
from .form import Program
from .load import build_p4

LIMP_CONDITION = 1e8  # cond(J_j) above which h_j = −J_j^{−T} τ'_j is refused (singular)


def drop_arm(samples: Samples, j: int) -> Samples:
    """The same samples without arm j (the survivors of a failure of arm j)."""
    N = samples.n_arms
    if not 0 <= j < N:
        raise AllocatorError(f"arm index must be in 0…{N - 1}, got {j}")
    if N < 2:
        raise AllocatorError(f"arm '{samples.arm_names[j]}' is the only arm: no survivors")
    keep = [i for i in range(N) if i != j]
    pick = lambda xs: tuple(xs[i] for i in keep) if xs else ()  # noqa: E731
    return Samples(t=samples.t, wrench_object=samples.wrench_object,
                   grasp_offsets=samples.grasp_offsets[:, keep], jacobians=pick(samples.jacobians),
                   tau_bias=pick(samples.tau_bias), tau_max=pick(samples.tau_max),
                   arm_names=pick(samples.arm_names), q=pick(samples.q), dq=pick(samples.dq),
                   ddq=pick(samples.ddq), tau_centre=pick(samples.tau_centre),
                   tau_scale=pick(samples.tau_scale),
                   contacts=None if samples.contacts is None else samples.contacts.subset(keep))


@dataclass(frozen=True)
class LimpLoad:
    """The wrench a limp arm j applies to the object, h_j = −J_j^{−T} τ'_j.

    Attributes:
        arm: the arm's name.
        wrench: (S, d) h_j [N, N·m] at its grasp point; NaN where undefined.
        defined: (S,) bool, J_j square and invertible (cond ≤ `LIMP_CONDITION`).
        reason: one line why it is undefined somewhere ("" if defined everywhere).
    """

    arm: str
    wrench: np.ndarray
    defined: np.ndarray
    reason: str


def limp_load(samples: Samples, j: int) -> LimpLoad:
    """h_j = −J_j^{−T} τ'_j at every sample: τ_j = τ'_j + J_jᵀ h_j = 0 (arm j limp).

    Refused (``defined`` False, NaN wrench, a one-line ``reason``) where J_j is
    not square (a redundant arm's τ_j = 0 is n_j > d equations in d unknowns) or
    is singular (cond(J_j) > `LIMP_CONDITION`).

    A grasp that can slip (`allocator.contacts`) transmits h_j only inside its contact:
    where h_j leaves it (a limp arm would pull on the face, or slide), the arm comes off
    the object, and h_j = 0 there (its release).
    """
    J, tau = samples.jacobians[j], samples.tau_bias[j]  # (S, d, n), (S, n)
    if samples.tau_centre:  # τ_j = 0 in the drives' form (`allocator.drives`)
        tau = tau + samples.tau_centre[j] / samples.tau_scale[j]
    S, d, n = J.shape
    name = samples.arm_names[j]
    if n != d:
        return LimpLoad(name, np.full((S, d), np.nan), np.zeros(S, bool),
                        f"arm '{name}' has J_j of shape {d}×{n}: τ_j = 0 fixes h_j only "
                        f"for a square J_j")
    cond = np.linalg.cond(J)
    ok = np.isfinite(cond) & (cond <= LIMP_CONDITION)
    h = np.full((S, d), np.nan)
    if ok.any():
        h[ok] = -np.linalg.solve(J[ok].transpose(0, 2, 1), tau[ok][..., None])[..., 0]
    if samples.contacts is not None and samples.contacts.model.kind[j] != "rigid" and ok.any():
        from .contact import contact_slip

        off = ok & contact_slip(samples.contacts.subset([j]), np.nan_to_num(h)[:, None], d)[:, 0]
        h[off] = 0.0  # it comes off: released there
    reason = ""
    if not ok.all():
        k = int(np.argmax(~ok))
        reason = (f"arm '{name}' has a singular J_j at t = {samples.t[k]:.4f} s "
                  f"(cond {cond[k]:.3g} > {LIMP_CONDITION:.0e})")
    return LimpLoad(name, h, ok, reason)


def limp_balance(samples: Samples, j: int, load: np.ndarray) -> np.ndarray:
    """G_j h_j (S, d): the limp arm's wrench about the CoM, moved to the right-hand side."""
    d = samples.d
    G = np.stack([grasp_matrix(r, d) for r in samples.grasp_offsets[:, j]])  # (S, d, d)
    return np.einsum("sab,sb->sa", G, load)


def build_p7(sample: Sample, j: int, mode: str, load: np.ndarray | None = None) -> Program:
    """P7 at one instant as a `Program`: P4 over the survivors of arm j's failure.

    Args:
        sample: the full team at one instant.
        j: the failed arm.
        mode: ``"release"`` (h_j = 0) or ``"limp"`` (h_j = ``load``, fixed).
        load: (d,) h_j [N, N·m] for ``"limp"`` (`limp_load`).

    Variables ``h`` (N − 1, d) [N, N·m] of the survivors and ``lam``; the balance
    row reads Σ_{i≠j} G_i h_i − λ h_o^d = −G_j h_j.
    """
    if mode not in ("release", "limp"):
        raise AllocatorError(f"failure mode must be release or limp, got '{mode}'")
    keep = [i for i in range(sample.n_arms) if i != j]
    if not keep or not 0 <= j < sample.n_arms:
        raise AllocatorError(f"arm {j} of a team of {sample.n_arms}: no survivors")
    reduced = Sample(wrench_object=sample.wrench_object, grasp_offsets=sample.grasp_offsets[keep],
                     jacobians=tuple(sample.jacobians[i] for i in keep),
                     tau_bias=tuple(sample.tau_bias[i] for i in keep),
                     tau_max=tuple(sample.tau_max[i] for i in keep), t=sample.t,
                     contacts=None if sample.contacts is None else sample.contacts.subset(keep))
    prog = build_p4(reduced)
    if mode == "release":
        return dataclasses.replace(prog, name="P7_release")
    if load is None or not np.all(np.isfinite(load)):
        raise AllocatorError(f"limp arm {j} at t = {sample.t:.4f} s needs a finite load h_j")
    rhs = -grasp_matrix(sample.grasp_offsets[j], sample.d) @ np.asarray(load, float)
    return dataclasses.replace(prog, name="P7_limp", b_eq=rhs)
