"""Only the effects a scene calls for: each switch the planner reads changes what actually runs.

Issue 7: no SPH when only offshore gauges are wanted, no FEM without loads, and the physical
terms (Kajiura filter, friction) on or off as the scene says — shown here on what the run
writes, not on the plan alone.
"""
import json

import numpy as np
import xarray as xr

from cases.bundled import bundled_scenes
from cases.pipeline import run_scene
from cases.scene import load_scene


def scene(name, **values):
    return load_scene(bundled_scenes()[name]).with_values(**values)


def test_plant_asked_only_for_gauges_runs_no_sph_and_no_fem(tmp_path):
    sc = scene("plant", **{"scene.outputs": ["gauges"], "offshore.grid.dx": 250.0})
    summary = run_scene(sc, tmp_path, progress=False)
    st = json.loads((tmp_path / "summary.json").read_text())["stages"]
    assert st["offshore"]["ran"] and st["offshore"]["steps"] > 0
    for skipped in ("nearshore", "loads"):
        assert not st[skipped]["ran"]
    assert "no requested output needs it" in st["nearshore"]["reason"]
    # the saving is the planner's estimate of the SPH stage it did not run (minutes)
    assert st["nearshore"]["estimated_saving_s"] > 10
    assert (tmp_path / "gauges.nc").exists()
    for absent in ("particles", "particles.xdmf", "boundary.nc", "probes.nc", "loads.nc",
                   "structure.vtu"):
        assert not (tmp_path / absent).exists(), absent
    assert summary["stages"]["offshore"]["ran"]


def test_building_without_loads_output_runs_sph_but_no_fem(tmp_path):
    sc = scene("flood_building", **{"scene.outputs": ["probes"], "nearshore.spacing": 0.05,
                                    "scene.duration": 0.1})
    run_scene(sc, tmp_path, progress=False)
    st = json.loads((tmp_path / "summary.json").read_text())["stages"]
    assert st["nearshore"]["ran"] and st["nearshore"]["steps"] > 0
    assert not st["loads"]["ran"] and "'loads' is not among scene.outputs" in st["loads"]["reason"]
    assert st["loads"]["estimated_saving_s"] > 0
    assert (tmp_path / "probes.nc").exists()
    assert not (tmp_path / "loads.nc").exists() and not (tmp_path / "structure.vtu").exists()


def _first_eta(out):
    """eta at t = 0 over the sea (on land eta = h + z is the bed)."""
    with xr.open_dataset(out / "offshore.nc") as ds:
        eta = ds["eta"].isel(time=0).values.astype(float)
        return np.where(ds["z"].values < 0, eta, np.nan)


def test_kajiura_switch_changes_the_initial_water_level(tmp_path):
    """Kajiura (1963): the filtered uplift is smoother — lower peak, same volume — than the
    raw Okada uplift; with kajiura = false the run starts from the raw one."""
    base = {"scene.duration": 10.0, "scene.outputs": ["snapshots"], "offshore.snapshot_every": 10.0}
    on, off = tmp_path / "on", tmp_path / "off"
    run_scene(scene("okada_coast", **base), on, progress=False)
    sc_off = scene("okada_coast", **base, **{"offshore.source.kajiura": False})
    summary = run_scene(sc_off, off, progress=False)
    assert not summary["effects"]["kajiura_filter"]["on"]
    eta_on, eta_off = _first_eta(on), _first_eta(off)
    assert np.nanmax(eta_on) < np.nanmax(eta_off)
    wet = np.isfinite(eta_on) & np.isfinite(eta_off)
    assert abs(np.sum(eta_on[wet]) - np.sum(eta_off[wet])) < 0.02 * np.sum(np.abs(eta_off[wet]))


def test_friction_switch_slows_the_dam_break(tmp_path):
    """Manning friction (on when manning_n > 0) takes momentum out: the dam-break discharge
    at the gate falls below the frictionless (Stoker) one."""
    base = {"scene.outputs": ["gauges"]}
    smooth, rough = tmp_path / "smooth", tmp_path / "rough"
    run_scene(scene("dam_break_1d", **base), smooth, progress=False)
    summary = run_scene(scene("dam_break_1d", **base, **{"offshore.manning_n": 0.05}), rough,
                        progress=False)
    assert summary["effects"]["friction"]["on"]
    with xr.open_dataset(smooth / "gauges.nc") as a, xr.open_dataset(rough / "gauges.nc") as b:
        ua, ub = a["u"].values.astype(float), b["u"].values.astype(float)
    moving = np.abs(ua) > 1e-3
    assert moving.any()
    assert np.all(np.abs(ub[moving]) <= np.abs(ua[moving]) + 1e-6)
    assert np.abs(ub[moving]).mean() < 0.95 * np.abs(ua[moving]).mean()


def _far_building_scene(walls):
    b1 = {"name": "B1", "min": [0.4, 0.2, 0.0], "max": [0.85, 0.6, 0.3], "wall": 0.075,
          "openings": [{"face": "east", "min": [0.85, 0.34, 0.0], "max": [0.85, 0.46, 0.2]}]}
    far = {"name": "far", "min": [0.02, 0.05, 0.0], "max": [0.3, 0.35, 0.3], "wall": 0.075}
    probes = [{"name": "front_face", "kind": "force", "building": "B1", "face": "east"},
              {"name": "column_base", "kind": "pressure", "at": [1.8, 0.4, 0.05]},
              {"name": "bore", "kind": "water_level", "at": [1.1, 0.4]}]
    return scene("flood_building", **{"scene.outputs": ["probes"], "nearshore.spacing": 0.05,
                                      "scene.duration": 0.3, "nearshore.buildings": [b1, far],
                                      "nearshore.probes": probes, "nearshore.walls": walls})


def test_walls_of_a_building_the_water_never_reaches_are_never_made(tmp_path):
    """nearshore.walls = "expanding" (the default with buildings): wall particles exist only
    where the water came within a kernel support; the far building gets none, and the flow
    (probe series) equals the run with every wall built up front (order of sums only)."""
    lazy = run_scene(_far_building_scene("expanding"), tmp_path / "lazy", progress=False)
    full = run_scene(_far_building_scene("up_front"), tmp_path / "full", progress=False)
    w = lazy["stages"]["nearshore"]["walls"]
    assert w["not_reached"] == ["far"]
    assert w["by_building"]["far"]["made"] == 0 and w["by_building"]["far"]["candidates"] > 0
    # B1 carries a force probe, so its walls are made up front
    assert w["by_building"]["B1"]["made"] == w["by_building"]["B1"]["candidates"]
    assert "walls" not in full["stages"]["nearshore"]
    assert lazy["stages"]["nearshore"]["particles_start"] < full["stages"]["nearshore"]["particles_start"]
    with xr.open_dataset(tmp_path / "lazy" / "probes.nc") as a, \
            xr.open_dataset(tmp_path / "full" / "probes.nc") as b:
        assert a.sizes["time"] == b.sizes["time"]
        assert np.nanmax(a["pressure"].values) > 1e3 and np.nanmax(a["force"].values) > 1.0
        assert np.isfinite(a["water_level"].values).any()
        np.testing.assert_allclose(a["water_level"].values, b["water_level"].values, rtol=1e-7,
                                   atol=1e-9)
        np.testing.assert_allclose(a["pressure"].values, b["pressure"].values, rtol=1e-7, atol=1e-6)
        np.testing.assert_allclose(a["force"].values, b["force"].values, rtol=1e-7, atol=1e-6)


def test_loads_on_walls_one_particle_thick_carry_a_warning():
    """A wall one particle thick has one pressure for both sides: the plan says so."""
    from cases.planner import make_plan
    plan = make_plan(scene("plant"))
    assert "walls thinner than 2 particle spacings: main" in plan.stages["loads"]["warning"]
    fine = make_plan(scene("plant", **{"nearshore.spacing": 0.5}))
    assert "warning" not in fine.stages["loads"]
