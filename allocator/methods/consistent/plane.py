"""P3′ in the plane by its exact envelope: the search over a window of samples (`PlaneSearch`)."""

from __future__ import annotations

import numpy as np

from ...errors import SolverFailed
from ...sample import Sample, Samples
from ...solvers.warm import polish
from .cuts import _Half, _Numbers
from .envelope import (
    DEFER,
    INFEASIBLE,
    MIN_WINDOW,
    NEAR,
    OPTIMAL,
    POINT_TOL,
    SEEDS,
    SHORT,
    WINDOW,
    PlaneData,
    PlaneOutcome,
    _Empty,
    along,
    envelope,
    shape_of,
)
from .layout import K_CAP, _Stack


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


# --- the cell search's samples as the plane's data, and the plane's outcome as results ---


def _plane_rows(st: _Stack, engine: str, search: str) -> np.ndarray:
    """The samples of a stack P3′ in the plane (`plane`) takes: p = 1, K bounded."""
    if search != "auto" or engine != "daqp" or not st.plane:
        return np.zeros(st.p.size, bool)
    return (st.p == 1) & (st.k_bar < K_CAP * (1 - 1e-9))


def _plane_data(st: _Stack, rows: np.ndarray) -> PlaneData:
    """`PlaneData` of the stack's samples ``rows`` (E = e_y: u_i = c_i − μ₀)."""
    return PlaneData(colk=st.colk[rows], mcol=st.colw[rows, :, 0], row_lo=st.row_lo[rows],
                     row_hi=st.row_hi[rows], c=st.mu0[rows, 1][:, None] + st.U[rows, :, 0],
                     k_arm=st.k_arm[rows])


def _plane_fields(out: PlaneOutcome, rows: np.ndarray, N: int, gap: float
                  ) -> dict[str, np.ndarray]:
    """The `ConsistentSeries` fields, and ``status``, of samples ``rows`` of a `PlaneSearch.solve`.

    None of ``rows`` is deferred.
    α_i = m_i / s (each ≥ 0 and Σα = 1 by the LP's rows); where s = 0 there is no
    moment to share and α is β. Infeasible: NaN, certified (as the branch and bound).
    """
    x, s = out.x[rows], out.s[rows]
    k = np.maximum(x[:, :N], 0.0)
    K = k.sum(axis=1, keepdims=True)
    beta = np.where(K > 0, k / np.where(K > 0, K, 1.0), 1.0 / N)
    moving = s != 0.0
    alpha = beta.copy()
    if moving.any():
        a = np.clip(x[moving, N:] / s[moving, None], 0.0, None)
        alpha[moving] = a / a.sum(axis=1, keepdims=True)
    mu = np.zeros((rows.size, 3))
    mu[:, 1] = s
    value, upper = out.value[rows], out.upper[rows]
    value = np.where(value > -np.inf, value, np.nan)  # a budget spent before any point
    g = np.maximum(upper - value, 0.0)
    stage = out.stage[rows]
    none = stage == INFEASIBLE
    fields = {"value": value, "k": k, "alpha": alpha, "beta": beta, "mu": mu,
              "upper_bound": np.maximum(upper, value), "gap": g, "certified": g <= gap,
              "n_lps": out.n_lps[rows], "n_cells": np.zeros(rows.size, int)}
    for key in ("value", "k", "alpha", "beta", "mu", "upper_bound"):
        fields[key][none] = np.nan
    fields["gap"][none], fields["certified"][none] = 0.0, True
    fields["status"] = np.where(none, "infeasible",
                                np.where(fields["certified"], "optimal", "gap_not_reached"))
    return fields


def _row_arms(sample: Sample | Samples) -> np.ndarray:
    """(nt,) the arm of each torque row."""
    return np.repeat(np.arange(len(sample.jacobians)),
                     [J.shape[-1] for J in sample.jacobians])
