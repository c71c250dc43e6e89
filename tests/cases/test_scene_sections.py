"""What a stage would refuse when it starts is refused when the scene is read.

The scene checker holds the solvers' own bounds (offshore cfl per scheme, EISPH cfl and
alpha), so a scene that passes `sojo plan` never dies building its solver after another
stage has run; and the bounds are the solvers' (a drift between them fails here)."""
import pytest

from cases import scene as sc
from cases.bundled import bundled_scenes
from cases.scene import load_scene
from cases.validation import SceneError


def test_the_checker_holds_the_solvers_own_bounds():
    from nearshore.eisph import ALPHA_MAX, EISPHParams
    from offshore.shallow_water import MAX_CFL
    assert sc.OFFSHORE_MAX_CFL == MAX_CFL
    assert sc.NEARSHORE_ALPHA_MAX == ALPHA_MAX
    EISPHParams(2, 0.01, cfl=sc.NEARSHORE_MAX_CFL)
    with pytest.raises(ValueError, match="cfl"):
        EISPHParams(2, 0.01, cfl=sc.NEARSHORE_MAX_CFL * 1.01)


@pytest.mark.parametrize("scene, change, message", [
    ("dam_break_1d", {"offshore.cfl": 0.7}, "[offshore] cfl = 0.7: must be <= 0.5"),
    ("dam_break_2d", {"nearshore.cfl": 0.7}, "[nearshore] cfl = 0.7: must be <= 0.5"),
    ("dam_break_2d", {"nearshore.alpha": 0.01}, "[nearshore] alpha = 0.01: must be <= 0.001"),
])
def test_a_setting_the_solver_refuses_is_refused_when_read(scene, change, message):
    s = load_scene(bundled_scenes()[scene])
    with pytest.raises(SceneError) as err:
        s.with_values(**change)
    assert message in str(err.value)


def test_a_setting_within_the_solver_bounds_builds_its_solver():
    """The other side: the largest allowed values are accepted by the solvers themselves."""
    from cases.stage_nearshore import particle_setup
    s = load_scene(bundled_scenes()["dam_break_2d"]).with_values(
        **{"nearshore.cfl": 0.5, "nearshore.alpha": 0.001, "nearshore.spacing": 0.02})
    _, prm = particle_setup(s)
    assert prm.cfl == 0.5 and prm.alpha == 0.001
    from cases.stage_offshore import build_offshore
    o = load_scene(bundled_scenes()["dam_break_1d"]).with_values(**{"offshore.cfl": 0.5})
    sw, _, _ = build_offshore(o)
    assert sw.calc_time_step() > 0


def test_a_2d_force_probe_names_a_face_2d_buildings_have():
    s = load_scene(bundled_scenes()["dam_break_2d"])
    b = [{"name": "B", "min": [0.4, 0.0], "max": [0.5, 0.1], "wall": 0.01}]
    ok = s.with_values(**{"nearshore.buildings": b, "nearshore.probes": [
        {"name": "f", "kind": "force", "building": "B", "face": "west"}]})
    assert ok.nearshore.probes[0].face == "west"
    with pytest.raises(SceneError, match="face = 'south': unknown"):
        s.with_values(**{"nearshore.buildings": b, "nearshore.probes": [
            {"name": "f", "kind": "force", "building": "B", "face": "south"}]})


def test_a_boundary_output_without_a_coupling_line_is_refused():
    s = load_scene(bundled_scenes()["okada_coast"])
    with pytest.raises(SceneError, match="'boundary' is the series on the coupling line"):
        s.with_values(**{"scene.outputs": ["gauges", "boundary"]})
