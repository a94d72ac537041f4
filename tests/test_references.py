"""Every module path named in the docs resolves: no reference to a module, function or
constant that has moved or gone.

Checked: every single-backtick reference (reST's interpreted text, e.g. `fast.series`,
`Method.fast`, `allocator.study.run_study`) in every docstring of the package, and every
backticked name in docs/*.md that starts with ``allocator.``, names one of the package's
modules (``fast.series``, ``arms.states.build_samples``) or a ``.py`` file.
Double-backtick literals (````after.name````, ````object.mass````) are code, not
references. A name resolves when it is, read from the module that holds the docstring,
an attribute path of that module's namespace, of a class or function of the package, of
a module of the package (by its full path or any tail of it: ``fast.series``,
``series``), or of an importable package.
"""

from __future__ import annotations

import ast
import dataclasses
import importlib
import re
from pathlib import Path

import allocator

LIB = Path(allocator.__file__).resolve().parent
ROOT = LIB.parent
DOTTED = re.compile(r"[A-Za-z_]\w*(\.[A-Za-z_]\w*)+")
SINGLE = re.compile(r"(?<![`\w])`([^`\s]+)`(?![`\w])")  # `x`, not ``x``
ANY = re.compile(r"`+([^`\s]+?)`+")
ALIASES = {"np": "numpy", "pin": "pinocchio", "cs": "casadi", "ca": "casadi"}
FILES = (".json", ".parquet", ".png", ".csv", ".toml", ".md", ".mp4", ".urdf", ".gif")


def _module_names() -> dict[str, str]:
    """Every module of the package: its full name, by full name and by shorter suffixes."""
    out: dict[str, str] = {}
    for p in sorted(LIB.rglob("*.py")):
        parts = list(p.relative_to(ROOT).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        full = ".".join(parts)
        for k in range(len(parts)):
            out.setdefault(".".join(parts[k:]), full)
    return out


MODULES = _module_names()


def _defined_names() -> dict[str, list[str]]:
    """Top-level classes, functions and constants of the package → the modules defining them."""
    out: dict[str, list[str]] = {}
    for p in sorted(LIB.rglob("*.py")):
        mod = MODULES[".".join(p.relative_to(ROOT).with_suffix("").parts).removesuffix(
            ".__init__")]
        for node in ast.parse(p.read_text(encoding="utf-8")).body:
            names = [node.name] if isinstance(node, (ast.ClassDef, ast.FunctionDef)) else \
                [t.id for t in getattr(node, "targets", [getattr(node, "target", None)])
                 if isinstance(t, ast.Name)]
            for n in names:
                out.setdefault(n, []).append(mod)
    return out


DEFINED = _defined_names()
PY_FILES = {p.relative_to(ROOT).as_posix() for p in ROOT.rglob("*.py")
            if ".git" not in p.parts}


def _attr(obj: object, names: list[str]) -> bool:
    for n in names:
        if dataclasses.is_dataclass(obj) and isinstance(obj, type) and \
                n in {f.name for f in dataclasses.fields(obj)}:
            return True  # a field without a default is not a class attribute
        if isinstance(obj, type) and n in getattr(obj, "__annotations__", {}):
            return True
        if not hasattr(obj, n):
            return False
        obj = getattr(obj, n)
    return True


def resolves(name: str, home: str | None) -> bool:
    """Whether ``name`` is an attribute path from ``home`` (a module) or a module."""
    if name.endswith(".py"):
        return name in PY_FILES or any(f.endswith("/" + name) for f in PY_FILES)
    parts = name.split(".")
    if home is not None and _attr(importlib.import_module(home), parts):
        return True
    if any(_attr(importlib.import_module(m), parts) for m in DEFINED.get(parts[0], [])):
        return True  # a class or function of the package named by itself (`Method.fast`)
    for k in range(len(parts), 0, -1):  # the longest prefix that is a module
        prefix = ".".join(parts[:k])
        full = MODULES.get(prefix) or (ALIASES.get(prefix) if k == 1 else None) or \
            (prefix if prefix.split(".")[0] not in MODULES and _importable(prefix) else None)
        if full is not None:
            return _attr(importlib.import_module(full), parts[k:])
    return False


def _importable(name: str) -> bool:
    try:
        importlib.import_module(name)
    except ImportError:
        return False
    return True


def _docstrings():
    for p in sorted(LIB.rglob("*.py")):
        mod = MODULES[".".join(p.relative_to(ROOT).with_suffix("").parts).removesuffix(
            ".__init__")]
        for node in ast.walk(ast.parse(p.read_text(encoding="utf-8"))):
            if isinstance(node, (ast.Module, ast.FunctionDef, ast.AsyncFunctionDef,
                                 ast.ClassDef)):
                doc = ast.get_docstring(node, clean=False)
                if doc:
                    yield p.relative_to(ROOT).as_posix(), mod, doc


def _candidates(text: str, pattern: re.Pattern[str]):
    for m in pattern.finditer(text):
        t = m.group(1).strip(":,.;()")
        t = t.removesuffix("()")
        if t.endswith(FILES):
            continue
        if DOTTED.fullmatch(t) or t.endswith(".py"):
            yield t


def test_every_reference_in_a_docstring_resolves():
    bad = [f"{where}: `{t}`" for where, mod, doc in _docstrings()
           for t in _candidates(doc, SINGLE) if not resolves(t, mod)]
    assert not bad, "references that do not resolve:\n" + "\n".join(sorted(set(bad)))


def test_every_module_path_in_the_docs_resolves():
    bad = []
    for p in sorted((ROOT / "docs").rglob("*.md")):
        for t in _candidates(p.read_text(encoding="utf-8"), ANY):
            if t.startswith("allocator.") or t.endswith(".py") or t.split(".")[0] in {
                    n for n in MODULES if "." not in n and n != "allocator"}:
                if not resolves(t, None):
                    bad.append(f"{p.relative_to(ROOT)}: `{t}`")
    assert not bad, "module paths that do not resolve:\n" + "\n".join(sorted(set(bad)))


def test_the_check_catches_a_stale_reference():
    assert not resolves("robot.WARN_CONDITION", "allocator.errors")
    assert not resolves("capability.py", None)
    assert not resolves("stacked.LPData", "allocator.fast.series")
    assert not resolves("methods.p4_series", "allocator.design.samples")
    assert not resolves("fast.series.no_such_name", None)
    assert resolves("arms.model.WARN_CONDITION", "allocator.errors")
    assert resolves("fast.series.fast_series", None) and resolves("Method.fast",
                                                                 "allocator.methods.method")
