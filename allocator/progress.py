"""Progress of long runs on stderr: a tqdm bar on a terminal, lines elsewhere.

A command of the CLI runs inside :func:`activity`: while it lasts, a watcher
thread reports on stderr, every ``ALLOCATOR_PROGRESS_SECONDS`` (default
``EVERY_SECONDS``) once the run is past ``QUIET_SECONDS`` (or that interval, if
shorter), the innermost loop
that is counting (``allocator: design: arm states 40 % (400/1000), 12 s, about
18 s left``) or, when none is, the time so far; nothing before the first loop
counts, so that an error in reading the inputs stays one line. Every loop of the library that
counts (a :func:`progress_bar`) reports to it, whether or not that loop was asked
to draw, so that a long design, polytope or animation is never silent.

Outside an activity (the library called from Python):

tqdm comes with the ``progress`` extra (``pip install allocator[progress]``); on
a terminal with tqdm installed it draws a bar. Otherwise (no tqdm, or stderr a
pipe or a file) a run that lasts longer than ``QUIET_SECONDS`` prints plain
lines, ``allocator: arm states: 40 % (400/1000), 12 s, about 18 s left``: on a
terminal one every ``EVERY_SECONDS``, elsewhere one per 10 % done. Short runs
print nothing, so scripted and tested runs stay quiet.
"""

from __future__ import annotations

import os
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from typing import IO, Any

Tick = Callable[[int], object]


def _no_tick(n: int = 1) -> None:
    return None


def bar_wanted(enabled: bool, stream: IO[str] | None = None) -> bool:
    """True if a bar should be drawn: asked for, tqdm importable, ``stream`` a TTY."""
    if not enabled:
        return False
    stream = sys.stderr if stream is None else stream
    try:
        if not stream.isatty():
            return False
    except (AttributeError, ValueError):  # no isatty, or a closed stream
        return False
    try:
        import tqdm  # noqa: F401
    except ImportError:
        return False
    return True


QUIET_SECONDS = 3.0  # [s] a run shorter than this prints no progress line
EVERY_SECONDS = 5.0  # [s] between lines on a terminal without tqdm


def _is_tty(stream: IO[str]) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


class ProgressLines:
    """``tick(n)`` that prints plain progress lines (see the module's docstring).

    ``clock`` [s] is injectable for tests; ``tty`` chooses time-based lines (every
    ``EVERY_SECONDS``) over one line per 10 %.
    """

    def __init__(self, total: int, desc: str, stream: IO[str], tty: bool,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.total, self.desc, self.stream, self.tty = max(int(total), 1), desc, stream, tty
        self.clock, self.start, self.done = clock, clock(), 0
        self.last_line = self.start  # [s] when the last line was printed
        self.last_tenth = 0  # tenths done at the last line

    def __call__(self, n: int = 1) -> None:
        """Advance by ``n`` steps; print a line if one is due."""
        self.done = min(self.done + n, self.total)
        now = self.clock()
        elapsed = now - self.start  # [s]
        if elapsed < QUIET_SECONDS:
            return
        tenth = 10 * self.done // self.total
        if self.tty:
            due = now - self.last_line >= EVERY_SECONDS or \
                (self.done == self.total and self.last_tenth < 10)
        else:
            due = tenth > self.last_tenth
        if due:
            self.last_line, self.last_tenth = now, tenth
            self._print(elapsed)

    def _print(self, elapsed: float) -> None:
        left = elapsed * (self.total - self.done) / self.done if self.done else float("nan")
        eta = f", about {left:.0f} s left" if self.done < self.total and left == left else ""
        head = f"{self.desc}: " if self.desc else ""
        print(f"allocator: {head}{100 * self.done // self.total} % "
              f"({self.done}/{self.total}), {elapsed:.0f} s{eta}", file=self.stream, flush=True)


@contextmanager
def progress_bar(total: int, desc: str = "", enabled: bool = True,
                 stream: IO[str] | None = None,
                 clock: Callable[[], float] = time.monotonic,
                 phases: bool = False) -> Iterator[Tick]:
    """Yield ``tick(n)``, which advances a progress display of ``total`` steps by n.

    ``phases``: the steps are phases of unequal length (a search, its checks, …): counted,
    but no time left is estimated from them.

    On ``stream`` (default: stderr): a tqdm bar if :func:`bar_wanted`, removed
    when the block ends (also on an exception or Ctrl-C, so it never mixes with
    the error line); otherwise :class:`ProgressLines`, silent for short runs.
    Nothing at all if not ``enabled``.
    """
    stream = sys.stderr if stream is None else stream
    act = _ACTIVE.get()
    if act is not None:
        with act.stage(total, desc, phases) as tick:
            yield tick
        return
    if not enabled:
        yield _no_tick
        return
    if not bar_wanted(enabled, stream):
        yield ProgressLines(total, desc, stream, _is_tty(stream), clock)
        return
    from tqdm import tqdm

    bar = tqdm(total=total, desc=desc, file=stream, leave=False, dynamic_ncols=True,
               mininterval=0.2, unit="sample")
    try:
        yield bar.update
    finally:
        bar.close()


def every_seconds() -> float:
    """[s] between an activity's lines: ``ALLOCATOR_PROGRESS_SECONDS``, else EVERY_SECONDS."""
    text = os.environ.get("ALLOCATOR_PROGRESS_SECONDS", "")
    try:
        value = float(text) if text else EVERY_SECONDS
    except ValueError:
        value = EVERY_SECONDS
    return value if 0.01 <= value <= 3600 else EVERY_SECONDS


class _Stage:
    """One counting loop inside an activity: what it counts, how far it is."""

    def __init__(self, total: int, desc: str, clock: Callable[[], float],
                 phases: bool = False) -> None:
        self.total, self.desc, self.done = max(int(total), 1), desc, 0
        self.start, self.phases = clock(), phases

    def tick(self, n: int = 1) -> None:
        self.done = min(self.done + n, self.total)


class Activity:
    """A command's progress: the stack of counting loops and a watcher that reports it.

    ``quiet`` [s] and ``every`` [s]: no line before ``quiet`` seconds, then one every
    ``every`` seconds. On a terminal with tqdm the report is a bar that the watcher
    refreshes; elsewhere it is a line.
    """

    def __init__(self, desc: str, stream: IO[str], bar: bool,
                 clock: Callable[[], float] = time.monotonic,
                 quiet: float = QUIET_SECONDS, every: float | None = None) -> None:
        self.desc, self.stream, self.clock = desc, stream, clock
        self.every = every_seconds() if every is None else every
        self.quiet = min(quiet, self.every)  # a shorter interval asked for: its first line too
        self.stages: list[_Stage] = []
        self.counted = False  # a loop has counted: the run is past loading its inputs
        self.start = clock()
        self.lines = 0
        self.bar: Any = None
        self.want_bar = bar
        self._stop = threading.Event()
        self._lock = threading.Lock()

    @contextmanager
    def stage(self, total: int, desc: str, phases: bool = False) -> Iterator[Tick]:
        """A counting loop of ``total`` steps (``phases``: of unequal length); its ``tick(n)``."""
        st = _Stage(total, desc, self.clock, phases)
        self.stages.append(st)
        self.counted = True
        try:
            yield st.tick
        finally:
            if st in self.stages:
                self.stages.remove(st)

    def line(self) -> str:
        """What the run is doing now, as one line (without the ``allocator:`` prefix).

        Every loop counting now, outermost first (``grasp candidates 40 % (10/25), about
        12 s left › arm states 50 % (48/96)``): a loop inside another restarts at 0 for
        each step of the outer one, so the estimate is the outermost's that has counted
        (and whose steps are not phases of unequal length).
        """
        now = self.clock()
        elapsed = now - self.start  # [s]
        head = f"{self.desc}: " if self.desc else ""
        stages = list(self.stages)
        if not stages:
            return f"{head}working, {elapsed:.0f} s"
        timed = next((st for st in stages if st.done and not st.phases),
                     next((st for st in reversed(stages) if not st.phases), stages[-1]))
        parts = []
        for st in stages:
            what = f"{st.desc} " if st.desc else ""
            part = f"{what}{100 * st.done // st.total} % ({st.done}/{st.total})"
            if st is timed:
                part += f", {elapsed:.0f} s"
                if st.phases:
                    parts.append(part)
                    continue
                spent = now - st.start  # [s] in this loop
                left = spent * (st.total - st.done) / st.done if st.done else float("nan")
                if st.done < st.total and left == left:
                    part += f", about {left:.0f} s left"
            parts.append(part)
        return head + " › ".join(parts)

    def report(self) -> None:
        """Print (or draw) the current line if the run is past ``quiet`` seconds.

        With no loop counting, the bare "working" line waits for ``3 × every``
        seconds of run: a short run between two loops stays silent.
        """
        elapsed = self.clock() - self.start  # [s]
        if elapsed < self.quiet or not self.counted:
            return  # quiet at first, and while the inputs load (their error is one line)
        if not self.stages and elapsed < 3 * self.every:
            return
        with self._lock:
            text = self.line()
            if self.want_bar:
                if self.bar is None:
                    from tqdm import tqdm

                    self.bar = tqdm(total=None, file=self.stream, leave=False,
                                    dynamic_ncols=True, bar_format="{desc}")
                self.bar.set_description_str(text, refresh=True)
            else:
                print(f"allocator: {text}", file=self.stream, flush=True)
            self.lines += 1

    def _watch(self) -> None:
        while not self._stop.wait(self.every if not self.want_bar else min(self.every, 0.5)):
            try:
                self.report()
            except (OSError, ValueError):  # the stream closed under us
                return

    def __enter__(self) -> Activity:
        self._thread = threading.Thread(target=self._watch, name="allocator-progress",
                                        daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()
        if self.bar is not None:
            self.bar.close()


_ACTIVE: ContextVar[Activity | None] = ContextVar("allocator_activity", default=None)


@contextmanager
def activity(desc: str, enabled: bool = True, stream: IO[str] | None = None) -> Iterator[None]:
    """Report the progress of the block on ``stream`` (default stderr); see the module."""
    if not enabled:
        yield
        return
    stream = sys.stderr if stream is None else stream
    act = Activity(desc, stream, bar_wanted(True, stream))
    token = _ACTIVE.set(act)
    try:
        with act:
            yield
    finally:
        _ACTIVE.reset(token)
