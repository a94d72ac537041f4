"""P3′ along a trajectory (`p3_consistent_series`).

The plane's envelope on windows of samples where it applies, the branch and bound on
the rest, warm from sample to sample.
"""

from __future__ import annotations

from time import perf_counter

import numpy as np

from ...errors import AllocatorError
from ...sample import Samples
from .envelope import DEFER
from .layout import GAP, MAX_LPS, SEARCHES, STACK, ConsistentSeries, stack
from .plane import PlaneSearch, _plane_data, _plane_fields, _plane_rows, _row_arms
from .search import _Search


def p3_consistent_series(samples: Samples, gap: float = GAP, max_lps: int = MAX_LPS,
                         engine: str = "daqp", progress: bool = False,
                         search: str = "auto") -> ConsistentSeries:
    """`p3_consistent` at every sample, each warm from the previous one.

    In the plane (p = 1, K bounded, engine ``"daqp"``) the samples of each stack are
    solved by `plane.PlaneSearch`, its cuts kept from stack to stack; the
    rest, and any sample it leaves, by the branch and bound (`_Search`), warm from the
    previous sample. ``search="cells"`` takes the branch and bound everywhere.
    A sample's ``solve_time`` in the plane is its share of its stack's time.

    Raises:
        AllocatorError: an unknown ``search`` (or as `p3_consistent`).
        SolverFailed: as `p3_consistent`, naming the sample's time.
    """
    from ...progress import progress_bar

    if search not in SEARCHES:
        raise AllocatorError(f"P3′: search must be one of {', '.join(SEARCHES)}, got {search!r}")
    if not gap > 0:
        raise AllocatorError(f"P3′: gap must be positive, got {gap}")
    S, N = len(samples), samples.n_arms
    cols = {"value": np.full(S, np.nan), "k": np.full((S, N), np.nan),
            "alpha": np.full((S, N), np.nan), "beta": np.full((S, N), np.nan),
            "mu": np.full((S, 3), np.nan), "upper_bound": np.full(S, np.nan),
            "gap": np.full(S, np.nan), "certified": np.zeros(S, bool),
            "n_lps": np.zeros(S, int), "n_cells": np.zeros(S, int), "solve_time": np.zeros(S)}
    status = [""] * S
    search_cells = _Search(engine)
    plane = PlaneSearch(_row_arms(samples), N) if S else None
    mu_prev: np.ndarray | None = None
    with progress_bar(S, "P3′", enabled=progress) as tick:
        for start in range(0, S, STACK):
            sl = slice(start, min(start + STACK, S))
            st = stack(samples.wrench_object[sl], samples.grasp_offsets[sl],
                       tuple(J[sl] for J in samples.jacobians),
                       tuple(b[sl] for b in samples.tau_bias), samples.tau_max, samples.t[sl])
            left = np.ones(sl.stop - start, bool)  # the samples the branch and bound solves
            rows = np.flatnonzero(_plane_rows(st, engine, search))
            if rows.size and plane is not None:
                t0 = perf_counter()
                out = plane.solve(_plane_data(st, rows), gap, max_lps)
                took = np.flatnonzero(out.stage != DEFER)
                at = start + rows[took]
                fields = _plane_fields(out, took, N, gap)
                for i, word in zip(at.tolist(), fields.pop("status").tolist(), strict=True):
                    status[i] = word
                for key, v in fields.items():
                    cols[key][at] = v
                cols["solve_time"][at] = (perf_counter() - t0) / rows.size
                left[rows[took]] = False
            for i in range(sl.stop - start):
                g = start + i
                if left[i]:
                    r = search_cells.solve(samples[g], gap, max_lps, mu_prev, st, i)
                    for key, v in cols.items():
                        v[g] = getattr(r, key)
                    status[g] = r.status
                if np.all(np.isfinite(cols["mu"][g])):
                    mu_prev = cols["mu"][g]
                tick(1)
    return ConsistentSeries(**cols, status=tuple(status))
