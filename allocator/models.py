"""Where bundled and packaged robot models live on disk."""

from __future__ import annotations

from importlib import metadata
from pathlib import Path

from .errors import AllocatorError

PROBLEMS = Path(__file__).resolve().parent.parent / "problems"


def example_robot_urdf(robot: str = "panda", variant: str | None = None) -> Path:
    """Path of a URDF shipped by the ``example-robot-data`` package.

    ``example_robot_urdf("panda")`` is ``…/robots/panda_description/urdf/panda.urdf``.
    """
    name = f"{robot}_description/urdf/{variant or robot}.urdf"
    try:
        dist = metadata.distribution("example-robot-data")
    except metadata.PackageNotFoundError:
        raise AllocatorError("example-robot-data is not installed: "
                             "pip install example-robot-data") from None
    for f in dist.files or ():
        if str(f).replace("\\", "/").endswith(f"robots/{name}"):
            return Path(str(dist.locate_file(f))).resolve()
    raise AllocatorError(f"example-robot-data has no {name}")
