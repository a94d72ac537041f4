"""The URDF side fuzzed: the bundled arm's XML mutated at random.

Attributes get other values (words, NaN, inf, negative and huge numbers, padded
or underscored numbers), attributes and elements disappear. Whatever comes out
of the model is either an :class:`AllocatorError` subclass, or a model whose
total mass is the sum of the ``<mass>`` values in the XML it was built from:
never a link that became massless without a word.
"""

from __future__ import annotations

import dataclasses
import re
import tempfile
import tomllib
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from allocator.arms.model import ArmModel
from allocator.errors import AllocatorError, ScenarioError
from allocator.scene.scenario import load_scenario, parse_scenario

from .problems import PAPER, ROOT

URDF = ROOT / "problems" / "robots" / "open_manipulator_x.urdf"
SPEC = load_scenario(PAPER).arms[0]
TEXT = URDF.read_text(encoding="utf-8")
N_ELEMENTS = sum(1 for _ in ET.fromstring(TEXT).iter()) - 1  # all but <robot>

NUMBERS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.floats(-1e3, 1e3).map(lambda x: f"{x:.3e}"),
    st.sampled_from(["", " ", "abc", "1_0", "0x10", "1e400", "-0", "1.0.0", "1,5", " 2 ",
                     "nan", "-inf", "1e-320", "3 4", "0 0 0", "1 2", "1 2 3 4", "NaN 0 0"]),
)
MUTATION = st.tuples(st.sampled_from(["set", "drop_attribute", "drop_element"]),
                     st.integers(0, N_ELEMENTS - 1), st.integers(0, 7), NUMBERS)


def _mutate(text: str, mutations) -> str:
    root = ET.fromstring(text)
    for kind, index, which, value in mutations:
        elements = list(root.iter())[1:]
        if not elements:
            break
        el = elements[index % len(elements)]
        keys = sorted(el.attrib)
        if kind == "drop_element":
            parent = next(p for p in root.iter() if el in list(p))
            parent.remove(el)
        elif keys:
            key = keys[which % len(keys)]
            if kind == "set":
                el.set(key, value)
            else:
                del el.attrib[key]
    return ET.tostring(root, encoding="unicode")


def _xml_mass(text: str) -> float:
    """Sum of the <mass value> of every link's <inertial> [kg]."""
    root = ET.fromstring(text)
    return sum(float(m.get("value")) for link in root.findall("link")
               for i in link.findall("inertial") for m in i.findall("mass"))


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(mutations=st.lists(MUTATION, min_size=1, max_size=3))
def test_a_mutated_urdf_is_an_allocator_error_or_keeps_its_mass(mutations):
    text = _mutate(TEXT, mutations)
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "arm.urdf"
        path.write_text(text, encoding="utf-8")
        try:
            arm = ArmModel(dataclasses.replace(SPEC, urdf=path))
        except AllocatorError as e:
            assert "\n" not in str(e)
            return
    total = float(sum(i.mass for i in arm.model.inertias))  # [kg]
    assert total == pytest.approx(_xml_mass(text), rel=1e-9, abs=1e-15)
    for link in ET.fromstring(text).findall("link"):
        for inertial in link.findall("inertial"):  # every inertial that was read is whole
            assert inertial.find("mass") is not None and inertial.find("inertia") is not None


@pytest.mark.parametrize("tag", ["mass", "inertia"])
def test_every_link_losing_its_mass_or_inertia_is_refused(tag, tmp_path):
    """Exhaustive over the links: remove one <mass> or <inertia>, always an error."""
    root = ET.fromstring(TEXT)
    links = [link.get("name") for link in root.findall("link") if link.find("inertial")]
    assert len(links) == 7
    for name in links:
        r = ET.fromstring(TEXT)
        inertial = r.find(f"link[@name='{name}']/inertial")
        inertial.remove(inertial.find(tag))
        path = tmp_path / f"{name}_{tag}.urdf"
        path.write_text(ET.tostring(r, encoding="unicode"), encoding="utf-8")
        with pytest.raises(AllocatorError, match=f"link '{name}' <inertial> has no <{tag}>"):
            ArmModel(dataclasses.replace(SPEC, urdf=path))


# --- a link's principal moments and the triangle inequality -------------------------------
#
# A rigid body's principal moments satisfy I1 + I2 >= I3 for every permutation. The URDF
# check (allocator/arms/urdf.py) refuses a link whose sorted moments have
# I1 + I2 < I3 (1 - REALISABLE_SLACK), REALISABLE_SLACK = 1 % of the largest; the object's
# check (allocator/scene/scenario.py) spares only 1e-9 of it. Here the violation v is
# written out: I1 + I2 = (1 - v) I3, so v > 0 breaks the inequality by v of I3.

TRIANGLE_SLACK = 1e-2  # the URDF check's stated tolerance, as a share of the largest moment
LINK = "link3"
SCALE = 2e-4  # [kg·m²] the size of a link's moments


def _moments(v: float, largest_axis: int) -> np.ndarray:
    """Diagonal principal moments with I1 + I2 = (1 - v) I3, I3 on ``largest_axis`` [kg·m²]."""
    small = [0.45 * (1 - v), 0.55 * (1 - v)]
    m = small[:largest_axis] + [1.0] + small[largest_axis:]
    return SCALE * np.array(m)


def _rotation(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Rz(yaw) Ry(pitch) Rx(roll), angles in degrees, written out here."""
    a, b, c = np.radians([roll, pitch, yaw])
    rx = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    ry = np.array([[np.cos(b), 0, np.sin(b)], [0, 1, 0], [-np.sin(b), 0, np.cos(b)]])
    rz = np.array([[np.cos(c), -np.sin(c), 0], [np.sin(c), np.cos(c), 0], [0, 0, 1]])
    return rz @ ry @ rx


ROTATIONS = {"diagonal": None, "rotated": (35.0, 50.0, -25.0)}


def _tensor(v: float, largest_axis: int, rotation: str) -> np.ndarray:
    inertia = np.diag(_moments(v, largest_axis))
    if ROTATIONS[rotation] is not None:
        R = _rotation(*ROTATIONS[rotation])
        inertia = R @ inertia @ R.T
        inertia = (inertia + inertia.T) / 2
    return inertia


def _diagonal_is_a_triangle(inertia: np.ndarray) -> bool:
    d = np.sort(np.diag(inertia))
    return d[0] + d[1] >= d[2]


def _with_link_inertia(tmp_path: Path, inertia: np.ndarray) -> Path:
    root = ET.fromstring(TEXT)
    el = root.find(f"link[@name='{LINK}']/inertial/inertia")
    for key, (r, c) in {"ixx": (0, 0), "ixy": (0, 1), "ixz": (0, 2), "iyy": (1, 1),
                        "iyz": (1, 2), "izz": (2, 2)}.items():
        el.set(key, repr(float(inertia[r, c])))
    path = tmp_path / "arm.urdf"
    path.write_text(ET.tostring(root, encoding="unicode"), encoding="utf-8")
    return path


@pytest.mark.parametrize("rotation", list(ROTATIONS))
@pytest.mark.parametrize("largest_axis", [0, 1, 2])
@pytest.mark.parametrize("violation", [0.02, 0.05, 0.10])
def test_a_link_breaking_the_triangle_inequality_is_refused(violation, largest_axis,
                                                            rotation, tmp_path):
    inertia = _tensor(violation, largest_axis, rotation)
    if rotation != "diagonal":  # only the eigenvalues tell: the diagonal alone passes
        assert _diagonal_is_a_triangle(inertia)
        assert np.abs(inertia - np.diag(np.diag(inertia))).max() > 0.1 * SCALE
    path = _with_link_inertia(tmp_path, inertia)
    with pytest.raises(ScenarioError) as info:
        ArmModel(dataclasses.replace(SPEC, urdf=path))
    message = str(info.value)
    assert f"link '{LINK}'" in message and str(path) in message
    assert "principal moments" in message and "rigid body" in message
    assert "\n" not in message
    # the moments it quotes are the ones the link was built from (sorted, to 4 digits)
    quoted = re.search(r"principal moments (.*) kg·m²", message).group(1)
    assert np.allclose([float(x) for x in quoted.split(", ")],
                       np.sort(_moments(violation, largest_axis)), rtol=1e-3)


@pytest.mark.parametrize("rotation", list(ROTATIONS))
@pytest.mark.parametrize("largest_axis", [0, 2])
@pytest.mark.parametrize("violation", [-0.3, 0.0, TRIANGLE_SLACK / 2])
def test_a_link_within_the_triangle_inequality_is_accepted(violation, largest_axis,
                                                           rotation, tmp_path):
    """Met (v <= 0), or broken by half the stated tolerance: the link is read as written."""
    inertia = _tensor(violation, largest_axis, rotation)
    path = _with_link_inertia(tmp_path, inertia)
    arm = ArmModel(dataclasses.replace(SPEC, urdf=path))
    # Pinocchio's body that holds link3 has link3's inertia about its CoM, in its frame
    moments = [np.linalg.eigvalsh(i.inertia) for i in arm.model.inertias]
    assert any(np.allclose(m, np.sort(_moments(violation, largest_axis)), rtol=1e-9)
               for m in moments)


@pytest.mark.parametrize("rotation", list(ROTATIONS))
@pytest.mark.parametrize("violation", [0.0, 0.02, 0.05, 0.10])
def test_the_objects_inertia_and_the_triangle_inequality(violation, rotation):
    """The object's check spares 1e-9 only: equality is accepted, 2–10 % beyond refused."""
    data = tomllib.loads(PAPER.read_text(encoding="utf-8"))
    inertia = _tensor(violation, 1, rotation) * 100  # [kg·m²], a box-sized object
    data["object"] = {"mass": 2.0, "inertia": inertia.tolist()}
    if violation == 0.0:
        s = parse_scenario(data, base_dir=PAPER.parent, path=str(PAPER))
        assert np.array_equal(s.object.inertia, inertia)
        return
    with pytest.raises(ScenarioError, match=r"object\.inertia: principal moments .*"
                                            r"\(triangle inequality\)"):
        parse_scenario(data, base_dir=PAPER.parent, path=str(PAPER))
