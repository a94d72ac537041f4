"""A URDF read strictly, before Pinocchio sees it.

urdfdom, Pinocchio's URDF parser, only *warns* about some faults and carries on:
a ``<mass value="abc"/>`` or an ``<inertial>`` without ``<inertia>`` leaves the
link massless, which changes every torque τ' = M q̈ + C q̇ + g without a word.
Here every element the model uses is checked first, and any fault is a
:class:`ScenarioError` naming the file, the link or joint and the attribute.
Features the numeric model does not honour are refused: a ``<mimic>`` joint
must be locked together with the joint it follows, and
a Coulomb ``friction`` is not part of τ'.

``massless_links`` removes the ``<inertial>`` of exactly the links named, each
of which must have one: a link without inertia of its own is merged by
Pinocchio into the body it is fixed to, and zeroing that body would drop
another link's mass.
"""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ScenarioError

JOINT_TYPES = ("revolute", "continuous", "prismatic", "fixed", "floating", "planar")
INERTIA_KEYS = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
REALISABLE_SLACK = 1e-2  # triangle inequality of a link's principal moments, × the largest
Fail = Callable[[str], ScenarioError]
# A decimal number as urdfdom reads it whole. float() alone would also take forms such
# as "1_0" (= 10) that urdfdom reads only in part, so those are refused.
_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?|[+-]?(?:nan|inf|infinity)",
                     re.IGNORECASE)
FailKey = Callable[[str, str], ScenarioError]  # (key, why): the arm's key in the scenario


@dataclass(frozen=True)
class Mimic:
    """``joint`` = multiplier · ``leader`` + offset, as the URDF's ``<mimic>`` asks."""

    joint: str
    leader: str
    multiplier: float
    offset: float  # [rad] or [m]


@dataclass(frozen=True)
class UrdfText:
    """The checked URDF: its XML (massless links' inertials removed), mimics, links."""

    xml: str
    mimics: tuple[Mimic, ...]
    links: tuple[str, ...]


def read_urdf_text(urdf: Path, massless_links: tuple[str, ...], fail_key: FailKey) -> UrdfText:
    """Parse and check ``urdf``; raise ``fail_key(key, why)`` (a ScenarioError) on any fault.

    The key is ``urdf`` for a fault of the file, ``massless_links`` for a bad link name.
    """
    def fail(why: str) -> ScenarioError:
        return fail_key("urdf", why)

    try:
        root = ET.parse(urdf).getroot()
    except ET.ParseError as e:
        raise fail(f"{urdf} is not valid XML: {e}") from e
    except (OSError, UnicodeDecodeError) as e:
        raise fail(f"cannot read {urdf}: {e}") from e
    if root.tag != "robot":
        raise fail(f"{urdf} is not a URDF: its root element is <{root.tag}>, not <robot>")
    links: dict[str, ET.Element] = {}
    for el in root.findall("link"):
        name = el.get("name")
        if not name:
            raise fail(f"{urdf}: a <link> has no name attribute")
        if name in links:
            raise fail(f"{urdf}: link '{name}' is defined twice")
        links[name] = el
        _check_link(urdf, name, el, fail)
    if not links:
        raise fail(f"{urdf} has no <link>")
    mimics = []
    joint_names: set[str] = set()
    for el in root.findall("joint"):
        mimic = _check_joint(urdf, el, links, joint_names, fail)
        if mimic is not None:
            mimics.append(mimic)
    for m in mimics:
        if m.leader not in joint_names:
            raise fail(f"{urdf}: joint '{m.joint}' <mimic joint='{m.leader}'>: no such joint")
    for name in massless_links:
        if name not in links:
            raise fail_key("massless_links", f"no link '{name}' in {urdf}; links are: "
                           f"{', '.join(links)}")
        inertial = links[name].find("inertial")
        if inertial is None:
            raise fail_key("massless_links", f"link '{name}' of {urdf} has no <inertial> of "
                           f"its own (it is merged into the body it is fixed to; naming it "
                           f"would drop that body's mass)")
        links[name].remove(inertial)
    return UrdfText(ET.tostring(root, encoding="unicode"), tuple(mimics), tuple(links))


def _number(urdf: Path, what: str, el: ET.Element, key: str, fail: Fail,
            default: float | None = None) -> float:
    text = el.get(key)
    if text is None:
        if default is None:
            raise fail(f"{urdf}: {what} <{el.tag}> has no '{key}' attribute")
        return default
    if not _NUMBER.fullmatch(text.strip()):
        raise fail(f"{urdf}: {what} <{el.tag} {key}={text!r}>: not a number")
    v = float(text)
    if not math.isfinite(v):
        raise fail(f"{urdf}: {what} <{el.tag} {key}={text!r}>: not finite")
    return v


def _vector(urdf: Path, what: str, el: ET.Element | None, key: str, fail: Fail) -> np.ndarray:
    if el is None or el.get(key) is None:
        return np.zeros(3)
    text = str(el.get(key))
    if not all(_NUMBER.fullmatch(x) for x in text.split()):
        raise fail(f"{urdf}: {what} <{el.tag} {key}={text!r}>: not three numbers")
    v = np.array([float(x) for x in text.split()])
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise fail(f"{urdf}: {what} <{el.tag} {key}={text!r}>: must be three finite numbers")
    return v


def _only(urdf: Path, what: str, parent: ET.Element, tag: str, fail: Fail) -> ET.Element | None:
    found = parent.findall(tag)
    if len(found) > 1:
        raise fail(f"{urdf}: {what} has {len(found)} <{tag}> elements, at most one is read")
    return found[0] if found else None


def _check_link(urdf: Path, name: str, el: ET.Element, fail: Fail) -> None:
    what = f"link '{name}'"
    inertial = _only(urdf, what, el, "inertial", fail)
    if inertial is None:
        return
    what = f"link '{name}' <inertial>"
    origin = _only(urdf, what, inertial, "origin", fail)
    _vector(urdf, what, origin, "xyz", fail)
    _vector(urdf, what, origin, "rpy", fail)
    mass_el = _only(urdf, what, inertial, "mass", fail)
    if mass_el is None:
        raise fail(f"{urdf}: {what} has no <mass> (the link would be massless)")
    mass = _number(urdf, what, mass_el, "value", fail)  # [kg]
    if mass < 0:
        raise fail(f"{urdf}: {what} <mass value='{mass_el.get('value')}'>: negative mass "
                   f"[kg]; no body has it")
    inertia_el = _only(urdf, what, inertial, "inertia", fail)
    if inertia_el is None:
        raise fail(f"{urdf}: {what} has no <inertia> (the link would be massless)")
    v = {k: _number(urdf, what, inertia_el, k, fail) for k in INERTIA_KEYS}  # [kg·m²]
    inertia = np.array([[v["ixx"], v["ixy"], v["ixz"]], [v["ixy"], v["iyy"], v["iyz"]],
                        [v["ixz"], v["iyz"], v["izz"]]])
    scale = float(np.abs(inertia).max())
    if scale == 0:
        return  # a point mass
    unit = np.linalg.eigvalsh(inertia / scale)  # ascending principal moments / scale
    if unit[0] < -REALISABLE_SLACK * unit[2] or \
            unit[0] + unit[1] < unit[2] * (1 - REALISABLE_SLACK):
        with np.errstate(over="ignore"):
            moments = unit * scale  # [kg·m²]
        raise fail(f"{urdf}: {what} <inertia>: principal moments "
                   f"{', '.join(f'{x:.4g}' for x in moments)} kg·m² are not those of a rigid "
                   f"body (each must be >= 0 and at most the sum of the other two)")


def _check_joint(urdf: Path, el: ET.Element, links: dict[str, ET.Element], seen: set[str],
                 fail: Fail) -> Mimic | None:
    name = el.get("name")
    if not name:
        raise fail(f"{urdf}: a <joint> has no name attribute")
    if name in seen:
        raise fail(f"{urdf}: joint '{name}' is defined twice")
    seen.add(name)
    what = f"joint '{name}'"
    kind = el.get("type")
    if kind not in JOINT_TYPES:
        raise fail(f"{urdf}: {what} type={kind!r}: must be one of {', '.join(JOINT_TYPES)}")
    for tag in ("parent", "child"):
        e = _only(urdf, what, el, tag, fail)
        link = None if e is None else e.get("link")
        if link is None:
            raise fail(f"{urdf}: {what} has no <{tag} link=...>")
        if link not in links:
            raise fail(f"{urdf}: {what} <{tag} link={link!r}>: no such link")
    origin = _only(urdf, what, el, "origin", fail)
    _vector(urdf, what, origin, "xyz", fail)
    _vector(urdf, what, origin, "rpy", fail)
    axis_el = _only(urdf, what, el, "axis", fail)
    if axis_el is not None and kind != "fixed":
        axis = _vector(urdf, what, axis_el, "xyz", fail)
        if not np.linalg.norm(axis) > 0:
            raise fail(f"{urdf}: {what} <axis xyz={axis_el.get('xyz')!r}>: the zero vector")
    limit = _only(urdf, what, el, "limit", fail)
    if limit is None and kind in ("revolute", "prismatic"):
        raise fail(f"{urdf}: {what} ({kind}) has no <limit>")
    if limit is not None and kind != "fixed":
        lo = _number(urdf, what, limit, "lower", fail, default=0.0)
        hi = _number(urdf, what, limit, "upper", fail, default=0.0)
        effort = _number(urdf, what, limit, "effort", fail, default=0.0)
        velocity = _number(urdf, what, limit, "velocity", fail, default=0.0)
        if kind != "continuous" and lo > hi:
            raise fail(f"{urdf}: {what} <limit lower={lo:g} upper={hi:g}>: lower > upper")
        if effort < 0 or velocity < 0:
            raise fail(f"{urdf}: {what} <limit>: effort and velocity must be >= 0")
    dynamics = _only(urdf, what, el, "dynamics", fail)
    if dynamics is not None:
        damping = _number(urdf, what, dynamics, "damping", fail, default=0.0)  # [N·m·s/rad]
        friction = _number(urdf, what, dynamics, "friction", fail, default=0.0)  # [N·m]
        if damping < 0:
            raise fail(f"{urdf}: {what} <dynamics damping={damping:g}>: must be >= 0")
        if friction != 0 and kind != "fixed":
            raise fail(f"{urdf}: {what} <dynamics friction={friction:g}>: Coulomb friction "
                       f"is not part of the model's torques; set it to 0 or remove it")
    mimic = _only(urdf, what, el, "mimic", fail)
    if mimic is None or kind == "fixed":
        return None
    leader = mimic.get("joint")
    if not leader:
        raise fail(f"{urdf}: {what} <mimic> has no joint attribute")
    return Mimic(name, leader, _number(urdf, what, mimic, "multiplier", fail, default=1.0),
                 _number(urdf, what, mimic, "offset", fail, default=0.0))


def check_mimics(mimics: tuple[Mimic, ...], locked: dict[str, float],
                 fail: Callable[[str, str], ScenarioError]) -> None:
    """A ``<mimic>`` joint must be locked, and so must the joint it follows.

    The model treats a mimic joint as an independent joint (Pinocchio's
    ``mimic=False``), so left free it would move on its own, and locked while its
    leader moves it would stay behind. The locked values are taken as given (a
    lock is the user's statement of the joint's value), even where they differ
    from multiplier · leader + offset. ``fail(key, why)``.
    """
    for m in mimics:
        if m.joint not in locked:
            raise fail("locked_joints", f"joint '{m.joint}' mimics '{m.leader}' (<mimic> in "
                       f"the URDF), which the model does not honour: lock both")
        if m.leader not in locked:
            raise fail("locked_joints", f"joint '{m.joint}' is locked but mimics "
                       f"'{m.leader}', which is free: lock '{m.leader}' too")
