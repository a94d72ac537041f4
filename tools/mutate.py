"""Mutation testing: plant known bugs one at a time and check that the tests catch each one.

Each mutant replaces one exact piece of source text (which must occur exactly once, so a
mutant that no longer applies is reported rather than silently skipped) in a temporary
copy of the project, then runs only the tests relevant to it, with a time limit. A
mutant is *killed* when those tests fail, *survives* when they pass, and *times out*
when they exceed the limit. The kill rate is killed / (killed + survived + timed out).

Usage (from the project root; run it niced, it is CPU-heavy)::

    nice python tools/mutate.py                  # every mutant
    nice python tools/mutate.py --only rate_eps_loosened casadi_solver_shared
    python tools/mutate.py --list                # the mutants and their tests
    python tools/mutate.py --check               # every mutant still applies

The tests run with CI=true (the derandomised Hypothesis profile) and without the
slow ones, exactly as the default suite does.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
COPIED = ("allocator", "tests", "problems", "docs", "pyproject.toml", "README.md")


@dataclass(frozen=True)
class Mutant:
    """One planted bug: replace ``old`` by ``new`` in ``path``; ``tests`` should catch it."""

    name: str
    path: str
    old: str
    new: str
    tests: tuple[str, ...]
    keyword: str | None = None  # pytest -k expression restricting the tests


CASADI_SHARED = '''_CACHE: dict[tuple, ca.Function] = {}


def _solver(plugin: str, program: Program, opts: dict[str, Any]) -> ca.Function:
    n, m = program.n, program.b_eq.size + program.b_ub.size
    key = (plugin, n, m, program.P is not None, repr(sorted(opts.items())))
    if key not in _CACHE:
        h = ca.Sparsity.dense(n, n) if program.P is not None else ca.Sparsity(n, n)
        with quiet_stdout():
            _CACHE[key] = ca.conic("allocator_conic", plugin,
                                   {"h": h, "a": ca.Sparsity.dense(m, n)}, opts)
    return _CACHE[key]
'''

MUTANTS: tuple[Mutant, ...] = (
    # --- the closed forms P0 / P1 -----------------------------------------------------
    Mutant("p0_sign_flipped", "allocator/programs/closed_form.py",
           "shifted = self.sign * bias", "shifted = -self.sign * bias",
           ("tests/test_capability.py", "tests/test_batch.py")),
    Mutant("p0_lower_end_not_clipped_at_zero", "allocator/programs/closed_form.py",
           "k_lo = np.maximum(np.maximum.reduceat(lower, starts, axis=1), 0.0)",
           "k_lo = np.maximum.reduceat(lower, starts, axis=1)",
           ("tests/test_capability.py",)),
    Mutant("rate_eps_loosened", "allocator/programs/closed_form.py",
           "RATE_EPS = 1e-12", "RATE_EPS = 5e-3", ("tests/test_capability.py",)),
    Mutant("h_delta_sign_flipped", "allocator/programs/closed_form.py",
           "h_delta = moment_wrench(-disturbance_moment(samples, beta), samples.d)",
           "h_delta = moment_wrench(disturbance_moment(samples, beta), samples.d)",
           ("tests/test_capability.py",)),
    Mutant("beta_not_proportional", "allocator/programs/closed_form.py",
           "np.where(positive, k0 / np.where(positive, total, 1.0), 1.0 / k0.shape[1])",
           "np.where(positive, k0[:, ::-1] / np.where(positive, total, 1.0), 1.0 / k0.shape[1])",
           ("tests/test_capability.py", "tests/test_regression.py")),
    # --- wrench algebra and the LPs ---------------------------------------------------
    Mutant("planar_grasp_matrix_sign", "allocator/spatial.py",
           "[r[2], -r[0], 1.0]", "[-r[2], r[0], 1.0]",
           ("tests/test_programs.py",), "p4 or p5 or orderings"),
    Mutant("spatial_grasp_matrix_sign", "allocator/spatial.py",
           "G[3:, :3] = skew(r)", "G[3:, :3] = skew(-r)",
           ("tests/test_spatial.py",), "hand"),
    Mutant("torque_rows_swapped", "allocator/programs/blocks.py",
           "np.subtract(upper, bias, out=bu[:, self._first])",
           "np.add(upper, bias, out=bu[:, self._first])",
           ("tests/test_programs.py",), "closed_forms or p4"),
    Mutant("p5_scale_sign", "allocator/programs/blocks.py",
           "lp.A2[:, self._u_flat] = -np.concatenate([upper, lower])",
           "lp.A2[:, self._u_flat] = np.concatenate([upper, lower])",
           ("tests/test_programs.py",), "u_star or p5"),
    Mutant("p4_load_sign", "allocator/programs/blocks.py",
           "np.negative(st.wrench_object, out=lp.A[:S, self.row0:self.row0 + d, self._s_col])",
           "np.positive(st.wrench_object, out=lp.A[:S, self.row0:self.row0 + d, self._s_col])",
           ("tests/test_programs.py",), "p4 or u_star"),
    Mutant("p0_program_minimises", "allocator/programs/joint.py",
           '{"k": -1.0}, maximise=True, name="P0")',
           '{"k": 1.0}, maximise=True, name="P0")',
           ("tests/test_programs.py",), "closed_forms"),
    Mutant("p2_counter_moment_sign", "allocator/programs/stacked.py",
           "        unit = counter / t_norm[:, None]",
           "        unit = -counter / t_norm[:, None]",
           ("tests/test_programs.py",), "p2 or orderings"),
    Mutant("t_delta_eps_loosened", "allocator/programs/stacked.py",
           "T_DELTA_EPS = 1e-12", "T_DELTA_EPS = 1e3",
           ("tests/test_programs.py", "tests/test_regression.py"), "p2 or K_alpha"),
    Mutant("planar_friction_tangent", "allocator/programs/blocks.py",
           "tv = np.array([-nv[1], nv[0]])", "tv = np.array([nv[1], nv[0]])",
           ("tests/test_programs.py",), "friction"),
    Mutant("spatial_friction_mu_dropped", "allocator/programs/blocks.py",
           "C = np.vstack([mu[i] * nv, *_tangents(nv)])", "C = np.vstack([nv, *_tangents(nv)])",
           ("tests/test_programs.py",), "friction"),
    # --- certification ----------------------------------------------------------------
    Mutant("certify_util_tol_loosened", "allocator/programs/certify.py",
           "UTIL_TOL = 1e-6", "UTIL_TOL = 0.1",
           ("tests/test_certify.py", "tests/test_regression.py")),
    Mutant("certify_residual_ignored", "allocator/programs/certify.py",
           "ok = (worst <= 1.0 + UTIL_TOL) & (residual <= RESIDUAL_TOL * scale)",
           "ok = (worst <= 1.0 + UTIL_TOL) | (residual <= RESIDUAL_TOL * scale)",
           ("tests/test_certify.py",)),
    Mutant("grasp_box_asymmetric", "allocator/programs/blocks.py",
           "lp.bu[:, cols] = flat", "lp.bu[:, cols] = 2 * flat",
           ("tests/test_programs.py",), "grasp_box"),
    Mutant("idle_joint_check_loosened", "allocator/programs/closed_form.py",
           "~self.active & ~joints_self_supporting(bias, tau_max)",
           "~self.active & (np.abs(bias) > 2 * tau_max)",
           ("tests/test_capability.py",)),
    # --- arm dynamics -----------------------------------------------------------------
    Mutant("damping_dropped", "allocator/arms/model.py",
           "return tau + self.model.damping * dq", "return tau",
           ("tests/test_regression.py",)),
    Mutant("gravity_not_rotated", "allocator/arms/model.py",
           "self.model.gravity.linear = self.rotation_base_to_world.T @ gravity_in_world\n"
           "        tau = pin.rnea",
           "self.model.gravity.linear = gravity_in_world\n        tau = pin.rnea",
           ("tests/test_regression.py",)),
    # --- object motion and Newton–Euler -----------------------------------------------
    Mutant("object_gravity_sign", "allocator/spatial.py",
           "f = mass * (np.asarray(accel) - np.asarray(gravity))",
           "f = mass * (np.asarray(accel) + np.asarray(gravity))",
           ("tests/test_trajectory.py",)),
    Mutant("gyroscopic_term_dropped", "allocator/spatial.py",
           "np.einsum(\"...ij,...j->...i\", inertia_world, omega_dot) + np.cross(omega, Iw)",
           "np.einsum(\"...ij,...j->...i\", inertia_world, omega_dot)",
           ("tests/test_trajectory.py",)),
    Mutant("planar_moment_axis", "allocator/spatial.py",
           "np.stack([f[..., 0], f[..., 2], t[..., 1]], axis=-1)",
           "np.stack([f[..., 0], f[..., 2], t[..., 2]], axis=-1)",
           ("tests/test_trajectory.py",)),
    Mutant("inertia_rotated_with_transpose", "allocator/arms/states.py",
           "inertia_world = motion.rotation @ scenario.object.inertia @ \\\n"
           "            motion.rotation.transpose(0, 2, 1)",
           "inertia_world = motion.rotation.transpose(0, 2, 1) @ scenario.object.inertia @ \\\n"
           "            motion.rotation",
           ("tests/test_trajectory.py",)),
    Mutant("sample_offsets_rotated_with_transpose", "allocator/arms/states.py",
           'offsets = np.einsum("sij,nj->sni", motion.rotation,',
           'offsets = np.einsum("sji,nj->sni", motion.rotation,',
           ("tests/test_trajectory.py",)),
    Mutant("grasp_offset_rotated_with_transpose", "allocator/arms/tracking.py",
           "r = R_o @ arm.spec.grasp_point  # [m]",
           "r = R_o.transpose(0, 2, 1) @ arm.spec.grasp_point  # [m]",
           ("tests/test_trajectory.py",), "grasp_kinematics"),
    Mutant("grasp_velocity_spin_dropped", "allocator/arms/tracking.py",
           "twist = np.concatenate([v_o + np.cross(w, r), w], axis=1)",
           "twist = np.concatenate([v_o, w], axis=1)",
           ("tests/test_trajectory.py",), "grasp_kinematics"),
    Mutant("centripetal_term_dropped", "allocator/arms/tracking.py",
           "a_o + np.cross(al, r) + np.cross(w, np.cross(w, r))", "a_o + np.cross(al, r)",
           ("tests/test_trajectory.py",), "grasp_kinematics"),
    Mutant("angular_acceleration_term_dropped", "allocator/arms/tracking.py",
           "a_o + np.cross(al, r) + np.cross(w, np.cross(w, r))",
           "a_o + np.cross(w, np.cross(w, r))",
           ("tests/test_trajectory.py",), "grasp_kinematics"),
    Mutant("spin_in_body_axes", "allocator/scene/trajectory.py",
           "_expm_so3_batch(w[None, :] * t[:, None]) @ R0",
           "R0 @ _expm_so3_batch(w[None, :] * t[:, None])",
           ("tests/test_trajectory.py",), "constant_spin"),
    Mutant("circle_velocity_sign", "allocator/scene/trajectory.py",
           "v[:, i], v[:, j] = -r * w * np.sin(th), r * w * np.cos(th)",
           "v[:, i], v[:, j] = r * w * np.sin(th), r * w * np.cos(th)",
           ("tests/test_trajectory.py",), "constant_spin"),
    Mutant("quintic_acceleration_scale", "allocator/scene/trajectory.py",
           "(60 * s - 180 * s**2 + 120 * s**3) / T**2", "(60 * s - 180 * s**2 + 120 * s**3) / T",
           ("tests/test_trajectory.py",), "constant_spin"),
    # --- P3′ in the plane (its exact envelope) -------------------------------------------
    Mutant("plane_cut_ignores_the_torque_rows", "allocator/methods/consistent/cuts.py",
           "low += np.where(yT > 0, yT * dt.row_lo[rows][:, None], yT * dt.row_hi[rows][:, None]",
           "low += np.where(yT > 0, 0 * yT * dt.row_lo[rows][:, None], "
           "yT * dt.row_hi[rows][:, None]",
           ("tests/test_consistent_plane.py",)),
    Mutant("plane_cut_moment_sign", "allocator/methods/consistent/cuts.py",
           "return np.stack((-low, -yM, w[None] - yS * s0[None], yS))",
           "return np.stack((-low, -yM, w[None] + yS * s0[None], yS))",
           ("tests/test_consistent_plane.py",)),
    Mutant("plane_along_takes_the_loosest_cut", "allocator/methods/consistent/envelope.py",
           "least = np.argmin(top, axis=1)  # (S, Z − 1)",
           "least = np.argmax(top, axis=1)  # (S, Z − 1)",
           ("tests/test_consistent_plane.py",)),
    Mutant("plane_lower_bounds_ignored", "allocator/methods/consistent/envelope.py",
           "feas = (L <= U + ENV_TOL * (1.0 + np.abs(U))) & ~flat",
           "feas = np.ones_like(U, bool)",
           ("tests/test_consistent_plane.py",)),
    Mutant("plane_point_unchecked", "allocator/methods/consistent/cuts.py",
           "            ok = np.all((r >= bl - POINT_TOL) & (r <= bu + POINT_TOL), axis=1)",
           "            ok = np.all((r >= bl - 1e-2) & (r <= bu + 1e-2), axis=1)",
           ("tests/test_consistent_plane.py",)),
    # --- the physics check and the solvers ---------------------------------------------
    Mutant("mujoco_tolerance_loosened", "allocator/check/validate.py",
           "TOLERANCE = 1e-6", "TOLERANCE = 0.5",
           ("tests/test_mujoco.py",), "slightly_wrong or agrees_with_mujoco"),
    Mutant("casadi_solver_shared", "allocator/solvers/casadi_.py",
           '''def _solver(plugin: str, program: Program, opts: dict[str, Any]) -> ca.Function:
    """A new ``conic`` for this program's shape: nothing is carried over from other calls."""
    n, m = program.n, program.b_eq.size + program.b_ub.size
    h = ca.Sparsity.dense(n, n) if program.P is not None else ca.Sparsity(n, n)
    with quiet_stdout():
        return ca.conic("allocator_conic", plugin, {"h": h, "a": ca.Sparsity.dense(m, n)}, opts)
''', CASADI_SHARED, ("tests/test_solvers.py",), "casadi"),
)


def applies(m: Mutant, root: Path) -> int:
    """How many times the mutant's text occurs in its file under ``root`` (must be 1)."""
    return (root / m.path).read_text(encoding="utf-8").count(m.old)


def copy_project(dest: Path) -> None:
    """Copy the sources, tests and data the tests need into ``dest``."""
    for name in COPIED:
        src = ROOT / name
        if src.is_dir():
            shutil.copytree(src, dest / name,
                            ignore=shutil.ignore_patterns("__pycache__", ".hypothesis"))
        elif src.is_file():
            shutil.copy2(src, dest / name)


def run_tests(m: Mutant, root: Path, timeout: float) -> tuple[str, float, str]:
    """(outcome, seconds, last line of output) of the mutant's tests in ``root``."""
    cmd = [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider",
           *m.tests, *(["-k", m.keyword] if m.keyword else [])]
    env = {**os.environ, "PYTHONPATH": str(root), "CI": "true", "MPLBACKEND": "Agg",
           "PYTHONDONTWRITEBYTECODE": "1"}
    start = time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=root, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, start_new_session=True)
    try:
        out, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)  # the pytest we started and its children
        proc.communicate()
        return "timeout", time.perf_counter() - start, ""
    seconds = time.perf_counter() - start
    tail = next((x for x in reversed(out.splitlines()) if x.strip()), "")
    if proc.returncode == 0:
        return "survived", seconds, tail
    if proc.returncode == 1:
        return "killed", seconds, tail
    if proc.returncode == 5:
        return "no tests", seconds, tail  # the -k expression selected nothing
    return "broken", seconds, tail  # collection or import error: killed, but say so


def main(argv: list[str] | None = None) -> int:
    """Run the mutants; exit 0 when every one that ran was killed."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", nargs="+", metavar="NAME", help="run these mutants only")
    ap.add_argument("--timeout", type=float, default=300.0, help="seconds per mutant")
    ap.add_argument("--list", action="store_true", help="list the mutants and exit")
    ap.add_argument("--check", action="store_true", help="check every mutant applies, exit")
    ap.add_argument("--json", type=Path, help="write the results here")
    args = ap.parse_args(argv)
    chosen = [m for m in MUTANTS if not args.only or m.name in args.only]
    if args.only and len(chosen) != len(set(args.only)):
        known = {m.name for m in MUTANTS}
        ap.error(f"unknown mutants: {sorted(set(args.only) - known)}")
    if args.list:
        for m in chosen:
            print(f"{m.name:40s} {m.path:36s} {' '.join(m.tests)}"
                  + (f" -k '{m.keyword}'" if m.keyword else ""))
        return 0
    stale = [(m.name, n) for m in chosen if (n := applies(m, ROOT)) != 1]
    if stale:
        for name, n in stale:
            print(f"mutant {name}: its text occurs {n} times (must be once)", file=sys.stderr)
        return 2
    if args.check:
        print(f"all {len(chosen)} mutants apply")
        return 0
    results = []
    with tempfile.TemporaryDirectory(prefix="allocator-mutants-") as tmp:
        root = Path(tmp)
        copy_project(root)
        for i, m in enumerate(chosen, 1):
            target = root / m.path
            original = target.read_text(encoding="utf-8")
            target.write_text(original.replace(m.old, m.new), encoding="utf-8")
            try:
                outcome, seconds, tail = run_tests(m, root, args.timeout)
            finally:
                target.write_text(original, encoding="utf-8")
            results.append({"name": m.name, "path": m.path, "outcome": outcome,
                            "seconds": round(seconds, 1), "tests": list(m.tests),
                            "keyword": m.keyword, "last_line": tail})
            print(f"[{i:2d}/{len(chosen)}] {outcome:9s} {seconds:6.1f} s  {m.name}", flush=True)
    counted = [r for r in results if r["outcome"] in ("killed", "broken", "survived", "timeout")]
    killed = sum(r["outcome"] in ("killed", "broken") for r in counted)
    rate = killed / len(counted) if counted else float("nan")
    print(f"\nkilled {killed} of {len(counted)} mutants: kill rate {rate:.1%}")
    for r in results:
        if r["outcome"] not in ("killed", "broken"):
            print(f"  {r['outcome']}: {r['name']} ({r['path']})")
    if args.json:
        args.json.write_text(json.dumps({"kill_rate": rate, "results": results}, indent=2))
    return 0 if killed == len(results) else 1


if __name__ == "__main__":
    sys.exit(main())
