"""P3′'s cells: a box of moments u, its McCormick LP filled in place, its safe bound.

`_Cells` fills the LP of a cell and bounds it for any multipliers; `_pieces` and
`_carved` cut cells around a point; `_candidate` and `_result` read a point back.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...sample import Sample
from .layout import K_CAP, ConsistentResult, _Layout, _Stack, _stack_of


class _Cells:
    """One sample's cell LPs: `_Layout`'s numbers at that sample, filled for many cells at once."""

    def __init__(self, lay: _Layout, sample: Sample | None = None, *,
                 stacked: _Stack | None = None, s: int = 0) -> None:
        """The cells of ``sample``, or of row ``s`` of ``stacked`` (`stack`)."""
        if stacked is None:
            assert sample is not None
            stacked, s = _stack_of(sample), 0
        st = stacked
        self.lay, self.t = lay, float(st.t[s])
        p, nt, n = lay.p, lay.nt, lay.n
        A1 = lay.A0_flat.copy()
        A1[lay.pos_k] = st.colk[s]
        A1[lay.pos_a] = st.cola[s]
        if p:
            A1[lay.pos_w] = st.colw[s, :, :p]
            A1[lay.pos_sum] = st.U[s, :, :p].T  # Σ u_i k_i = z
        self.A1 = A1
        self.A = A1.reshape(lay.m, n)
        self.row_lo, self.row_hi = st.row_lo[s], st.row_hi[s]
        self.root_lo, self.root_hi = st.root_lo[s, :p].copy(), st.root_hi[s, :p].copy()
        self._k_bar = float(st.k_bar[s])
        self.templates = {}
        self.buffers = {}  # per mode: A, bl, bu before a cell's numbers, as ``_Layout.buf``
        for mode, (tl, tu) in lay.templates.items():
            tl, tu = tl.copy(), tu.copy()
            tl[n:n + nt], tu[n:n + nt] = self.row_lo, self.row_hi
            self.templates[mode] = (tl, tu)
            self.buffers[mode] = np.concatenate((A1, tl, tu))

    def fill(self, lo: np.ndarray, hi: np.ndarray, k_bar: float, point: bool,
             A: np.ndarray, bl: np.ndarray, bu: np.ndarray, k_low: float = 0.0) -> None:
        """Write the cell [lo, hi] ((p,) each) with K̲ ≤ K ≤ K̄ into A (m, n), bl, bu (n + m,).

        At a point (lo = hi) each McCormick block reduces to its first row, an equality
        (w_i = α_i u, z = u K); the other three are free, since repeated rows make the
        active set degenerate. With K̲ > 0 the rows of z = u K are those of K ∈ [K̲, K̄],
        which hold only for the points with K ≥ K̲; a slack e ≥ 0 (cost `SLACK_COST` in
        the objective, which then is Σk − SLACK_COST·e) relaxes them with K ≥ K̲ so that
        the LP stays feasible. Every point with K ≥ K̲ is feasible with e = 0, so a bound
        of the LP bounds those points' Σk.
        """
        lay = self.lay
        theta = self._theta(lo, hi, k_bar, 0.0 if point else float(k_low))
        g = lay.gathers[point]
        A2 = A.reshape(-1)
        A2[:] = self.A1
        tl, tu = self.templates[point]
        bl[:] = tl
        bu[:] = tu
        for out, (pos, src, sign) in ((A2, g["A"]), (bl, g["bl"]), (bu, g["bu"])):
            out[pos] = theta[src] * sign

    @staticmethod
    def _theta(lo: np.ndarray, hi: np.ndarray, k_bar: float, k_low: float) -> np.ndarray:
        """θ of the cell [lo, hi] with K̲ ≤ K ≤ K̄ (`_Layout._THETA`)."""
        kb, kl = float(k_bar), float(k_low)
        if lo.size == 1:  # the plane and the line in space: the same numbers, written out
            lw, hg = float(lo[0]), float(hi[0])
            lw0, hg0 = min(lw, 0.0), max(hg, 0.0)
            em = kb * (1.0 + max(abs(lw), abs(hg))) if kl else 0.0
            return np.array((lw, hg, lw0, hg0, kb * lw0, kb * hg0, -kb * hg, -kb * lw,
                             -kl * lw, -kl * hg, kb, kl, em))
        if lo.size == 2:  # a box in space: the same numbers, written out
            a, b = lo.tolist()
            c, d = hi.tolist()
            a0, b0, c0, d0 = min(a, 0.0), min(b, 0.0), max(c, 0.0), max(d, 0.0)
            em = kb * (1.0 + max(abs(a), abs(b), abs(c), abs(d))) if kl else 0.0
            return np.array((a, b, c, d, a0, b0, c0, d0, kb * a0, kb * b0, kb * c0, kb * d0,
                             -kb * c, -kb * d, -kb * a, -kb * b, -kl * a, -kl * b, -kl * c,
                             -kl * d, kb, kl, em))
        lo_l, hi_l = lo.tolist(), hi.tolist()
        lo0, hi0 = [min(v, 0.0) for v in lo_l], [max(v, 0.0) for v in hi_l]
        e_max = kb * (1.0 + max([abs(v) for v in lo_l + hi_l], default=0.0)) if kl else 0.0
        return np.array(lo_l + hi_l + lo0 + hi0 + [kb * v for v in lo0] + [kb * v for v in hi0]
                        + [-kb * v for v in hi_l] + [-kb * v for v in lo_l]
                        + [-kl * v for v in lo_l] + [-kl * v for v in hi_l] + [kb, kl, e_max])

    def fill_own(self, lo: np.ndarray, hi: np.ndarray, k_bar: float, point: bool,
                 k_low: float = 0.0) -> None:
        """`fill` into the layout's own instance (``_Layout.buf``): one copy and one scatter."""
        lay = self.lay
        theta = self._theta(lo, hi, k_bar, 0.0 if point else float(k_low))
        pos, src, sign = lay.scatter[point]
        buf = lay.buf
        buf[:] = self.buffers[point]
        buf[pos] = theta[src] * sign

    def fill_many(self, lo: np.ndarray, hi: np.ndarray, k_bar: float, k_low: float
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """`fill` of C cells at once (lo, hi (C, p)): A (C, m, n), bl and bu (C, n + m)."""
        lay = self.lay
        kb, kl = float(k_bar), float(k_low)
        C = lo.shape[0]
        lo0, hi0 = np.minimum(lo, 0.0), np.maximum(hi, 0.0)
        span = np.maximum(np.abs(lo).max(axis=1, initial=0.0), np.abs(hi).max(axis=1, initial=0.0))
        e_max = kb * (1.0 + span) if kl else np.zeros(C)
        theta = np.concatenate((lo, hi, lo0, hi0, kb * lo0, kb * hi0, -kb * hi, -kb * lo,
                                -kl * lo, -kl * hi, np.full((C, 1), kb), np.full((C, 1), kl),
                                e_max[:, None]), axis=1)
        pos, src, sign = lay.scatter[False]
        buf = np.tile(self.buffers[False], (C, 1))  # each row as ``_Layout.buf``
        buf[:, pos] = theta[:, src] * sign
        mn, nm = lay.m * lay.n, lay.n + lay.m
        return (buf[:, :mn].reshape(C, lay.m, lay.n), buf[:, mn:mn + nm], buf[:, mn + nm:])

    def bounds(self, y: np.ndarray, A: np.ndarray, bl: np.ndarray, bu: np.ndarray
               ) -> np.ndarray:
        """`bound` of C cells at once: y (C, m), A (C, m, n), bl and bu (C, n + m); (C,)."""
        n = self.lay.n
        rl, ru = bl[:, n:], bu[:, n:]
        lo_ok, hi_ok = np.isfinite(rl), np.isfinite(ru)
        y_lo = np.where(lo_ok & (y > 0), y, 0.0)
        y_hi = np.where(hi_ok & (y < 0), y, 0.0)
        g = self.lay.f - np.einsum("cm,cmn->cn", y_lo + y_hi, A)
        low = np.minimum(g * bl[:, :n], g * bu[:, :n]).sum(axis=1)
        low += np.einsum("cm,cm->c", y_lo, np.where(lo_ok, rl, 0.0))
        low += np.einsum("cm,cm->c", y_hi, np.where(hi_ok, ru, 0.0))
        return -low

    def bound(self, y: np.ndarray, A: np.ndarray, bl: np.ndarray, bu: np.ndarray) -> float:
        """A rigorous bound on max Σk − SLACK_COST·e over the filled LP from any row multipliers y.

        For any y, −fᵀx = −(f − Aᵀy)ᵀx − yᵀ(A x); each term is bounded over the column
        boxes and the row bounds (y_r is dropped where its side of the row is infinite,
        and where it is NaN). It holds whatever the accuracy of y; a good y makes it tight.
        """
        n = self.lay.n
        rl, ru = bl[n:], bu[n:]
        lo_ok, hi_ok = rl > -np.inf, ru < np.inf
        y_lo = np.where(lo_ok & (y > 0), y, 0.0)  # multipliers of a row's lower side
        y_hi = np.where(hi_ok & (y < 0), y, 0.0)
        g = self.lay.f - (y_lo + y_hi) @ A
        gl, gu = g * bl[:n], g * bu[:n]
        low = np.minimum(gl, gu).sum() + y_lo @ np.where(lo_ok, rl, 0.0) \
            + y_hi @ np.where(hi_ok, ru, 0.0)
        return -float(low)

    def k_bar(self) -> float:
        """A bound on K = Σk from each torque row alone (K̄ of the first cells; inf if none).

        Row j of arm i, b_j + k_i a_j + t_j ≤ 1 and ≥ −1, where the moment term t_j lies
        between its values at α_i = 0 and at α_i = 1 with u at a corner of the hull's box,
        bounds k_i by itself; the least such bound of each arm, summed, bounds K (`stack`).
        """
        return self._k_bar


@dataclass(eq=False)
class _Cell:
    """A cell of the search, as fractions of the root box (u = lo_root + frac · width).

    Kept from sample to sample (p = 1): ``empty`` where its LP showed no point above the
    incumbent; ``cut`` where a cell merged from two splits back; ``hold`` samples before
    a cell split from a merge may merge again.
    """

    lo: np.ndarray
    hi: np.ndarray
    empty: bool = False
    cut: float | None = None
    hold: int = 0
    y: np.ndarray | None = None  # the row multipliers of its last LP


def _pieces(lo: np.ndarray, hi: np.ndarray, at: np.ndarray,
            half: np.ndarray) -> tuple[list[_Cell], _Cell]:
    """The box [lo, hi] cut into a cell [at − half, at + half] (clipped) and 2p slabs around it.

    Returns (every piece, the middle one); together they cover the box exactly.
    """
    out: list[_Cell] = []
    mid_lo, mid_hi = lo.copy(), hi.copy()
    for q in range(lo.size):
        a = min(max(at[q] - half[q], mid_lo[q]), mid_hi[q])
        b = max(min(at[q] + half[q], mid_hi[q]), a)
        if a > mid_lo[q]:
            out.append(_Cell(mid_lo.copy(), np.where(np.arange(lo.size) == q, a, mid_hi)))
        if b < mid_hi[q]:
            out.append(_Cell(np.where(np.arange(lo.size) == q, b, mid_lo), mid_hi.copy()))
        mid_lo[q], mid_hi[q] = a, b
    middle = _Cell(mid_lo, mid_hi)
    return [middle, *out], middle


def _carved(cover: list[_Cell], at: np.ndarray, half: np.ndarray) -> list[_Cell]:
    """The last sample's cells (p = 1) with [at − half, at + half] cut out, that cell first.

    Runs of neighbours that held no point above the incumbent are merged into one (a merge
    that fails splits back at its ``cut``, its last join), so the cells do not pile up
    along the path.
    """
    a, b = max(float(at[0] - half[0]), 0.0), min(float(at[0] + half[0]), 1.0)
    rest: list[_Cell] = []
    for cl in cover:
        lo, hi = float(cl.lo[0]), float(cl.hi[0])
        hold = max(cl.hold - 1, 0)
        if hi <= a or lo >= b:
            rest.append(_Cell(cl.lo, cl.hi, cl.empty, None, hold, cl.y))
            continue
        if lo < a:
            rest.append(_Cell(cl.lo, np.array([a]), cl.empty, None, hold, cl.y))
        if hi > b:
            rest.append(_Cell(np.array([b]), cl.hi, cl.empty, None, hold, cl.y))
    merged: list[_Cell] = []
    j = 0
    while j < len(rest):
        c0 = rest[j]
        c1 = rest[j + 1] if j + 1 < len(rest) else None
        if c1 is not None and c0.empty and c1.empty and not c0.hold and not c1.hold \
                and c0.hi[0] == c1.lo[0]:
            k = j + 2  # and the empty cells after them: one cell, split back at the last join
            while k < len(rest) and rest[k].empty and not rest[k].hold \
                    and rest[k].lo[0] == rest[k - 1].hi[0]:
                k += 1
            merged.append(_Cell(c0.lo, rest[k - 1].hi, cut=float(rest[k - 1].lo[0])))
            j = k
        else:
            merged.append(c0)
            j += 1
    return [_Cell(np.array([a]), np.array([b])), *merged]


def _above(bound: float) -> float:
    """A K̄ a little above a bound of K, so that rounding never cuts a point off."""
    return bound * (1.0 + 1e-12) + 1e-12



def _candidate(cells: _Cells, x: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """The point of a cell to evaluate: the u its relaxed k implies, z / K, in the cell."""
    lay = cells.lay
    K = float(x[lay.iK])
    if K > 1e-12:
        return np.clip(x[lay.iz] / K, lo, hi)
    return 0.5 * (lo + hi)


def _result(sample: Sample, cells: _Cells, x: np.ndarray, u: np.ndarray, mu0: np.ndarray,
            E: np.ndarray, value: float, upper: float, gap: float, n_lps: int, n_cells: int,
            dt: float) -> ConsistentResult:
    N, lay = sample.n_arms, cells.lay
    k = np.maximum(x[lay.ik], 0.0)
    alpha = np.clip(x[lay.ia], 0.0, 1.0)
    alpha = alpha / alpha.sum()
    K = float(k.sum())
    beta = k / K if K > 0 else np.full(N, 1.0 / N)
    mu = mu0 + E.T @ u
    common = {"k": k, "alpha": alpha, "beta": beta, "mu": mu, "m": alpha[:, None] * mu[None],
              "dim": E.shape[0], "n_lps": n_lps, "n_cells": n_cells, "solve_time": dt,
              "t": sample.t}
    if K >= K_CAP * (1 - 1e-9):
        return ConsistentResult(value=np.inf, upper_bound=np.inf, gap=0.0, certified=True,
                                status="unbounded", **common)
    g = max(upper - value, 0.0)
    return ConsistentResult(value=value, upper_bound=max(upper, value), gap=g,
                            certified=g <= gap,
                            status="optimal" if g <= gap else "gap_not_reached", **common)
