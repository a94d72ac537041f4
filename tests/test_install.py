"""What a new user installs: pyproject.toml's dependencies, constraints.txt, and CI's script.

CI installs the newest versions pyproject.toml allows, as a new user gets them, and then
again with constraints.txt, the last versions known to pass. These tests keep the two
files and the script saying the same thing.
"""

from __future__ import annotations

import importlib.metadata
import re
import tomllib

from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from packaging.version import Version

from .problems import ROOT

PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
CONSTRAINTS = ROOT / "constraints.txt"
CI = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
README = (ROOT / "README.md").read_text(encoding="utf-8")


def _requirements(group: str) -> list[Requirement]:
    project = PYPROJECT["project"]
    lines = project["dependencies"] if group == "runtime" else \
        project["optional-dependencies"][group]
    return [Requirement(line) for line in lines]


def _pins() -> dict[str, Version]:
    pins: dict[str, Version] = {}
    for n, line in enumerate(CONSTRAINTS.read_text(encoding="utf-8").splitlines(), 1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        m = re.fullmatch(r"([A-Za-z0-9][A-Za-z0-9._-]*)==([^\s;]+)", line)
        assert m, f"constraints.txt line {n}: not 'name==version': {line!r}"
        name = canonicalize_name(m[1])
        assert name not in pins, f"constraints.txt line {n}: {m[1]} pinned twice"
        pins[name] = Version(m[2])
    return pins


def test_constraints_pin_every_dependency_within_its_range():
    """Every runtime and test dependency (and the distributions their extras name, such
    as dask's distributed) is pinned to one version that pyproject.toml's range admits.
    """
    pins = _pins()
    assert "allocator" not in pins  # the project itself is what is installed
    for group in ("runtime", "test"):
        for req in _requirements(group):
            if req.name == "allocator":  # the bench extra names the test extra
                continue
            name = canonicalize_name(req.name)
            assert name in pins, f"constraints.txt does not pin {req.name} ({group})"
            assert req.specifier.contains(pins[name], prereleases=True), \
                f"constraints.txt pins {req.name}=={pins[name]}, outside {req.specifier}"
            for extra in sorted(req.extras):  # what the extra adds, read from its metadata
                for line in importlib.metadata.requires(req.name) or []:
                    dep = Requirement(line)
                    if dep.marker is not None and dep.marker.evaluate({"extra": extra}) \
                            and canonicalize_name(dep.name) != name:
                        assert canonicalize_name(dep.name) in pins, \
                            f"constraints.txt does not pin {dep.name} ({req.name}[{extra}])"


def test_ci_tests_the_newest_versions_then_the_constraints():
    """CI's first environment is new, upgraded and uncached; it prints its versions; it
    runs the README's test command as written; a second one installs constraints.txt.
    """
    assert "mktemp -d" in CI and "trap 'rm -rf \"${venvs[@]}\"' EXIT" in CI
    assert "/tmp/allocator-ci-venv" not in CI  # never a fixed directory two runs share
    assert "PIP_NO_CACHE_DIR=1" in CI
    assert re.search(r"pip install --upgrade --upgrade-strategy eager \"\.\[test\]\"", CI)
    command = re.search(r"Install the test extras and run the tests:\n\n```\n(.*?)\n```",
                        README, flags=re.S)
    assert command and command[1] in CI.splitlines()
    assert CI.count("versions ") >= 2  # the versions of both environments are printed
    assert "pip install -c constraints.txt \".[test]\"" in CI
    assert CI.index("--upgrade-strategy eager") < CI.index("-c constraints.txt")


def test_readme_says_how_to_install_the_last_versions_known_to_pass():
    assert "pip install -c constraints.txt" in README
    python = re.search(r"Python (3\.\d+) or newer", README)
    assert python, "the README names the lowest Python"
    assert PYPROJECT["project"]["requires-python"] == f">={python[1]}"
