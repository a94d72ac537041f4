"""Physical ranges of every number a scenario file gives, and the unit slip outside them.

Each range is wide enough for every real robot and task (a hobby servo's 0.01 N·m
to a heavy industrial joint's 10⁵ N·m, a gram to a hundred tonnes, a millimetre
to a hundred metres, a body in free fall to ten times Earth's gravity). A number
outside its range is refused with the key, the value, the range and, where the
value is the right one in a neighbouring unit, that unit ("gravity 9806.7 m/s²:
did you write mm/s²?"). The README's key-by-key table states the same ranges;
`tests/test_scenario.py` checks that the two agree.

Keys are written as in the file with ``arms[]`` for any arm.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass


@dataclass(frozen=True)
class Range:
    """``lo ≤ |x| ≤ hi`` in ``unit`` (a vector: each entry; gravity: its length).

    Written ``lo … hi unit``, or ``|x| ≤ hi unit`` when ``lo`` is 0. ``slips`` are
    (unit written by mistake, factor to this unit): a value outside
    the range that lands inside it once multiplied by the factor is reported as
    that unit written by mistake. ``zero`` admits 0 below ``lo`` (gravity in free
    fall, a body at rest).
    """

    lo: float
    hi: float
    unit: str
    slips: tuple[tuple[str, float], ...] = ()
    zero: bool = False

    def text(self) -> str:
        """The range as the README's table states it."""
        if self.lo == 0:
            return f"|x| ≤ {_num(self.hi)} {self.unit}"
        return f"{_num(self.lo)} … {_num(self.hi)} {self.unit}"


def _num(x: float) -> str:
    if x == 0:
        return "0"
    e = math.floor(math.log10(abs(x)) + 1e-12)
    if -2 <= e <= 4:
        return f"{x:g}"
    m = x / 10**e
    return f"1e{e}" if abs(m - 1) < 1e-12 else f"{m:g}e{e}"


_MM = (("mm", 1e-3), ("cm", 1e-2))
_LENGTH = Range(0.0, 100.0, "m", _MM, zero=True)  # a coordinate: |x| ≤ 100 m
_ANGLE_RATE = Range(0.0, 100.0, "rad/s", (("deg/s", math.pi / 180), ("rpm", math.pi / 30)),
                    zero=True)
_JOINT = Range(0.0, 100.0, "rad", (("deg", math.pi / 180),), zero=True)

RANGES: dict[str, Range] = {
    "gravity": Range(0.0, 100.0, "m/s²", (("mm/s²", 1e-3), ("cm/s²", 1e-2)), zero=True),
    "object.mass": Range(1e-3, 1e5, "kg", (("g", 1e-3), ("t", 1e3))),
    "object.box": Range(1e-3, 100.0, "m", _MM),
    "object.inertia": Range(1e-12, 1e7, "kg·m²", (("g·mm²", 1e-9), ("kg·mm²", 1e-6)),
                            zero=True),
    "trajectory.duration": Range(1e-3, 1e6, "s", (("ms", 1e-3),)),
    "trajectory.sample_rate": Range(1e-3, 1e5, "Hz", (("kHz", 1e3),)),
    "trajectory.radius": Range(1e-3, 100.0, "m", _MM),
    "trajectory.centre": _LENGTH,
    "trajectory.start": _LENGTH,
    "trajectory.end": _LENGTH,
    "trajectory.angular_rate": _ANGLE_RATE,
    "trajectory.period": Range(1e-2, 1e6, "s", (("ms", 1e-3),)),
    "trajectory.phase": Range(0.0, 100.0, "rad", (("deg", math.pi / 180),), zero=True),
    "trajectory.rpy_deg": Range(0.0, 360.0, "deg", zero=True),
    "trajectory.angular_velocity": _ANGLE_RATE,
    "trajectory.times": Range(0.0, 1e6, "s", (("ms", 1e-3),), zero=True),
    "trajectory.positions": _LENGTH,
    "trajectory.smoothing": Range(0.0, 1e6, "s³", zero=True),
    "arms[].placement.position": _LENGTH,
    "arms[].placement.rpy_deg": Range(0.0, 360.0, "deg", zero=True),
    "arms[].grasp.point": _LENGTH,
    "arms[].grasp.rpy_deg": Range(0.0, 360.0, "deg", zero=True),
    "arms[].grasp.mu": Range(1e-3, 10.0, "-"),
    "arms[].grasp.normal_force_max": Range(1e-3, 1e6, "N", (("kN", 1e3),)),
    "arms[].grasp.torsion": Range(0.0, 1.0, "m", _MM, zero=True),
    "arms[].torque_limit": Range(1e-3, 1e5, "N·m", (("N·mm", 1e-3), ("N·cm", 1e-2),
                                                    ("kN·m", 1e3))),
    "arms[].torque_range": Range(1e-3, 1e5, "N·m", (("N·mm", 1e-3), ("N·cm", 1e-2),
                                                    ("kN·m", 1e3)), zero=True),
    "arms[].torque_speed.no_load_speed": Range(1e-2, 1e4, "rad/s", (("deg/s", math.pi / 180),
                                                                   ("rpm", math.pi / 30))),
    "arms[].locked_joints": _JOINT,
    "arms[].velocity_limit": Range(1e-3, 1e3, "rad/s", (("deg/s", math.pi / 180),
                                                         ("rpm", math.pi / 30))),
    "arms[].ik_seed": _JOINT,
    "trajectory.time_law_table.s_dot": Range(0.0, 1e3, "m/s or rad/s", zero=True),
    "trajectory.time_law_table.s_ddot": Range(0.0, 1e5, "m/s² or rad/s²", zero=True),
}


def range_of(key: str) -> Range | None:
    """The range of a dotted key (``arms[2].torque_limit``, ``arms[0].locked_joints.j2``)."""
    generic = re.sub(r"arms\[\d+\]", "arms[]", key)
    if generic.startswith("arms[].locked_joints."):
        generic = "arms[].locked_joints"
    return RANGES.get(generic)


def out_of_range(key: str, value: float) -> str | None:
    """Why ``value`` is outside the range of ``key``, with the likely slip; None if inside.

    Vectors are checked by their largest entry (``gravity`` by its norm).
    """
    rng = range_of(key)
    if rng is None:
        return None
    size = abs(value)
    if (rng.zero and size == 0) or rng.lo <= size <= rng.hi:
        return None
    why = f"{value:.6g} {rng.unit} is outside the physical range {rng.text()}"
    for unit, factor in rng.slips:
        if rng.lo <= size * factor <= rng.hi and (size > rng.hi) == (factor < 1):
            return f"{why}: did you write {unit}?"
    return why
