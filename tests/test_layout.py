"""The package's layout: one dependency direction, no import cycle, a small top level.

Read from the source (AST), not from what happens to be imported at run time.
"""

from __future__ import annotations

import ast
from pathlib import Path

import allocator

LIB = Path(allocator.__file__).resolve().parent
# Bottom to top: a package may import only packages in its own layer or below.
LAYERS = (
    {"errors", "spatial", "sample", "drives", "contacts", "progress"},
    {"scene"},
    {"arms"},
    {"programs"},
    {"solvers"},
    {"fast", "polytope"},
    {"methods"},
    {"study", "design", "check"},
    {"report"},
    {"sweep"},
    {"cli"},
)
LAYER = {pkg: i for i, layer in enumerate(LAYERS) for pkg in layer}


def _modules() -> dict[str, Path]:
    out = {}
    for p in LIB.rglob("*.py"):
        parts = list(p.relative_to(LIB.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = p
    return out


MODULES = _modules()


def _is_package(name: str) -> bool:
    return MODULES[name].name == "__init__.py"


def _type_checking(node: ast.If) -> bool:
    return "TYPE_CHECKING" in ast.unparse(node.test)


def _imports(tree: ast.Module):
    """Every import node a module can run: at module level and inside functions and classes
    (a lazy import is a dependency too), not those under ``if TYPE_CHECKING``.
    """
    stack: list[ast.AST] = [tree]
    while stack:
        node = stack.pop()
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            yield node
        elif isinstance(node, ast.If) and _type_checking(node):
            stack += node.orelse
        else:
            stack += ast.iter_child_nodes(node)


def _targets(name: str, node: ast.Import | ast.ImportFrom) -> set[str]:
    if isinstance(node, ast.Import):
        return {a.name for a in node.names if a.name in MODULES}
    if node.level:
        base = name.split(".") if _is_package(name) else name.split(".")[:-1]
        base = base[: len(base) - node.level + 1]
        mod = ".".join(base + ([node.module] if node.module else []))
    else:
        mod = node.module or ""
    if mod not in MODULES:
        return set()
    subs = {f"{mod}.{a.name}" for a in node.names if f"{mod}.{a.name}" in MODULES}
    plain = [a for a in node.names if f"{mod}.{a.name}" not in MODULES]
    return subs | ({mod} if plain else set())


def _graph() -> dict[str, set[str]]:
    return {name: set().union(*[_targets(name, n) for n in
                                _imports(ast.parse(path.read_text()))] or [set()])
            for name, path in MODULES.items()}


def _package(name: str) -> str:
    parts = name.split(".")
    return parts[1] if len(parts) > 1 else ""


def test_no_import_cycle_between_modules():
    graph = _graph()
    state: dict[str, int] = {}

    def visit(node: str, path: list[str]) -> None:
        state[node] = 1
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                cycle = path[path.index(nxt):] + [nxt] if nxt in path else [node, nxt]
                raise AssertionError("import cycle: " + " → ".join(cycle))
            if nxt not in state:
                visit(nxt, path + [nxt])
        state[node] = 2

    for name in sorted(graph):
        if name not in state:
            visit(name, [name])


def test_packages_import_only_their_layer_or_below():
    wrong = []
    for name, targets in _graph().items():
        src = _package(name)
        if not src:  # the root's public API imports everything
            continue
        for t in targets:
            dst = _package(t)
            if dst and dst != src and LAYER[dst] > LAYER[src]:
                wrong.append(f"{name} → {t}")
    assert not wrong, "imports against the layer order:\n" + "\n".join(sorted(wrong))


def test_every_module_is_in_a_layer():
    assert {_package(n) for n in MODULES} - {""} <= set(LAYER)


def test_solver_backends_import_only_the_program_form():
    allowed = {"allocator.programs.form", "allocator.errors", "allocator.solvers.base"}
    for name in MODULES:
        if name.startswith("allocator.solvers.") and name.endswith("_"):
            extra = _graph()[name] - allowed
            assert not extra, f"{name} imports {sorted(extra)}"


def test_top_level_is_small_and_every_subpackage_says_what_it_may_import():
    top = [p for p in LIB.glob("*.py") if p.name != "__init__.py"]
    assert len(top) <= 10, sorted(p.name for p in top)
    for init in LIB.rglob("__init__.py"):
        if init.parent == LIB:
            continue
        doc = ast.get_docstring(ast.parse(init.read_text())) or ""
        assert "import" in doc.lower() and len(doc) > 80, f"{init} lacks a docstring saying so"


def test_public_api_names_resolve():
    for name in allocator.__all__:
        assert getattr(allocator, name) is not None, name
    from allocator import CapabilityMonitor, design, load_scenario, run_study, validate

    assert callable(run_study) and callable(design) and callable(validate)
    assert callable(load_scenario) and isinstance(CapabilityMonitor, type)


SOLVER_PACKAGES = {"highspy", "daqp", "clarabel"}  # reached only through allocator.solvers


def _solver_uses(tree: ast.Module) -> list[str]:
    """Imports of the solver packages and calls of scipy's linprog anywhere in a module."""
    found = []
    for node in ast.walk(tree):  # functions included: a lazy import counts
        if isinstance(node, ast.Import):
            found += [a.name for a in node.names if a.name.split(".")[0] in SOLVER_PACKAGES]
        elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
            if node.module.split(".")[0] in SOLVER_PACKAGES:
                found.append(node.module)
            found += [f"{node.module}.{a.name}" for a in node.names if a.name == "linprog"]
        elif isinstance(node, ast.Call):
            f = node.func
            name = f.id if isinstance(f, ast.Name) else f.attr if isinstance(f, ast.Attribute) \
                else ""
            if name == "linprog":
                found.append("linprog()")
        elif isinstance(node, ast.Attribute) and node.attr == "linprog":
            found.append("….linprog")
    return found


def test_only_the_solvers_package_touches_the_solver_packages():
    """No module outside allocator/solvers/ imports highspy, daqp or clarabel, or calls linprog.

    Every LP runs on the warm layer (`allocator.solvers.warm`) or the backends.
    """
    wrong = []
    for name, path in MODULES.items():
        if name == "allocator.solvers" or name.startswith("allocator.solvers."):
            continue
        uses = _solver_uses(ast.parse(path.read_text()))
        if uses:
            wrong.append(f"{name}: {', '.join(sorted(set(uses)))}")
    assert not wrong, "solver packages used outside allocator.solvers:\n" + "\n".join(wrong)


def test_the_solver_rule_sees_every_form():
    """The rule catches each way a module could reach a solver package (it can fail)."""
    for src in ("import highspy", "import daqp as d", "from clarabel import DefaultSolver",
                "from scipy.optimize import linprog", "import scipy.optimize as so\nso.linprog(1)",
                "def f():\n    import highspy.Highs"):
        assert _solver_uses(ast.parse(src)), src
    assert not _solver_uses(ast.parse("from ..solvers.warm import make_engine\nimport numpy"))


def test_the_import_graph_sees_lazy_imports_and_skips_type_checking_ones():
    """An import inside a function, a method or a try is an edge of the graph (it can
    fail: the layer rule and the cycle rule read it); one under TYPE_CHECKING is not.
    """
    src = ("from typing import TYPE_CHECKING\n"
           "if TYPE_CHECKING:\n    from ..study import StudyResult\n"
           "def f():\n    from ..solvers import warm\n"
           "class C:\n    def m(self):\n        try:\n            from ..fast import lp\n"
           "        except ImportError:\n            pass\n")
    found = {n.module for n in _imports(ast.parse(src)) if isinstance(n, ast.ImportFrom)}
    assert found == {"typing", "solvers", "fast"}


MAX_LINES = 600
# Modules still over MAX_LINES, each at most as long as it is now: the list only shrinks.
STILL_LONG: dict[str, int] = {}


def test_no_module_is_over_600_lines():
    lines = {str(p.relative_to(LIB.parent)): len(p.read_text(encoding="utf-8").splitlines())
             for p in LIB.rglob("*.py")}
    long = {m: n for m, n in lines.items() if n > STILL_LONG.get(m, MAX_LINES)}
    assert not long, f"over {MAX_LINES} lines (or longer than before): {long}"
    done = {m for m, n in STILL_LONG.items() if lines.get(m, 0) <= MAX_LINES}
    assert not done, f"no longer long, take them off STILL_LONG: {sorted(done)}"
