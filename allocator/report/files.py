"""Files out, written to a temporary name and renamed into place.

An interrupted run (an error, a full disk, Ctrl-C) never leaves a truncated CSV,
JSON or PNG, nor a ``.part`` file: the old file, if any, stays as it was.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import OutputError


def _cannot(what: Path, e: OSError) -> OutputError:
    return OutputError(f"cannot write {what}: {e.strerror or e}")


def ensure_dir(path: str | Path) -> Path:
    """Create ``path`` and its parents if needed; OSError becomes :class:`OutputError`."""
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise _cannot(path, e) from e
    return path


@contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` on success.

    On any exception (Ctrl-C included) the temporary file is removed and ``path``
    keeps its old content, if any. An OSError is re-raised as :class:`OutputError`.
    """
    path = Path(path)
    ensure_dir(path.parent)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=path.parent)
    except OSError as e:
        raise _cannot(path, e) from e
    os.close(fd)
    try:
        yield Path(tmp)
        os.replace(tmp, path)
    except BaseException as e:
        Path(tmp).unlink(missing_ok=True)
        if isinstance(e, OSError):
            raise _cannot(path, e) from e
        raise


def write_text(path: str | Path, text: str) -> None:
    """Write UTF-8 text atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def write_json(path: str | Path, data: Any) -> None:
    """Write JSON atomically; NaN or inf raise ValueError before anything is written."""
    write_text(path, json.dumps(data, indent=2, sort_keys=False, allow_nan=False) + "\n")


def format_number(x: float) -> str:
    """Shortest text that reads back as the same float; 'nan'/'inf' spelled out."""
    return repr(float(x)) if np.isfinite(x) else str(float(x))


def write_csv(path: str | Path, columns: dict[str, np.ndarray]) -> None:
    """One header row, then one row per sample; numbers round-trip exactly."""
    names = list(columns)
    data = [np.asarray(columns[n]) for n in names]
    lines = [",".join(names)]
    for row in zip(*data, strict=True):
        lines.append(",".join(v if isinstance(v, str) else format_number(v) for v in row))
    write_text(path, "\n".join(lines) + "\n")


def read_csv(path: str | Path) -> dict[str, np.ndarray]:
    """Read a file written by :func:`write_csv` (numeric columns only)."""
    lines = Path(path).read_text(encoding="utf-8").splitlines()
    names = lines[0].split(",")
    rows = [line.split(",") for line in lines[1:]]
    out = {}
    for j, n in enumerate(names):
        col = [r[j] for r in rows]
        try:
            out[n] = np.array([float(x) for x in col])
        except ValueError:
            out[n] = np.array(col)
    return out
