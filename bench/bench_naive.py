"""The paper study at 1 kHz, per sample: the whole study against a naive script, and the LP floor.

    python bench/bench_naive.py [--repeats 3] [--stride 100] [--rate 1000]

The naive script (`naive_sample`) computes every column the study writes, plainly, the
way one would without the toolkit. Per sample:

- dynamics: Pinocchio per arm, from the joint states q, q̇, q̈ the toolkit's
  `build_samples` gives (IK and rates are the toolkit's): the grasp frame's
  world-aligned Jacobian (`computeFrameJacobian`, task rows x, z, ω_y) and
  τ' = RNEA(q, q̇, q̈) + D q̇ with gravity in the arm's base frame;
- K0 and K1 by the paper's closed forms (Eq. 9 and 11: the least ratio of a joint's
  margin to its rate; K1 with α = β ∝ k from P0);
- one `scipy.optimize.linprog(method="highs")` per LP: P2 with α ≥ 0 and α free, P3's
  two sign LPs, P4 (λ*), P5 (u*), and the 2N failure LPs (λ* of the survivors when arm
  j lets go, and when it goes limp with h_j = −J_j^{−T} τ'_j);
- P3′ by a 41-point grid of μ = T(β) over [min c_i, max c_i], one fixed-μ LP each,
  and one bounded refinement (`minimize_scalar(method="bounded")`) between the
  neighbours of the best grid point;
- every method's certificate in numpy: the implied allocation h_i, the joint
  torques, the worst utilisation and the object-wrench residual.

It takes h_o^d and r_i from the toolkit's samples. Against it, in one run, interleaved:

- ``toolkit``: `run_study(scenario, rate)`, the whole study as `allocator study`
  computes it (every column, P3′ and the failure columns included), dynamics included;
  ``toolkit dynamics``: `build_samples` alone;
- ``naive``: `naive_sample` on every ``stride``-th sample, extrapolated linearly.

The LP floor (`lp_floor`): the naive script's LPs, recorded once, solved again by raw
warm DAQP (one model per family, updated and re-solved sample after sample; only
update + solve timed); per sample, the 6 + 2N fixed LPs and, for P3′, as many fixed-μ
LPs as the toolkit's P3′ solves per sample. The study's cost is reported as a multiple
of that floor.
"""

from __future__ import annotations

import argparse
from time import perf_counter

import numpy as np
import pinocchio as pin
from common import PAPER, fmt, interleaved, save, stats
from scipy.optimize import linprog, minimize_scalar

from allocator.arms.states import build_samples, load_arms, task_rows
from allocator.methods.consistent import p3_consistent_series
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


def _lp(c, A_ub, b_ub, A_eq=None, b_eq=None, bounds=None, record=None, tag=""):
    """Minimise cᵀx by scipy's HiGHS; (objective, x), or (nan, None) if not optimal.

    ``record`` ({tag: [LP, …]}) collects the LP under ``tag``, for the floor (`lp_floor`).
    """
    if record is not None:
        record.setdefault(tag, []).append((c, A_ub, b_ub, A_eq, b_eq, bounds))
    r = linprog(c, A_ub=A_ub, b_ub=b_ub, A_eq=A_eq, b_eq=b_eq, bounds=bounds, method="highs")
    return (r.fun, r.x) if r.status == 0 else (np.nan, None)


def _certificate(Js, taus, tau_max, r, h_o, h):
    """Worst utilisation and ‖Σ G_i h_i − h_o^d‖ of the allocation h (N, 3) in the plane."""
    util = max(np.max(np.abs(b + J.T @ hi) / tm) for J, b, tm, hi in zip(Js, taus, tau_max, h))
    net = h.sum(axis=0)
    net[2] += np.sum(r[:, 2] * h[:, 0] - r[:, 0] * h[:, 1])  # t_y += r_z f_x − r_x f_z
    return util, float(np.linalg.norm(net - h_o))


def _closed_form_k(a, lo, hi):
    """The paper's k_i (Eq. 9): the least ratio of a joint's margin to its rate, per arm."""
    k = []
    for ai, li, hi_ in zip(a, lo, hi, strict=True):
        with np.errstate(divide="ignore", invalid="ignore"):
            cap = np.where(ai > 0, hi_ / ai, np.where(ai < 0, li / ai, np.inf))
        k.append(max(float(cap.min()), 0.0) if np.all((li <= 0) & (hi_ >= 0)) else np.nan)
    return np.array(k)


def _p4(Js, taus, tau_max, r, h_o, arms, fixed=None, record=None, tag="P4"):
    """λ* over the wrenches of ``arms`` (the others apply ``fixed`` (N, 3), or nothing)."""
    N = len(Js)
    n = 3 * len(arms) + 1
    G = np.zeros((3, n))
    for col, i in enumerate(arms):
        G[:, 3 * col:3 * col + 3] = np.eye(3)
        G[2, 3 * col] += r[i, 2]
        G[2, 3 * col + 1] -= r[i, 0]
    G[:, -1] = -h_o
    rhs = np.zeros(3)
    if fixed is not None:  # Σ G_j h_j of the limp arms, moved to the right-hand side
        for j in range(N):
            if j not in arms:
                net = fixed[j].copy()
                net[2] += r[j, 2] * fixed[j][0] - r[j, 0] * fixed[j][1]
                rhs -= net
    rows = [(i, J) for i, J in enumerate(Js) if i in arms]
    Jt = np.zeros((sum(J.shape[1] for _, J in rows), n))
    row = 0
    for col, (_i, J) in enumerate(rows):
        Jt[row:row + J.shape[1], 3 * col:3 * col + 3] = J.T
        row += J.shape[1]
    lo = np.concatenate([-tau_max[i] - taus[i] for i in arms])
    hi = np.concatenate([tau_max[i] - taus[i] for i in arms])
    return _lp(-np.eye(n)[-1], np.vstack([Jt, -Jt]), np.concatenate([hi, -lo]), G, rhs,
               [(None, None)] * (n - 1) + [(0, None)], record=record, tag=tag)


def naive_sample(Js, taus, tau_max, r, h_o, record=None):
    """Every column the study writes at one planar sample, one scipy LP per program.

    K0, K1 by the paper's closed forms; P2 (α ≥ 0, α free), P3's two sign LPs, P4 (λ*),
    P5 (u*) and the 2N failure LPs (release and limp of each arm) one `linprog` each;
    P3′ by a 41-point μ grid of the fixed-μ LP and one bounded refinement around the
    best grid point (`scipy.optimize.minimize_scalar`). ``record`` collects every LP.

    Returns (K0, K1, K_alpha, K_alpha_free, K_alpha_beta, K_beta_consistent, λ*, u*,
    λ_release per arm, λ_limp per arm) and the certificates' (worst utilisation,
    residual) per method.
    """
    N = len(Js)
    a = [J.T @ h_o for J in Js]  # J_iᵀ h_o^d [N·m]
    lo = [-tm - b for b, tm in zip(taus, tau_max, strict=True)]
    hi = [tm - b for b, tm in zip(taus, tau_max, strict=True)]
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
    # P0: the closed form per arm
    k0 = _closed_form_k(a, lo, hi)
    K0 = float(k0.sum())
    beta = k0 / k0.sum() if np.isfinite(K0) and K0 > 0 else np.full(N, 1.0 / N)
    h_k0 = beta[:, None] * h_o
    cert["K0"] = _certificate(Js, taus, tau_max, r, h_o, h_k0)
    t_y = float(beta @ rf)  # t_Δ's y component [N·m]
    c = [J.T @ np.array([0.0, 0.0, -t_y]) for J in Js]  # J_iᵀ h_Δ
    h_delta = np.array([0.0, 0.0, -t_y])
    # P1: α = β, the closed form with the counter term moved to the bounds
    k1 = _closed_form_k(a, [li - bi * ci for li, bi, ci in zip(lo, beta, c, strict=True)],
                        [hi_ - bi * ci for hi_, bi, ci in zip(hi, beta, c, strict=True)])
    K1 = float(k1.sum())
    cert["K1"] = _certificate(Js, taus, tau_max, r, h_o, h_k0 + beta[:, None] * h_delta)
    # P2: x = [k, α], Σα = 1, α ≥ 0 or free
    A, b = k_rows(lambda i, j: [(i, c[i][j])], N)
    A_eq, b_eq = np.concatenate([np.zeros(N), np.ones(N)])[None], [1.0]
    P2 = []
    for alpha_lb in (0.0, None):
        v, x = _lp(c_k(N), A, b, A_eq, b_eq, [(0, None)] * N + [(alpha_lb, None)] * N,
                   record=record, tag=f"P2 {alpha_lb}")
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
                   [(0, None)] * N + [m_bounds] * N + [(0, None)] * N, record=record,
                   tag=f"P3 {m_bounds}")
        if -v > best:
            best, best_x = -v, x
    h3 = np.full((N, 3), np.nan)
    if best_x is not None:
        h3 = best_x[2 * N:, None] * h_o
        h3[:, 2] += best_x[N:2 * N]
    cert["P3"] = _certificate(Js, taus, tau_max, r, h_o, h3)
    # P3′: V(μ) = max Σk over (k, α), Σ(c_i − μ) k_i = 0, Σα = 1, α ≥ 0, on a μ grid
    cm = -rf  # c_i = −(r_i × f_o)_y, the disturbance moment of arm i's grasp [N·m]

    def V(mu):
        A, b = k_rows(lambda i, j: [(i, Js[i][2, j] * mu)], N)
        A_eq = np.zeros((2, 2 * N))
        A_eq[0, :N], A_eq[1, N:] = cm - mu, 1.0
        v, x = _lp(c_k(N), A, b, A_eq, [0.0, 1.0], [(0, None)] * 2 * N, record=record,
                   tag="P3′ fixed μ")
        return (-v if np.isfinite(v) else -np.inf), x

    grid = np.linspace(cm.min(), cm.max(), 41)
    vals = [V(mu)[0] for mu in grid]
    j = int(np.argmax(vals))
    ref = minimize_scalar(lambda mu: -V(mu)[0], method="bounded",
                          bounds=(grid[max(j - 1, 0)], grid[min(j + 1, 40)]))
    mu_star = float(ref.x) if -ref.fun >= vals[j] else float(grid[j])
    P3c, x3c = V(mu_star)
    if x3c is not None:
        k3, al3 = x3c[:N], x3c[N:]
        b3 = k3 / k3.sum() if k3.sum() > 0 else np.full(N, 1.0 / N)
        h3c = b3[:, None] * h_o
        h3c[:, 2] += al3 * (-float(b3 @ rf))
        cert["P3c"] = _certificate(Js, taus, tau_max, r, h_o, h3c)
    # P4 and P5: x = [h_1 … h_N, s], Σ G_i h_i = s h_o (P4) or = h_o (P5)
    everyone = list(range(N))
    v4, x4 = _p4(Js, taus, tau_max, r, h_o, everyone, record=record)
    lam = -v4
    cert["P4"] = _certificate(Js, taus, tau_max, r, h_o, x4[:-1].reshape(N, 3) / lam
                              if x4 is not None else np.full((N, 3), np.nan))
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
    tm_all, b_all = np.concatenate(tau_max), np.concatenate(taus)
    A5 = np.vstack([Jt, -Jt])
    A5[:, -1] = -np.concatenate([tm_all, tm_all])
    v5, x5 = _lp(np.eye(n)[-1], A5, np.concatenate([-b_all, b_all]), G, h_o,
                 [(None, None)] * (n - 1) + [(0, None)], record=record, tag="P5")
    cert["P5"] = _certificate(Js, taus, tau_max, r, h_o, x5[:-1].reshape(N, 3)
                              if x5 is not None else np.full((N, 3), np.nan))
    # P7: arm j lets go (release) or goes limp (h_j = −J_j^{−T} τ'_j, fixed), 2N LPs
    release, limp = [], []
    for j in range(N):
        others = [i for i in everyone if i != j]
        release.append(-_p4(Js, taus, tau_max, r, h_o, others, record=record,
                            tag=f"release {j}")[0])
        fixed = np.zeros((N, 3))
        fixed[j] = -np.linalg.solve(Js[j].T, taus[j])
        limp.append(-_p4(Js, taus, tau_max, r, h_o, others, fixed=fixed, record=record,
                         tag=f"limp {j}")[0])
    return np.array([K0, K1, P2[0], P2[1], best, P3c, lam, v5, *release, *limp]), cert


def naive_study(arms, rows, gravity, samples: Samples, idx, record=None) -> np.ndarray:
    """`naive_sample` with `naive_dynamics` at the samples ``idx``: (len(idx), columns)."""
    out = []
    for k in idx:
        Js, taus = naive_dynamics(arms, rows, gravity, [q[k] for q in samples.q],
                                  [v[k] for v in samples.dq], [a[k] for a in samples.ddq])
        values, _ = naive_sample(Js, taus, samples.tau_max, samples.grasp_offsets[k],
                                 samples.wrench_object[k], record=record)
        out.append(values)
    return np.array(out)


def lp_floor(record: dict) -> dict[str, dict[str, float]]:
    """The raw warm DAQP cost of the same LPs: per family, one DAQP model updated and re-solved.

    Each family (``record[tag]``: one LP per sample, or several, in order) is put in
    DAQP's form (min fᵀx, bl ≤ [x; A x] ≤ bu) and solved in turn, each from the last
    active set (`Model.update`, `Model.solve`), with the LP layer's DAQP settings.
    Only update + solve is timed. Returns {tag: {us_per_lp, lps, optimal}}.
    """
    import daqp

    from allocator.solvers.daqp_ import EQUALITY
    from allocator.solvers.warm import DAQP_SETTINGS

    out = {}
    for tag, lps in record.items():
        model, spent, ok = None, 0.0, 0
        for c, A_ub, b_ub, A_eq, b_eq, bounds in lps:
            n = c.size
            bounds = bounds if bounds is not None else [(0, None)] * n
            xl = np.array([-np.inf if lo is None else lo for lo, _ in bounds], float)
            xu = np.array([np.inf if hi is None else hi for _, hi in bounds], float)
            A = np.vstack([A_ub] + ([np.atleast_2d(A_eq)] if A_eq is not None else []))
            m_eq = 0 if A_eq is None else np.atleast_2d(A_eq).shape[0]
            bu = np.concatenate([xu, b_ub, np.asarray(b_eq if A_eq is not None else [], float)])
            bl = np.concatenate([xl, np.full(len(b_ub), -np.inf),
                                 np.asarray(b_eq if A_eq is not None else [], float)])
            sense = np.zeros(n + A.shape[0], dtype=np.intc)
            sense[n + len(b_ub):] = EQUALITY if m_eq else 0
            t0 = perf_counter()
            if model is None:
                model = daqp.Model()
                model.setup(np.zeros((n, n)), np.asarray(c, float), A, bu, bl, sense)
                st = model.settings
                st.update(DAQP_SETTINGS)
                model.settings = st
            else:
                model.update(f=np.asarray(c, float), A=A, bupper=bu, blower=bl)
            _, _, flag, _ = model.solve()
            spent += perf_counter() - t0
            ok += flag == 1
        out[tag] = {"us_per_lp": 1e6 * spent / len(lps), "lps": len(lps), "optimal": ok}
    return out


def subset(s: Samples, idx) -> Samples:
    """The samples ``idx``."""
    return Samples(s.t[idx], s.wrench_object[idx], s.grasp_offsets[idx],
                   tuple(J[idx] for J in s.jacobians), tuple(b[idx] for b in s.tau_bias),
                   s.tau_max, s.arm_names)


def columns_of(arm_names) -> tuple[str, ...]:
    """The study's columns that `naive_sample` computes, in its order."""
    return ("K0", "K1", "K_alpha", "K_alpha_free", "K_alpha_beta", "K_beta_consistent",
            "lambda_opt", "u_opt", *(f"lambda_release_{a}" for a in arm_names),
            *(f"lambda_limp_{a}" for a in arm_names))


def main() -> None:
    """Run, print and save bench/results/naive.json."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--stride", type=int, default=100)
    ap.add_argument("--rate", type=float, default=1000.0)
    args = ap.parse_args()

    scenario = load_scenario(PAPER)
    arms, rows = load_arms(scenario), task_rows(scenario)
    samples = build_samples(scenario, args.rate)
    S = len(samples)
    idx = np.arange(0, S, args.stride)
    result: dict = {}
    variants = {  # the toolkit: the whole study, as `allocator study` runs it (every column)
        "toolkit": lambda: result.__setitem__("toolkit", run_study(scenario, args.rate)),
        "toolkit dynamics": lambda: build_samples(scenario, args.rate),
        "naive": lambda: result.__setitem__(
            "naive", naive_study(arms, rows, scenario.gravity, samples, idx)),
        "naive dynamics": lambda: [naive_dynamics(
            arms, rows, scenario.gravity, [q[k] for q in samples.q], [v[k] for v in samples.dq],
            [a[k] for a in samples.ddq]) for k in idx],
    }
    times = interleaved(variants, args.repeats, warmup=False)
    per = {  # [s per sample]
        "toolkit": times["toolkit"] / S,
        "toolkit dynamics": times["toolkit dynamics"] / S,
        "naive": times["naive"] / idx.size,
        "naive dynamics": times["naive dynamics"] / idx.size,
    }
    # the floor: the same LPs (the naive script's, recorded once), raw warm DAQP
    record: dict = {}
    naive_study(arms, rows, scenario.gravity, samples, idx, record=record)
    floor = lp_floor(record)
    p3c = p3_consistent_series(subset(samples, np.arange(min(S, 2000))))  # its LPs per sample
    p3c_lps = float(np.mean(p3c.n_lps))
    fixed = {t: f for t, f in floor.items() if t != "P3′ fixed μ"}
    floor_us = (sum(f["us_per_lp"] * f["lps"] / idx.size for f in fixed.values())
                + p3c_lps * floor["P3′ fixed μ"]["us_per_lp"])
    cols = result["toolkit"].columns
    names = columns_of(samples.arm_names)
    ours = np.stack([cols[c][idx] for c in names], axis=1)
    with np.errstate(invalid="ignore"):
        diff = np.nanmax(np.abs(ours - result["naive"]), axis=0)
    out = {
        "samples": S, "subset": int(idx.size), "stride": args.stride, "repeats": args.repeats,
        "columns": list(names),
        "per_sample_s": {k: stats(v) for k, v in per.items()},
        "ratio_naive_over_toolkit": stats(per["naive"] / per["toolkit"]),
        "lp_floor": {
            "families": floor, "p3_consistent_lps_per_sample": p3c_lps,
            "fixed_lps_per_sample": float(sum(f["lps"] for f in fixed.values()) / idx.size),
            "us_per_sample": floor_us,
        },
        "ratio_toolkit_over_floor": stats(per["toolkit"] / (1e-6 * floor_us)),
        "ratio_toolkit_minus_dynamics_over_floor": stats(
            (per["toolkit"] - per["toolkit dynamics"]) / (1e-6 * floor_us)),
        "max_abs_diff_vs_naive": dict(zip(names, map(float, diff), strict=True)),
    }
    for k, v in out["per_sample_s"].items():
        print(f"{k:18s} {fmt(v, 1e6, ' µs')} per sample")
    print(f"LP floor (raw warm DAQP, the same LPs: {out['lp_floor']['fixed_lps_per_sample']:g} "
          f"fixed + {p3c_lps:.2f} of P3′ per sample): {floor_us:.1f} µs per sample")
    for k in ("ratio_naive_over_toolkit", "ratio_toolkit_over_floor",
              "ratio_toolkit_minus_dynamics_over_floor"):
        print(f"{k:40s} {fmt(out[k], 1, '×')}")
    print(f"max |toolkit − naive| per column: {out['max_abs_diff_vs_naive']}")
    figures = {"naive_ratio": f"{out['ratio_naive_over_toolkit']['median']:.0f}×",
               "floor_multiple": f"{out['ratio_toolkit_over_floor']['median']:.1f}×"}
    print(f"written {save('naive', {**out, 'figures': figures})}")


if __name__ == "__main__":
    main()
