"""A tabulated time law s(t): the table's grid times, and s, ṡ, s̈ at any time.

The table holds (s_k, ṡ_k, s̈_k) with s̈ constant on each [s_k, s_{k+1}]. Both the
scenario loader (a table's duration) and the trajectory (the object's motion) read it.
"""

from __future__ import annotations

import numpy as np


def law_times(law: np.ndarray) -> np.ndarray:
    """t_k at the grid points of a tabulated law (s_k, ṡ_k, s̈_k) [s].

    s̈ is constant on [s_k, s_{k+1}], so ṡ is linear in t there and the interval
    takes Δt_k = 2 (s_{k+1} − s_k) / (ṡ_k + ṡ_{k+1}), exactly.
    """
    s, v = law[:, 0], law[:, 1]
    with np.errstate(divide="ignore"):
        dt = 2.0 * np.diff(s) / (v[:-1] + v[1:])
    return np.concatenate([[0.0], np.cumsum(dt)])


def law_at(law: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """s(t), ṡ(t), s̈(t) of a tabulated law at times t [s] (clipped to [0, t_end])."""
    tk = law_times(law)
    t = np.clip(np.asarray(t, float), 0.0, tk[-1])
    k = np.clip(np.searchsorted(tk, t, side="right") - 1, 0, len(tk) - 2)
    tau = t - tk[k]
    u = law[k, 2]
    sd = np.maximum(law[k, 1] + u * tau, 0.0)
    s = np.minimum(law[k, 0] + law[k, 1] * tau + 0.5 * u * tau**2, law[k + 1, 0])
    return s, sd, u
