"""Hand-over: frame transform, start time, books from the series, refusal of bad hand-overs."""
import math

import numpy as np
import pytest

from cases.bundled import resolve
from cases.handover_site import handover_site
from cases.scene import load_scene
from coupling.boundary import BoundarySeries, write_boundary
from coupling.handover import HandoverError, check_handover, make_inflow, volume_through
from coupling.site import Frame, HandoverLine, HandoverSite, NearshoreFace

G = 9.81
D0, A, TC, TAU = 0.1, 0.02, 9.0, 1.0       # a long-wave pulse at the line (depth 0.1 m)


def pulse_series(path, t_end=16.0, x_line=2.0):
    """eta = A sech^2((t - TC)/TAU) uniform along the line x = x_line, u = -sqrt(g/d) eta
    (a linear long wave travelling shoreward, towards -x)."""
    t = np.arange(0.0, t_end + 1e-9, 0.02)
    ys = np.linspace(0.0, 0.2, 5)
    eta = (A / np.cosh((t - TC) / TAU) ** 2)[:, None] * np.ones(ys.size)
    u = -math.sqrt(G / D0) * eta
    write_boundary(path, t, D0 + eta, u, 0 * u, eta, np.full(ys.size, x_line), ys, ys - ys[0])
    return path


@pytest.fixture(scope="module")
def scene():
    return load_scene(resolve("coupled_beach"))


def test_frame_round_trip_and_rotation_of_vectors():
    f = Frame((10.0, -3.0), 90.0)
    p = np.array([[1.0, 2.0], [-4.0, 0.5]])
    assert np.allclose(f.to_nearshore(f.to_offshore(p)), p)
    # rotated by 90 deg: the nearshore x axis points along offshore +y
    assert np.allclose(f.to_offshore([1.0, 0.0]) - f.origin, [[0.0, 1.0]])
    un, vn = f.velocity_to_nearshore(np.array([0.0]), np.array([2.0]))
    assert np.allclose([un[0], vn[0]], [2.0, 0.0])


def test_make_inflow_starts_at_arrival_and_books_the_series_volume(scene, tmp_path):
    from cases.stage_nearshore import particle_setup
    path = pulse_series(tmp_path / "boundary.nc")
    P, prm = particle_setup(scene)
    inflow, start, books = make_inflow(handover_site(scene), P, prm, path)
    # first |eta| > threshold: A sech^2(x) = thr -> |t - TC| = TAU acosh(sqrt(A/thr)); one sample early
    t_arr = TC - TAU * math.acosh(math.sqrt(A / scene.coupling.threshold))
    assert t_arr - 0.02 - 1e-9 <= start <= t_arr + 1e-9
    assert P.count(2) > 0                                   # the face's strip is buffer
    # volume through the line from the series = the analytic integral of h u over the window
    series = BoundarySeries.open(path)
    v = volume_through(series, np.array([0.1]), start, 15.0, 0.2)
    tt = np.linspace(start, 15.0, 20001)
    eta = A / np.cosh((tt - TC) / TAU) ** 2
    exact = np.trapezoid((D0 + eta) * math.sqrt(G / D0) * eta, tt) * 0.2
    assert v == pytest.approx(exact, rel=2e-3)
    assert books()["volume_through_line"] == 0.0            # nothing has run yet


@pytest.mark.parametrize("change, key", [
    ({"nearshore.spacing": 0.04}, "nearshore.spacing"),          # < 4 particles over the crest
    ({"coupling.threshold": 0.05}, "threshold"),                 # the wave never arrives
    ({"scene.duration": 30.0}, "scene.duration"),                # series ends at 16 s
])
def test_bad_handover_is_refused_naming_the_key(scene, tmp_path, change, key):
    path = pulse_series(tmp_path / "boundary.nc")
    bad = scene.with_values(**change)
    with pytest.raises(HandoverError, match=key.replace(".", r"\.")) as err:
        check_handover(handover_site(bad), BoundarySeries.open(path))
    assert isinstance(err.value, ValueError)


@pytest.mark.parametrize("change, key", [
    ({"coupling.line": {"x": 1.0}}, "line"),                      # not on the seaward face
    ({"coupling.origin": [0.0, 5.0]}, "origin"),                  # domain off the offshore grid
])
def test_a_handover_geometry_that_cannot_work_is_refused_when_the_scene_is_read(scene, change, key):
    from cases.validation import SceneError
    with pytest.raises(SceneError, match=rf"\[coupling\] {key} = "):
        scene.with_values(**change)


def test_the_face_at_the_coupling_line_is_open_without_being_listed(scene):
    assert "east" in scene.with_values(**{"nearshore.open": ["top"]}).nearshore.open


def test_a_handover_given_without_a_scene_is_the_scenes(scene, tmp_path):
    # the coupling reads typed inputs, not a Scene: a site written out by hand, as a user's
    # script would, finds the same start, columns and crest as the scene's; and a threshold
    # the wave never reaches is refused by the key it names
    path = pulse_series(tmp_path / "boundary.nc")
    c, near, off = scene.coupling, scene.nearshore, scene.offshore
    site = HandoverSite(
        line=HandoverLine(points=((2.0, 0.0), (2.0, 0.2)), axis="x", origin=tuple(c.origin),
                          rotation=c.rotation, threshold=c.threshold),
        near=NearshoreFace(dimension=near.dimension, domain_min=tuple(near.domain_min),
                           domain_max=tuple(near.domain_max), spacing=near.spacing,
                           open=tuple(near.open)),
        offshore_extent=tuple(off.extent), offshore_dx=off.dx, end_time=scene.duration)
    series = BoundarySeries.open(path)
    mine, theirs = check_handover(site, series), check_handover(handover_site(scene), series)
    assert [tuple(c.points[0]), tuple(c.points[-1])] == [(2.0, 0.0), (2.0, 0.2)]
    assert mine["start_time"] == theirs["start_time"] > 0
    assert np.array_equal(mine["s"], theirs["s"]) and mine["crest_depth"] == theirs["crest_depth"]
    import dataclasses
    late = dataclasses.replace(site, line=dataclasses.replace(site.line, threshold=1.0))
    with pytest.raises(HandoverError, match=r"\[coupling\] threshold = 1\.0"):
        check_handover(late, series)


def test_missing_boundary_series_is_refused(scene):
    with pytest.raises(ValueError, match="--from"):
        make_inflow(handover_site(scene), None, None, None)


def test_line_off_the_seaward_face_is_refused(scene, tmp_path):
    from cases.validation import SceneError
    with pytest.raises(SceneError, match="seaward face"):
        scene.with_values(**{"coupling.line": {"x": 1.0}})


@pytest.mark.slow
def test_coupled_beach_runs_end_to_end_and_reruns_from_its_boundary(tmp_path):
    """`sojo run coupled_beach` through the pipeline, then the nearshore stage alone from the
    boundary.nc it wrote (`--from`): the same books (about 3 minutes on one core)."""
    import json

    from cases.pipeline import run_scene
    scene = load_scene(resolve("coupled_beach"))
    s1 = run_scene(scene, tmp_path / "a", progress=False)
    assert s1["stages"]["offshore"]["ran"] and s1["stages"]["nearshore"]["ran"]
    b1 = s1["coupling"]
    assert abs(b1["entered_error"]) < 0.05
    s2 = run_scene(scene, tmp_path / "b", progress=False,
                   from_boundary=str(tmp_path / "a" / "boundary.nc"))
    assert not s2["stages"]["offshore"]["ran"]
    assert s2["coupling"]["volume_entered"] == b1["volume_entered"]
    # the same series, so the same volume through the line; and summary.json carries the
    # books the run returned
    assert s2["coupling"]["volume_through_line"] == b1["volume_through_line"]
    written = json.loads((tmp_path / "b" / "summary.json").read_text())["coupling"]
    for key in ("volume_through_line", "volume_entered", "volume_left", "entered_error"):
        assert written[key] == pytest.approx(s2["coupling"][key], rel=1e-12, nan_ok=True), key


def test_the_plan_warns_when_the_offshore_grid_misses_the_nearshore_coast():
    # the plant's 50 m offshore cells hold neither its +3 m seawall nor its buildings: its
    # books then measure two coasts (entered -24.5 %; on the offshore's own coast -0.8 %)
    from cases.planner import make_plan
    from cases.coast import coast_mismatch
    plant = load_scene(resolve("plant"))
    m = coast_mismatch(plant)
    assert 3.0 < m["max_rise_m"] < 3.5          # the seawall (+3 m) over the 50 m bed's ramp
    assert [n for n, _ in m["buildings"]] == ["main", "turbine", "pump_house"]
    warn = make_plan(plant).nearshore.warning
    assert "does not see the nearshore's coast" in warn and "main" in warn
    # coupled_beach's slope is the offshore plane itself: no warning
    beach = load_scene(resolve("coupled_beach"))
    assert abs(coast_mismatch(beach)["max_rise_m"]) < 1e-9
    assert make_plan(beach).nearshore.warning is None
