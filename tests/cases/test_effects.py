"""Only the effects a scene calls for: each switch the planner reads changes what actually runs.

Issue 7: no SPH when only offshore gauges are wanted, no FEM without loads, and the physical
terms (Kajiura filter, friction, Coriolis, the nonlinear leapfrog's regions) on or off as the
scene says — shown here on what the run writes, not on the plan alone.
"""
import json
import math

import numpy as np
import pytest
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
    assert "walls thinner than 2 particle spacings: main" in plan.loads.warning
    fine = make_plan(scene("plant", **{"nearshore.spacing": 0.5}))
    assert fine.loads.warning is None


def test_auto_coriolis_follows_the_rossby_criterion():
    """coriolis = "auto" is on where the domain L exceeds 0.1 Rossby radius R = sqrt(g H)/|f|
    (f = 2 Omega sin(latitude)): the 320 km okada_coast over 4 km of water at 38 N has L/R =
    0.15, the 20 km plant over 400 m 0.03; on the equator f = 0 and R is infinite."""
    from cases.planner import make_plan
    coast = make_plan(scene("okada_coast")).effects["coriolis"]
    assert coast.on and coast.domain_over_rossby > 0.1
    assert coast.coriolis_f == pytest.approx(2 * 7.2921e-5 * math.sin(math.radians(38.0)))
    assert "L / R > 0.1" in coast.criterion and coast.estimated_cost_s is not None
    plant = make_plan(scene("plant")).effects["coriolis"]
    assert not plant.on and plant.domain_over_rossby < 0.1 and plant.coriolis_f == 0.0
    assert plant.estimated_saving_s > 0
    equator = make_plan(scene("okada_coast", **{"offshore.latitude": 0.0})).effects["coriolis"]
    assert not equator.on and equator.domain_over_rossby == 0.0
    forced = make_plan(scene("plant", **{"offshore.coriolis": True})).effects["coriolis"]
    assert forced.on and forced.reason == "coriolis = true"


def _gauges(out):
    # decode_times=False: the seconds themselves (time is "seconds since" a nominal epoch)
    with xr.open_dataset(out / "gauges.nc", decode_times=False) as ds:
        g = {k: ds[k].values.astype(float) for k in ("eta", "u", "v")}
        g["time"], g["names"] = ds["time"].values.astype(float), list(ds["gauge"].values)
        return g


def test_coriolis_switch_turns_the_flow_on_the_plant_run(tmp_path):
    """coriolis = true at 38 N: f = 9.0e-5 s^-1 acts on the offshore run (its summary says so),
    and the gauges' flow turns as the rotating shallow-water equations say: the switch adds
    dv/dt = -f u (plus -g d(eta_on - eta_off)/dy, small while L/R = 0.03), so at the deep
    shelf gauge v_on - v_off follows -f int_0^t u dt (measured: max 5.93e-3 against 5.59e-3
    m/s, correlation 0.994; within 20 %), while eta changes much less."""
    base = {"scene.outputs": ["gauges"], "offshore.grid.dx": 250.0}
    on, off = tmp_path / "on", tmp_path / "off"
    s_on = run_scene(scene("plant", **base, **{"offshore.coriolis": True}), on, progress=False)
    s_off = run_scene(scene("plant", **base), off, progress=False)
    assert s_on["effects"]["coriolis"]["on"] and not s_off["effects"]["coriolis"]["on"]
    f = 2 * 7.2921e-5 * math.sin(math.radians(38.0))
    assert s_on["stages"]["offshore"]["coriolis_f"] == pytest.approx(f)
    assert s_off["stages"]["offshore"]["coriolis_f"] == 0.0
    a, b = _gauges(on), _gauges(off)
    k = b["names"].index("shelf")
    t, u = b["time"], b["u"][:, k]
    turned = -f * np.concatenate([[0.0], np.cumsum(0.5 * (u[1:] + u[:-1]) * np.diff(t))])
    dv = a["v"][:, k] - b["v"][:, k]
    assert np.abs(dv).max() == pytest.approx(np.abs(turned).max(), rel=0.2)
    assert np.corrcoef(dv, turned)[0, 1] > 0.95          # the sign too: f > 0 turns u to -v
    assert np.abs(a["eta"] - b["eta"]).max() < 0.01 * np.abs(b["eta"]).max()


@pytest.mark.slow      # ~70 s on 2 cores (CI's 30 minutes)
def test_nonlinear_depth_changes_the_faces_computed_nonlinear(tmp_path):
    """okada_coast on the nonlinear leapfrog: "auto" runs the nonlinear terms only shallower than
    h_nl = (100 a0 h0^(1/4))^(4/5) = 599 m (the shelf and the coast), "everywhere" on every face;
    the run reports the fraction of faces it computed nonlinear, the planner the cells and the
    time saved, and the gauges hardly move (a/h < 0.01 where the terms are dropped)."""
    base = {"scene.outputs": ["gauges"], "offshore.scheme": "nonlinear", "scene.duration": 600.0}
    auto, full = tmp_path / "auto", tmp_path / "full"
    s_auto = run_scene(scene("okada_coast", **base), auto, progress=False)
    s_full = run_scene(scene("okada_coast", **base, **{"offshore.nonlinear_depth": "everywhere"}),
                       full, progress=False)
    nl_auto, nl_full = s_auto["effects"]["nonlinearity"], s_full["effects"]["nonlinearity"]
    assert nl_auto["threshold_depth_m"] == pytest.approx(599, rel=2e-3)
    assert 0.05 < s_auto["stages"]["offshore"]["nonlinear_faces"] < 0.2
    assert nl_auto["faces_nonlinear"] == s_auto["stages"]["offshore"]["nonlinear_faces"]
    assert nl_auto["fraction_cells"] == pytest.approx(nl_auto["faces_nonlinear"], abs=0.01)
    assert nl_auto["estimated_saving_s"] > 0
    assert s_full["stages"]["offshore"]["nonlinear_faces"] == 1.0
    assert nl_full["threshold_depth_m"] == math.inf and nl_full["estimated_saving_s"] == 0.0
    a, b = _gauges(auto), _gauges(full)
    assert not np.array_equal(a["eta"], b["eta"])
    assert np.abs(a["eta"] - b["eta"]).max() < 0.01 * np.abs(b["eta"]).max()


@pytest.mark.slow      # ~60 s on 2 cores (CI's 30 minutes); tests/offshore/test_dispersion.py in CI
def test_dispersion_switch_runs_the_boussinesq_term_on_the_leapfrog(tmp_path):
    """okada_coast on the nonlinear leapfrog: the source's kH = 0.42 puts the long-wave phase
    speed 2.8 % above Airy's (>= 2 %), so dispersion = "auto" runs the linear Boussinesq term
    (the run says so); on fv2 the planner says it has none and what it would cost.
    The effect has the sign and size linear dispersion gives: every component of the
    Boussinesq relation omega^2 = g H k^2 / (1 + (kH)^2/3) is slower than sqrt(g H), by
    d_p = 1 - (1 + (kH)^2/3)^(-1/2) = 2.8 % in phase and about 3 d_p in group speed at the
    source's kH, less over the shallower slope; so at the shelf gauge the crest comes later
    and lower than without: its delay over the travel time T (the crest's arrival without
    dispersion) lies within [0.5, 3] d_p T. Measured: 28.5 s after T = 675 s (1.5 d_p T),
    1.530 m against 1.609 m."""
    import re

    from cases.planner import make_plan
    base = {"scene.outputs": ["gauges"], "offshore.scheme": "nonlinear", "scene.duration": 800.0}
    on, off = tmp_path / "on", tmp_path / "off"
    s_on = run_scene(scene("okada_coast", **base), on, progress=False)
    s_off = run_scene(scene("okada_coast", **base, **{"offshore.dispersion": False}), off,
                      progress=False)
    d_on, d_off = s_on["effects"]["dispersion"], s_off["effects"]["dispersion"]
    assert d_on["on"] and d_on["ran"] and s_on["stages"]["offshore"]["dispersion"]
    assert "2.8%" in d_on["criterion"] and d_on["estimated_cost_s"] > 0
    assert not d_off["on"] and not d_off["ran"] and d_off["reason"] == "dispersion = false"
    a, b = _gauges(on), _gauges(off)
    kH = float(re.search(r"kH = ([0-9.]+)", d_on["criterion"]).group(1))
    d_p = 1.0 - (1.0 + kH ** 2 / 3.0) ** -0.5
    k = b["names"].index("shelf")
    i_on, i_off = int(np.argmax(a["eta"][:, k])), int(np.argmax(b["eta"][:, k]))
    t_travel = b["time"][i_off]
    assert t_travel < b["time"][-1] - 30.0              # the crest passed well inside the run
    delay = a["time"][i_on] - t_travel
    assert 0.5 * d_p * t_travel <= delay <= 3.0 * d_p * t_travel, (delay, d_p * t_travel)
    assert 0.0 < 1.0 - a["eta"][i_on, k] / b["eta"][i_off, k] < 0.2
    fv2 = make_plan(scene("okada_coast")).effects["dispersion"]
    assert not fv2.on and "fv2 has no dispersive form" in fv2.reason
