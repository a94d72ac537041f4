"""Running a sweep: one study per point, in batches, in-process or on Dask.

Every point is a row: ``point`` (its id), one column per axis, for each metric its
value at its worst sample (``<metric>_min``; ``<metric>_max`` for u*), ``<metric>_mean``
(over the samples where it is finite, as in the study's ``summary.json``), the time of
the worst sample and the number of infeasible ones (`allocator.sweep.outputs`), then
``status``, ``reason``, ``error`` and ``seconds``. A point that raises records the
exception's class name as its status and its message as ``error``; the sweep goes on.

Finished batches go to a part store (``DIR/sweep.parts/``, one Parquet file per batch,
each written atomically) as they come back, so an interrupted sweep keeps them and
``resume=True`` computes only the missing points. The table is always put in the
points' order (each part keeps its points' positions), so it does not depend on the
order in which batches finish.

The client streams: points are made a batch at a time as they are submitted
(`allocator.sweep.spec.Points`), at most `in_flight` batches are out at once, and
what it keeps per point is two booleans while it runs, then, to write the files, the
part and row of each point's row and the few numbers the picture draws
(`PartStore.ordered`, `allocator.sweep.outputs.write_streamed`). Dask's own logs of
recent messages are kept short (`dask_client`). Its memory is flat in the number of
points.
"""

from __future__ import annotations

import dataclasses
import math
import os
import shutil
import sys
import time
import warnings
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np

from ..errors import AllocatorError, ScenarioError, SelfSupportWarning
from ..sample import first_maximum
from .outputs import Rows, nan_reason, worst_stat
from .spec import Point, SweepSpec, point_scenario_data

Row = dict[str, Any]
Evaluate = Callable[[SweepSpec, Point], Row]
KILLED = "KilledWorker"  # status of a point whose worker died on every try
PARTS = "sweep.parts"
MAX_BATCH = 64  # points per task at most, when the sweep file does not say
IN_FLIGHT = 3  # tasks per worker submitted and not yet stored, at most (see `in_flight`)
SCHEDULER_TIMEOUT = "10s"  # to reach a running scheduler
LOG_LENGTH = 16  # Dask's low-level logs kept per connection, at most (see `dask_client`)


@dataclass(frozen=True)
class SweepResult:
    """A finished sweep: its rows in the points' order, the counts and the files."""

    spec: SweepSpec
    rows: Sequence[Row] = field(repr=False)  # read from sweep.parquet when asked (`outputs.Rows`)
    counts: dict[str, int]
    computed: int  # points computed by this run (the rest came from the part store)
    files: tuple[Path, ...] = ()


def study_point(scenario: Any, rate: float | None, metrics: tuple[str, ...]) -> Any:
    """The study of one point: `allocator.study.run_study` of the requested metrics only.

    Only the requested metrics, the methods they need and their certificates are
    computed (`allocator.study.study_plan`). The arm states come from the worker's
    caches (`allocator.arms.cache`): a point that changes only the object, the limits
    or nothing the arms read reuses them.
    """
    from ..arms.cache import cached_samples
    from ..study import run_study

    samples = cached_samples(scenario, rate)
    return run_study(scenario, rate=rate, samples=samples, metrics=metrics)


def _one_line(e: BaseException) -> str:
    return " ".join(str(e).split()) or type(e).__name__


def evaluate_point(spec: SweepSpec, point: Point) -> Row:
    """Load the point's scenario (same loader and checks as a file), study it, summarise.

    Any exception becomes the row's ``status`` (its class name) and ``error``.
    """
    from ..scene.scenario import parse_scenario

    start = time.perf_counter()
    row = failed_row(spec, point, "", "")
    try:
        scenario = parse_scenario(point_scenario_data(spec, point), base_dir=spec.base_dir,
                                  path=spec.scenario_path)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            result = study_point(scenario, spec.rate, spec.metrics)
        summary = result.summary()
        reasons = []
        for m in spec.metrics:
            s = summary.get(m, {})
            v = result.columns.get(m)
            if v is None:
                raise AllocatorError(f"the study of this point has no metric '{m}'")
            w = worst_stat(m)
            x = s.get("mean")
            row[f"{m}_mean"] = float("nan") if x is None else float(x)
            nan = np.isnan(v)
            row[f"{m}_infeasible"] = int(nan.sum())
            if nan.any():  # infeasible somewhere: no worst value; its time is the first such
                row[f"{m}_{w}"] = float("nan")
                row[f"{m}_t_at_{w}"] = float(result.t[int(np.argmax(nan))])
            elif s.get(w) is not None:  # the study's statistic over the finite samples
                row[f"{m}_{w}"] = float(s[w])
                if w == "min":  # the summary's own time (`first_minimum`)
                    row[f"{m}_t_at_{w}"] = float(s["t_at_min"])
                else:
                    k = first_maximum(np.where(np.isfinite(v), v, np.nan))
                    assert k is not None
                    row[f"{m}_t_at_{w}"] = float(result.t[k])
            else:  # ±inf at every sample (+inf: nothing limits the load)
                row[f"{m}_{w}"] = float(v[0])
                row[f"{m}_t_at_{w}"] = float(result.t[0])
            if not np.isfinite(v).all():
                reasons.append(nan_reason(m, v, result.t, result.samples))
        hit = (result.clearance or {}).get("first_collision")
        if hit:  # the team cannot follow the path there: nothing is certified
            reasons.append(f"collision: {hit['pair']} at t = {hit['t']:.4g} s "
                           f"({result.clearance['collisions']} samples)")
        reasons += [f"joint speed: {line}" for line in (result.joint_speed or {}).get(
            "lines", [])]
        row["status"] = "ok"
        row["reason"] = "; ".join(reasons)
        row["error"] = " ".join(f"warning: {_one_line(Exception(str(w.message)))}"
                                for w in caught if issubclass(w.category, SelfSupportWarning))
    except Exception as e:  # noqa: BLE001 - every failure of a point is a recorded result
        row["status"], row["error"] = type(e).__name__, _one_line(e)
        row["reason"] = f"not computed ({row['status']}): {row['error']}"
    row["seconds"] = time.perf_counter() - start
    return row


def run_batch(spec: SweepSpec, points: list[Point], evaluate: Evaluate | None = None
              ) -> list[Row]:
    """Every point of a batch (one Dask task), in order."""
    evaluate = evaluate or evaluate_point
    return [evaluate(spec, p) for p in points]


def failed_row(spec: SweepSpec, point: Point, status: str, error: str) -> Row:
    """The row of a point that never returned (its worker died)."""
    nan = float("nan")
    row: Row = {"point": point.id, **point.as_dict()}
    for m in spec.metrics:
        w = worst_stat(m)
        row[f"{m}_{w}"] = row[f"{m}_mean"] = row[f"{m}_t_at_{w}"] = nan
        row[f"{m}_infeasible"] = None
    row.update(status=status, reason=f"not computed ({status}): {error}" if status else "",
               error=error, seconds=nan)
    return row


class PartStore:
    """Finished rows on disk: ``DIR/sweep.parts/part-*.parquet`` and the sweep's fingerprint.

    A fresh run empties the store; ``resume=True`` keeps it if its fingerprint is the
    sweep's, and refuses it (`ScenarioError`) if it belongs to another sweep.
    """

    def __init__(self, out: str | Path, spec: SweepSpec, resume: bool) -> None:
        from ..report.files import ensure_dir, write_text

        self.dir, self.spec = Path(out) / PARTS, spec
        stamp = self.dir / "fingerprint"
        if resume and stamp.is_file():
            found = stamp.read_text(encoding="utf-8").strip()
            if found != spec.fingerprint():
                raise ScenarioError(spec.path, "--resume", f"{self.dir} holds the points of "
                                    "another sweep (scenario, metrics, rate or points differ); "
                                    "run without --resume to start again")
        elif self.dir.exists():
            shutil.rmtree(self.dir)
        ensure_dir(self.dir)
        write_text(stamp, spec.fingerprint() + "\n")
        self._n = len(list(self.dir.glob("part-*.parquet")))

    def columns(self) -> list[str]:
        """A part's columns: the point's position in the sweep (``index``), then the table's."""
        from .outputs import columns

        return ["index", *columns(self.spec)]

    def parts(self) -> Iterator[Any]:
        """Each stored part as a `pyarrow.Table`, in file order.

        A part that cannot be read as this sweep's table (truncated, corrupt, another
        layout, an index outside the sweep) is set aside as ``*.parquet.bad`` with a
        warning: its points are computed again.
        """
        for _, table in self._parts():
            yield table

    def _parts(self) -> Iterator[tuple[Path, Any]]:
        """(file, table) of each readable part, in file order (see `parts`)."""
        import pyarrow as pa
        import pyarrow.compute as pc
        import pyarrow.parquet as pq

        every = self.columns()
        n = len(self.spec.points)
        for f in sorted(self.dir.glob("part-*.parquet")):
            try:
                with pq.ParquetFile(f) as pf:
                    found = pf.schema_arrow.names
                    if found != every:
                        raise ValueError(f"its columns are {found}, not {every}")
                    table = pf.read(use_threads=False)
                idx = table.column("index")
                if table.num_rows:
                    lo, hi = (x.as_py() for x in pc.min_max(idx).values())
                    if lo is None or lo < 0 or hi >= n:
                        raise ValueError(f"its points are not among the sweep's {n}")
            except (pa.ArrowException, OSError, ValueError) as e:
                f.replace(f.with_name(f.name + ".bad"))
                warnings.warn(f"sweep: {f} cannot be read ({_one_line(e)}); set aside as "
                              f"{f.name}.bad, its points are computed again", stacklevel=4)
                continue
            yield f, table

    def done(self) -> tuple[np.ndarray, np.ndarray]:
        """Per point of the sweep: stored (and not `KILLED`), and stored as not ``ok``.

        A point stored twice counts by its last row (a later run recomputed it). Two
        booleans per point, read a part at a time.
        """
        import pyarrow.compute as pc

        n = len(self.spec.points)
        done, bad = np.zeros(n, dtype=bool), np.zeros(n, dtype=bool)
        for t in self.parts():  # whole parts: one that cannot be read is set aside now
            idx = t.column("index").to_numpy()
            done[idx] = pc.not_equal(t.column("status"), KILLED).to_numpy(zero_copy_only=False)
            bad[idx] = pc.not_equal(t.column("status"), "ok").to_numpy(zero_copy_only=False)
        return done, bad & done

    def ordered(self) -> Iterator[Any]:
        """Every point's stored row, in the points' order, as Arrow tables of a few rows.

        A first pass reads the parts one at a time (each checked as in `parts`) and
        keeps, per point, the part and row of its last stored row (a point stored twice
        gives its last row; 8 bytes per point); a point with none raises
        `AllocatorError` before anything is yielded.
        Then the rows go out `outputs.CHUNK_ROWS` at a time, each chunk taken from the
        few parts that hold it: no table of the whole sweep, in Arrow or in Python.
        """
        files: list[Path] = []
        n = len(self.spec.points)
        part = np.full(n, -1, dtype=np.int32)
        row = np.zeros(n, dtype=np.int32)
        for f, t in self._parts():
            idx = t.column("index").to_numpy()
            part[idx], row[idx] = len(files), np.arange(idx.size, dtype=np.int32)
            files.append(f)
        missing = np.flatnonzero(part < 0)
        if missing.size:
            raise AllocatorError(f"sweep: {missing.size} points are missing from "
                                 f"{self.dir} (first: {self.spec.points[int(missing[0])].id})")
        return self._chunks(files, part, row)

    def table(self) -> Any:
        """Every point's stored row, in the points' order, as one `pyarrow.Table`.

        The whole sweep in memory, for a caller that wants it so; `run_sweep` writes
        its files from `ordered` instead.
        """
        import pyarrow as pa

        from .outputs import schema

        return pa.Table.from_batches([b for t in self.ordered() for b in t.to_batches()],
                                     schema=schema(self.spec))

    def _chunks(self, files: list[Path], part: np.ndarray, row: np.ndarray) -> Iterator[Any]:
        import pyarrow as pa
        import pyarrow.parquet as pq

        from .outputs import CHUNK_ROWS

        cache: dict[int, Any] = {}  # the parts of the last chunk: a part may span two
        for start in range(0, part.size, CHUNK_ROWS):
            p, r = part[start:start + CHUNK_ROWS], row[start:start + CHUNK_ROWS]
            order = np.argsort(p, kind="stable")  # this chunk's rows grouped by part
            used, first = np.unique(p[order], return_index=True)
            tables = {int(u): cache[int(u)] if int(u) in cache else pq.read_table(
                files[int(u)], use_threads=False).drop_columns(["index"]) for u in used}
            pieces = [tables[int(u)].take(pa.array(r[order[a:b]]))
                      for u, a, b in zip(used, first, [*first[1:], order.size])]
            cache = tables
            yield pa.concat_tables(pieces).take(pa.array(np.argsort(order)))

    def write(self, points: Sequence[Point], rows: list[Row]) -> None:
        """Store one batch's rows, ``rows[k]`` of ``points[k]`` (atomically: whole or absent)."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        from ..report.files import atomic_path
        from .outputs import to_arrow

        if not rows:
            return
        if len(rows) != len(points) or any(r["point"] != p.id for r, p in zip(rows, points)):
            raise AllocatorError("sweep: a batch's rows are not its points' rows")
        table = to_arrow(self.spec, rows).add_column(
            0, "index", pa.array([p.index for p in points], pa.int64()))
        path = self.dir / f"part-{self._n:06d}-{os.getpid()}.parquet"
        self._n += 1
        with atomic_path(path) as tmp:
            pq.write_table(table, tmp)


def format_progress(done: int, failed: int, total: int, rate: float) -> str:
    """``sweep: 120/1000 points, 3 failed, 4.1 points/s, 3m35s left``."""
    if rate > 0 and done < total:
        left = (total - done) / rate  # [s]
        eta = f"{int(left // 60)}m{int(left % 60):02d}s left"
    else:
        eta = "done" if done >= total else "time left unknown"
    return f"sweep: {done}/{total} points, {failed} failed, {rate:.2f} points/s, {eta}"


class Progress:
    """Points done, failed, rate and time left on ``stream`` (rewritten in place on a TTY)."""

    def __init__(self, total: int, done: int, failed: int, enabled: bool,
                 stream: IO[str] | None = None, every: float = 10.0) -> None:
        self.total, self.done, self.failed = total, done, failed
        self.enabled, self.stream = enabled, stream or sys.stderr
        self.start, self.start_done = time.perf_counter(), done
        self.every, self.last = every, -math.inf
        try:
            self.tty = self.stream.isatty()
        except (AttributeError, ValueError):
            self.tty = False

    def update(self, rows: list[Row]) -> None:
        """Count a finished batch and redraw (a TTY at most 5×/s, a pipe every ``every`` s)."""
        self.done += len(rows)
        self.failed += sum(r["status"] != "ok" for r in rows)
        now = time.perf_counter()
        if self.enabled and (now - self.last >= (0.2 if self.tty else self.every)
                             or self.done >= self.total):
            self.last = now
            rate = (self.done - self.start_done) / max(now - self.start, 1e-9)
            line = format_progress(self.done, self.failed, self.total, rate)
            end = "\n" if not self.tty or self.done >= self.total else ""
            print(("\r\x1b[K" if self.tty else "") + line, end=end, file=self.stream,
                  flush=True)


def batch_size(spec: SweepSpec, n_todo: int, n_workers: int) -> int:
    """The sweep file's ``batch``, else about four tasks per worker, at most `MAX_BATCH`."""
    if spec.batch:
        return spec.batch
    return max(1, min(MAX_BATCH, math.ceil(n_todo / (4 * max(n_workers, 1)))))


def scheduler_address(scheduler: str) -> str:
    """The address of ``--scheduler`` (an address, or a scheduler file), checked.

    Raises `ScenarioError` (key ``--scheduler``) with one line for an empty value, a
    directory, a file that is not a scheduler file, or an unknown address scheme.
    """
    import json

    from distributed.comm.registry import backends

    def fail(why: str) -> ScenarioError:
        return ScenarioError("", "--scheduler", why)

    text = scheduler.strip()
    if not text:
        raise fail("is empty: give a scheduler address (tcp://HOST:PORT) or a scheduler file "
                   "(dask scheduler --scheduler-file FILE)")
    path = Path(text)
    if "://" not in text and path.exists():
        if not path.is_file():
            raise fail(f"{text} is a directory, not a scheduler file")
        try:
            data = json.loads(path.read_bytes().decode("utf-8-sig"))
        except (OSError, UnicodeDecodeError, ValueError) as e:
            raise fail(f"{text} is not a Dask scheduler file (JSON written by "
                       f"'dask scheduler --scheduler-file'): {_one_line(e)}") from None
        if not isinstance(data, dict) or not isinstance(data.get("address"), str):
            raise fail(f"{text} is not a Dask scheduler file: it has no \"address\" (the "
                       "file 'dask scheduler --scheduler-file' writes)")
        text = data["address"]
    elif "://" not in text and (text.endswith(".json") or "/" in text):
        raise fail(f"no scheduler file {text}; give tcp://HOST:PORT or an existing file")
    scheme, sep, rest = text.partition("://")
    if sep and scheme not in backends:
        raise fail(f"unknown scheme '{scheme}://' in {text}; schemes are "
                   f"{', '.join(s + '://' for s in sorted(backends))}")
    host, colon, port = (rest if sep else text).rpartition(":")
    if scheme in ("tcp", "tls", "ws", "wss", text) and (not colon or not host or
                                                        not port.isdigit()):
        raise fail(f"'{text}' is not an address: give tcp://HOST:PORT")
    return text if sep else f"tcp://{text}"


@contextmanager
def dask_client(workers: int | None, scheduler: str | None) -> Iterator[Any]:
    """A Dask client: on ``scheduler`` (address or scheduler file) or a new LocalCluster.

    Distributed keeps, per connection and for the scheduler's transitions and events,
    the last ``distributed.admin.low-level-log-length`` messages (1,000 by default) for
    debugging. A sweep's messages carry its points (a task's batch), so those logs
    would hold ~1,000 tasks' points per worker, in this process (the client's stream
    and a LocalCluster's scheduler) and in each worker: memory that grows with the
    sweep up to a few hundred MB. While the client lives (workers restarted by their
    nanny included), the length is at most `LOG_LENGTH`.
    """
    import dask
    from distributed import Client, LocalCluster

    key = "distributed.admin.low-level-log-length"
    with dask.config.set({key: min(int(dask.config.get(key, LOG_LENGTH)), LOG_LENGTH)}):
        if scheduler is not None:
            address = scheduler_address(scheduler)
            try:
                client = Client(address, timeout=SCHEDULER_TIMEOUT)
            except (OSError, TimeoutError, ValueError) as e:
                raise AllocatorError(f"cannot reach the Dask scheduler at {address} "
                                     f"(--scheduler {scheduler}): {_one_line(e)}") from e
            with client:
                yield client
            return
        n = workers or os.cpu_count() or 1
        # everything on the loopback interface; the scheduler's HTTP port is any free one
        with LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                          dashboard_address="127.0.0.1:0") as cluster, \
                Client(cluster) as client:
            yield client


def _n_workers(client: Any) -> int:
    return max(1, len(client.scheduler_info().get("workers", {})))


def run_sweep(spec: SweepSpec, out: str | Path, workers: int | None = None,
              scheduler: str | None = None, resume: bool = False, progress: bool = False,
              evaluate: Evaluate | None = None, client: Any = None) -> SweepResult:
    """Every point of ``spec``; the table and figure written to ``out``.

    Args:
        spec: the loaded sweep (`allocator.sweep.load_sweep`).
        out: output directory: ``sweep.parquet``, ``sweep.json``, ``sweep.png`` and
            the part store ``sweep.parts/``.
        workers: 0 runs in-process without Dask; None (default) starts a LocalCluster
            with one worker process per core on 127.0.0.1; N starts one with N.
        scheduler: a running Dask scheduler (``tcp://host:port`` or a scheduler file);
            overrides ``workers``.
        resume: keep the points already in the part store and compute the rest.
        progress: report points done, failed, rate and time left on stderr.
        evaluate: the function of one point (default `evaluate_point`); it must be
            importable by the workers.
        client: an existing `distributed.Client` to use (overrides both above); its
            logs are as it was made with (`dask_client` makes one that keeps them short).

    Returns:
        The rows in the points' order, counts by status, and the files written.
    """
    from contextlib import ExitStack

    from .outputs import write_streamed

    with ExitStack() as stack:
        if client is None and (workers != 0 or scheduler is not None):  # before touching DIR
            client = stack.enter_context(dask_client(workers, scheduler))
        store = PartStore(out, spec, resume)
        done, failed = store.done()
        n_todo = len(spec.points) - int(done.sum())
        bar = Progress(len(spec.points), int(done.sum()), int(failed.sum()), progress)
        if n_todo and client is not None:
            size = batch_size(spec, n_todo, _n_workers(client))
            _on_dask(client, spec, todo_batches(spec, done, size), store, bar, evaluate)
        elif n_todo:
            for points in todo_batches(spec, done, batch_size(spec, n_todo, 1)):
                rows = run_batch(spec, points, evaluate)
                store.write(points, rows)
                bar.update(rows)
        del done, failed
    files, content = write_streamed(spec, store.ordered(), out)  # a chunk of rows at a time
    return SweepResult(spec=spec, rows=Rows(Path(out) / "sweep.parquet"),
                       counts=content["counts"], computed=n_todo, files=tuple(files))


def todo_batches(spec: SweepSpec, done: np.ndarray, size: int) -> Iterator[list[Point]]:
    """The points not ``done``, in order, ``size`` at a time, made as they are asked for."""
    batch: list[Point] = []
    for p in spec.points:
        if not done[p.index]:
            batch.append(p)
            if len(batch) == size:
                yield batch
                batch = []
    if batch:
        yield batch


def in_flight(n_workers: int) -> int:
    """Tasks submitted and not yet stored at most: `IN_FLIGHT` per worker (and 4 or more)."""
    return max(4, IN_FLIGHT * n_workers)


def _on_dask(client: Any, spec: SweepSpec, batches: Iterator[list[Point]], store: PartStore,
             bar: Progress, evaluate: Evaluate | None) -> None:
    """Submit the batches, at most `in_flight` at a time, store each as it finishes.

    A window slides over ``batches``: each stored batch lets the next one in, so the
    client holds a bounded number of futures and points whatever the sweep's size. A
    batch whose worker died is split into one task per point (to find the point that
    kills). The scheduler blames every task a dying worker held, the one queued behind
    the killer too, so a point is recorded as killing only once it has killed with
    nothing else in the cluster: a point blamed beside others waits until the cluster is
    empty and runs alone. Workers that die may take the scattered spec with them: from
    the first death on, tasks carry the spec themselves, and a task cancelled for lost
    data is submitted again once.
    """
    import itertools
    import uuid

    from distributed import KilledWorker, as_completed
    from distributed.client import FutureCancelledError

    window = in_flight(_n_workers(client))
    tag = f"{spec.fingerprint()}-{uuid.uuid4().hex[:8]}"  # one run's keys, never reused
    seq = itertools.count()
    live: dict[str, tuple[Any, list[Point], bool, bool]] = {}  # key: (future, points,
    #                                                      resent, alone)
    suspects: list[Point] = []  # blamed for a death beside other tasks: to run alone
    # the spec goes to every worker once, without its points (each task carries its own)
    bare = dataclasses.replace(spec, points=())
    [shared] = client.scatter([bare], broadcast=True)
    state = {"spec": shared}
    ac = as_completed()

    def submit(points: list[Point], resent: bool = False, alone: bool = False) -> None:
        key = f"sweep-{tag}-{points[0].index}-{len(points)}-{next(seq)}"
        fut = client.submit(run_batch, state["spec"], points, evaluate, key=key, pure=False)
        live[fut.key] = (fut, points, resent, alone)
        ac.add(fut)

    def refill() -> None:
        if suspects:  # nothing new until each suspect has run with the cluster empty
            if not live:
                submit([suspects.pop(0)], alone=True)
            return
        while len(live) < window:
            points = next(batches, None)
            if points is None:
                return
            submit(points)

    refill()
    try:
        for fut in ac:
            _, points, resent, alone = live.pop(fut.key)
            try:
                rows = fut.result()
            except KilledWorker as e:
                state["spec"] = bare  # the dead workers may have held the scattered spec
                if len(points) > 1:  # find the point that kills: one task per point
                    for p in points:
                        submit([p])
                    continue
                if not alone:  # perhaps queued behind the killer: try it by itself
                    suspects.append(points[0])
                    refill()
                    continue
                rows = [failed_row(spec, points[0], KILLED, _one_line(e))]
            except FutureCancelledError as e:  # not by this loop: its input was lost
                if not resent:
                    state["spec"] = bare
                    submit(points, resent=True, alone=alone)
                    continue
                rows = [failed_row(spec, p, type(e).__name__, _one_line(e)) for p in points]
            except Exception as e:  # noqa: BLE001 - e.g. a lost connection: record it
                rows = [failed_row(spec, p, type(e).__name__, _one_line(e)) for p in points]
            fut.release()
            del fut
            store.write(points, rows)
            bar.update(rows)
            refill()
    finally:  # Ctrl-C, SIGTERM or an error: drop what is still queued
        if live:
            client.cancel([f for f, *_ in live.values()])
