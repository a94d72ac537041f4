"""Progress of long studies on stderr: a tqdm bar on a terminal, lines elsewhere.

tqdm comes with the ``progress`` extra (``pip install allocator[progress]``); on
a terminal with tqdm installed it draws a bar. Otherwise (no tqdm, or stderr a
pipe or a file) a run that lasts longer than ``QUIET_SECONDS`` prints plain
lines, ``allocator: arm states: 40 % (400/1000), 12 s, about 18 s left``: on a
terminal one every ``EVERY_SECONDS``, elsewhere one per 10 % done. Short runs
print nothing, so scripted and tested runs stay quiet.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import IO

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
                 clock: Callable[[], float] = time.monotonic) -> Iterator[Tick]:
    """Yield ``tick(n)``, which advances a progress display of ``total`` steps by n.

    On ``stream`` (default: stderr): a tqdm bar if :func:`bar_wanted`, removed
    when the block ends (also on an exception or Ctrl-C, so it never mixes with
    the error line); otherwise :class:`ProgressLines`, silent for short runs.
    Nothing at all if not ``enabled``.
    """
    stream = sys.stderr if stream is None else stream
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
