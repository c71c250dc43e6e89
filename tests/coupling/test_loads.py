"""Quasi-static load definition, FEMA P-646 estimates, loads.nc."""
import numpy as np
import pytest
import xarray as xr

from coupling.loads import fema_p646_estimates, quasi_static_load, write_loads


def test_running_median_removes_short_impact_spike_and_keeps_the_quasi_static_plateau():
    t = np.arange(0.0, 2.0, 1e-3)
    F0, spike = 150.0, 900.0
    f = np.full_like(t, F0)
    f[(t >= 0.8) & (t < 0.8 + 0.009)] += spike        # 9 ms slamming spike
    out = quasi_static_load(t, f, spike_duration=0.01)
    assert out["quasi_static"] == pytest.approx(F0, rel=1e-12)
    assert out["raw_peak"] == pytest.approx(F0 + spike, rel=1e-12)
    assert out["filtered"].shape == t.shape


def test_quasi_static_load_follows_a_slow_ramp_and_a_step_exactly():
    t = np.linspace(0.0, 1.0, 1001)
    ramp = 10.0 * t + 3.0 * (t > 0.6)                   # monotone: a median leaves it intact
    out = quasi_static_load(t, ramp, spike_duration=0.02)
    half = 0.5 * out["window_s"]                        # T_half = k dt, k = 21 samples
    full = (t >= half - 1e-12) & (t <= 1.0 - half + 1e-12)
    assert np.allclose(out["filtered"][full], ramp[full])
    # still rising at the end: the load is the last full window's, and the result says so
    assert out["quasi_static"] == pytest.approx(10.0 * (1.0 - half) + 3.0)
    assert out["at_end"]


@pytest.mark.parametrize("where", ["start", "end"])
def test_a_spike_at_either_end_of_the_record_is_not_the_quasi_static_load(where):
    """A window padded with the end value made the last (first) sample its own median: a 9 ms
    spike in the last 9 ms of the record was returned as the load, 1050 N for 150 N."""
    t = np.arange(0.0, 2.0, 1e-3)
    f = np.full_like(t, 150.0)
    f[(t >= 2.0 - 0.009) if where == "end" else (t < 0.009)] += 900.0
    out = quasi_static_load(t, f, spike_duration=0.01)
    assert out["quasi_static"] == pytest.approx(150.0, rel=1e-12)
    assert out["raw_peak"] == pytest.approx(1050.0)
    assert not out["at_end"]                            # a plateau, not a rising load


def test_a_record_shorter_than_the_window_is_one_window():
    t = np.arange(0.0, 0.01, 1e-3)                       # 10 samples, window 2 k + 1 = 21
    f = np.r_[np.full(7, 100.0), np.full(3, 900.0)]
    out = quasi_static_load(t, f, spike_duration=0.01)
    assert out["quasi_static"] == pytest.approx(100.0) and np.all(out["filtered"] == 100.0)


def test_quasi_static_load_resamples_uneven_histories_and_still_drops_the_spike():
    rng = np.random.default_rng(0)
    t = np.sort(np.concatenate([[0.0, 1.0], rng.uniform(0, 1, 3000)]))
    f = 50.0 + 400.0 * ((t > 0.5) & (t < 0.503))
    out = quasi_static_load(t, f, spike_duration=0.005)
    assert out["quasi_static"] == pytest.approx(50.0)
    assert out["raw_peak"] == pytest.approx(450.0)


def test_quasi_static_load_refuses_bad_histories():
    with pytest.raises(ValueError, match="spike_duration"):
        quasi_static_load([0, 1, 2], [1, 2, 3], -1.0)
    with pytest.raises(ValueError, match="increasing"):
        quasi_static_load([0, 2, 1], [1, 2, 3], 0.1)


def test_fema_p646_hydrostatic_drag_and_surge_formulas():
    # FEMA P-646 (2012) App. C example: rho_s 1100, Cd 2, B 10 m, (h u^2)max 105 -> 1155 kN, 1.5x
    est = fema_p646_estimates(h_max=9.0, hu2_max=105.0, B=10.0, rho=1100.0)
    assert est["drag"] == pytest.approx(1155e3)
    assert est["surge"] == pytest.approx(1.5 * 1155e3)
    assert est["hydrostatic"] == pytest.approx(0.5 * 1100.0 * 9.81 * 10.0 * 81.0)
    with pytest.raises(ValueError, match="B"):
        fema_p646_estimates(1.0, 1.0, B=0.0)


def test_loads_netcdf_has_face_coordinate_units_and_values(tmp_path):
    faces = ["B1.west.outer", "B1.west.inner"]
    times = np.linspace(0, 1, 5)
    force = np.arange(10.0).reshape(5, 2)
    p = write_loads(tmp_path / "loads.nc", faces, times, force, force / 0.1, [8.0, 9.0], [8.0, 9.0],
                    1e-6, 2e5, [-17.0, 0.0, 1e-9])
    ds = xr.open_dataset(p, decode_times=False)
    assert list(ds["face"].values) == faces
    assert ds["force"].attrs["units"] == "N"
    assert ds["time"].attrs["units"] == "seconds since 1970-01-01 00:00:00"
    np.testing.assert_array_equal(ds["time"].values, times)
    assert ds["reaction"].sel(component="x").item() == -17.0
    np.testing.assert_allclose(ds["force"].values, force)
    assert ds["von_mises_max"].attrs["units"] == "Pa"
    ds.close()
    assert not list(tmp_path.glob("*.part"))


def _face_normal(name):
    """Normal of an SPH face "B1.east.outer" out of the wall into the water that loads it."""
    side, half = name.split(".")[-2:]
    axis, sign = {"west": (0, -1.0), "east": (0, 1.0), "south": (1, -1.0), "north": (1, 1.0),
                  "roof": (2, 1.0)}[side]
    n = np.zeros(3)
    n[axis] = sign if half == "outer" else -sign
    return n


@pytest.fixture(scope="module")
def flood_building_run(tmp_path_factory):
    from cases.bundled import bundled_scenes
    from cases.pipeline import run_scene
    from cases.scene import load_scene
    scene = load_scene(bundled_scenes()["flood_building"]).with_values(
        **{"nearshore.spacing": 0.05, "scene.duration": 0.45})
    out = tmp_path_factory.mktemp("flood_building_loads")
    summary = run_scene(scene, out, progress=False)
    return out, summary, scene


def test_fem_load_at_t_star_is_the_sum_of_the_quasi_static_face_forces_on_flood_building(
        flood_building_run):
    """flood_building at dx = 0.05 m, 0.45 s (the surge reaches B1's east face at ~0.25 s): the FEM's applied load (the sum of its traction
    vector) equals -sum_faces M[F_face](t*) n_face, M the running median of loads.nc's face
    forces and t* the building's own, within 2 % (issue 15: the structure was loaded with
    each wall particle's own median, zero for the particles wetted now and then)."""
    import xarray as xr
    from coupling.loads import quasi_static_load
    out, summary, scene = flood_building_run
    b = summary["stages"]["loads"]["buildings"]["B1"]
    with xr.open_dataset(out / "loads.nc", decode_times=False) as ds:
        t = ds["time"].values.astype(float)            # seconds since the start
        faces = [str(f) for f in ds["face"].values]
        force = ds["force"].values
    k = int(np.argmin(np.abs(t - b["t_star"])))
    assert abs(t[k] - b["t_star"]) < 1e-9
    expected, pushed = np.zeros(3), 0.0
    for j, f in enumerate(faces):
        if f.startswith("B1.") and f.split(".")[-2] in ("west", "east", "south", "north", "roof"):
            F = quasi_static_load(t, force[:, j], scene.loads.spike_duration)["filtered"][k]
            expected -= F * _face_normal(f)
            pushed += abs(F)
    applied = np.asarray(b["applied_n"], float)
    # the bore loads the building: its faces' quasi-static forces at t* add up to more than
    # 1/2 rho g h^2 w = 20 N of still water h = 0.1 m deep on the 0.4 m east face (measured
    # ~70 N from the load pressure; the net vector is smaller, the faces push from all sides)
    assert pushed > 20.0, pushed
    assert np.linalg.norm(expected) > 0.0, expected
    assert np.linalg.norm(applied - expected) <= 0.02 * np.linalg.norm(expected), (applied, expected)
    assert b["displacement_max_m"] > 0


def test_each_fem_face_carries_its_filtered_face_force_and_loads_nc_names_the_force(
        flood_building_run):
    import xarray as xr
    from cases.stage_loads import mesh_face_of
    out, summary, scene = flood_building_run
    b = summary["stages"]["loads"]["buildings"]["B1"]
    assert b["loaded"] is True and b["face_force"] == "force"
    for f, F in b["face_force_at_t_star_n"].items():
        mf = mesh_face_of(f)
        if F != 0.0 and mf is not None:
            assert b["fem_face_force_n"][mf] == pytest.approx(F, rel=1e-9), f
    with xr.open_dataset(out / "loads.nc") as ds:
        assert ds.attrs["face_force"] == "force"
        assert "force_fluid" in ds and "force_wall" in ds and "load_at_t_star" in ds
        assert np.array_equal(ds["force"].values, ds["force_wall"].values)


def _synthetic_loads_stage(tmp_path, scene, set_forces):
    """The loads stage on flood_building's B1 with face-force histories made by hand
    (``set_forces(probes, t)``) and no recorded wall pressures."""
    from types import SimpleNamespace

    from cases.load_recorders import FrontFlowMonitor
    from cases.stage_loads import run_loads_stage
    from nearshore.probes import Probes
    faces = [{"name": f"B1.{s}.{h}", "building": "B1", "side": s, "half": h,
              "normal": _face_normal(f"B1.{s}.{h}").tolist(), "area_per_particle": 1e-4}
             for s in ("west", "east", "south", "north", "roof") for h in ("outer", "inner")]
    parts = SimpleNamespace(dim=3, faces=faces, n=0)
    probes = Probes([{"name": f["name"], "kind": "force", "building": "B1", "face": f["name"]}
                     for f in faces], parts, 0.025, 0.035)
    t = np.linspace(0.0, 1.0, 201)
    probes.count = t.size
    probes._alloc(t.size)
    probes.time[:] = t
    set_forces(probes, t)
    rec = SimpleNamespace(ids=np.zeros(0), position=np.zeros((0, 3)), face=np.zeros(0, int),
                          window_mean=lambda *a, **k: np.zeros(0), close=lambda: None)
    mon = FrontFlowMonitor(scene, ["B1"])
    res = SimpleNamespace(probes=probes, particles=SimpleNamespace(faces=faces))
    from cases.stage_context import NearshoreOutputs, StageContext
    context = StageContext(nearshore=NearshoreOutputs(res, load_hooks=(rec, mon)))
    return run_loads_stage(scene, tmp_path, context, {})


def test_a_building_reached_but_never_loaded_quasi_statically_says_so(tmp_path):
    """Face forces that are only spikes shorter than spike_duration: no quasi-static load,
    so no FEM response -- the summary says why instead of reporting a zero displacement."""
    from cases.bundled import bundled_scenes
    from cases.scene import load_scene
    scene = load_scene(bundled_scenes()["flood_building"])

    def spike(probes, t):
        probes.force[:] = 0.0
        probes.force[100, 2] = 5e3                     # one 5 ms spike on B1.east.outer

    st = _synthetic_loads_stage(tmp_path, scene, spike)
    b = st["buildings"]["B1"]
    assert b["loaded"] is False and "shorter than spike_duration" in b["reason"]
    assert b["displacement_max_m"] is None and not (tmp_path / "structure.vtu").exists()


@pytest.mark.slow      # ~40 s on 2 cores (CI's 30 minutes)
def test_loads_from_the_fluid_side_force_when_the_scene_asks_for_it(tmp_path):
    """loads.face_force = "fluid": t* and the FEM's load come from force_fluid (here a ramp
    on the east face and a steady push on the roof; force, the wall particles', is zero);
    with no particle pressures recorded each face's load is spread uniformly, and the
    applied load is still -sum F n."""
    import xarray as xr
    from cases.bundled import bundled_scenes
    from cases.scene import load_scene
    scene = load_scene(bundled_scenes()["flood_building"]).with_values(**{"loads.face_force": "fluid"})

    def fluid_only(probes, t):
        probes.force[:] = 0.0
        probes.force_fluid[:] = 0.0
        probes.force_fluid[:, 2] = 400.0 * np.minimum(t / 0.5, 1.0) * (t < 0.8)   # east.outer
        probes.force_fluid[:, 8] = 150.0                                          # roof.outer

    st = _synthetic_loads_stage(tmp_path, scene, fluid_only)
    b = st["buildings"]["B1"]
    assert st["face_force"] == "force_fluid" and b["loaded"] is True
    assert 0.5 <= b["t_star"] <= 0.8
    assert b["face_force_at_t_star_n"]["B1.east.outer"] == pytest.approx(400.0)
    assert b["applied_n"] == pytest.approx([-400.0, 0.0, -150.0], rel=1e-9, abs=1e-6)
    assert set(b["load_spread"].values()) == {"uniform (no particle pressure on the face over the window)"}
    with xr.open_dataset(tmp_path / "loads.nc") as ds:
        assert ds.attrs["face_force"] == "force_fluid"
        assert np.array_equal(ds["force"].values, ds["force_fluid"].values)


def test_front_flow_depth_is_read_over_the_sites_dem():
    """The plant's terrain is a DEM: the flow depth in front of the main building is the
    water's top + dp/2 less the DEM's platform (+2 m) under it, not less 0 (which read 4.94 m
    for ~2.9 m of water in the default run's FEMA P-646 estimates)."""
    from types import SimpleNamespace

    from cases.bundled import bundled_scenes
    from cases.load_recorders import FrontFlowMonitor
    from cases.scene import load_scene
    from cases.site import site_bed
    scene = load_scene(bundled_scenes()["plant"])
    dp = scene.nearshore.spacing
    mon = FrontFlowMonitor(scene, ["main"])
    x0, x1, y0, y1 = mon.boxes["main"]
    xs, ys = np.meshgrid(np.linspace(x0, x1, 3), np.linspace(y0, y1, 9))
    pos = np.column_stack([xs.ravel(), ys.ravel(), np.full(xs.size, 3.25)])
    vel = np.zeros_like(pos)
    vel[:, 0] = -2.0
    parts = SimpleNamespace(n_owned=pos.shape[0], position=pos, velocity=vel,
                            kind=np.zeros(pos.shape[0], np.int8))
    mon(0.0, parts, SimpleNamespace())
    z_b = float(site_bed(scene.nearshore)(np.array([[0.5 * (x0 + x1), 0.5 * (y0 + y1)]]))[0])
    assert z_b == pytest.approx(2.0, abs=0.3)              # the platform
    assert mon.h_max["main"] == pytest.approx(3.25 + 0.5 * dp - z_b, rel=1e-12)
    assert mon.hu2_max["main"] == pytest.approx(mon.h_max["main"] * 4.0, rel=1e-12)
