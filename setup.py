"""The bundled scenarios as package data: problems/ → allocator/problems (see pyproject.toml).

A package found by ``find_packages`` lives in its own folder; the bundled scenarios do not,
so ``allocator.problems`` (and its ``robots`` folder) are added by name.
"""

from setuptools import find_packages, setup

setup(packages=find_packages(include=["allocator*"]) +
      ["allocator.problems", "allocator.problems.robots"])
