"""The paper study at 1 kHz, per sample: the toolkit's study path against a naive script.

    python bench/bench_naive.py [--repeats 5] [--stride 50] [--rate 1000]

The naive script (`naive_sample`) is written plainly, the way one would without
the toolkit. Per sample:

- dynamics: Pinocchio per arm, from the joint states q, q̇, q̈ the toolkit's
  `build_samples` gives (it does no IK of its own): the grasp frame's
  world-aligned Jacobian (`computeFrameJacobian`, task rows x, z, ω_y) and
  τ' = RNEA(q, q̇, q̈) + D q̇ with gravity in the arm's base frame;
- one `scipy.optimize.linprog(method="highs")` per program: P0 (all arms in one
  separable LP), P1 (β ∝ k from P0, α = β), P2 with α ≥ 0, P2 with α free, P3's
  two sign LPs, P4 (λ*), P5 (u*): eight LPs;
- every method's certificate in numpy: the implied allocation h_i, the joint
  torques, the worst utilisation and the object-wrench residual.

It takes h_o^d and r_i from the toolkit's samples (the object's motion is not
what is compared). Against it, in one run, interleaved:

- ``toolkit``: `run_study(scenario, rate, metrics=COLUMNS)`, dynamics included (IK,
  rates, Pinocchio: `build_samples`), every metric and certificate but P3′ and P7; its
  two parts are also timed on their own (``toolkit dynamics``: `build_samples`;
  ``toolkit LPs``: the same study on given samples);
- ``naive``: `naive_sample` on every ``stride``-th sample, extrapolated linearly;
- ``reference``: the same study on the reference engine on the same subset
  (`methods.registry.series` with HiGHS, one `Program` per method per sample,
  P3′ left out), extrapolated.
"""

from __future__ import annotations

import argparse

import numpy as np
import pinocchio as pin
from common import PAPER, fmt, interleaved, save, stats
from scipy.optimize import linprog

from allocator.arms.states import build_samples, load_arms, task_rows
from allocator.sample import Samples
from allocator.scene.scenario import load_scenario
from allocator.study import run_study


def naive_dynamics(arms, rows, gravity, q, dq, ddq):
    """J_i (d, n_i) task rows and τ'_i [N·m] of every arm at one sample, by Pinocchio."""
    Js, taus = [], []
    for arm, qi, dqi, ddqi in zip(arms, q, dq, ddq, strict=True):
        model, data, R = arm.model, arm.data, arm.rotation_base_to_world
        J = pin.computeFrameJacobian(model, data, qi, arm.frame_id, pin.LOCAL_WORLD_ALIGNED)
        Js.append(np.vstack([R @ J[:3], R @ J[3:]])[list(rows)])
        model.gravity.linear = R.T @ gravity
        taus.append(pin.rnea(model, data, qi, dqi, ddqi) + model.damping * dqi)
    return Js, taus


def _lp(c, A_ub, b_ub, A_eq=None, b_eq=None, bounds=None):
    """Minimise cᵀx by scipy's HiGHS; (objective, x), or (nan, None) if not optimal."""
    r = linprog(c, A_ub=A_ub, b_ub=b_ub, A_eq=A_eq, b_eq=b_eq, bounds=bounds, method="highs")
    return (r.fun, r.x) if r.status == 0 else (np.nan, None)


def _certificate(Js, taus, tau_max, r, h_o, h):
    """Worst utilisation and ‖Σ G_i h_i − h_o^d‖ of the allocation h (N, 3) in the plane."""
    util = max(np.max(np.abs(b + J.T @ hi) / tm) for J, b, tm, hi in zip(Js, taus, tau_max, h))
    net = h.sum(axis=0)
    net[2] += np.sum(r[:, 2] * h[:, 0] - r[:, 0] * h[:, 1])  # t_y += r_z f_x − r_x f_z
    return util, float(np.linalg.norm(net - h_o))


def naive_sample(Js, taus, tau_max, r, h_o):
    """Every metric and certificate at one planar sample, one scipy LP per program.

    Returns (K0, K1, K_alpha, K_alpha_free, K_alpha_beta, λ*, u*) and the certificates'
    (worst utilisation, residual) per method.
    """
    N = len(Js)
    a = [J.T @ h_o for J in Js]  # J_iᵀ h_o^d [N·m]
    lo = [-tm - b for b, tm in zip(taus, tau_max)]
    hi = [tm - b for b, tm in zip(taus, tau_max)]
    rf = r[:, 2] * h_o[0] - r[:, 0] * h_o[1]  # (r_i × f_o)_y [N·m]

    def k_rows(extra=None, n_extra=0):
        """Rows lo ≤ a k_i + extra_i x_i ≤ hi over x = [k, extra vars]."""
        A, b = [], []
        for i in range(N):
            for j in range(a[i].size):
                row = np.zeros(N + n_extra)
                row[i] = a[i][j]
                if extra is not None:
                    for col, v in extra(i, j):
                        row[N + col] = v
                A += [row, -row]
                b += [hi[i][j], -lo[i][j]]
        return np.array(A), np.array(b)

    c_k = lambda n: np.concatenate([-np.ones(N), np.zeros(n)])  # noqa: E731
    cert = {}
    # P0: max Σk, all arms at once (separable)
    A, b = k_rows()
    v0, k0 = _lp(-np.ones(N), A, b, bounds=[(0, None)] * N)
    K0 = -v0
    beta = k0 / k0.sum() if k0 is not None and k0.sum() > 0 else np.full(N, 1.0 / N)
    h_k0 = beta[:, None] * h_o
    cert["K0"] = _certificate(Js, taus, tau_max, r, h_o, h_k0)
    t_y = float(beta @ rf)  # t_Δ's y component [N·m]
    c = [J.T @ np.array([0.0, 0.0, -t_y]) for J in Js]  # J_iᵀ h_Δ
    h_delta = np.array([0.0, 0.0, -t_y])
    # P1: α = β, max Σk with the counter term moved to the bounds
    A1, b1 = [], []
    for i in range(N):
        for j in range(a[i].size):
            row = np.zeros(N)
            row[i] = a[i][j]
            A1 += [row, -row]
            b1 += [hi[i][j] - beta[i] * c[i][j], -(lo[i][j] - beta[i] * c[i][j])]
    v1, _ = _lp(-np.ones(N), np.array(A1), np.array(b1), bounds=[(0, None)] * N)
    K1 = -v1
    cert["K1"] = _certificate(Js, taus, tau_max, r, h_o, h_k0 + beta[:, None] * h_delta)
    # P2: x = [k, α], Σα = 1, α ≥ 0 or free
    A, b = k_rows(lambda i, j: [(i, c[i][j])], N)
    A_eq, b_eq = np.concatenate([np.zeros(N), np.ones(N)])[None], [1.0]
    P2 = []
    for alpha_lb in (0.0, None):
        v, x = _lp(c_k(N), A, b, A_eq, b_eq, [(0, None)] * N + [(alpha_lb, None)] * N)
        P2.append(-v)
        alpha = x[N:] if x is not None else np.full(N, np.nan)
        cert["P2" if alpha_lb == 0 else "P2_free"] = _certificate(
            Js, taus, tau_max, r, h_o, h_k0 + alpha[:, None] * h_delta)
    # P3: x = [k, m, β], Σ m + Σ β (r×f)_y = 0, Σβ = 1, m ≥ 0 or m ≤ 0
    A, b = k_rows(lambda i, j: [(i, Js[i][2, j])], 2 * N)
    A_eq = np.zeros((2, 3 * N))
    A_eq[0, N:2 * N], A_eq[0, 2 * N:], A_eq[1, 2 * N:] = 1.0, rf, 1.0
    best, best_x = -np.inf, None
    for m_bounds in ((0, None), (None, 0)):
        v, x = _lp(c_k(2 * N), A, b, A_eq, [0.0, 1.0],
                   [(0, None)] * N + [m_bounds] * N + [(0, None)] * N)
        if -v > best:
            best, best_x = -v, x
    h3 = np.full((N, 3), np.nan)
    if best_x is not None:
        h3 = best_x[2 * N:, None] * h_o
        h3[:, 2] += best_x[N:2 * N]
    cert["P3"] = _certificate(Js, taus, tau_max, r, h_o, h3)
    # P4 and P5: x = [h_1 … h_N, s], Σ G_i h_i = s h_o (P4) or = h_o (P5)
    n = 3 * N + 1
    G = np.zeros((3, n))
    for i in range(N):
        G[:, 3 * i:3 * i + 3] = np.eye(3)
        G[2, 3 * i] += r[i, 2]
        G[2, 3 * i + 1] -= r[i, 0]
    Jt = np.zeros((sum(t.size for t in taus), n))
    row = 0
    for i, J in enumerate(Js):
        Jt[row:row + J.shape[1], 3 * i:3 * i + 3] = J.T
        row += J.shape[1]
    lo_all, hi_all = np.concatenate(lo), np.concatenate(hi)
    G4 = G.copy()
    G4[:, -1] = -h_o
    v4, x4 = _lp(np.eye(n)[-1] * -1, np.vstack([Jt, -Jt]), np.concatenate([hi_all, -lo_all]),
                 G4, np.zeros(3), [(None, None)] * (n - 1) + [(0, None)])
    lam = -v4
    cert["P4"] = _certificate(Js, taus, tau_max, r, h_o, x4[:-1].reshape(N, 3) / lam
                              if x4 is not None else np.full((N, 3), np.nan))
    tm_all, b_all = np.concatenate(tau_max), np.concatenate(taus)
    A5 = np.vstack([Jt, -Jt])
    A5[:, -1] = -np.concatenate([tm_all, tm_all])
    v5, x5 = _lp(np.eye(n)[-1], A5, np.concatenate([-b_all, b_all]), G, h_o,
                 [(None, None)] * (n - 1) + [(0, None)])
    cert["P5"] = _certificate(Js, taus, tau_max, r, h_o, x5[:-1].reshape(N, 3)
                              if x5 is not None else np.full((N, 3), np.nan))
    return np.array([K0, K1, P2[0], P2[1], best, lam, v5]), cert


def naive_study(arms, rows, gravity, samples: Samples, idx) -> np.ndarray:
    """`naive_sample` with `naive_dynamics` at the samples ``idx``: (len(idx), 7) values."""
    out = []
    for k in idx:
        Js, taus = naive_dynamics(arms, rows, gravity, [q[k] for q in samples.q],
                                  [v[k] for v in samples.dq], [a[k] for a in samples.ddq])
        values, _ = naive_sample(Js, taus, samples.tau_max, samples.grasp_offsets[k],
                                 samples.wrench_object[k])
        out.append(values)
    return np.array(out)


def subset(s: Samples, idx) -> Samples:
    """The samples ``idx``."""
    return Samples(s.t[idx], s.wrench_object[idx], s.grasp_offsets[idx],
                   tuple(J[idx] for J in s.jacobians), tuple(b[idx] for b in s.tau_bias),
                   s.tau_max, s.arm_names)


COLUMNS = ("K0", "K1", "K_alpha", "K_alpha_free", "K_alpha_beta", "lambda_opt", "u_opt")


def main() -> None:
    """Run, print and save."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--stride", type=int, default=50)
    ap.add_argument("--rate", type=float, default=1000.0)
    args = ap.parse_args()

    scenario = load_scenario(PAPER)
    arms, rows = load_arms(scenario), task_rows(scenario)
    samples = build_samples(scenario, args.rate)
    S = len(samples)
    idx = np.arange(0, S, args.stride)
    sub = subset(samples, idx)
    result: dict = {}
    variants = {
        "toolkit": lambda: result.__setitem__(
            "toolkit", run_study(scenario, args.rate, metrics=COLUMNS)),
        "toolkit dynamics": lambda: build_samples(scenario, args.rate),
        "toolkit LPs": lambda: run_study(scenario, metrics=COLUMNS, samples=samples),
        "naive": lambda: result.__setitem__(
            "naive", naive_study(arms, rows, scenario.gravity, samples, idx)),
        "naive dynamics": lambda: [naive_dynamics(
            arms, rows, scenario.gravity, [q[k] for q in samples.q], [v[k] for v in samples.dq],
            [a[k] for a in samples.ddq]) for k in idx],
        "reference LPs": lambda: result.__setitem__(
            "reference", run_study(scenario, metrics=COLUMNS, samples=sub,
                                   engine="reference")),
    }
    times = interleaved(variants, args.repeats, warmup=False)
    per = {  # [s per sample]
        "toolkit": times["toolkit"] / S,
        "toolkit dynamics": times["toolkit dynamics"] / S,
        "toolkit LPs": times["toolkit LPs"] / S,
        "naive": times["naive"] / idx.size,
        "naive dynamics": times["naive dynamics"] / idx.size,
        "reference LPs": times["reference LPs"] / idx.size,
    }
    per["naive LPs"] = per["naive"] - per["naive dynamics"]
    cols = result["toolkit"].columns
    ours = np.stack([cols[c][idx] for c in COLUMNS], axis=1)
    ref = np.stack([result["reference"].columns[c] for c in COLUMNS], axis=1)
    diff_naive = np.nanmax(np.abs(ours - result["naive"]), axis=0)
    diff_ref = np.nanmax(np.abs(ours - ref), axis=0)
    dyn = [naive_dynamics(arms, rows, scenario.gravity, [q[k] for q in samples.q],
                          [v[k] for v in samples.dq], [a[k] for a in samples.ddq]) for k in idx]
    dyn_diff = max(max(np.abs(J - samples.jacobians[i][k]).max(),
                       np.abs(b - samples.tau_bias[i][k]).max())
                   for (Js, bs), k in zip(dyn, idx, strict=True)
                   for i, (J, b) in enumerate(zip(Js, bs, strict=True)))
    out = {
        "samples": S, "subset": int(idx.size), "stride": args.stride, "repeats": args.repeats,
        "per_sample_s": {k: stats(v) for k, v in per.items()},
        "ratio_naive_over_toolkit": stats(per["naive"] / per["toolkit"]),
        "ratio_naive_LPs_over_toolkit_LPs": stats(per["naive LPs"] / per["toolkit LPs"]),
        "ratio_reference_LPs_over_toolkit_LPs": stats(per["reference LPs"] / per["toolkit LPs"]),
        "ratio_naive_over_toolkit_LPs_plus_naive_dynamics": stats(
            per["naive"] / (per["toolkit LPs"] + per["naive dynamics"])),
        "max_abs_diff_vs_naive": dict(zip(COLUMNS, map(float, diff_naive), strict=True)),
        "max_abs_diff_vs_reference": dict(zip(COLUMNS, map(float, diff_ref), strict=True)),
        "naive_dynamics_max_abs_diff": float(dyn_diff),
    }
    for k, v in out["per_sample_s"].items():
        print(f"{k:18s} {fmt(v, 1e6, ' µs')} per sample")
    for k in ("ratio_naive_over_toolkit", "ratio_naive_LPs_over_toolkit_LPs",
              "ratio_reference_LPs_over_toolkit_LPs",
              "ratio_naive_over_toolkit_LPs_plus_naive_dynamics"):
        print(f"{k:48s} {fmt(out[k], 1, '×')}")
    print(f"max |toolkit − naive| per column: {out['max_abs_diff_vs_naive']}")
    print(f"max |toolkit − reference| per column: {out['max_abs_diff_vs_reference']}")
    print(f"max |naive J, τ' − toolkit's|: {dyn_diff:.2e}")
    print(f"written {save('naive', out)}")


if __name__ == "__main__":
    main()
