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

from ..errors import SolverFailed
from ..solvers.warm import LeanDaqpEngine, LPArrays, WarmEngine, make_engine, polish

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


class _Half:
    """One sign of s: its LP and phase-1 LP (one instance each), and its kept cuts."""

    def __init__(self, sign: int, N: int, nt: int) -> None:
        n, m = 2 * N, nt + 2
        self.sign, self.n, self.m, self.N, self.nt = sign, n, m, N, nt
        lp = LPArrays(n, m, maximise=True, name="P3′ in the plane")
        lp.f[:N] = -1.0
        lp.equalities(slice(nt, nt + 2))
        lp.A[0, nt, N:] = 1.0  # Σm = s
        lp.bl[0, :N] = 0.0
        if sign > 0:
            lp.bl[0, N:n] = 0.0
        else:
            lp.bu[0, N:n] = 0.0
        lp.bl[0, n + nt + 1] = lp.bu[0, n + nt + 1] = 0.0  # Σ(c_i − s) k_i = 0
        self.lp, self.engine = lp, LeanDaqpEngine(lp)
        # phase 1: min |e_M| + |e_S| with both rows relaxed, the same P
        ph = LPArrays(n + 4, m, name="P3′ in the plane, phase 1")
        ph.f[n:] = 1.0
        ph.equalities(slice(nt, nt + 2))
        ph.A[0, nt, N:n] = 1.0
        ph.A[0, nt, n:n + 2] = (1.0, -1.0)
        ph.A[0, nt + 1, n + 2:n + 4] = (1.0, -1.0)
        ph.bl[0, :n], ph.bu[0, :n] = lp.bl[0, :n], lp.bu[0, :n]
        ph.bl[0, n:n + 4] = 0.0
        ph.bl[0, n + 4 + nt + 1] = ph.bu[0, n + 4 + nt + 1] = 0.0
        self.phase1 = ph
        self._phase1_engine: WarmEngine | None = None
        # the kept cuts: multipliers Y (F, m) at s0 (F,) with weight w (F,); where has_W,
        # the working set of its LP: W (F, n) constraint indices in [x; A x] (``valid``
        # (F, n) marks the |W| ≤ n real ones), their sides ``up``, and its point x0 (F, n);
        # Y0 the multipliers as its LP found them. Held in buffers of room for `ROOM` cuts,
        # the first F of them kept (the attributes are views)
        self._buf = {"Y": np.zeros((ROOM, m)), "Y0": np.zeros((ROOM, m)), "s0": np.zeros(ROOM),
                     "w": np.zeros(ROOM), "W": np.zeros((ROOM, n), np.intp),
                     "valid": np.zeros((ROOM, n), bool), "up": np.zeros((ROOM, n), bool),
                     "x0": np.zeros((ROOM, n)), "has_W": np.zeros(ROOM, bool)}
        self._views(0)
        self.shape: np.ndarray | None = None  # the cuts of the last envelope (`along`)

    def _views(self, F: int) -> None:
        """The first F cuts of the buffers as the attributes."""
        b = self._buf
        self.F = F
        self.Y, self.Y0, self.s0, self.w = b["Y"][:F], b["Y0"][:F], b["s0"][:F], b["w"][:F]
        self.W, self.valid, self.up = b["W"][:F], b["valid"][:F], b["up"][:F]
        self.x0, self.has_W = b["x0"][:F], b["has_W"][:F]

    @property
    def phase1_engine(self) -> WarmEngine:
        """HiGHS on the phase-1 LP, made when first needed (an infeasible LP is rare)."""
        if self._phase1_engine is None:
            self._phase1_engine = make_engine(self.phase1, "highs")
        return self._phase1_engine

    def add(self, y: np.ndarray, s0: float, w: float, W: np.ndarray | None = None,
            up: np.ndarray | None = None, x0: np.ndarray | None = None) -> None:
        """A cut; W (|W| ≤ n indices, sorted), its sides and its LP's point where it has them.

        A cut on a working set already kept replaces that one (the same facet).
        """
        n, F = self.n, self.F
        Wp, valid, upp = np.zeros(n, np.intp), np.zeros(n, bool), np.zeros(n, bool)
        j = F
        if W is not None:
            Wp[:W.size], valid[:W.size], upp[:W.size] = W, True, up
            same = self.has_W & np.all((self.W == Wp) & (self.valid == valid)
                                       & (self.up == upp), axis=1)
            if same.any():  # the same working set: the same facet, found again
                j = int(np.flatnonzero(same)[0])
        if j == F:
            if F == self._buf["s0"].size:  # more room
                self._buf = {key: np.concatenate((buf, np.zeros_like(buf)))
                             for key, buf in self._buf.items()}
            self._views(F + 1)
        b = self._buf
        b["Y"][j], b["Y0"][j], b["s0"][j], b["w"][j] = y, y, s0, w
        b["W"][j], b["valid"][j], b["up"][j], b["has_W"][j] = Wp, valid, upp, W is not None
        b["x0"][j] = x0 if x0 is not None else 0.0

    def keep(self, mask: np.ndarray) -> None:
        """Keep the cuts of ``mask``, the last `KEEP` of them (the shape follows, or is dropped)."""
        idx = np.flatnonzero(mask)[-KEEP:]
        if self.shape is not None:
            cut = self.shape
            real = cut >= 0
            pos = np.searchsorted(idx, cut[real])
            if np.all(pos < idx.size) and np.all(idx[np.minimum(pos, idx.size - 1)] == cut[real]):
                cut = cut.copy()
                cut[real] = pos
                self.shape = cut
            else:
                self.shape = None
        for buf in self._buf.values():
            buf[:idx.size] = buf[idx]
        self._views(idx.size)


class _Numbers:
    """The constraint normals and bounds of S samples (rows of `PlaneData`), for both halves.

    G0 (S, n + m, n): [I; A] with the S row's coefficients c_i (its −s added where used);
    per half: the column boxes (xl, xu) (S, n) of the safe bound, the LP's bounds
    bl, bu (S, n + m) without s (Σm = s written where used), the range [lo, hi] (S,).
    """

    def __init__(self, data: PlaneData, arm: np.ndarray) -> None:
        S, N = data.c.shape
        nt = arm.size
        n, m = 2 * N, nt + 2
        self.S, self.N, self.nt, self.n, self.m = S, N, nt, n, m
        G0 = np.zeros((S, n + m, n))
        G0[:, np.arange(n), np.arange(n)] = 1.0
        rows = n + np.arange(nt)
        G0[:, rows, arm] = data.colk
        G0[:, rows, N + arm] = data.mcol
        G0[:, n + nt, N:] = 1.0
        G0[:, n + nt + 1, :N] = data.c
        self.G0, self.data = G0, data
        cmin, cmax = data.c.min(axis=1), data.c.max(axis=1)
        self.range = {1: (np.maximum(cmin, 0.0), cmax), -1: (cmin, np.minimum(cmax, 0.0))}
        self.present = {1: cmax > 0, -1: cmin < 0}
        self.k_bar = data.k_arm.sum(axis=1)
        self.boxes: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self.bounds: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        for h in (1, -1):
            lo, hi = self.range[h]
            xl, xu = np.zeros((S, n)), np.zeros((S, n))
            xu[:, :N] = data.k_arm
            if h > 0:
                xu[:, N:] = np.maximum(hi, 0.0)[:, None]
            else:
                xl[:, N:] = np.minimum(lo, 0.0)[:, None]
            self.boxes[h] = (xl, xu)
            bl, bu = np.full((S, n + m), -np.inf), np.full((S, n + m), np.inf)
            bl[:, :N] = 0.0
            if h > 0:
                bl[:, N:n] = 0.0
            else:
                bu[:, N:n] = 0.0
            bl[:, n:n + nt], bu[:, n:n + nt] = data.row_lo, data.row_hi
            bl[:, n + nt + 1] = bu[:, n + nt + 1] = 0.0
            self.bounds[h] = (bl, bu)

    def resolve(self, rows: np.ndarray, half: _Half) -> np.ndarray:
        """The multipliers (len(rows), F, m) of the half's cuts re-solved on their working sets.

        λ_W solves f + G_Wᵀ λ_W = 0 (DAQP's KKT) in the least-squares sense (`_on_sets`);
        while the working set stays optimal this is exact. Where a cut has no working
        set, its kept Y.
        """
        n, N = self.n, self.N
        F = half.s0.size
        Y = np.broadcast_to(half.Y, (rows.size, F, self.m)).copy()
        idx = np.flatnonzero(half.has_W)
        if not idx.size or not rows.size:
            return Y
        W, valid = half.W[idx], half.valid[idx]  # (f, n)
        GW = self._rows_of(rows, W, valid, np.broadcast_to(half.s0[idx], (rows.size, idx.size)))
        f = -half.w[idx][:, None] * _cost(N)  # (f, n): G_Wᵀ λ = −w f
        lam = _on_sets(GW, valid, None, np.broadcast_to(f, GW.shape[:2] + (n,)), dual=True)
        full = np.zeros((rows.size, idx.size, n + self.m + 1))  # the last: padding
        put = np.broadcast_to(np.where(valid, W, n + self.m)[None], lam.shape)
        np.put_along_axis(full, put, lam, axis=2)
        good = np.all(np.isfinite(lam), axis=2)
        Y[:, idx] = np.where(good[..., None], -full[..., n:-1], Y[:, idx])
        half.Y[idx] = Y[-1, idx]  # kept as at the last sample: a start where it is not re-solved
        return Y

    def _rows_of(self, rows: np.ndarray, W: np.ndarray, valid: np.ndarray, s: np.ndarray
                 ) -> np.ndarray:
        """G_W (R, f, n, n) of working sets W (f, n) at the samples ``rows`` and s (R, f).

        The S row's k coefficients are c_i − s; a padded entry of W is a zero row.
        """
        n, N = self.n, self.N
        GW = self.G0[rows][:, W]  # (R, f, n, n)
        on_s = W == n + self.nt + 1
        if on_s.any():
            fi, ki = np.nonzero(on_s)
            GW[:, fi, ki, :N] -= s[:, fi][..., None]
        GW *= valid[None, :, :, None]
        return GW

    def cuts(self, rows: np.ndarray, h: int, Y: np.ndarray, s0: np.ndarray,
             w: np.ndarray) -> np.ndarray:
        """(4, R, F): a, b, c, d of the cuts with multipliers Y (R, F, m) at samples ``rows``."""
        N, nt, n = self.N, self.nt, self.n
        dt = self.data
        AT = self.G0[rows, n:n + nt]  # (R, nt, n)
        G = w[None, :, None] * _cost(N)[None, None] - np.einsum("rfj,rjn->rfn", Y[..., :nt], AT)
        yM, yS = Y[..., nt], Y[..., nt + 1]
        G[..., N:] -= yM[..., None]
        G[..., :N] -= yS[..., None] * (dt.c[rows][:, None, :] - s0[None, :, None])
        xl, xu = self.boxes[h]
        low = np.minimum(G * xl[rows][:, None], G * xu[rows][:, None]).sum(axis=2)
        yT = Y[..., :nt]
        low += np.where(yT > 0, yT * dt.row_lo[rows][:, None], yT * dt.row_hi[rows][:, None]
                        ).sum(axis=2)
        return np.stack((-low, -yM, w[None] - yS * s0[None], yS))

    def point(self, rows: np.ndarray, h: int, s: np.ndarray, half: _Half, f: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray]:
        """The points x (R, n) on the working sets of cuts f (R,) at s (R,); whether each is one.

        x is the cut's LP point x0 moved onto its working set at s (least squares,
        `_on_sets`); it is a point where every bound and row of the half's LP at s holds
        to `POINT_TOL`.
        """
        n, N, nt = self.n, self.N, self.nt
        R = rows.size
        G = self.G0[rows].copy()
        G[:, n + nt + 1, :N] -= s[:, None]
        bl, bu = self.bounds[h][0][rows].copy(), self.bounds[h][1][rows].copy()
        bl[:, n + nt] = bu[:, n + nt] = s
        W, valid, up = half.W[f], half.valid[f], half.up[f]
        side = np.where(up, np.take_along_axis(bu, W, axis=1), np.take_along_axis(bl, W, axis=1))
        side = np.where(valid, side, 0.0)
        GW = G[np.arange(R)[:, None], W] * valid[..., None]  # (R, n, n)
        x = _on_sets(GW[:, None], valid[:, None], half.x0[f][:, None], side[:, None],
                     dual=False)[:, 0]
        r = np.einsum("rkn,rn->rk", G, x)
        with np.errstate(invalid="ignore"):
            ok = np.all((r >= bl - POINT_TOL) & (r <= bu + POINT_TOL), axis=1)
        return x, ok & np.all(np.isfinite(x), axis=1)


def _on_sets(GW: np.ndarray, valid: np.ndarray, x0: np.ndarray | None, rhs: np.ndarray,
             dual: bool) -> np.ndarray:
    """Least-squares solves on working sets G_W (R, f, n, n), zero rows where not ``valid``.

    dual: λ (R, f, n) minimising ‖G_Wᵀ λ − rhs‖ (rhs (R, f, n)), 0 on the padding;
    else: x (R, f, n), x0 moved the least onto G_W x = rhs. Both through the normal
    equations M = G_W G_Wᵀ (+ I on the padding); NaN where M is singular. Neither is
    trusted: a cut holds for any multipliers, and a point is checked against every row.
    """
    pad = ~valid
    M = GW @ np.swapaxes(GW, 2, 3)
    M += np.eye(GW.shape[-1]) * pad[..., None]
    shape = M.shape
    M2 = M.reshape(-1, shape[-1], shape[-1])

    def solve(r: np.ndarray) -> np.ndarray:
        return _solve_many(M2, r.reshape(-1, shape[-1])).reshape(shape[:-1])

    if dual:
        return solve(np.einsum("rfkn,rfn->rfk", GW, rhs))
    assert x0 is not None
    res = np.where(valid, rhs - np.einsum("rfkn,rfn->rfk", GW, x0), 0.0)
    return x0 + np.einsum("rfkn,rfk->rfn", GW, solve(res))


def _cost(N: int) -> np.ndarray:
    """The LP's f (min −Σk) over (k, m)."""
    return np.concatenate((-np.ones(N), np.zeros(N)))


def _solve_many(M: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Solve M[r] x = rhs[r] for every r; NaN where M[r] is singular."""
    try:
        return np.linalg.solve(M, rhs[..., None])[..., 0]
    except np.linalg.LinAlgError:
        out = np.full(rhs.shape, np.nan)
        for r in range(M.shape[0]):
            try:
                out[r] = np.linalg.solve(M[r], rhs[r])
            except np.linalg.LinAlgError:
                pass
        return out


class PlaneSearch:
    """P3′ of one team in the plane, sample after sample, its cuts kept between them.

    Args:
        arm: (nt,) the arm of each torque row. N: arms.
    """

    def __init__(self, arm: np.ndarray, N: int) -> None:
        self.arm, self.N, self.nt = np.asarray(arm, np.intp), N, len(arm)
        self.halves = {1: _Half(1, N, self.nt), -1: _Half(-1, N, self.nt)}
        self.lead = 1  # the half whose bound was the larger at the last sample

    def solve(self, data: PlaneData, gap: float, max_lps: int) -> PlaneOutcome:
        """P3′ at every sample of ``data``: first all at once by the kept cuts, then the rest.

        The samples the kept cuts certify (re-solved on their working sets, the point at
        the envelope's maximum from the bounding cut's working set) are done without an LP.
        The samples are taken in order, `WINDOW` at a time; the first one the kept cuts
        leave is searched (`_search`), adding cuts, and the window's rest after it is
        tried again with them.
        """
        nb = _Numbers(data, self.arm)
        S, n = nb.S, nb.n
        out = {"value": np.full(S, -np.inf), "upper": np.full(S, np.inf),
               "s": np.full(S, np.nan), "x": np.full((S, n), np.nan),
               "stage": np.full(S, DEFER, np.intp), "n_lps": np.zeros(S, np.intp)}
        pending = np.arange(S)
        size = WINDOW
        while pending.size:
            if not any(hf.s0.size for hf in self.halves.values()):  # no cuts yet: search
                self._search(nb, int(pending[0]), gap, max_lps, out)
                pending = pending[1:]
                continue
            win = pending[:size]
            done, start = self._at_once(nb, win, gap, out)
            if done.all():
                pending = pending[win.size:]
                size = min(2 * size, WINDOW)
                continue
            first = int(np.argmin(done))  # the first the kept cuts leave: search it
            self._search(nb, int(win[first]), gap, max_lps, out,
                         start={h: (float(ub[first]), float(at[first]), float(s_lp[first]))
                                for h, (ub, at, s_lp) in start.items()})
            pending = np.concatenate((win[first + 1:][~done[first + 1:]], pending[win.size:]))
            size = MIN_WINDOW  # the cuts are changing: a few samples at a time
        return PlaneOutcome(**out)

    def _at_once(self, nb: _Numbers, rows: np.ndarray, gap: float, out: dict
                 ) -> tuple[np.ndarray, dict[int, tuple[np.ndarray, ...]]]:
        """Certify ``rows`` by the kept cuts alone; fill ``out`` where it does.

        First on the last envelope's pieces, moved (`along`: a few values a sample), then
        by the whole envelope (`envelope`) where that does not close the gap; that also
        prunes the cuts and keeps the pieces of its last sample.

        Returns (done (R,), per half its envelope's (ub, at, the s of its LP) (R,) each),
        the latter for `_search` to start from.
        """
        R = rows.size
        everything = np.arange(R)

        def cuts_of(h: int, sub: np.ndarray, fresh: bool) -> list[np.ndarray]:
            """The half's cuts at rows[sub], the cap last; re-solved, or as last kept."""
            half = self.halves[h]
            Y = nb.resolve(rows[sub], half) if fresh else \
                np.broadcast_to(half.Y, (sub.size,) + half.Y.shape)
            a, b, c, d = nb.cuts(rows[sub], h, Y, half.s0, half.w)
            one = np.ones((sub.size, 1))
            return [np.hstack((a, nb.k_bar[rows[sub]][:, None])), np.hstack((b, 0 * one)),
                    np.hstack((c, one)), np.hstack((d, 0 * one))]

        abcd: dict[int, list[np.ndarray]] = {}  # per half present: a, b, c, d (R, F + 1)
        span: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}  # lo, hi, present
        fresh: dict[int, bool] = {}
        for h in self.halves:
            present = nb.present[h][rows]
            if present.any():
                lo, hi = nb.range[h][0][rows], nb.range[h][1][rows]
                span[h] = (lo, np.maximum(hi, lo), present)
        made_of = {h: s for h in span if (s := self.halves[h].shape) is not None}
        shaped = len(made_of) == len(span)
        for h in span:  # the half that bounded last is re-solved; the other first as kept
            fresh[h] = h == self.lead or not shaped
            abcd[h] = cuts_of(h, everything, fresh[h])
        found = {"best": np.full(R, -np.inf), "x": np.full((R, nb.n), np.nan),
                 "s": np.full(R, np.nan), "upper": np.full(R, np.inf)}
        start: dict[int, tuple[np.ndarray, ...]] = {}
        todo = everything

        def moved(h: int, sub: np.ndarray) -> tuple[np.ndarray, ...]:
            """`along` at rows[sub]: (ub, at, the cuts at it, the s of its LP)."""
            lo, hi, present = (v[sub] for v in span[h])
            a, b, c, d = (v[sub] for v in abcd[h])
            ub, at, near, into = along(a, b, c, d, lo, hi, made_of[h])
            return np.where(present, ub, -np.inf), at, near, at + into

        if shaped:
            res = {h: moved(h, todo) for h in span}
            self._points(nb, rows, todo, res, found)
            todo = np.flatnonzero(found["upper"] - found["best"] > gap)
            for h in span:
                if todo.size and not fresh[h]:  # where it did not close: re-solved after all
                    for q, v in enumerate(cuts_of(h, todo, True)):
                        abcd[h][q][todo] = v
                    for q, v in enumerate(moved(h, todo)):
                        res[h][q][todo] = v
                    sub = {k: tuple(v[todo] for v in r) for k, r in res.items()}
                    self._points(nb, rows, todo, sub, found)  # (the winning half may change)
                    todo = todo[found["upper"][todo] - found["best"][todo] > gap]
            start.update(res)

        def whole(todo: np.ndarray) -> None:
            """The whole envelope at rows[todo]: bound, point, pruning and pieces."""
            T = todo.size
            parts = {h: (*(v[todo] for v in abcd[h]), *(v[todo] for v in span[h])) for h in span}
            F = max(p[0].shape[1] for p in parts.values())
            used = list(parts)

            def padded(v: np.ndarray) -> np.ndarray:  # the cap repeated to F columns
                return np.concatenate((v, np.repeat(v[:, -1:], F - v.shape[1], axis=1)), axis=1)

            stacked = [np.vstack([padded(parts[h][q]) for h in used]) for q in range(4)]
            ub, at, order, active, into, (least, z) = envelope(
                stacked[0], stacked[1], stacked[2], stacked[3],
                np.concatenate([parts[h][4] for h in used]),
                np.concatenate([parts[h][5] for h in used]))
            res: dict[int, tuple[np.ndarray, ...]] = {}
            for j, h in enumerate(used):
                sl = slice(j * T, (j + 1) * T)
                present = parts[h][6]
                half = self.halves[h]
                Fh = half.s0.size
                res[h] = (np.where(present, ub[sl], -np.inf), at[sl], order[sl], at[sl] + into[sl])
                last = int(np.flatnonzero(present)[-1]) + j * T if present.any() else -1
                mask = active[sl][present][:, :Fh].any(axis=0)
                if last >= 0:
                    half.shape = shape_of(least[last], z[last], Fh)
                half.keep(mask)
            self._points(nb, rows, todo, res, found)
            for h, r in res.items():
                if h not in start:  # (R,) each, written where the envelope was taken
                    start[h] = (np.full(R, -np.inf), np.zeros(R), np.zeros((R, 2), np.intp),
                                np.zeros(R))
                for q in range(4):  # (of the cuts at ``at``, the two least)
                    start[h][q][todo] = r[q][:, :2] if q == 2 else r[q]

        if todo.size:  # the first sample left: where the whole envelope closes it, the rest
            whole(todo[:1])  # too (else a cut is missing, and `_search` adds it)
            if todo.size > 1 and found["upper"][todo[0]] - found["best"][todo[0]] <= gap:
                whole(todo[1:])
        if start:  # the half whose bound was the larger at the last sample
            self.lead = max(start, key=lambda h: float(start[h][0][-1]))
        done = found["upper"] - found["best"] <= gap
        idx = rows[done]
        out["value"][idx], out["upper"][idx] = found["best"][done], found["upper"][done]
        out["s"][idx], out["x"][idx] = found["s"][done], found["x"][done]
        out["stage"][idx] = OPTIMAL
        return done, {h: (r[0], r[1], r[3]) for h, r in start.items()}

    def _points(self, nb: _Numbers, rows: np.ndarray, sub: np.ndarray,
                res: dict[int, tuple[np.ndarray, ...]], found: dict[str, np.ndarray]) -> None:
        """The bound and the point of the samples rows[sub] from each half's (ub, at, cuts at it).

        The bound is the larger half's; the point is sought on the working sets of the
        cuts that bound K at ``at`` (two at most) in that half. Writes ``found`` at ``sub``.
        """
        upper = np.max([r[0] for r in res.values()], axis=0)
        found["upper"][sub] = upper
        best = np.full(sub.size, -np.inf)
        for h, (ub, at, near, _) in res.items():
            half = self.halves[h]
            F = half.s0.size
            win = ub >= upper
            for rank in range(min(2, near.shape[1])):
                f = near[:, rank]
                fc = np.minimum(np.maximum(f, 0), max(F - 1, 0))
                use = win & (f >= 0) & (f < F) & (best == -np.inf)
                if F:
                    use &= half.has_W[fc]
                if not use.any():
                    continue
                sel = np.flatnonzero(use)
                x, ok = nb.point(rows[sub[sel]], h, at[sel], half, fc[sel])
                val = x[:, :nb.N].sum(axis=1)
                better = ok & (val > best[sel])
                take = sel[better]
                best[take] = val[better]
                found["x"][sub[take]] = x[better]
                found["s"][sub[take]] = at[take]
        found["best"][sub] = best

    def _search(self, nb: _Numbers, s: int, gap: float, max_lps: int, out: dict,
                start: dict[int, tuple[float, float, float]] | None = None) -> None:
        """One sample by Kelley's method: an LP where the envelope is largest, its cut, again.

        ``start``: each half's envelope (ub, at, s of its LP) by the kept cuts, where
        `_at_once` just computed it (its point did not close the gap). A half without cuts is first
        seeded by its LP at `SEEDS` points inside its range; until its gap is within
        `NEAR` it bounds by its LPs' own multipliers. After an LP only its half's
        envelope is computed again.
        """
        N = nb.N
        row = np.array([s])
        best, x_best, s_best = -np.inf, np.full(nb.n, np.nan), np.nan
        tried: set[tuple[int, float]] = set()
        n_lps, stage, upper = 0, DEFER, np.inf
        res: dict[int, tuple[float, float, float]] = {}  # per half: ub, at, the LP's s

        def take(found: tuple[int, np.ndarray | None], at: float) -> None:
            nonlocal best, x_best, s_best, n_lps
            n_lps += found[0]
            if found[1] is not None and found[1][:N].sum() > best:
                best, x_best, s_best = float(found[1][:N].sum()), found[1], at

        # a sample searched cold bounds by its LPs' own multipliers (valid, a little loose)
        # until the gap is within `NEAR`, then by the cuts re-solved on their working sets
        exact = {h: bool(half.s0.size) for h, half in self.halves.items()}

        def bound(h: int) -> None:
            nonlocal best, x_best, s_best
            half = self.halves[h]
            lo, hi = nb.range[h][0][row], nb.range[h][1][row]
            F = half.s0.size
            if exact[h]:  # re-solved on the working sets, and as found (a working set
                # DAQP ends on need not be optimal: its least squares may be the looser)
                Y = np.concatenate((nb.resolve(row, half), half.Y0[None]), axis=1)
                a, b, c, d = nb.cuts(row, h, Y, np.tile(half.s0, 2), np.tile(half.w, 2))
            else:
                a, b, c, d = nb.cuts(row, h, half.Y0[None], half.s0, half.w)
            ub, at, order, _, into, shape = envelope(np.hstack((a, nb.k_bar[row][:, None])),
                                        np.hstack((b, [[0.0]])), np.hstack((c, [[1.0]])),
                                        np.hstack((d, [[0.0]])), lo, np.maximum(hi, lo))
            res[h] = (float(ub[0]), float(at[0]), float(at[0] + into[0]))
            least = shape[0][0]  # (with both copies of a cut: the same cut)
            cap = a.shape[1]  # the cap's column; before it the cuts (twice where exact)
            same = np.where((least >= 0) & (least < cap), least % max(F, 1),
                            np.where(least < 0, least, F))
            half.shape = shape_of(same, shape[1][0], F)
            for f in order[0][:2]:  # the point from the bounding cuts' working sets
                f = f % F if f < cap else F
                if f < F and half.has_W[f] and best < ub[0] - gap:
                    x, ok = nb.point(row, h, at, half, np.array([f]))
                    if ok[0] and x[0, :N].sum() > best:
                        best, x_best, s_best = float(x[0, :N].sum()), x[0], float(at[0])

        empty: set[int] = set()  # halves with no point at this sample

        def lp(h: int, at: float, upper: float = np.inf) -> None:
            try:
                take(self._lp(nb, s, h, at, upper), at)
            except _Empty:
                empty.add(h)
                res[h] = (-np.inf, at, at)

        try:
            for h, half in self.halves.items():
                if not nb.present[h][s]:
                    continue
                if start is not None and h in start:
                    res[h] = start[h]
                    continue
                if not half.s0.size:  # seeds
                    lo, hi = nb.range[h][0][s], nb.range[h][1][s]
                    for at in (lo + (hi - lo) * (np.arange(SEEDS) + 0.5) / SEEDS).tolist():
                        if n_lps < max_lps and h not in empty:
                            lp(h, at)
                if h not in empty:
                    bound(h)
            while res:
                h = max(res, key=lambda key: res[key][0])
                upper, at, into = res[h]
                if upper == -np.inf:  # no point anywhere
                    stage = INFEASIBLE
                    break
                if upper - best <= gap:
                    stage = OPTIMAL
                    break
                if upper - best <= NEAR and not all(exact[k] for k in res):
                    for k in res:
                        if not exact[k]:
                            exact[k] = True
                            bound(k)
                    continue
                if n_lps >= max_lps:  # the budget: the best point, if any, and the bound
                    stage = SHORT
                    break
                if (h, into) in tried:  # no progress here: the caller solves it
                    break
                tried.add((h, into))
                lp(h, into, upper)
                if h not in empty:
                    bound(h)
        except SolverFailed:
            stage = DEFER
        out["value"][s], out["upper"][s], out["s"][s], out["x"][s] = best, upper, s_best, x_best
        out["stage"][s], out["n_lps"][s] = stage, n_lps

    def _lp(self, nb: _Numbers, s: int, h: int, at: float, upper: float = np.inf
            ) -> tuple[int, np.ndarray | None]:
        """The half's LP at ``at``; its cut added. Returns (LPs solved, a point or None).

        DAQP's point is a point where it meets every row to `POINT_TOL`; else, where its
        Σk is within `NEAR` of ``upper`` (it may close the gap), it is polished on its
        working set (`solvers.warm.polish`) and checked again.

        Raises:
            _Empty: the phase-1 LP has no point: no s of this half has one, at this sample.
            SolverFailed: neither the LP nor its phase 1 could be settled.
        """
        half = self.halves[h]
        n, N, nt = nb.n, nb.N, nb.nt
        lp, eng = half.lp, half.engine
        lp.A[0] = nb.G0[s, n:]
        lp.A[0, nt + 1, :N] -= at
        lp.bl[0, n:], lp.bu[0, n:] = nb.bounds[h][0][s, n:], nb.bounds[h][1][s, n:]
        lp.bl[0, n + nt] = lp.bu[0, n + nt] = at
        outcome = eng.solve_unchecked()
        if outcome == "optimal":
            lam, x, y = eng.lam, eng.x.copy(), eng.y.copy()
            A, bl, bu = lp.A[0], lp.bl[0], lp.bu[0]

            def is_point(v: np.ndarray) -> bool:
                r = np.concatenate((v, A @ v))
                return bool(np.all(r >= bl - POINT_TOL) and np.all(r <= bu + POINT_TOL))

            if not np.all(np.isfinite(lam)):  # HiGHS' answer: no working set
                half.add(y, at, 1.0)
                return 1, x if is_point(x) else None
            W = np.flatnonzero(lam)
            point = x if is_point(x) else None
            if point is None and x[:N].sum() >= upper - NEAR:  # DAQP meets its rows to ~1e-9
                sol = polish(A, bl, bu, lp.f, x, lam)
                if sol is not None and is_point(sol[0]):
                    point = sol[0]
            half.add(y, at, 1.0, W, lam[W] > 0, x if point is None else point)
            return 1, point
        if outcome == "infeasible":
            ph = half.phase1
            ph.A[0, :, :n] = lp.A[0]
            ph.bl[0, n + 4:], ph.bu[0, n + 4:] = lp.bl[0, n:], lp.bu[0, n:]
            ph_out = half.phase1_engine.solve()
            if ph_out == "infeasible":  # not even the torque rows and boxes: the half is empty
                raise _Empty(h)
            if ph_out != "optimal":
                raise SolverFailed("highs", half.phase1_engine.status,
                                   why=f"P3′ phase 1 at s = {at:.6g} N·m")
            half.add(half.phase1_engine.y.copy(), at, 0.0)
            return 2, None
        raise SolverFailed(eng.backend, eng.status, why=f"P3′ in the plane at s = {at:.6g} N·m")
