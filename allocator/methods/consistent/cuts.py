"""The plane's cuts: each half's cuts and their working sets (`_Half`), re-solved (`_Numbers`).

At a new sample the kept cuts' multipliers are re-solved on their working sets with the
new numbers, a window of samples at once.
"""

from __future__ import annotations

import numpy as np

from ...solvers.warm import LeanDaqpEngine, LPArrays, WarmEngine, make_engine
from .envelope import KEEP, POINT_TOL, ROOM, PlaneData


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
