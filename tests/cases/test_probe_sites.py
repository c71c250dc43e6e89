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


@pytest.mark.parametrize("scene, at, what", [
    ("dam_break_3d", [0.7, 0.4, 0.1], "obstacle 0"),
    ("flood_building", [0.83, 0.25, 0.1], "building B1 .wall"),
    ("flood_building", [0.62, 0.4, 0.1], "inner wall 0"),
])
def test_pressure_probe_inside_a_solid_is_refused_with_its_name(scene, at, what):
    data = _scene(scene)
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
