"""One block-sparse LP over all samples against many small LPs (λ*, P4, on the paper trajectory).

    python bench/bench_block.py [--repeats 3] [--samples 101 1001]

- ``many_daqp``: the fast path (`batch.P4Data` filled once, warm-started DAQP per sample);
- ``many_highs``: the same with the persistent HiGHS engine per sample;
- ``block_highs``: one LP with S independent blocks (block-diagonal constraint matrix,
  objective Σ λ_s) solved once by HiGHS' dual simplex — its optimum is every λ*_s at once;
- ``block_clarabel``: the same block LP by Clarabel (interior point, sparse KKT).
Every time includes building the solver's data from the filled arrays. Up to 1001
samples the scenario's 100 Hz trajectory is used, above it the 1 kHz one.
"""

from __future__ import annotations

import argparse

import numpy as np
import scipy.sparse as sp
from common import fmt, interleaved, paper_samples, ratio, save, stats

from allocator.fast.lp import P4Data, make_engine
from allocator.fast.stacked import stack, team_of
from allocator.solvers.base import quiet_stdout


def block_matrix(data: P4Data, S: int) -> sp.csc_matrix:
    """The block-diagonal constraint matrix of S samples' P4."""
    return sp.block_diag([sp.csr_matrix(data.A[k]) for k in range(S)], format="csc")


def block_highs(data: P4Data, S: int) -> np.ndarray:
    """λ* of S samples as one LP, HiGHS' dual simplex."""
    import highspy

    M = block_matrix(data, S)
    n = data.n
    with quiet_stdout():
        h = highspy.Highs()
    h.setOptionValue("output_flag", False)
    h.passModel(n * S, data.m * S, M.nnz, int(highspy.MatrixFormat.kColwise),
                int(highspy.ObjSense.kMinimize), 0.0, np.tile(data.f, S),
                data.bl[:S, :n].ravel(), data.bu[:S, :n].ravel(), data.bl[:S, n:].ravel(),
                data.bu[:S, n:].ravel(), M.indptr.astype(np.int32), M.indices.astype(np.int32),
                M.data, np.zeros(n * S, dtype=np.int32))
    h.run()
    return np.array(h.getSolution().col_value).reshape(S, n)[:, -1]


def block_clarabel(data: P4Data, S: int) -> np.ndarray:
    """λ* of S samples as one LP, Clarabel (interior point)."""
    import clarabel

    n = data.n
    M = block_matrix(data, S).tocsr()
    lo, hi = data.bl[:S].ravel(), data.bu[:S].ravel()  # [x bounds; rows] per sample
    xs = np.concatenate([np.arange(n) + k * (n + data.m) for k in range(S)])
    rs = np.concatenate([n + np.arange(data.m) + k * (n + data.m) for k in range(S)])
    eq = lo[rs] == hi[rs]
    E = sp.eye(n * S, format="csr")
    fin_l, fin_u = np.isfinite(lo[xs]), np.isfinite(hi[xs])
    A = sp.vstack([M[eq], M[~eq], -M[~eq], -E[fin_l], E[fin_u]]).tocsc()
    b = np.concatenate([hi[rs][eq], hi[rs][~eq], -lo[rs][~eq], -lo[xs][fin_l], hi[xs][fin_u]])
    cones = [clarabel.ZeroConeT(int(eq.sum())),
             clarabel.NonnegativeConeT(int(2 * (~eq).sum() + fin_l.sum() + fin_u.sum()))]
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    sol = clarabel.DefaultSolver(sp.csc_matrix((n * S, n * S)), np.tile(data.f, S), A, b, cones,
                                 settings).solve()
    return np.array(sol.x).reshape(S, n)[:, -1]


def many(data: P4Data, S: int, backend: str) -> np.ndarray:
    """λ* of S samples, one warm-started LP per sample."""
    eng = make_engine(data, backend)
    out = []
    for k in range(S):
        eng.solve(k)
        out.append(float(eng.x[-1]))  # λ*, the last variable
    return np.array(out)


def main() -> None:
    """Run and print the comparison."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--samples", type=int, nargs="+", default=[101, 1001])
    args = ap.parse_args()
    full = paper_samples(None if max(args.samples) <= 1001 else 1000.0)  # 1001 or 10,001
    if max(args.samples) > len(full):
        raise SystemExit(f"at most {len(full)} samples")
    st, team = stack(full), team_of(full)
    out = {}
    for S in args.samples:
        data = P4Data(team, S)
        data.fill(st.rows(slice(0, S)))
        results: dict[str, np.ndarray] = {}

        def variant(name, run, data=data, S=S, results=results):
            return lambda: results.__setitem__(name, run(data, S))

        variants = {"many_daqp": variant("many_daqp", lambda dt, s: many(dt, s, "daqp")),
                    "many_highs": variant("many_highs", lambda dt, s: many(dt, s, "highs")),
                    "block_highs": variant("block_highs", block_highs),
                    "block_clarabel": variant("block_clarabel", block_clarabel)}
        times = interleaved(variants, args.repeats, warmup=S <= 1001)
        ref = results["many_daqp"]
        out[S] = {"time_s": {k: stats(v) for k, v in times.items()},
                  "ratio_over_many_daqp": {k: ratio(times, k, "many_daqp") for k in times},
                  "max_abs_diff_vs_many_daqp": {k: float(np.abs(v - ref).max())
                                                for k, v in results.items()}}
        print(f"\nP4 over {S} samples, {args.repeats} repeats")
        for k in times:
            r = out[S]["ratio_over_many_daqp"][k]["median"]
            print(f"  {k:15s} {fmt(out[S]['time_s'][k], 1, ' s')}  ×{r:.1f} of many_daqp, "
                  f"max |Δλ*| {out[S]['max_abs_diff_vs_many_daqp'][k]:.1e}")
    print(f"\nwritten {save('block_' + '_'.join(map(str, args.samples)), out)}")


if __name__ == "__main__":
    main()
