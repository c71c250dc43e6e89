"""Scene check: a pressure probe inside a solid or outside the domain is refused before
anything runs, naming the probe; a probe on a face gets that face's normal (issue 15)."""
import tomllib

import pytest

from cases.bundled import SCENES
from cases.scene import parse_scene
from cases.stage_nearshore import probe_specs
from cases.validation import SceneError


def _scene(name):
    return tomllib.loads((SCENES / f"{name}.toml").read_text())


@pytest.mark.parametrize("scene, at, what, spacing", [
    ("dam_break_3d", [0.744, 0.5, 0.08], "obstacle 0", None),     # 0.08 m from every face
    # 0.04 m inside B1's east face (0.075 m wall; spacing 0.025: more than one spacing)
    ("flood_building", [0.81, 0.25, 0.1], "building B1 .wall", None),
    # 0.02 m inside a 0.05 m inner wall, at spacing 0.0125
    ("flood_building", [0.62, 0.4, 0.1], "inner wall 0", 0.0125),
])
def test_pressure_probe_inside_a_solid_is_refused_with_its_name(scene, at, what, spacing):
    """More than one spacing inside a solid (the check's tolerance, a face is known to one
    particle): refused, naming the probe and the solid."""
    data = _scene(scene)
    if spacing:
        data["nearshore"]["spacing"] = spacing
    data["nearshore"]["probes"].append({"name": "misplaced", "kind": "pressure", "at": at})
    with pytest.raises(SceneError, match=rf"nearshore.probes.*'misplaced'.*{what}"):
        parse_scene(data)


def test_probe_on_a_face_gets_its_normal_and_a_given_normal_or_bandwidth_is_kept():
    data = _scene("dam_break_3d")
    data["nearshore"]["probes"].append({"name": "P2", "kind": "pressure", "at": [0.8245, 0.471, 0.061],
                                        "normal": [1.0, 0.0, 0.0], "bandwidth_hz": 500.0})
    specs = {p["name"]: p for p in probe_specs(parse_scene(data).nearshore)}
    assert specs["P1"]["normal"] == [1.0, 0.0, 0.0]          # the box face, not the floor
    assert specs["P2"]["normal"] == [1.0, 0.0, 0.0] and specs["P2"]["bandwidth_hz"] == 500.0
    assert "normal" not in specs["H_reservoir"]
    data["nearshore"]["probes"][-1]["normal"] = [0.0, 0.0, 0.0]
    with pytest.raises(SceneError, match="normal"):
        parse_scene(data)


def test_pressure_probe_within_one_spacing_inside_a_wall_is_a_face_sensor():
    """0.02 m inside B1's east face at spacing 0.025: read on the face (x = 0.85), with its
    normal (+x, into the water); at spacing 0.0125 the same point is refused."""
    data = _scene("flood_building")
    data["nearshore"]["probes"].append({"name": "in_wall", "kind": "pressure",
                                        "at": [0.83, 0.25, 0.1]})
    specs = {p["name"]: p for p in probe_specs(parse_scene(data).nearshore)}
    assert specs["in_wall"]["normal"] == [1.0, 0.0, 0.0]
    assert specs["in_wall"]["at"] == pytest.approx([0.85, 0.25, 0.1], abs=1e-8)
    data["nearshore"]["spacing"] = 0.0125
    with pytest.raises(SceneError, match="'in_wall'.*building B1 .wall"):
        parse_scene(data)
