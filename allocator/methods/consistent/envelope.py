"""P3′ in the plane, exactly: V(s) bounded by cuts from its LP's own multipliers (FORMULATIONS.md).

In the plane T(β) is the scalar moment s = μ_y, and the moment arm i contributes is
m_i = α_i s. With m as the variables (α_i = m_i / s), Σα = 1 is Σm = s and α ≥ 0 is
sign(s)·m ≥ 0, so at a fixed s P3′ is the LP

    V(s) = max Σk  s.t.  row_lo ≤ colk_j k_i + mcol_j m_i ≤ row_hi   (row j of arm i),
                         Σm = s,   Σ_i (c_i − s) k_i = 0,   k ≥ 0,   sign(s)·m ≥ 0,

in (k, m), and P3′ = max V(s) over s in [min c_i, max c_i]. Only the right side of
Σm = s and the k coefficients of one row depend on s.

**Cuts.** Take one sign of s (a *half*) and P, the polytope of the torque rows and
the column boxes (k_i ∈ [0, k̄_i], m_i between 0 and the half's end). For any
multipliers y = (y_T, y_M, y_S) of the torque rows, of Σm = s₀ and of the S row at
some s₀, and a weight ω ≥ 0, every x ∈ P has ω·(−K) ≥ low + y_M M + y_S S₀, with
low the safe bound over P (the same bound as `consistent._Cells.bound`), K = Σk,
M = Σm and S₀ = Σ(c_i − s₀)k_i. A point of the LP at s has M = s and S₀ = (s − s₀)K,
so every point of V(s) satisfies the *cut*

    K · (c + d s) ≤ a + b s,   a = −low, b = −y_M, c = ω − y_S s₀, d = y_S.

It holds for any y. With the LP's optimal multipliers at s₀ (ω = 1) it gives K ≤ V(s₀)
at s₀, and it is a facet of the projection of P onto (K, M, S): exact on the whole
range of s where that facet bounds V. From a phase-1 LP (ω = 0) it proves that no
point exists near an s₀ where the LP is infeasible.

**The envelope.** Where c + ds > 0 a cut bounds K from above by the linear-fractional
(a + bs)/(c + ds), which is monotone in s; where c + ds < 0 it bounds K from below.
Between consecutive candidates (the half's ends, every crossing of two cuts, their
poles and zeros), the order of every pair of bounds is fixed, so the largest K any
point there can have is the least, over the upper cuts, of the larger of its two end
values, and whether the bounds leave any K ≥ 0 at all is decided at the midpoint
(`envelope`). The largest of these over both halves bounds P3′; it is reached where
an increasing cut meets a decreasing one, or at an end.

**Working sets.** A cut is kept with the working set of its LP (DAQP's active
constraints, at most n of them). At the next sample its multipliers are re-solved on
that working set with the new numbers (least squares, `_on_sets`): while the working
set stays optimal the cut is the same facet, exact. The point at the envelope's
maximum is the bounding cut's LP point moved onto its working set, checked against
every row (`POINT_TOL`). So along a trajectory most samples are certified by a few
small linear solves for a window of samples at once (`PlaneSearch._at_once`: first on
the pieces between the crossings of the cuts the last envelope was made of, `along`),
without an LP; a sample the kept cuts leave is searched alone (Kelley's method: an LP
where the envelope is largest, its cut, again, `PlaneSearch._search`) and adds cuts.

Everything here is arrays; `consistent.p3_consistent_series` builds the results.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

ENV_TOL = 1e-12  # relative: a denominator this small is a pole; bounds this close leave a point
POINT_TOL = 1e-10  # [utilisation] a point within this of every row and bound is a point
KEEP = 10  # cuts of a half kept from sample to sample
ROOM = 32  # cuts a half holds before its buffers grow
SLIVER = 1e-9  # relative to the range: a piece this narrow is not kept in a shape (`shape_of`)
OFFSET = 1e-6  # relative to the range: the step from a crossing into the piece to solve
ACTIVE = 1e-9  # a cut within this (relative) of the envelope somewhere is active there
NEAR = 1e-6  # a cold search's gap below which its cuts are re-solved on their working sets
SEEDS = 4  # LPs that seed a half without cuts, evenly inside its range
WINDOW = 256  # samples tried at once by the kept cuts
MIN_WINDOW = 64  # and after a sample they left (doubled after each window they certify)
STAGES = ("optimal", "gap_not_reached", "defer", "infeasible")  # outcomes of a sample here
OPTIMAL, SHORT, DEFER, INFEASIBLE = range(4)


@dataclass(frozen=True)
class PlaneData:
    """The numbers of S plane samples' LPs at fixed s (torque rows scaled by 1/τ_max).

    Attributes:
        colk, mcol: (S, nt) the rows' coefficients of k_i and of m_i.
        row_lo, row_hi: (S, nt) the rows' bounds.
        c: (S, N) the disturbance moments c_i [N·m] (the parameter's range is their hull).
        k_arm: (S, N) a bound of each k_i from its arm's rows alone.
    """

    colk: np.ndarray
    mcol: np.ndarray
    row_lo: np.ndarray
    row_hi: np.ndarray
    c: np.ndarray
    k_arm: np.ndarray


@dataclass(frozen=True)
class PlaneOutcome:
    """`PlaneSearch.solve` of S samples.

    Attributes:
        value: (S,) Σk at the best point found (−inf where none). upper: (S,) the bound.
        s: (S,) the moment at that point [N·m]. x: (S, 2N) its (k, m).
        stage: (S,) index into `STAGES`: ``optimal`` (the gap closed), ``gap_not_reached``
            (the LP budget spent), ``infeasible`` (no s has a point: every half's bound
            is −inf, or its torque rows and boxes alone have none), ``defer`` where this
            method did not finish (an LP it could not settle, no progress at a point):
            the caller solves those samples otherwise.
        n_lps: (S,) LPs solved for the sample (0 where the kept cuts certified it).
    """

    value: np.ndarray
    upper: np.ndarray
    s: np.ndarray
    x: np.ndarray
    stage: np.ndarray
    n_lps: np.ndarray


class _Empty(Exception):
    """A half of s with no point at all at the sample being searched (`PlaneSearch._lp`)."""

    def __init__(self, half: int) -> None:
        super().__init__(half)
        self.half = half


_PAIRS: dict[int, tuple[np.ndarray, np.ndarray]] = {}


def _pairs(F: int) -> tuple[np.ndarray, np.ndarray]:
    if F not in _PAIRS:
        _PAIRS[F] = np.triu_indices(F, 1)
    return _PAIRS[F]


def _crossings(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray, i: np.ndarray,
               j: np.ndarray) -> np.ndarray:
    """(S, 2P): where cuts i and j (P pairs) cross, both roots (NaN: none).

    (a_i + b_i s)(c_j + d_j s) = (a_j + b_j s)(c_i + d_i s), a quadratic in s, solved
    without cancellation (the smaller root from the larger).
    """
    A2 = b[:, i] * d[:, j] - b[:, j] * d[:, i]
    B1 = a[:, i] * d[:, j] + b[:, i] * c[:, j] - a[:, j] * d[:, i] - b[:, j] * c[:, i]
    C0 = a[:, i] * c[:, j] - a[:, j] * c[:, i]
    disc = B1 * B1 - 4.0 * A2 * C0
    q = -0.5 * (B1 + np.copysign(np.sqrt(np.abs(disc)), B1))
    lin = np.abs(A2) <= 1e-13 * (np.abs(B1) + np.abs(C0))
    real = disc >= 0
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.concatenate((np.where(lin, -C0 / B1, np.where(real, q / A2, np.nan)),
                               np.where(real & ~lin, C0 / q, np.nan)), axis=1)


def envelope(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray, lo: np.ndarray,
             hi: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                      tuple[np.ndarray, np.ndarray]]:
    """The largest K of S samples' cuts K(c + ds) ≤ a + bs (a.. (S, F)), K ≥ 0, s in [lo, hi].

    Returns:
        ub (S,): the largest K any s of [lo, hi] allows (−inf where none does);
        at (S,): an s where it is reached (a candidate point, `module docstring`);
        order (S, F): the cuts by their upper bound at ``at`` (least first);
        active (S, F): the cuts within `ACTIVE` of the upper envelope, or cutting the
        lower bound above it, somewhere in the sample's range;
        into (S,): where the bound is a piece's, a step from ``at`` into that piece
        (`OFFSET` of the range, at most half the piece), else 0. ``at`` is then where
        two cuts cross, and an LP there is degenerate; a step in gives the LP of the
        piece's own facet;
        (least, z): each piece's least upper cut (S, Z − 1) (−1 where no K is left) and
        the candidates (S, Z), for `shape_of`.
    """
    S, F = a.shape
    i, j = _pairs(F)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.concatenate((_crossings(a, b, c, d, i, j), -c / d, -a / b), axis=1)
    inside = (r > lo[:, None]) & (r < hi[:, None])  # NaN is outside
    r = np.where(inside, r, np.inf)
    r.sort(axis=1)
    width = int(inside.sum(axis=1).max(initial=0))
    z = np.concatenate((lo[:, None], r[:, :width], hi[:, None]), axis=1)  # (S, Z), inf padded
    pad = ~np.isfinite(z)
    z = np.where(pad, hi[:, None], z)  # a padded candidate repeats hi: an empty piece
    Z = z.shape[1]
    pts = np.concatenate((z, 0.5 * (z[:, :-1] + z[:, 1:])), axis=1)  # (S, 2Z − 1)
    num = a[:, :, None] + b[:, :, None] * pts[:, None]
    den = c[:, :, None] + d[:, :, None] * pts[:, None]
    tol = ENV_TOL * (np.abs(c)[:, :, None] + np.abs(d)[:, :, None] * np.abs(pts)[:, None])
    up, dn = den > tol, den < -tol
    phi = num / np.where(up | dn, den, 1.0)
    phi_u = np.where(up, phi, np.inf)
    U = phi_u.min(axis=1)  # (S, P)
    L = np.maximum(np.where(dn, phi, -np.inf).max(axis=1), 0.0)
    flat = np.any(~up & ~dn & (num < -ENV_TOL * (1.0 + np.abs(num))), axis=1)
    feas = (L <= U + ENV_TOL * (1.0 + np.abs(U))) & ~flat
    at_z = np.where(feas[:, :Z], U[:, :Z], -np.inf)  # at the candidates
    ends = phi_u[:, :, :Z]
    top = np.maximum(ends[:, :, :-1], ends[:, :, 1:])  # (S, F, Z − 1) each cut's max on a piece
    piece = np.where(feas[:, Z:], np.where(up[:, :, Z:], top, np.inf).min(axis=1), -np.inf)
    rows = np.arange(S)
    jz = np.argmax(at_z, axis=1)
    ub, at = at_z[rows, jz], z[rows, jz]
    into = np.zeros(S)
    if Z > 1:
        lp = np.argmax(piece, axis=1)
        better = piece[rows, lp] > ub
        f = np.argmin(np.where(up[rows, :, Z + lp], top[rows, :, lp], np.inf), axis=1)
        left = ends[rows, f, lp] >= ends[rows, f, lp + 1]
        at = np.where(better, np.where(left, z[rows, lp], z[rows, lp + 1]), at)
        ub = np.where(better, piece[rows, lp], ub)
        step = np.minimum(OFFSET * (hi - lo), 0.5 * (z[rows, lp + 1] - z[rows, lp]))
        into = np.where(better, np.where(left, step, -step), 0.0)
    order = _order_at(a, b, c, d, at)
    near = (phi_u <= U[:, None] + ACTIVE * (1.0 + np.abs(U[:, None]))) | (dn & (phi > U[:, None]))
    # each piece's least upper cut (−1 where the bounds leave no K), for `shape_of`
    least = np.where(feas[:, Z:], np.argmin(np.where(up[:, :, Z:], top, np.inf), axis=1), -1)
    return ub, at, order, near.any(axis=2), into, (least, z)


def shape_of(least: np.ndarray, z: np.ndarray, F: int) -> np.ndarray | None:
    """The cuts one sample's envelope is made of, for `along`: (q,) sorted, −2 the cap.

    ``least`` (Z − 1,) and ``z`` (Z,) as `envelope` returns them for that sample (pieces
    narrower than `SLIVER` of the range left out); an index ≥ F (the cap, or its copies)
    becomes −2. None where a piece has no K at all (a lower bound decides there, which
    `along` does not use).
    """
    wide = z[1:] - z[:-1] > SLIVER * (z[-1] - z[0])
    cut = np.where(least >= F, -2, least)[wide]
    if not cut.size or np.any(cut == -1):
        return None
    return np.unique(cut)


def along(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray, lo: np.ndarray,
          hi: np.ndarray, made_of: np.ndarray
          ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The bound of S samples' cuts from the pieces of the last sample's envelope, moved.

    ``made_of`` (q,): the cuts the last sample's envelope was made of (−2: the cap, the
    last column). The pieces here end where two of them cross (every pair, both roots),
    in [lo, hi]; a piece's bound is the least, over all the cuts that bound K from
    above at both its ends (hence on it: monotone there), of the larger end value. Any
    pieces that cover [lo, hi] give a valid bound; these make it tight while the same
    cuts make the envelope. Lower bounds (phase-1 cuts) are not used here.

    Returns ub (S,), at (S,), the two least cuts at ``at`` (S, 2), and the step into its
    piece (S,) (as `envelope`).
    """
    S, F = a.shape
    f = np.where(made_of == -2, F - 1, made_of)  # the cap: the last column
    i, j = _pairs(f.size)
    r = _crossings(a, b, c, d, f[i], f[j])
    inside = (r > lo[:, None]) & (r < hi[:, None])
    z = np.sort(np.where(inside, r, hi[:, None]), axis=1)  # outside: hi, an empty piece
    z = np.concatenate((lo[:, None], z, hi[:, None]), axis=1)
    den = c[:, :, None] + d[:, :, None] * z[:, None]
    ok = den > ENV_TOL * (np.abs(c)[:, :, None] + np.abs(d)[:, :, None] * np.abs(z)[:, None])
    with np.errstate(divide="ignore", invalid="ignore"):
        phi = np.where(ok, (a[:, :, None] + b[:, :, None] * z[:, None]) / np.where(ok, den, 1.0),
                       np.inf)  # (S, F, Z)
    top = np.maximum(phi[:, :, :-1], phi[:, :, 1:])  # (S, F, Z − 1)
    least = np.argmin(top, axis=1)  # (S, Z − 1)
    rows = np.arange(S)
    bound = np.take_along_axis(top, least[:, None], axis=1)[:, 0]
    k = np.argmax(bound, axis=1)
    g = least[rows, k]
    left = phi[rows, g, k] >= phi[rows, g, k + 1]
    at = np.where(left, z[rows, k], z[rows, k + 1])
    step = np.minimum(OFFSET * (hi - lo), 0.5 * (z[rows, k + 1] - z[rows, k]))
    near = _order_at(a, b, c, d, at)[:, :2]
    if near.shape[1] < 2:  # the cap alone: twice
        near = np.repeat(near, 2, axis=1)
    return bound[rows, k], at, near, np.where(left, step, -step)


def _order_at(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray, at: np.ndarray
              ) -> np.ndarray:
    """(S, F): the cuts by their upper bound at ``at`` (S,), least first (no bound: last)."""
    den = c + d * at[:, None]
    ok = den > ENV_TOL * (np.abs(c) + np.abs(d) * np.abs(at)[:, None])
    return np.argsort(np.where(ok, (a + b * at[:, None]) / np.where(ok, den, 1.0), np.inf),
                      axis=1)
