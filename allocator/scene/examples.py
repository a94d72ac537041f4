"""The bundled scenarios (the repository's ``problems/``), found by name from any directory.

Installed with the package as ``allocator/problems`` (pyproject maps the top-level
``problems/`` folder there); in a source checkout they are read from that folder.
``paper_omx4`` names ``problems/paper_omx4.toml``; a path that exists always wins.
"""

from __future__ import annotations

from pathlib import Path

SWEEP_SUFFIX = ".sweep.toml"


def examples_dir() -> Path | None:
    """The folder of the bundled scenarios: installed package data, else the source tree's."""
    package = Path(__file__).resolve().parents[1]  # allocator/
    for candidate in (package / "problems", package.parent / "problems"):
        if candidate.is_dir() and any(candidate.glob("*.toml")):
            return candidate
    return None


def examples() -> dict[str, Path]:
    """{name: file} of every bundled scenario and sweep, sorted by name."""
    folder = examples_dir()
    if folder is None:
        return {}
    files = sorted(folder.glob("*.toml"))
    return {p.name.removesuffix(SWEEP_SUFFIX).removesuffix(".toml"): p for p in files}


def resolve(name: str | Path) -> Path:
    """The file ``name`` refers to: itself if it exists, else the bundled example of that name.

    ``paper_omx4`` and ``paper_omx4.toml`` both name the bundled file, unless a file of
    that name exists here. Anything else comes back unchanged (its reader reports it).
    """
    path = Path(name)
    try:
        if path.exists() or len(path.parts) != 1:
            return path
    except (OSError, ValueError):  # a name the file system refuses: its reader reports it
        return path
    found = examples().get(path.name.removesuffix(SWEEP_SUFFIX).removesuffix(".toml"))
    return path if found is None else found


def scenario_file(name: str | Path) -> Path:
    """The scenario file ``name`` refers to (see :func:`resolve`), checked to exist.

    Raises :class:`ScenarioError` for a missing file (listing the bundled names) or
    a directory; reads nothing.
    """
    from ..errors import ScenarioError

    path = resolve(name)
    try:
        is_dir, exists = path.is_dir(), path.exists()
    except (OSError, ValueError):  # a name the file system refuses: the reader reports it
        return path
    if is_dir:
        raise ScenarioError(str(path), "", "is a directory, not a scenario file")
    if not exists:
        names = ", ".join(n for n, p in examples().items() if not p.name.endswith(SWEEP_SUFFIX))
        hint = f" (nor a bundled scenario: {names}; `allocator examples` lists them)" \
            if names and len(path.parts) == 1 else ""
        raise ScenarioError(str(path), "", f"file not found{hint}")
    return path


def describe(path: Path) -> str:
    """A bundled file's first comment line (what it is), without the ``#``."""
    for line in path.read_text(encoding="utf-8").splitlines():
        text = line.strip()
        if text.startswith("#") and text.lstrip("# ").strip():
            return text.lstrip("# ").strip()
        if text and not text.startswith("#"):
            break
    return ""
