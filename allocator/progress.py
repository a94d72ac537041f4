"""A progress bar for long studies: on a terminal only, and only if tqdm is installed.

tqdm comes with the ``progress`` extra (``pip install allocator[progress]``).
Without it, or when stderr is not a terminal (a pipe, a file, a test), the bar
is a no-op, so scripted runs stay quiet.
"""

from __future__ import annotations

import sys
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


@contextmanager
def progress_bar(total: int, desc: str = "", enabled: bool = True,
                 stream: IO[str] | None = None) -> Iterator[Tick]:
    """Yield ``tick(n)``, which advances a bar of ``total`` steps by n.

    The bar is drawn on ``stream`` (default: stderr) only if :func:`bar_wanted`;
    otherwise ``tick`` does nothing. The bar is removed when the block ends, also
    on an exception or Ctrl-C, so it never mixes with the error line.
    """
    stream = sys.stderr if stream is None else stream
    if not bar_wanted(enabled, stream):
        yield _no_tick
        return
    from tqdm import tqdm

    bar = tqdm(total=total, desc=desc, file=stream, leave=False, dynamic_ncols=True,
               mininterval=0.2, unit="sample")
    try:
        yield bar.update
    finally:
        bar.close()
