"""The DAQP engines of the warm LP layer: DAQP's dense workspace updated in place.

- `DaqpEngine`: warm-started from the last active set (cheap for small programs);
- `LeanDaqpEngine`: one small program re-solved many times, its multipliers kept, so
  that `polish` re-solves x and y exactly on DAQP's working set;
- `StackedDaqp`: many instances of one program in one call.

Each follows `allocator.solvers.engine.WarmEngine`'s policy.
"""

from __future__ import annotations

from typing import Any

import daqp
import numpy as np

from .base import OUTCOMES
from .daqp_ import EXIT_FLAGS
from .engine import _DAQP_OPTIMAL, DAQP_SETTINGS, OPTIMAL, LPArrays, WarmEngine


def daqp_warm(model: Any, settings: dict[str, float], f: np.ndarray, A: np.ndarray,
              bl: np.ndarray, bu: np.ndarray, sense: np.ndarray, new_f: bool = False
              ) -> tuple[Any, np.ndarray, int, dict[str, Any] | None]:
    """One DAQP solve of min fᵀx s.t. bl ≤ [x; A x] ≤ bu, warm from ``model``'s working set.

    ``model`` None: set up cold with ``settings``; else A and the bounds (and f if
    ``new_f``) are updated in place. Returns (model, x, flag, info); where the set-up
    fails, (None, an empty x, its flag, None).
    """
    if model is None:
        model = daqp.Model()
        flag, _ = model.setup(np.zeros((f.size, f.size)), f, A, bu, bl, sense)
        if flag < 0:
            return None, np.empty(0), flag, None
        s = model.settings
        s.update(settings)
        model.settings = s
    elif new_f:
        model.update(f=f, A=A, bupper=bu, blower=bl)
    else:
        model.update(A=A, bupper=bu, blower=bl)
    x, _, flag, info = model.solve()
    return model, x, flag, info


class DaqpEngine(WarmEngine):
    """DAQP for one `LPArrays`: the dense workspace updated in place, warm from the last active set.

    The first solve sets DAQP up; each later one updates A, the bounds (and f if it
    changed) and starts from the previous active set. DAQP is dense: an update of A
    costs O(m·n²), so this engine is for small programs (`make_engine`).
    """

    backend = "daqp"

    def __init__(self, data: LPArrays, **settings: float) -> None:
        super().__init__(data)
        self.settings = {**DAQP_SETTINGS, **settings}
        self._model: Any = None
        self._f = data.f.copy()

    def reset(self) -> None:
        """Start the next solve cold."""
        self._model = None

    def _solve_warm(self, k: int) -> bool:
        dt = self.data
        cold = self._model is None
        new_f = not cold and self._f.tobytes() != dt.f.tobytes()  # rare
        self._model, x, flag, info = daqp_warm(self._model, self.settings, dt.f, dt.A[k],
                                               dt.bl[k], dt.bu[k], dt.sense, new_f)
        if info is None:  # e.g. a row no x satisfies: left to the cold HiGHS to settle
            self.status = f"daqp setup {flag}"
            return False
        if cold or new_f:
            self._f[:] = dt.f
        self.iterations += info["iterations"]
        if flag != 1:
            self.status = f"daqp {flag} ({EXIT_FLAGS.get(flag, 'unknown')})"
            return False
        self.status = _DAQP_OPTIMAL
        np.copyto(self.x, x)
        self._lam = info["lam"]  # y on demand (`WarmEngine.y`)
        return True


# --- One small dense LP solved many times in a row, with exact multipliers on demand -----------

from scipy.linalg import lapack, qr  # noqa: E402  (LAPACK's LU and QR for `polish`)


class LeanDaqpEngine(DaqpEngine):
    """`DaqpEngine` for a program re-solved many times per second from one instance (k = 0).

    The same policy and check (`WarmEngine`); DAQP's full multipliers are kept in
    ``lam`` (n + m,) (DAQP's KKT: f + [I; A]ᵀ lam = 0; NaN unless the warm solve was
    optimal), so that `polish` can re-solve x and y exactly on DAQP's working set.
    """

    def __init__(self, data: LPArrays, **settings: float) -> None:
        super().__init__(data, **settings)
        self.lam = np.full(data.n + data.m, np.nan)

    def _solve_warm(self, k: int) -> bool:
        """`DaqpEngine`'s warm solve, with DAQP's full multipliers kept in ``lam``."""
        if not super()._solve_warm(k):
            self.lam.fill(np.nan)
            return False
        self.lam[:] = self._lam  # y stays on demand (`WarmEngine.y`)
        return True

    def solve_unchecked(self, k: int = 0) -> str:
        """`solve` without the check that x is a point of the LP.

        For a caller whose use of the answer holds for any x and y (a safe dual bound,
        a candidate it evaluates). DAQP's optimum is taken as it is; anything else is
        settled by the cold HiGHS.
        """
        if self._solve_warm(k):
            self.code, self.outcome = OPTIMAL, OUTCOMES[OPTIMAL]
            return self.outcome
        return self.settle(k)

    def settle(self, k: int) -> str:
        """As `WarmEngine.settle`; ``lam`` is NaN after it (HiGHS' answer has no working set)."""
        self.lam.fill(np.nan)
        return super().settle(k)


POLISH_TOL = 1e-13  # relative violation of a constraint that `polish` moves into its working set
POLISH_PIVOTS = 8  # dual simplex pivots `polish` may take before it gives up
POLISH_ZERO = 1e-12  # a multiplier (relative to the largest) below which its sign is noise
POLISH_NEAR = 1e-6  # relative slack of a constraint that may complete a degenerate working set
POLISH_RESIDUAL = 1e-12  # relative residual of the working set's solve above which W is singular


_EYES: dict[int, np.ndarray] = {}


def _eye(n: int) -> np.ndarray:
    if n not in _EYES:
        _EYES[n] = np.eye(n)
    return _EYES[n]


def polish(A: np.ndarray, bl: np.ndarray, bu: np.ndarray, f: np.ndarray, x: np.ndarray,
           lam: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """The point x and row multipliers y of min fᵀx s.t. bl ≤ [x; A x] ≤ bu, exact on a working set.

    An active-set solver's answer meets its rows to its primal tolerance (DAQP: 1e-9),
    and its multipliers are as accurate. This re-solves both in floating point on
    DAQP's working set W, where ``lam`` (f + [I; A]ᵀ lam = 0) is nonzero: the upper
    side of a constraint where lam > 0, the lower where lam < 0. x is moved onto W
    and lam_W re-solved from f + M_Wᵀ lam_W = 0 (where W holds fewer than n constraints,
    a degenerate answer, it is first completed by the constraints nearest to tight,
    with multipliers 0, and else solved by least squares as it is). Where the polished x
    violates a constraint outside W by more than `POLISH_TOL` (relative), W was not quite
    the optimal working set: a dual simplex pivot brings that constraint in and the one
    whose multiplier reaches zero first out (multipliers keep their signs), up to
    `POLISH_PIVOTS` times.

    Returns:
        (x (n,), y (m,)) with y_r = −lam of row r; or None where W is empty or larger
        than n, touches an infinite side, a re-solved multiplier has the wrong sign,
        no pivot restores its signs, or the pivots run out. Neither is to be trusted
        blindly: check x against every row and bound, and use y only in a bound that
        holds for any multipliers (as P3′'s safe bound does).
    """
    m, n = A.shape
    if not np.all(np.isfinite(lam)) or not np.all(np.isfinite(x)):
        return None
    G = np.empty((n + m, n))  # the constraints' normals, [I; A]
    G[:n] = _eye(n)
    G[n:] = A
    W = np.flatnonzero(lam)
    if W.size == 0 or W.size > n:
        return None
    up = lam[W] > 0
    if W.size == n:
        return _pivots(G, bl, bu, f, x, W, up)
    # a degenerate answer: first W completed by the constraints nearest to tight (multipliers
    # 0), a vertex; where that is singular, W as it is, by least squares
    extra = _completion(G, bl, bu, x, W)
    if extra is not None:
        r = G[extra] @ x
        out = _pivots(G, bl, bu, f, x, np.concatenate((W, extra)),
                      np.concatenate((up, bu[extra] - r < r - bl[extra])))
        if out is not None:
            return out
    return _pivots(G, bl, bu, f, x, W, up)


def _completion(G: np.ndarray, bl: np.ndarray, bu: np.ndarray, x: np.ndarray,
                W: np.ndarray) -> np.ndarray | None:
    """The n − |W| constraints that make W a vertex: the nearest to tight of the independent.

    The candidates' normals projected on the null space of W's, weighted by how near to
    tight each is, and picked by QR with column pivoting (the largest remaining first).
    None where no such set is near enough to tight (`POLISH_NEAR`).
    """
    n = G.shape[1]
    d = n - W.size
    _, sv, vt = np.linalg.svd(G[W])
    if sv.size and sv[-1] <= 1e-12 * sv[0]:
        return None  # W itself is dependent
    N = vt[W.size:]  # (d, n) its null space
    r = G @ x
    slack = np.minimum(bu - r, r - bl) / (1.0 + np.abs(r))
    slack[W] = np.inf
    cand = np.flatnonzero(slack <= POLISH_NEAR)
    if cand.size < d:
        return None
    P = (G[cand] @ N.T) / (slack[cand] + 1e-14)[:, None]  # (K, d), the tightest weigh most
    _, R, order = qr(P.T, mode="economic", pivoting=True)
    if abs(R[d - 1, d - 1]) <= 1e-10 * abs(R[0, 0]):
        return None
    return cand[order[:d]]


def _pivots(G: np.ndarray, bl: np.ndarray, bu: np.ndarray, f: np.ndarray, x: np.ndarray,
            W: np.ndarray, up: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """`polish` from the working set W (sides ``up``): solve on W, pivot, up to `POLISH_PIVOTS`."""
    n = G.shape[1]
    m = G.shape[0] - n
    for _ in range(POLISH_PIVOTS + 1):
        side = np.where(up, bu[W], bl[W])
        if not np.all(np.isfinite(side)):
            return None
        M = G[W]
        square = W.size == n
        if square:
            lu, piv, info = lapack.dgetrf(M)
            if info != 0:
                return None  # singular
            x, _ = lapack.dgetrs(lu, piv, side)
            lw, _ = lapack.dgetrs(lu, piv, -f, trans=1)
        else:
            x = x + np.linalg.lstsq(M, side - M @ x, rcond=None)[0]
            lw = np.linalg.lstsq(M.T, -f, rcond=None)[0]
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(lw))) \
                or np.abs(M @ x - side).max() > POLISH_RESIDUAL * (1.0 + np.abs(side).max()):
            return None  # (nearly) singular: W does not fix its constraints
        one_sided = bl[W] != bu[W]  # an equality's multiplier may take either sign
        s_k = np.where(up, 1.0, -1.0)
        signed = s_k * lw  # ≥ 0 where the multiplier has its side's sign
        if np.any(one_sided & (signed < -POLISH_ZERO * (1.0 + np.abs(lw).max()))):
            return None
        signed = np.maximum(signed, 0.0)  # a degenerate multiplier: zero, not of either sign
        r = G @ x
        tol = POLISH_TOL * (1.0 + np.abs(r))
        over, under = r - bu - tol, bl - r - tol
        viol = np.maximum(over, under)
        viol[W] = -np.inf
        j = int(np.argmax(viol))
        if viol[j] <= 0:
            y = np.zeros(m)
            rows = W >= n
            y[W[rows] - n] = -lw[rows]
            return x, y
        s_j = 1.0 if over[j] > under[j] else -1.0  # the side of j that is violated
        # a_j = Σ_W v_k a_k; adding j with lam_j = s_j θ moves lam_W to lam_W − s_j θ v
        if square:
            v, _ = lapack.dgetrs(lu, piv, G[j], trans=1)
        else:
            v = np.linalg.lstsq(M.T, G[j], rcond=None)[0]
            if np.abs(M.T @ v - G[j]).max() > 1e-9 * (1.0 + np.abs(G[j]).max()):
                W, up = np.append(W, j), np.append(up, s_j > 0)  # j is independent: add it
                continue
        shrink = one_sided & (s_j * s_k * v > POLISH_ZERO)
        if not shrink.any():
            return None  # no multiplier bounds θ: the constraints cannot all hold
        ratio = np.where(shrink, signed / np.where(shrink, s_j * s_k * v, 1.0), np.inf)
        i = int(np.argmin(ratio))
        W, up = W.copy(), up.copy()
        W[i], up[i] = j, s_j > 0
    return None


class StackedDaqp:
    """C instances of one `LPArrays` program solved in one call, one DAQP model warm through them.

    The instances share f and the sense of every row; each has its own A, bl, bu. One
    block-diagonal program would be the same LP, but DAQP's dense update costs
    O(m·n²) of the whole, so the blocks are solved in turn, each from the last one's
    working set, with nothing but the solve between them. The answers are not
    checked as points here: they are for callers whose use of x and y holds for any
    x and y (a safe dual bound, a candidate to evaluate), and who solve an instance
    alone where it matters.
    """

    def __init__(self, data: LPArrays, **settings: float) -> None:
        self.data = data
        self.settings = {**DAQP_SETTINGS, **settings}
        self._model: Any = None
        self.iterations = 0

    def solve(self, A: np.ndarray, bl: np.ndarray, bu: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Solve instances A (C, m, n), bl and bu (C, n + m) in turn.

        Returns x (C, n), row multipliers y (C, m) and ok (C,): ``ok[c]`` False where
        DAQP did not report an optimum (x, y NaN there; the caller solves that instance
        alone).
        """
        dt = self.data
        n, m = dt.n, dt.m
        C = A.shape[0]
        x = np.full((C, n), np.nan)
        lam = np.full((C, n + m), np.nan)
        ok = np.zeros(C, bool)
        for c in range(C):
            self._model, xc, flag, info = daqp_warm(self._model, self.settings, dt.f, A[c],
                                                    bl[c], bu[c], dt.sense)
            if info is None:
                continue
            self.iterations += info["iterations"]
            if flag == 1:
                x[c], lam[c], ok[c] = xc, info["lam"], True
            else:
                self._model = None  # the next one cold
        return x, -lam[:, n:], ok
