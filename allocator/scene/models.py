"""Where packaged robot models live on disk."""

from __future__ import annotations

from importlib import metadata
from pathlib import Path

from ..errors import AllocatorError


def example_robot_data_file(relative: str) -> Path:
    """A file of the ``example-robot-data`` package, by its path under ``robots/``.

    E.g. ``example_robot_data_file("panda_description/urdf/panda.urdf")``.
    """
    suffix = f"example-robot-data/robots/{relative}"
    try:
        dist = metadata.distribution("example-robot-data")
    except metadata.PackageNotFoundError:
        raise AllocatorError("example-robot-data is not installed: "
                             "pip install example-robot-data") from None
    for f in dist.files or ():
        if str(f).replace("\\", "/").endswith(suffix):
            path = Path(str(dist.locate_file(f))).resolve()
            if path.is_file():
                return path
    raise AllocatorError(f"example-robot-data {dist.version} has no robots/{relative}")


def example_robot_urdf(robot: str = "panda") -> Path:
    """``example_robot_urdf("panda")`` is ``…/robots/panda_description/urdf/panda.urdf``."""
    return example_robot_data_file(f"{robot}_description/urdf/{robot}.urdf")
