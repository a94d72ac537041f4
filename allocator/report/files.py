"""Files out, written to a temporary name and renamed into place.

An interrupted run (an error, a full disk, Ctrl-C, SIGTERM) never leaves a
truncated CSV, JSON or PNG, nor a ``.part`` file: the old file, if any, stays as
it was. :func:`staged_dir` goes further for a run that writes several files:
they are written into a temporary directory beside the target and moved in
together, with SIGINT and SIGTERM held off while they move, so the target holds
either all the new files or all the old ones. Files get the mode ``0666`` less
the umask, as ``open`` would give them.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import tempfile
from collections.abc import Iterator, Sequence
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

    On any exception (Ctrl-C included) the temporary file is removed, with any
    directory created for it, and ``path`` keeps its old content, if any. An OSError is re-raised as
    :class:`OutputError`.
    """
    path = Path(path)
    created = _make_parents(path.parent)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=path.parent)
    except OSError as e:
        _remove_dirs(created)
        raise _cannot(path, e) from e
    os.close(fd)
    try:
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp's 0600 → what open() would give
        yield Path(tmp)
        os.replace(tmp, path)
    except BaseException as e:
        Path(tmp).unlink(missing_ok=True)
        _remove_dirs(created)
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


def _column_text(values: np.ndarray) -> list[str]:
    """Each entry as `write_csv` writes it: text as it is, a number by `format_number`."""
    if values.dtype.kind in "biuf":  # numbers: repr of the Python float, column at once
        return list(map(repr, values.astype(float).tolist()))
    return [v if isinstance(v, str) else format_number(v) for v in values.tolist()]


CSV_BLOCK = 4096  # rows formatted at once by `write_csv`: its text in memory is this many rows


def write_csv(path: str | Path, columns: dict[str, np.ndarray]) -> None:
    """One header row, then one row per sample; numbers round-trip exactly.

    Written atomically, `CSV_BLOCK` rows at a time: the text of a long study's table
    never sits in memory whole (a 200,000-sample study's is ~250 MB as text, several
    times that as Python strings).
    """
    names = list(columns)
    arrays = [np.asarray(columns[n]) for n in names]
    rows = len(arrays[0]) if arrays else 0
    if any(len(a) != rows for a in arrays):
        raise ValueError("write_csv: the columns differ in length")
    with atomic_path(path) as tmp, open(tmp, "w", encoding="utf-8", newline="") as f:
        f.write(",".join(names) + "\n")
        for start in range(0, rows, CSV_BLOCK):
            block = [_column_text(a[start:start + CSV_BLOCK]) for a in arrays]
            f.write("\n".join(map(",".join, zip(*block, strict=True))) + "\n")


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


def _umask() -> int:
    """The process's umask (read by setting it and setting it back)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


NAME_ROOM = 32  # bytes a staging name (".<name>.XXXXXXXX.part") adds to a name


def output_dir(out: str | None, default: str | Path) -> Path:
    """The output directory ``out`` (``default`` if None), checked before any work.

    Raises :class:`OutputError` naming ``--out`` if it is empty, has a name
    component too long for the file system (less room for the staging names),
    is an existing non-directory, or lies in a directory that cannot be written.
    Creates nothing.
    """
    if out is not None and not out.strip():
        raise OutputError("--out: must name a directory, got an empty string")
    path = Path(default if out is None else out)
    try:
        name_max = os.pathconf(path.anchor or ".", "PC_NAME_MAX")
    except (OSError, ValueError, AttributeError):
        name_max = 255
    for part in path.parts:
        size = len(os.fsencode(part))
        if size > name_max - NAME_ROOM:
            raise OutputError(f"--out: the name {part[:40]!r}… is {size} bytes long; at most "
                              f"{name_max - NAME_ROOM} bytes per name here (NAME_MAX {name_max})")
    if path.exists() and not path.is_dir():
        raise OutputError(f"--out: {path} exists and is not a directory")
    check_writable(path, "--out: ")
    return path


def check_writable(path: Path, prefix: str = "") -> None:
    """OutputError unless ``path`` is, or could be created as, a writable directory.

    Creates nothing: the nearest existing ancestor must be a directory one may write in.
    """
    ancestor = path
    while not ancestor.exists():
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise OutputError(f"{prefix}cannot create {path}: {ancestor} is not a directory")
    target = path if path.exists() else ancestor
    if not os.access(target, os.W_OK | os.X_OK):
        raise OutputError(f"{prefix}cannot write in {target}: permission denied")


@contextmanager
def staged_dir(out: str | Path, names: Sequence[str]) -> Iterator[Path]:
    """Yield a temporary directory beside ``out``; move its files into ``out`` on success.

    ``names`` are the files this run owns in ``out``: those the run did not write
    this time are removed from ``out``, so no file of an earlier run is left beside
    the new ones. Other files in ``out`` are kept. If ``out`` does not exist, the
    temporary directory itself is renamed onto it. The move holds SIGINT and
    SIGTERM off (they arrive after it), so the files appear together. On any
    exception the temporary directory, and any parent directory created for it,
    are removed. An OSError becomes :class:`OutputError`.
    """
    out = Path(out)
    created = _make_parents(out.parent)
    try:
        stage = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".part", dir=out.parent))
    except OSError as e:
        _remove_dirs(created)
        raise _cannot(out, e) from e
    try:
        yield stage
        _commit(stage, out, names)
    except BaseException as e:
        shutil.rmtree(stage, ignore_errors=True)
        if not out.exists():
            _remove_dirs(created)
        if isinstance(e, OSError):
            raise _cannot(out, e) from e
        raise


def _commit(stage: Path, out: Path, names: Sequence[str]) -> None:
    held = {signal.SIGINT, signal.SIGTERM}
    try:
        old = signal.pthread_sigmask(signal.SIG_BLOCK, held)
    except (AttributeError, ValueError, OSError):  # no signal masks here
        old = None
    try:
        if not out.exists():
            os.chmod(stage, 0o777 & ~_umask())
            os.replace(stage, out)
            return
        new = {p.name for p in stage.iterdir()}
        for name in new:
            os.replace(stage / name, out / name)
        for name in set(names) - new:
            (out / name).unlink(missing_ok=True)
        stage.rmdir()
    finally:
        if old is not None:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)


def _make_parents(path: Path) -> list[Path]:
    """Create ``path`` and its parents; return the directories created, deepest first."""
    missing = []
    p = path
    while not p.exists():
        missing.append(p)
        p = p.parent
    ensure_dir(path)
    return missing


def _remove_dirs(created: list[Path]) -> None:
    """Remove the directories a failed run created (deepest first), if they are empty."""
    for d in created:
        try:
            d.rmdir()
        except OSError:
            break
