"""The URDF side fuzzed: the bundled arm's XML mutated at random.

Attributes get other values (words, NaN, inf, negative and huge numbers, padded
or underscored numbers), attributes and elements disappear. Whatever comes out
of the model is either an :class:`AllocatorError` subclass, or a model whose
total mass is the sum of the ``<mass>`` values in the XML it was built from:
never a link that became massless without a word.
"""

from __future__ import annotations

import dataclasses
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from allocator.arms.model import ArmModel
from allocator.errors import AllocatorError
from allocator.scene.scenario import load_scenario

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
