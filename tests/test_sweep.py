"""Design-space sweeps: the sweep file, the runner on and off Dask, faults, resume, outputs."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import numpy as np
import pytest
import tomli_w

from allocator.cli import main
from allocator.errors import ScenarioError
from allocator.scene.scenario import load_scenario
from allocator.study import run_study
from allocator.sweep import load_sweep, parse_sweep, read_table, run_sweep, set_key
from allocator.sweep.outputs import columns
from allocator.sweep.run import evaluate_point, format_progress
from allocator.sweep.spec import parse_key, point_id, resolve_key

ROOT = Path(__file__).resolve().parent.parent
PAPER = ROOT / "problems" / "paper_omx4.toml"


@pytest.fixture(scope="module")
def short(tmp_path_factory) -> Path:
    """The paper scenario over 1 s (URDF paths absolute), so a full study takes ~0.1 s."""
    data = tomllib.loads(PAPER.read_text())
    data["trajectory"]["duration"] = 1.0
    for a in data["arms"]:
        a["urdf"] = str((PAPER.parent / a["urdf"]).resolve())
    path = tmp_path_factory.mktemp("scn") / "short.toml"
    path.write_text(tomli_w.dumps(data))
    return path


def same_table(a, b) -> bool:
    """Same columns, same rows, every value equal (NaN equal to NaN), ``seconds`` aside."""
    def key(v):
        return "nan" if isinstance(v, float) and np.isnan(v) else v

    if a.column_names != b.column_names or a.schema != b.schema:
        return False
    ra = [{k: key(v) for k, v in r.items() if k != "seconds"} for r in a.to_pylist()]
    rb = [{k: key(v) for k, v in r.items() if k != "seconds"} for r in b.to_pylist()]
    return ra == rb


def sweep_file(tmp_path: Path, scenario: Path, body: str, name: str = "s.toml") -> Path:
    path = tmp_path / name
    path.write_text(f'scenario = "{scenario}"\n' + body)
    return path


GOOD_AND_BAD = """
metrics = ["K1", "lambda_opt"]
rate = 5.0
batch = 2
[[axes]]
key = "object.mass"
values = [1.0, -1.0, 2.0]
[[axes]]
key = "arms.arm2.torque_limit"
values = [0.2, 1.0]
"""  # mass −1: ScenarioError; arm2 at 0.2 N·m cannot hold itself: Infeasible


# -- key paths ---------------------------------------------------------------------------

def test_key_paths_set_one_arm_every_arm_and_list_entries():
    d = tomllib.loads(PAPER.read_text())
    one = set_key(d, "arms.arm1.torque_limit", 0.5)
    assert [a["torque_limit"] for a in one["arms"]] == [0.5, 1.0, 1.0, 1.0]
    every = set_key(d, "arms.*.torque_limit", 0.7)
    assert [a["torque_limit"] for a in every["arms"]] == [0.7] * 4
    entry = set_key(d, "arms.arm2.grasp.point[2]", -0.05)
    assert entry["arms"][1]["grasp"]["point"] == [0.0, 0.0, -0.05]
    assert set_key(d, "arms[3].placement.position[0]", 0.4)["arms"][3]["placement"][
        "position"] == [0.4, 0.0, 0.7]
    assert d["arms"][1]["grasp"]["point"] == [0.0, 0.0, -0.075]  # the input is not touched
    assert len(resolve_key(d, "arms.*.grasp.point[0]")) == 4
    assert parse_key("a.b[1][2]") == [("key", "a"), ("key", "b"), ("index", 1), ("index", 2)]


@pytest.mark.parametrize("key, says", [
    ("object.mas", "did you mean 'mass'"),
    ("arms.arn1.torque_limit", "did you mean 'arm1'"),
    ("arms.arm1.torque_limt", "did you mean 'torque_limit'"),
    ("arms.arm1.grasp.point[3]", "has 3 entries"),
    ("object.mass[0]", "is not a list"),
    ("trajectory", "is a table"),
    ("object..mass", "is not a key"),
])
def test_unknown_key_paths_are_refused_with_a_suggestion(key, says):
    with pytest.raises(ValueError, match=says.replace("[", r"\[")):
        resolve_key(tomllib.loads(PAPER.read_text()), key)


# -- modes -------------------------------------------------------------------------------

def spec_of(tmp_path, body):
    return load_sweep(sweep_file(tmp_path, PAPER, body))


def test_grid_is_the_cartesian_product_in_axis_order(tmp_path):
    s = spec_of(tmp_path, """
[[axes]]
key = "object.mass"
values = [1, 2]
[[axes]]
key = "arms.*.torque_limit"
start = 0.8
stop = 1.4
num = 4
""")
    vals = [tuple(v for _, v in p.values) for p in s.points]
    assert vals == [(m, t) for m in (1.0, 2.0) for t in np.linspace(0.8, 1.4, 4)]
    assert s.metrics[:2] == ("K0", "K1") and "lambda_opt" in s.metrics  # default: all
    assert len({p.id for p in s.points}) == 8
    d = tomllib.loads(Path(s.path).read_text())
    assert parse_sweep(d, base_dir=tmp_path, path=s.path) == s  # from a dict: the same sweep


def test_zip_pairs_the_axes_and_random_draws_within_ranges_reproducibly(tmp_path):
    z = spec_of(tmp_path, """
mode = "zip"
[[axes]]
key = "object.mass"
values = [1.0, 2.0, 3.0]
[[axes]]
key = "arms.arm1.grasp.point[1]"
values = [0.0, 0.005, 0.01]
""")
    assert [tuple(v for _, v in p.values) for p in z.points] == \
        [(1.0, 0.0), (2.0, 0.005), (3.0, 0.01)]
    body = """
mode = "random"
samples = 50
seed = 3
[[axes]]
key = "object.mass"
start = 1.0
stop = 3.0
[[axes]]
key = "trajectory.angular_rate"
values = [0.5, 2.0]
"""
    r1, r2 = spec_of(tmp_path, body), spec_of(tmp_path, body)
    assert r1.points == r2.points and len(r1.points) == 50
    m = np.array([[v for _, v in p.values] for p in r1.points])
    assert m[:, 0].min() >= 1.0 and m[:, 0].max() <= 3.0
    assert m[:, 1].min() >= 0.5 and m[:, 1].max() <= 2.0
    assert m[:, 0].std() > 0.3  # really spread, not one value
    r3 = spec_of(tmp_path, body.replace("seed = 3", "seed = 4"))
    assert r3.points != r1.points


def test_point_ids_depend_on_values_only():
    a = point_id((("object.mass", 2.0),))
    assert a == point_id((("object.mass", 2.0),))
    assert a != point_id((("object.mass", 2.5),))
    assert a != point_id((("arms.*.torque_limit", 2.0),))


BAD_SWEEPS = {
    "unknown top key": ("metric = ['K1']\n[[axes]]\nkey='object.mass'\nvalues=[1.0]\n",
                        "metric: unknown key (did you mean 'metrics'?)"),
    "unknown metric": ("metrics = ['lamda_opt']\n[[axes]]\nkey='object.mass'\nvalues=[1.0]\n",
                       "metrics[0]: unknown metric 'lamda_opt' (did you mean 'lambda_opt'?)"),
    "unknown key path": ("[[axes]]\nkey='object.mas'\nvalues=[1.0]\n",
                         "axes[0].key: 'object.mas': 'object' has no key 'mas' "
                         "(did you mean 'mass'?)"),
    "no axes": ("rate = 5.0\n", "axes: must be a non-empty array of tables"),
    "bad mode": ("mode = 'grd'\n[[axes]]\nkey='object.mass'\nvalues=[1.0]\n",
                 "mode: must be one of grid, zip, random"),
    "zip lengths": ("mode = 'zip'\n[[axes]]\nkey='object.mass'\nvalues=[1.0, 2.0]\n"
                    "[[axes]]\nkey='trajectory.radius'\nvalues=[0.05]\n", "one length"),
    "random without samples": ("mode = 'random'\n[[axes]]\nkey='object.mass'\nstart=1.0\n"
                               "stop=2.0\n", "samples: missing"),
    "value of wrong kind": ("[[axes]]\nkey='arms.arm1.grasp.point'\nvalues=[1.0]\n",
                            "axes[0].values[0]: 1.0 does not fit"),
    "values and range": ("[[axes]]\nkey='object.mass'\nvalues=[1.0]\nstart=1.0\n",
                         "give either values or start, stop"),
    "same point twice": ("[[axes]]\nkey='object.mass'\nvalues=[1.0, 1]\n", "same point"),
    "overlapping axes": ("[[axes]]\nkey='arms.*.torque_limit'\nvalues=[1.0]\n"
                         "[[axes]]\nkey='arms.arm1.torque_limit'\nvalues=[1.0]\n",
                         "sets the same scenario key"),
    "negative rate": ("rate = -5.0\n[[axes]]\nkey='object.mass'\nvalues=[1.0]\n",
                      "rate: must be a finite number > 0"),
}


@pytest.mark.parametrize("case", BAD_SWEEPS, ids=list(BAD_SWEEPS))
def test_bad_sweep_files_are_one_line_errors_and_exit_2(case, tmp_path, capsys):
    body, says = BAD_SWEEPS[case]
    path = sweep_file(tmp_path, PAPER, body)
    with pytest.raises(ScenarioError, match=None) as e:
        load_sweep(path)
    assert says in str(e.value) and str(path) in str(e.value)
    assert main(["sweep", str(path), "--out", str(tmp_path / "o"), "--workers", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"allocator: error: {e.value}"]
    assert not (tmp_path / "o").exists()  # nothing written


def test_missing_files_are_one_line_errors(tmp_path, capsys):
    assert main(["sweep", str(tmp_path / "none.toml"), "--workers", "0"]) == 2
    assert "file not found" in capsys.readouterr().err
    p = tmp_path / "s.toml"
    p.write_text('scenario = "nowhere.toml"\n[[axes]]\nkey="object.mass"\nvalues=[1.0]\n')
    assert main(["sweep", str(p), "--workers", "0"]) == 2
    assert capsys.readouterr().err.startswith(f"allocator: error: {p}: scenario: file not found")


# -- one point ---------------------------------------------------------------------------

def test_a_point_is_the_study_of_the_scenario_file_with_its_values(short, tmp_path):
    spec = load_sweep(sweep_file(tmp_path, short, """
metrics = ["K0", "K1", "lambda_opt"]
rate = 5.0
[[axes]]
key = "object.mass"
values = [1.5]
[[axes]]
key = "arms.arm4.grasp.point[0]"
values = [0.03]
"""))
    row = evaluate_point(spec, spec.points[0])
    data = tomllib.loads(short.read_text())
    data["object"]["mass"] = 1.5
    data["arms"][3]["grasp"]["point"][0] = 0.03
    f = tmp_path / "by_hand.toml"
    f.write_text(tomli_w.dumps(data))
    want = run_study(load_scenario(f), rate=5.0).summary()
    assert row["status"] == "ok", row["error"]
    for m in ("K0", "K1", "lambda_opt"):
        assert row[f"{m}_min"] == want[m]["min"]
        assert row[f"{m}_mean"] == want[m]["mean"]
        assert row[f"{m}_t_at_min"] == want[m]["t_at_min"]
    base = run_study(load_scenario(short), rate=5.0).summary()
    assert row["K1_min"] != base["K1"]["min"]  # the values really were applied


# -- in-process: bad points, outputs, resume ---------------------------------------------

def test_bad_points_are_recorded_and_the_sweep_goes_on(short, tmp_path):
    spec = load_sweep(sweep_file(tmp_path, short, GOOD_AND_BAD))
    res = run_sweep(spec, tmp_path / "out", workers=0)
    t = read_table(tmp_path / "out")
    assert t.column_names == columns(spec) == [
        "point", "object.mass", "arms.arm2.torque_limit",
        "K1_min", "K1_mean", "K1_t_at_min", "K1_infeasible", "lambda_opt_min",
        "lambda_opt_mean", "lambda_opt_t_at_min", "lambda_opt_infeasible", "status",
        "reason", "error", "seconds"]
    rows = t.to_pylist()
    by = {(r["object.mass"], r["arms.arm2.torque_limit"]): r for r in rows}
    assert [r["point"] for r in rows] == [p.id for p in spec.points]
    for m in (-1.0,):
        for tl in (0.2, 1.0):
            assert by[m, tl]["status"] == "ScenarioError"
            assert "object.mass: must be > 0, got -1.0" in by[m, tl]["error"]
            assert np.isnan(by[m, tl]["K1_min"])
    for m in (1.0, 2.0):  # arm 2 cannot move itself: K1 infeasible there, λ* computed
        assert by[m, 0.2]["status"] == "ok"
        assert "warning: arm 'arm2' cannot move itself" in by[m, 0.2]["error"]
        assert np.isnan(by[m, 0.2]["K1_min"]) and np.isfinite(by[m, 0.2]["lambda_opt_min"])
        assert by[m, 1.0]["status"] == "ok" and by[m, 1.0]["error"] == ""
        assert by[m, 1.0]["lambda_opt_min"] >= by[m, 1.0]["K1_min"] > 0  # λ* ≥ K1 (P4 ⊇ P1)
    assert by[1.0, 1.0]["K1_min"] > by[2.0, 1.0]["K1_min"]  # lighter: more capability
    assert res.counts == {"ok": 4, "ScenarioError": 2}
    import json

    js = json.loads((tmp_path / "out" / "sweep.json").read_text())
    assert js["counts"] == res.counts
    assert js["metrics"]["K1"]["best"]["values"] == {"object.mass": 1.0,
                                                    "arms.arm2.torque_limit": 1.0}
    worst = js["metrics"]["K1"]["worst"]  # infeasible somewhere ranks below every minimum
    assert worst["values"]["arms.arm2.torque_limit"] == 0.2
    assert worst["min"] is None and worst["infeasible_samples"] > 0
    assert worst["infeasible_samples"] == max(by[m, 0.2]["K1_infeasible"] for m in (1.0, 2.0))
    assert js["metrics"]["K1"]["infeasible_points"] == 2
    assert "K1: infeasible at" in worst["reason"] and "cannot move itself" in worst["reason"]
    assert js["definition"]["axes"][0]["values"] == [1.0, -1.0, 2.0]
    assert (tmp_path / "out" / "sweep.png").stat().st_size > 5000
    assert not list((tmp_path / "out").glob(".*.part"))


def test_plots_for_one_and_three_axes(short, tmp_path):
    one = load_sweep(sweep_file(tmp_path, short, 'metrics=["K1"]\nrate=5.0\n[[axes]]\n'
                                'key="object.mass"\nvalues=[1.0, 2.0, 3.0]\n'))
    run_sweep(one, tmp_path / "one", workers=0)
    three = load_sweep(sweep_file(tmp_path, short, """
metrics = ["K0"]
rate = 5.0
[[axes]]
key = "object.mass"
values = [1.0, 2.0]
[[axes]]
key = "trajectory.radius"
values = [0.04, 0.05]
[[axes]]
key = "arms.*.torque_limit"
values = [0.9, 1.1]
""", "three.toml"))
    run_sweep(three, tmp_path / "three", workers=0)
    rnd = load_sweep(sweep_file(tmp_path, short, """
metrics = ["K1"]
rate = 5.0
mode = "random"
samples = 6
[[axes]]
key = "object.mass"
start = 1.0
stop = 3.0
[[axes]]
key = "arms.*.torque_limit"
start = 0.9
stop = 1.3
""", "rnd.toml"))
    res = run_sweep(rnd, tmp_path / "rnd", workers=0)
    assert res.counts == {"ok": 6}
    import json

    d = json.loads((tmp_path / "rnd" / "sweep.json").read_text())["definition"]
    assert d["axes"][0] == {"key": "object.mass", "start": 1.0, "stop": 3.0}
    assert d["seed"] == 0 and d["samples"] == 6
    for d in ("one", "three", "rnd"):
        assert (tmp_path / d / "sweep.png").stat().st_size > 5000


class Interrupt:
    """An evaluator that stops the run (as Ctrl-C would) at the point of index ``at``."""

    def __init__(self, at: int | None, log: list[str]) -> None:
        self.at, self.log = at, log

    def __call__(self, spec, point):
        """The point's row, or KeyboardInterrupt at index ``at``."""
        if point.index == self.at:
            raise KeyboardInterrupt
        self.log.append(point.id)
        return evaluate_point(spec, point)


def test_resume_after_interruption_computes_only_the_missing_points(short, tmp_path):
    body = GOOD_AND_BAD.replace('["K1", "lambda_opt"]', '["K0", "K1"]')
    spec = load_sweep(sweep_file(tmp_path, short, body))
    full = run_sweep(spec, tmp_path / "full", workers=0)
    log: list[str] = []
    with pytest.raises(KeyboardInterrupt):
        run_sweep(spec, tmp_path / "out", workers=0, evaluate=Interrupt(3, log))
    kept = len(list((tmp_path / "out" / "sweep.parts").glob("part-*.parquet")))
    assert kept == 1 and len(log) == 3  # batches of 2: the first is on disk, 3rd point lost
    assert not (tmp_path / "out" / "sweep.parquet").exists()
    log2: list[str] = []
    res = run_sweep(spec, tmp_path / "out", workers=0, resume=True,
                    evaluate=Interrupt(None, log2))
    assert log2 == [p.id for p in spec.points[2:]] and res.computed == 4
    a, b = read_table(tmp_path / "full"), read_table(tmp_path / "out")
    assert same_table(a, b)
    # a fresh run (no --resume) starts again; a resume of another sweep is refused
    log3: list[str] = []
    run_sweep(spec, tmp_path / "out", workers=0, evaluate=Interrupt(None, log3))
    assert len(log3) == 6
    other = load_sweep(sweep_file(tmp_path, short, body.replace("5.0", "4.0"), "o.toml"))
    with pytest.raises(ScenarioError, match="another sweep"):
        run_sweep(other, tmp_path / "out", workers=0, resume=True)
    assert full.counts == res.counts


def test_same_table_tells_tables_apart(short, tmp_path):
    spec = load_sweep(sweep_file(tmp_path, short, 'metrics=["K1"]\nrate=5.0\n[[axes]]\n'
                                 'key="object.mass"\nvalues=[1.0, -1.0]\n'))
    run_sweep(spec, tmp_path / "a", workers=0)
    a = read_table(tmp_path / "a")
    assert same_table(a, a)
    col = a.column("K1_min").to_pylist()
    b = a.set_column(a.column_names.index("K1_min"), "K1_min",
                     __import__("pyarrow").array([col[0] + 1e-15, col[1]]))
    assert not same_table(a, b)


def test_progress_line():
    assert format_progress(120, 3, 1000, 4.0) == \
        "sweep: 120/1000 points, 3 failed, 4.00 points/s, 3m40s left"
    assert format_progress(10, 0, 10, 2.0).endswith("done")


# -- Dask --------------------------------------------------------------------------------

DETERMINISM = """
metrics = ["K0", "K1", "lambda_opt"]
rate = 5.0
batch = 2
[[axes]]
key = "object.mass"
values = [1.0, -1.0, 2.0, 3.0]
[[axes]]
key = "arms.*.torque_limit"
values = [0.9, 1.2]
"""


@pytest.fixture()
def dask_cluster(tmp_path):
    """A real cluster as processes on 127.0.0.1: `dask scheduler` and two `dask worker`s."""
    pytest.importorskip("distributed")
    f = tmp_path / "scheduler.json"
    dask = shutil.which("dask", path=os.path.dirname(sys.executable)) or "dask"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    procs = [subprocess.Popen([dask, "scheduler", "--scheduler-file", str(f), "--host",
                               "127.0.0.1", "--no-dashboard", "--port", "0"], env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        for _ in range(200):
            if f.is_file() and f.stat().st_size:
                break
            time.sleep(0.1)
        for _ in range(2):
            procs.append(subprocess.Popen(
                [dask, "worker", "--scheduler-file", str(f), "--nthreads", "1",
                 "--host", "127.0.0.1", "--no-dashboard"], env=env, cwd=str(tmp_path),
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        from distributed import Client

        with Client(scheduler_file=str(f), timeout="20s") as c:
            c.wait_for_workers(2, timeout=60)
        yield f
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()


@pytest.mark.slow  # Dask processes start in several seconds
def test_same_table_in_process_on_a_local_cluster_and_on_a_real_cluster(short, tmp_path,
                                                                       dask_cluster):
    spec = load_sweep(sweep_file(tmp_path, short, DETERMINISM))
    run_sweep(spec, tmp_path / "inproc", workers=0)
    run_sweep(spec, tmp_path / "local", workers=2)
    assert main(["sweep", str(spec.path), "--out", str(tmp_path / "cluster"),
                 "--scheduler", str(dask_cluster)]) == 0
    ref = read_table(tmp_path / "inproc")
    assert ref.column("status").to_pylist().count("ok") == 6
    for d in ("local", "cluster"):
        assert same_table(read_table(tmp_path / d), ref), d


def die(spec, point):
    """Kill the worker at mass 3 kg always, at mass 2 kg once (a marker file remembers)."""
    mass = point.as_dict()["object.mass"]
    marker = Path(os.environ["SWEEP_TEST_MARKER"])
    if mass == 3.0 or (mass == 2.0 and not marker.exists()):
        if mass == 2.0:
            marker.touch()
        os._exit(1)
    return evaluate_point(spec, point)


@pytest.mark.slow  # Dask processes start in several seconds
def test_a_killed_worker_is_retried_then_recorded(short, tmp_path, monkeypatch):
    import cloudpickle
    import dask
    from distributed import Client, LocalCluster

    monkeypatch.setenv("SWEEP_TEST_MARKER", str(tmp_path / "killed-once"))
    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    spec = load_sweep(sweep_file(tmp_path, short, DETERMINISM.replace("lambda_opt", "K1_uniform")
                                 .replace("batch = 2", "batch = 4")))
    # every task queued on a worker at once: a dying worker takes the scheduler's blame
    # for the tasks behind the killer too, which must not be recorded as killing
    with dask.config.set({"distributed.scheduler.allowed-failures": 1,
                          "distributed.scheduler.worker-saturation": "inf"}), \
            LocalCluster(n_workers=2, threads_per_worker=1, host="127.0.0.1",
                         dashboard_address="127.0.0.1:0") as cluster, Client(cluster) as client:
        res = run_sweep(spec, tmp_path / "out", client=client, evaluate=die)
    by = {(r["object.mass"], r["arms.*.torque_limit"]): r for r in res.rows}
    assert (tmp_path / "killed-once").exists()
    for tl in (0.9, 1.2):
        assert by[3.0, tl]["status"] == "KilledWorker", by[3.0, tl]
        assert by[2.0, tl]["status"] == "ok"  # retried after the first death
        assert by[1.0, tl]["status"] == "ok" and by[-1.0, tl]["status"] == "ScenarioError"
    assert res.counts == {"ok": 4, "ScenarioError": 2, "KilledWorker": 2}
    ref = run_sweep(spec, tmp_path / "ref", workers=0)
    for r, q in zip(res.rows, ref.rows):
        if r["status"] == "ok":
            assert r["K1_min"] == q["K1_min"]


@pytest.mark.slow  # Dask processes start in several seconds
def test_sigterm_keeps_finished_points_and_resume_completes(short, tmp_path):
    body = ('metrics = ["K1"]\nrate = 5.0\nbatch = 1\n[[axes]]\nkey = "object.mass"\n'
            'start = 1.0\nstop = 3.0\nnum = 400\n')
    path = sweep_file(tmp_path, short, body)
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "allocator.cli", "sweep", str(path), "--out", str(out),
           "--workers", "0"]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    p = subprocess.Popen(cmd, env=env, stderr=subprocess.PIPE, text=True)
    parts = out / "sweep.parts"
    for _ in range(300):
        if len(list(parts.glob("part-*.parquet"))) >= 3:
            break
        time.sleep(0.05)
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=30)
    assert p.returncode == 130, err
    assert "rerun with --resume" in err
    kept = len(list(parts.glob("part-*.parquet")))
    assert 3 <= kept < 400 and not (out / "sweep.parquet").exists()
    done = subprocess.run(cmd + ["--resume"], env=env, capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr
    assert f"{400 - kept} computed now" in done.stdout
    t = read_table(out)
    assert t.num_rows == 400 and set(t.column("status").to_pylist()) == {"ok"}


# -- streaming: points made when read, a bounded window of batches ------------------------

def test_points_made_on_demand_are_the_grid_zip_and_random_points(tmp_path):
    """Every access (index, slice, batches) gives the points built all at once."""
    import itertools

    grid = spec_of(tmp_path, "[[axes]]\nkey='object.mass'\nvalues=[1.0, 2.0, 3.0]\n"
                   "[[axes]]\nkey='arms.*.torque_limit'\nvalues=[0.8, 0.9, 1.0, 1.1]\n"
                   "[[axes]]\nkey='trajectory.angular_rate'\nstart=0.5\nstop=2.0\nnum=5\n")
    zipped = spec_of(tmp_path, "mode='zip'\n[[axes]]\nkey='object.mass'\n"
                     "values=[1.0, 2.0, 3.0, 1.0]\n[[axes]]\nkey='arms.*.torque_limit'\n"
                     "values=[0.8, 0.9, 1.0, 1.1]\n")
    rand = spec_of(tmp_path, "mode='random'\nsamples=37\nseed=5\n[[axes]]\n"
                   "key='object.mass'\nstart=1.0\nstop=3.0\n[[axes]]\n"
                   "key='arms.*.torque_limit'\nstart=0.8\nstop=1.4\n")
    draws = np.random.default_rng(5).uniform([1.0, 0.8], [3.0, 1.4], size=(37, 2))
    expected = {
        "grid": list(itertools.product(*(a.values for a in grid.axes))),
        "zip": list(zip(*(a.values for a in zipped.axes))),
        "random": [tuple(float(x) for x in r) for r in draws],
    }
    for spec in (grid, zipped, rand):
        want = expected[spec.mode]
        pts = spec.points
        assert len(pts) == len(want) and [p.index for p in pts] == list(range(len(want)))
        assert [tuple(v for _, v in p.values) for p in pts] == want, spec.mode
        assert [p.id for p in pts] == [point_id(tuple(zip((a.key for a in spec.axes), w)))
                                       for w in want]
        assert [pts[i] for i in range(len(pts))] == list(pts) == list(pts[:])
        assert pts[-1] == list(pts)[-1] and list(pts[5:11]) == list(pts)[5:11]
        assert [p for b in pts.batches(7) for p in b] == list(pts)
        with pytest.raises(IndexError):
            pts[len(pts)]
    dup = "mode='zip'\n[[axes]]\nkey='object.mass'\nvalues=[1.0, 2.0, 1.0, 2.0]\n" \
        "[[axes]]\nkey='arms.*.torque_limit'\nvalues=[0.8, 0.9, 0.8, 0.9]\n"
    with pytest.raises(ScenarioError, match="points 0 and 2 are the same point"):
        spec_of(tmp_path, dup)


def cheap_row(spec, point):
    """A row without a study: K0_min = mass × torque limit (checks order and values)."""
    from allocator.sweep.run import failed_row

    row = failed_row(spec, point, "ok", "")
    v = point.as_dict()
    row.update(K0_min=v["object.mass"] * v["arms.*.torque_limit"], reason="", seconds=0.0)
    return row


class LivePoints:
    """Counts the sweep's `Point` records alive at once (a subclass put in their place)."""

    def __init__(self, monkeypatch) -> None:
        import weakref

        import allocator.sweep.spec as spec_module

        self.live = self.peak = self.made = 0
        counter = self

        class Counted(spec_module.Point):
            def __init__(self, *args, **kwargs) -> None:
                super().__init__(*args, **kwargs)
                counter.live += 1
                counter.made += 1
                counter.peak = max(counter.peak, counter.live)
                weakref.finalize(self, counter.release)

        monkeypatch.setattr(spec_module, "Point", Counted)
        monkeypatch.setattr(spec_module, "CHUNK", 20, raising=False)

    def release(self) -> None:
        """One record fewer (its finalizer)."""
        self.live -= 1


BIG = """
metrics = ["K0"]
batch = 4
[[axes]]
key = "object.mass"
start = 1.0
stop = 3.0
num = 40
[[axes]]
key = "arms.*.torque_limit"
start = 0.8
stop = 1.4
num = 30
"""  # 1,200 points, 300 batches


def check_big_table(spec, res) -> None:
    import itertools

    want = [m * t for m, t in itertools.product(*(a.values for a in spec.axes))]
    t = res.rows.table
    assert t.num_rows == 1200 and res.counts == {"ok": 1200}
    assert t.column("point").to_pylist() == [p.id for p in spec.points]
    assert t.column("K0_min").to_pylist() == want


def test_an_in_process_sweep_holds_a_bounded_number_of_points(tmp_path, monkeypatch):
    live = LivePoints(monkeypatch)
    spec = load_sweep(sweep_file(tmp_path, PAPER, BIG))
    res = run_sweep(spec, tmp_path / "out", workers=0, evaluate=cheap_row)
    assert live.peak <= 2 * 20 + 4, live.peak  # a chunk and a batch, never the 1,200
    assert live.made >= 2 * 1200  # every point made at least twice: the check, the run
    check_big_table(spec, res)


@pytest.mark.slow  # a Dask cluster and 300 tasks: several seconds
def test_a_dask_sweep_keeps_a_bounded_window_of_futures(tmp_path, monkeypatch):
    from distributed import Client, LocalCluster

    live = LivePoints(monkeypatch)
    spec = load_sweep(sweep_file(tmp_path, PAPER, BIG))
    held: list[int] = []
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                      dashboard_address=None) as cluster, Client(cluster) as client:
        submit = client.submit

        def counted(*args, **kwargs):
            fut = submit(*args, **kwargs)
            held.append(len(client.futures))  # futures the client holds, this one too
            return fut

        monkeypatch.setattr(client, "submit", counted)
        res = run_sweep(spec, tmp_path / "out", client=client, evaluate=cheap_row)
    assert len(held) == 300  # one task per batch
    window = 3 * 2  # `run.in_flight(2)`: 3 tasks per worker
    assert max(held) <= window + 3, max(held)  # the window, the spec, releases; not 300
    assert live.peak <= 2 * 20 + (window + 1) * 4, live.peak
    check_big_table(spec, res)


def test_a_point_recorded_killed_is_computed_again_on_resume_and_its_new_row_kept(
        tmp_path, monkeypatch):
    from allocator.sweep.run import KILLED, failed_row

    spec = load_sweep(sweep_file(tmp_path, PAPER, BIG.replace("num = 40", "num = 2")))
    victim = spec.points[13].id

    def dies_once(spec, point):
        return failed_row(spec, point, KILLED, "worker died") if point.id == victim \
            else cheap_row(spec, point)

    first = run_sweep(spec, tmp_path / "out", workers=0, evaluate=dies_once)
    assert first.counts == {"ok": 59, KILLED: 1} and first.rows[13]["status"] == KILLED
    log: list[str] = []

    def logged(spec, point):
        log.append(point.id)
        return cheap_row(spec, point)

    again = run_sweep(spec, tmp_path / "out", workers=0, resume=True, evaluate=logged)
    assert log == [victim] and again.computed == 1
    assert again.counts == {"ok": 60} and again.rows[13]["status"] == "ok"
    check = run_sweep(spec, tmp_path / "ref", workers=0, evaluate=cheap_row)
    assert same_table(again.rows.table, check.rows.table)
    assert same_table(read_table(tmp_path / "out"), read_table(tmp_path / "ref"))


# -- the final files, streamed --------------------------------------------------------------

class Writes:
    """Each write of ``sweep.parquet``: its rows, and Arrow's bytes allocated at that moment."""

    def __init__(self, monkeypatch) -> None:
        import pyarrow as pa
        import pyarrow.parquet as pq

        self.rows: list[int] = []
        self.arrow: list[int] = []
        write = pq.ParquetWriter.write_table

        def spied(writer, table, *args, **kwargs):
            if "sweep.parquet" in str(writer.where) and "sweep.parts" not in str(writer.where):
                self.rows.append(table.num_rows)
                self.arrow.append(pa.total_allocated_bytes())
            return write(writer, table, *args, **kwargs)

        monkeypatch.setattr(pq.ParquetWriter, "write_table", spied)


def test_the_final_table_is_written_a_chunk_at_a_time_never_whole(tmp_path, monkeypatch):
    """Rows per write of sweep.parquet: a chunk at most; Arrow's memory does not grow
    with the table (four times the points: a small part of four times its bytes).
    """
    import pyarrow as pa

    import allocator.sweep.outputs as outputs

    monkeypatch.setattr(outputs, "CHUNK_ROWS", 100, raising=False)
    found = {}
    for n in (30, 120):  # 1,200 and 4,800 points
        writes = Writes(monkeypatch)
        spec = load_sweep(sweep_file(tmp_path, PAPER, BIG.replace("num = 30", f"num = {n}")
                                     .replace("batch = 4", "batch = 25"), f"s{n}.toml"))
        before = pa.total_allocated_bytes()
        res = run_sweep(spec, tmp_path / f"out{n}", workers=0, evaluate=cheap_row)
        whole = read_table(tmp_path / f"out{n}").nbytes  # what a whole table holds
        assert sum(writes.rows) == 40 * n and max(writes.rows) <= 100, writes.rows[:5]
        found[n] = (max(writes.arrow) - before, whole)
        assert len(res.rows) == 40 * n and res.rows[-1]["point"] == spec.points[-1].id
        if n == 30:
            check_big_table(spec, res)  # in the points' order, every value right
    (small, small_whole), (large, large_whole) = found[30], found[120]
    assert large - small < 0.3 * (large_whole - small_whole), found


def test_the_final_table_is_in_order_when_parts_are_scattered_and_stored_twice(
        tmp_path, monkeypatch):
    """Parts in any order, a point in two parts (the later wins), chunks across parts."""
    import allocator.sweep.outputs as outputs
    from allocator.sweep.run import PartStore

    monkeypatch.setattr(outputs, "CHUNK_ROWS", 7, raising=False)
    spec = load_sweep(sweep_file(tmp_path, PAPER, BIG.replace("num = 40", "num = 3")))  # 90
    store = PartStore(tmp_path / "out", spec, resume=False)
    rng = np.random.default_rng(3)
    order = rng.permutation(len(spec.points))
    for chunk in np.array_split(order, 13):  # parts of scattered points
        pts = [spec.points[int(i)] for i in chunk]
        store.write(pts, [cheap_row(spec, p) | {"K0_mean": -1.0} for p in pts])
    again = sorted(int(i) for i in rng.choice(len(spec.points), 11, replace=False))
    pts = [spec.points[i] for i in again]
    store.write(pts, [cheap_row(spec, p) | {"K0_mean": float(p.index)} for p in pts])
    got = [t for t in store.ordered()]
    assert max(t.num_rows for t in got) <= 7
    import pyarrow as pa

    table = pa.concat_tables(got)
    assert table.column("point").to_pylist() == [p.id for p in spec.points]
    want = [float(i) if i in again else -1.0 for i in range(len(spec.points))]
    assert table.column("K0_mean").to_pylist() == want
    assert same_table(store.table(), table)  # the whole table, for a caller that wants it


def test_sweep_json_best_and_worst_streamed_equal_an_exhaustive_ranking(tmp_path, monkeypatch):
    """Chunks of 3 rows against a sort of every row by the rule of `outputs` (ties: earlier)."""
    import allocator.sweep.outputs as outputs
    from allocator.sweep.outputs import summary
    from allocator.sweep.run import failed_row

    sp = load_sweep(sweep_file(tmp_path, PAPER, 'metrics = ["K1", "K0"]\n[[axes]]\n'
                               'key = "object.mass"\nstart = 1.0\nstop = 2.0\nnum = 40\n'))
    rng = np.random.default_rng(7)
    rows = []
    for p in sp.points:
        status = str(rng.choice(["ok", "ok", "ok", "ScenarioError"]))
        row = failed_row(sp, p, status, "" if status == "ok" else "bad")
        for m in sp.metrics:
            n_bad = int(rng.choice([0, 0, 0, 1, 2]))
            row[f"{m}_min"] = float(rng.choice([0.5, 0.7, 1.1])) if n_bad == 0 else float("nan")
            row[f"{m}_infeasible"] = n_bad
        rows.append(row)
    for size in (3, 1000):
        monkeypatch.setattr(outputs, "CHUNK_ROWS", size, raising=False)
        got = summary(sp, rows)
        assert got["counts"] == {s: sum(r["status"] == s for r in rows)
                                 for s in dict.fromkeys(r["status"] for r in rows)}
        for m in sp.metrics:
            ok = [(i, r) for i, r in enumerate(rows) if r["status"] == "ok"]

            def rank(item, m=m):  # larger is better
                i, r = item
                v = r[f"{m}_min"]
                return (0.0, v) if np.isfinite(v) else (-1.0 - r[f"{m}_infeasible"], -np.inf)

            best = max(ok, key=lambda it: (rank(it), -it[0]))
            worst = min(ok, key=lambda it: (rank(it), it[0]))
            assert got["metrics"][m]["best"]["point"] == best[1]["point"], (m, size)
            assert got["metrics"][m]["worst"]["point"] == worst[1]["point"], (m, size)
            assert got["metrics"][m]["infeasible_points"] == sum(
                not np.isfinite(r[f"{m}_min"]) for _, r in ok)


def test_the_picture_kept_chunk_by_chunk_is_the_picture_of_the_whole(tmp_path, monkeypatch):
    """Three axes (one of lists): coordinates, labels and panels do not depend on chunks."""
    import allocator.sweep.outputs as outputs

    spec = load_sweep(sweep_file(tmp_path, PAPER, """
metrics = ["K0"]
[[axes]]
key = "object.mass"
values = [1.0, 2.0, 3.0]
[[axes]]
key = "arms.arm1.grasp.point"
values = [[0.0, 0.0, 0.0], [0.01, 0.0, 0.0]]
[[axes]]
key = "arms.*.torque_limit"
values = [0.9, 1.1, 1.3, 1.5]
"""))
    rows = [cheap_row(spec, p) | {"status": "ok" if p.index % 5 else "ValueError"}
            for p in spec.points]
    pics = {}
    for size in (5, 10_000):
        monkeypatch.setattr(outputs, "CHUNK_ROWS", size, raising=False)
        pic = outputs.Picture(spec)
        for chunk in outputs.chunks(spec, rows):
            pic.add(chunk)
        pics[size] = pic
    a, b = pics[5], pics[10_000]
    assert list(a.panels) == [(str(v),) for v in (0.9, 1.1, 1.3, 1.5)] == list(b.panels)
    assert a.labels == b.labels and list(a.labels["arms.arm1.grasp.point"]) == \
        ["[0.0, 0.0, 0.0]", "[0.01, 0.0, 0.0]"]
    for name in ("z", "ok", "panel"):
        assert np.array_equal(np.concatenate(getattr(a, name)),
                              np.concatenate(getattr(b, name)), equal_nan=True)
    panel = np.concatenate(a.panel)
    assert np.array_equal(panel, [i % 4 for i in range(len(spec.points))])  # torque limit
    assert np.array_equal(np.concatenate(a.ok), [p.index % 5 != 0 for p in spec.points])
    x = np.concatenate(a.coords["arms.arm1.grasp.point"])
    assert np.array_equal(x, [(i // 4) % 2 for i in range(len(spec.points))])
    a.draw(tmp_path / "a.png")
    assert (tmp_path / "a.png").stat().st_size > 5000


# -- Dask's logs ----------------------------------------------------------------------------

def test_the_dask_client_keeps_distributed_low_level_logs_short(monkeypatch):
    import dask
    import distributed

    from allocator.sweep.run import LOG_LENGTH, dask_client

    key = "distributed.admin.low-level-log-length"
    seen: list[int] = []

    class Fake:
        def __init__(self, *args, **kwargs) -> None:
            seen.append(dask.config.get(key))

        def __enter__(self):
            return self

        def __exit__(self, *exc) -> None:
            seen.append(dask.config.get(key))

    monkeypatch.setattr(distributed, "LocalCluster", Fake)
    monkeypatch.setattr(distributed, "Client", Fake)
    outside = dask.config.get(key)
    with dask_client(2, None):
        seen.append(dask.config.get(key))  # while the sweep runs: restarted workers too
    assert seen and max(seen) <= LOG_LENGTH < outside, (seen, outside)
    assert dask.config.get(key) == outside


@pytest.mark.slow  # a LocalCluster of processes and 300 tasks: several seconds
def test_a_dask_sweep_leaves_no_batch_of_points_in_the_client_process(tmp_path):
    """The scheduler of a LocalCluster lives here: its logs must not keep the tasks' points."""
    import gc

    from allocator.sweep.run import LOG_LENGTH, dask_client
    from allocator.sweep.spec import Point

    spec = load_sweep(sweep_file(tmp_path, PAPER, BIG))  # 300 tasks of 4 points
    with dask_client(2, None) as client:
        res = run_sweep(spec, tmp_path / "out", client=client, evaluate=cheap_row)
        gc.collect()
        alive = sum(isinstance(o, Point) for o in gc.get_objects())
    assert alive <= 4 * LOG_LENGTH * 3, alive  # a few logged messages per stream, not 1,200
    check_big_table(spec, res)


# -- unbounded points and the direction of each metric ----------------------------------

STILL_AXES = """
metrics = ["K0", "lambda_opt", "u_opt"]
rate = 5.0
[[axes]]
key = "gravity"
values = [[0.0, 0.0, 0.0], [0.0, 0.0, -9.8067]]
[[axes]]
key = "trajectory.angular_rate"
values = [0.0, 1.2566370614359172]
"""  # zero gravity, at rest: the object needs no wrench, every capability is +inf


def test_an_unbounded_point_is_the_best_and_u_star_is_judged_by_its_largest_value(
        short, tmp_path):
    import json

    spec = load_sweep(sweep_file(tmp_path, short, STILL_AXES))
    assert columns(spec)[3:7] == ["K0_min", "K0_mean", "K0_t_at_min", "K0_infeasible"]
    assert columns(spec)[11:15] == ["u_opt_max", "u_opt_mean", "u_opt_t_at_max",
                                    "u_opt_infeasible"]
    run_sweep(spec, tmp_path / "out", workers=0)
    rows = read_table(tmp_path / "out").to_pylist()
    by = {(r["gravity"][2], r["trajectory.angular_rate"]): r for r in rows}
    still = by[0.0, 0.0]
    for m in ("K0", "lambda_opt"):  # +inf at every sample: a value, not infeasible
        assert still[f"{m}_min"] == np.inf and still[f"{m}_infeasible"] == 0
        assert f"{m}: unbounded at 6 of 6 samples" in still["reason"]
    for key, r in by.items():  # each row is the study of its scenario
        want = run_study(_scenario_with(short, key), rate=5.0)
        u = want.columns["u_opt"]
        assert r["u_opt_max"] == pytest.approx(u.max(), abs=1e-12)
        # the first sample within 1e-9 (relative) of the largest: at a still point every
        # sample holds the same u* to a solver's rounding, and the first one is named
        tie = u >= u.max() - 1e-9 * max(1.0, abs(u.max()))
        assert r["u_opt_t_at_max"] == want.t[np.flatnonzero(tie)[0]]
        if key != (0.0, 0.0):
            assert r["lambda_opt_min"] == pytest.approx(want.columns["lambda_opt"].min(),
                                                        rel=1e-12)
    js = json.loads((tmp_path / "out" / "sweep.json").read_text())["metrics"]
    for m in ("K0", "lambda_opt"):
        assert js[m]["best"]["values"] == {"gravity": [0.0, 0.0, 0.0],
                                           "trajectory.angular_rate": 0.0}
        assert js[m]["infeasible_points"] == 0
        assert js[m]["worst"]["values"]["gravity"] == [0.0, 0.0, -9.8067]
    worst_u = max(by.values(), key=lambda r: r["u_opt_max"])
    best_u = min(by.values(), key=lambda r: r["u_opt_max"])
    assert js["u_opt"]["worst"]["point"] == worst_u["point"]
    assert js["u_opt"]["best"]["point"] == best_u["point"]
    assert js["u_opt"]["worst"]["max"] == worst_u["u_opt_max"]


def _scenario_with(path: Path, key: tuple[float, float]):
    from allocator.scene.keys import edit_scenario

    g, w = key
    return edit_scenario(path, [f"gravity=[0, 0, {g}]", f"trajectory.angular_rate={w}"])
