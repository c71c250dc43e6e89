"""Offshore outputs: netCDF files (CF attributes, plain-xarray round trip, atomic writes,
contract), gauges, and the run loop that produces them (against a fake solver whose exact
solution is known)."""
import json
import math
import subprocess
import sys

import numpy as np
import pytest
import xarray as xr
from landlab import RasterModelGrid

from offshore.driver import InstabilityError, run_offshore
from offshore.gauges import Gauges
from offshore.output import atomic_path, plot_eta_max, write_gauges, write_offshore


def _fields():
    x = np.linspace(0.0, 90.0, 10)
    y = np.linspace(0.0, 40.0, 5)
    X, Y = np.meshgrid(x, y)
    times = np.array([0.0, 0.5, 1.25])
    eta = np.stack([0.01 * np.sin(X / 10 + t) * np.cos(Y / 7) for t in times])
    z = -5.0 + 0.1 * X
    arrival = np.where(X < 50, 0.1 * X, np.nan)
    return x, y, times, eta, eta.max(axis=0), arrival, z


def test_offshore_file_round_trips_with_plain_xarray_in_seconds(tmp_path):
    x, y, times, eta, emax, arr, z = _fields()
    p = write_offshore(tmp_path / "offshore.nc", x, y, times, eta, emax, arr, z,
                       {"scene": "demo", "scheme": "fv2"})
    assert not (tmp_path / "offshore.nc.part").exists()
    # CF time: "seconds since" a nominal epoch, the numbers the seconds from the start
    with xr.open_dataset(p, decode_times=False) as ds:
        assert ds["time"].values.tolist() == times.tolist()
        assert ds["time"].attrs["units"] == "seconds since 1970-01-01 00:00:00"
        assert ds["time"].attrs["calendar"] == "standard" and "_FillValue" not in ds["time"].attrs
        assert "history" in ds.attrs and "sojo" in ds.attrs["history"]
    # what a user of plain xarray sees: datetimes from the epoch, the same seconds apart
    with xr.open_dataset(p) as ds:
        assert ds["time"].values[0] == np.datetime64("1970-01-01T00:00:00")
        assert ((ds["time"] - ds["time"][0]) / np.timedelta64(1, "s")).values.tolist() == times.tolist()
        assert ds["eta"].dims == ("time", "y", "x")
        assert ds["time"].attrs["axis"] == "T"
        assert ds["x"].attrs["units"] == "m" and ds["y"].attrs["units"] == "m"
        assert ds["eta"].attrs["units"] == "m"
        assert ds["eta"].attrs["standard_name"] == "sea_surface_height_above_mean_sea_level"
        assert ds.attrs["Conventions"] == "CF-1.11" and ds.attrs["scene"] == "demo"
        assert ds["eta"].encoding["dtype"] == np.float32 and ds["eta"].encoding["zlib"]
        # float32 storage: relative round-off ~6e-8
        assert np.allclose(ds["eta"].values, eta, rtol=0, atol=1e-8)
        assert np.allclose(ds["z"].values, z, atol=1e-6)
        assert np.array_equal(np.isnan(ds["arrival_time"].values), np.isnan(arr))
        assert np.allclose(ds["x"].values, x, rtol=0, atol=0)


def test_gauges_file_has_string_gauge_coordinate(tmp_path):
    names = ["g1", "tide_gauge_2"]
    times = np.linspace(0.0, 2.0, 5)
    eta = np.outer(times, [1.0, -1.0])
    p = write_gauges(tmp_path / "gauges.nc", names, times, eta, 2 * eta, 3 * eta,
                     xs=[1.0, 2.0], ys=[3.0, 4.0])
    with xr.open_dataset(p) as ds:
        assert list(ds["gauge"].values) == names
        assert ds["eta"].dims == ("time", "gauge")
        assert np.allclose(ds["v"].values, 3 * eta)
        assert ds["u"].attrs["units"] == "m s-1"
        assert ds["x"].values.tolist() == [1.0, 2.0]
    with xr.open_dataset(p, decode_times=False) as ds:
        assert ds["time"].values.tolist() == times.tolist()


def test_failed_write_leaves_no_part_file_and_no_target(tmp_path):
    target = tmp_path / "offshore.nc"
    with pytest.raises(RuntimeError):
        with atomic_path(target) as part:
            part.write_bytes(b"half a file")
            raise RuntimeError("killed")
    assert not target.exists() and not (tmp_path / "offshore.nc.part").exists()
    x, y, times, eta, emax, arr, z = _fields()
    with pytest.raises(ValueError, match="eta_snapshots"):
        write_offshore(target, x, y, times, eta[:, :, :3], emax, arr, z)
    assert list(tmp_path.iterdir()) == []


def test_eta_max_map_is_a_png(tmp_path):
    x, y, times, eta, emax, arr, z = _fields()
    p = plot_eta_max(tmp_path / "eta_max.png", x, y, emax, z,
                     extra_lines=[([20.0, 20.0], [0.0, 40.0], "coupling line")])
    assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not (tmp_path / "eta_max.png.part").exists()


def test_eta_max_map_draws_a_uniform_grid_as_its_quads_do(tmp_path):
    """The raster image drawn for an equally spaced grid puts every cell where the quads drawn
    for an unequal one do: a field high only in one corner, drawn both ways."""
    import matplotlib.image as mpimg
    x, y = np.linspace(0.0, 300.0, 61), np.linspace(0.0, 200.0, 41)
    emax = np.where((x[None, :] > 200.0) & (y[:, None] < 60.0), 1.0, -0.2)
    z = np.full(emax.shape, -5.0)
    image = mpimg.imread(plot_eta_max(tmp_path / "image.png", x, y, emax, z))
    x_quads = x.copy()
    x_quads[1:-1] += 1e-6 * np.sin(np.arange(1, x.size - 1))       # not equally spaced
    quads = mpimg.imread(plot_eta_max(tmp_path / "quads.png", x_quads, y, emax, z))
    assert image.shape == quads.shape
    differs = np.abs(image - quads).max(axis=2) > 0.1
    assert differs.mean() < 0.002          # a cell edge's pixels at most


def test_written_folder_passes_the_contract_checker(tmp_path):
    x, y, times, eta, emax, arr, z = _fields()
    write_offshore(tmp_path / "offshore.nc", x, y, times, eta, emax, arr, z)
    write_gauges(tmp_path / "gauges.nc", ["a"], times, eta[:, 0, :1], eta[:, 0, :1], eta[:, 0, :1])
    (tmp_path / "summary.json").write_text(json.dumps(
        {"scene": "demo", "stages": {"offshore": {"ran": True, "wall_s": 0, "steps": 1, "cells": 4}}}))
    r = subprocess.run([sys.executable, "-m", "cases.contract", str(tmp_path)], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "contract: 0 problem(s)" in r.stdout
    # and a file that breaks it is found: eta with its dimensions swapped
    with xr.open_dataset(tmp_path / "offshore.nc") as ds:
        bad = ds.load().transpose("time", "x", "y")
    bad.to_netcdf(tmp_path / "offshore.nc")
    r = subprocess.run([sys.executable, "-m", "cases.contract", str(tmp_path)], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 1 and "offshore.nc: eta dims are ('time', 'x', 'y')" in r.stdout


# --- run loop and gauges ------------------------------------------------------------

A, R, C, D, X0 = 0.1, 3.0, 2.0, 1.0, 10.0


class TranslatingHump:
    """eta = A exp(-(x - X0 - C t)^2 / R^2) over a flat bed at -D, moved exactly each step.

    Volume leaves through an imaginary east boundary at a fixed rate ``leak`` (m^3/s)
    and is booked in ``boundary_outflow``, so the mass balance must close exactly.
    """

    def __init__(self, nx=81, ny=5, dx=0.5, dt=0.07, leak=0.0, nan_at_step=None):
        self.grid = RasterModelGrid((ny, nx), xy_spacing=dx)
        g = self.grid
        g.add_full("topographic__elevation", -D, at="node")
        for f in ("surface_water__depth", "water_surface__elevation",
                  "surface_water__x_velocity", "surface_water__y_velocity"):
            g.add_zeros(f, at="node")
        self.dx, self._dt, self.t, self.leak = dx, dt, 0.0, leak
        self.nan_at_step, self.steps = nan_at_step, 0
        self.boundary_outflow = 0.0
        self._lost = 0.0
        self._set()

    def _set(self):
        g = self.grid
        eta = A * np.exp(-((g.x_of_node - X0 - C * self.t) ** 2) / R ** 2)
        g.at_node["water_surface__elevation"][:] = eta
        if not hasattr(self, "_mean0"):
            self._mean0 = eta.mean()
        # the sampled hump's sum drifts as its tails leave the grid: keep the fake's own
        # volume exact so that only the booked outflow changes it
        g.at_node["surface_water__depth"][:] = eta - eta.mean() + self._mean0 + D - self._lost
        g.at_node["surface_water__x_velocity"][:] = C * eta / (D + eta)

    def calc_time_step(self):
        return self._dt

    def run_one_step(self, dt):
        self.steps += 1
        self.t += dt
        self.boundary_outflow += self.leak * dt
        self._lost = self.boundary_outflow / (self.grid.number_of_nodes * self.dx ** 2)
        self._set()
        if self.steps == self.nan_at_step:
            self.grid.at_node["surface_water__x_velocity"][17] = np.nan

    def volume(self):
        return float(self.grid.at_node["surface_water__depth"].sum() * self.dx ** 2)


def test_snapshots_at_start_every_interval_and_end_with_exact_times():
    sw = TranslatingHump()
    res = run_offshore(sw, duration=2.3, snapshot_every=0.5, progress=False)
    assert res.times.tolist() == [0.0, 0.5, 1.0, 1.5, 2.0, 2.3]
    assert sw.t == pytest.approx(2.3, abs=1e-12)
    x = sw.grid.x_of_node[:81]
    for t, snap in zip(res.times, res.eta_snapshots):
        exact = A * np.exp(-((x - X0 - C * t) ** 2) / R ** 2)
        assert np.max(np.abs(snap[2] - exact)) < 1e-7        # float32 storage
    assert res.completed and res.steps >= math.ceil(2.3 / 0.07)
    assert res.dt_max == pytest.approx(0.07) and res.dt_min == pytest.approx(0.07)


def test_arrival_time_and_eta_max_follow_the_moving_crest():
    sw = TranslatingHump(dt=0.02)
    res = run_offshore(sw, duration=4.0, progress=False, arrival_threshold=1e-3)
    x = sw.grid.x_of_node[:81]
    # |eta| > thr first when x - X0 - C t = R sqrt(ln(A/thr))
    reach = R * math.sqrt(math.log(A / 1e-3))
    t_exact = (x - X0 - reach) / C
    ahead = (t_exact > 0) & (t_exact < 4.0)
    assert ahead.sum() > 10
    err = res.arrival_time[2, ahead] - t_exact[ahead]
    assert np.all(err >= -1e-12) and np.all(err <= 0.02 + 1e-12)   # within one step, never early
    assert np.all(np.isnan(res.arrival_time[2, x - X0 - reach > C * 4.0 + 1e-9]))
    passed = (x >= X0) & (x <= X0 + C * 4.0)
    # the crest passes each of these nodes; sampled every C dt = 0.04 m of travel
    assert np.all(res.eta_max[2, passed] >= A * math.exp(-(0.02 ** 2) / R ** 2) - 1e-12)
    assert np.all(res.eta_max <= A + 1e-15)


def test_maxima_and_runup_kept_in_the_scan_equal_a_per_step_callback_over_the_fields():
    """max_depth, max_speed and the run-up are updated inside the fused per-step scan
    (offshore.watch.scan); an on_step callback reading the same fields with numpy after each
    step (and the initial state) is the independent route."""
    sw = TranslatingHump(dt=0.03)
    at = sw.grid.at_node
    ref = {"h": at["surface_water__depth"].copy(),
           "s": np.hypot(at["surface_water__x_velocity"], at["surface_water__y_velocity"])}
    runup_depth = D + 0.5 * A          # only the crest's cells count
    ref["ru"] = at["water_surface__elevation"][at["surface_water__depth"] > runup_depth].max()

    def follow(t, s):
        h, eta = s.grid.at_node["surface_water__depth"], s.grid.at_node["water_surface__elevation"]
        np.maximum(ref["h"], h, out=ref["h"])
        np.maximum(ref["s"], np.hypot(s.grid.at_node["surface_water__x_velocity"],
                                      s.grid.at_node["surface_water__y_velocity"]), out=ref["s"])
        if (h > runup_depth).any():
            ref["ru"] = max(ref["ru"], eta[h > runup_depth].max())

    res = run_offshore(sw, duration=2.0, on_step=follow, progress=False, maxima=True,
                       runup_depth=runup_depth)
    assert res.max_depth.shape == (5, 81)
    # float32, the type inundation.nc holds; max_depth is read off eta_max - z (a float64
    # difference, then rounded) and the speed kept squared: equal to float32's resolution
    assert res.max_depth.dtype == res.max_speed.dtype == np.float32
    np.testing.assert_allclose(res.max_depth.ravel(), ref["h"], rtol=2 ** -23, atol=0)
    # (a float32 square flushes speeds below ~1e-19 m/s to 0)
    np.testing.assert_allclose(res.max_speed.ravel(), ref["s"], rtol=2 ** -22, atol=1e-18)
    assert res.runup == ref["ru"] and A * 0.99 < res.runup <= A
    # the crest passed x in [X0, X0 + 4]: its speed C A / (D + A) reached there
    x = sw.grid.x_of_node[:81]
    passed = (x >= X0) & (x <= X0 + C * 2.0)
    assert np.all(res.max_speed[2, passed] >= 0.99 * C * A / (D + A))
    off = run_offshore(TranslatingHump(dt=0.03), duration=0.3, progress=False)
    assert off.max_depth is None and off.runup == -math.inf


def test_scan_runup_skips_films_thinner_than_runup_depth_and_names_the_first_bad_node():
    from offshore.watch import Watch
    ny, nx = 6, 7
    h = np.full(ny * nx, 2.0)
    eta = np.linspace(0.0, 1.0, ny * nx)
    h[-3:] = 0.01                     # the highest water is a film: not a run-up
    u = np.zeros_like(h)
    v = np.zeros_like(h)
    scan = Watch(ny, nx, maxima=True, runup_depth=0.05, z=eta - h)
    assert scan.scan((h, u, v, eta), 0.0, 1e-3) is None
    assert scan.runup == eta[-4]
    u[30], v[9] = np.inf, np.nan      # rows 4 and 1: the first node in row-major order is named
    node, qi, val = scan.scan((h, u, v, eta), 1.0, 1e-3)
    assert (node, qi) == (9, 2) and np.isnan(val)


def _hump(scheme):
    from offshore.bathymetry import make_grid
    from offshore.shallow_water import ShallowWater
    grid = make_grid((0.0, 60.0, 0.0, 40.0), 1.0, {"profile": "plane_beach", "depth": 2.0,
                                                   "slope": 0.05, "shore_x": 10.0})
    z = grid.at_node["topographic__elevation"]
    eta = 0.2 * np.exp(-((grid.x_of_node - 35.0) ** 2 + (grid.y_of_node - 20.0) ** 2) / 25.0)
    grid.add_field("surface_water__depth", np.maximum(eta - z, 0.0), at="node")
    return ShallowWater(grid, scheme=scheme)


def test_linear_sweep_watches_what_the_scan_after_the_step_watches():
    """The linear scheme watches its fields in the sweep that writes them (offshore.watch,
    fused); the same run with that turned off is scanned by the run loop after each step."""
    fused, apart = _hump("linear"), _hump("linear")
    assert fused.watch(None)
    apart.watch = lambda mon: False
    a = run_offshore(fused, 6.0, progress=False, maxima=True, runup_depth=0.01)
    b = run_offshore(apart, 6.0, progress=False, maxima=True, runup_depth=0.01)
    assert np.isfinite(a.arrival_time).sum() > 1000 and a.max_speed.max() > 0.05
    for q in ("eta_max", "arrival_time", "max_depth", "max_speed"):
        np.testing.assert_array_equal(getattr(a, q), getattr(b, q), err_msg=q)
    assert a.runup == b.runup > 0.0
    # a non-finite value made inside the sweep is caught there, naming the node
    def spoil(t, sw):
        sw.stepper.eta[7, 11] = np.nan   # the solver's own state, after step 1: step 2 spreads it

    with pytest.raises(InstabilityError) as info:
        run_offshore(_hump("linear"), 1.0, on_step=spoil, progress=False)
    e = info.value
    # through the faces it reached its four neighbours; the first in row-major order is south
    assert e.step == 2 and e.quantity == "surface_water__depth" and (e.x, e.y) == (11.0, 6.0)


def test_gauges_record_every_step_and_match_the_exact_series():
    sw = TranslatingHump(dt=0.05)
    x = sw.grid.x_of_node[:81]
    y = sw.grid.y_of_node[::81]
    g = Gauges(["a", "b"], [12.25, 20.0], [1.0, 1.3], x, y, capacity=4)
    calls = []
    run_offshore(sw, duration=1.0, gauges=g, on_step=lambda t, s: calls.append(t), progress=False)
    assert g.times[0] == 0.0 and g.times[-1] == pytest.approx(1.0)
    assert len(g.times) == len(calls) + 1 and np.all(np.diff(calls) > 0)
    exact = A * np.exp(-((20.0 - X0 - C * g.times) ** 2) / R ** 2)
    assert np.max(np.abs(g.eta[:, 1] - exact)) < 1e-15     # gauge on a node: exact
    # between nodes, bilinear interpolation of a Gaussian: error <= dx^2/8 max|eta''|
    exact_a = A * np.exp(-((12.25 - X0 - C * g.times) ** 2) / R ** 2)
    assert np.max(np.abs(g.eta[:, 0] - exact_a)) <= 0.5 ** 2 / 8 * 2 * A / R ** 2


def test_mass_error_closes_with_boundary_outflow():
    sw = TranslatingHump(leak=0.05)
    res = run_offshore(sw, duration=1.0, progress=False)
    assert res.outflow == pytest.approx(0.05, rel=1e-12)
    assert abs(res.mass_error) < 1e-13


def test_non_finite_velocity_raises_instability_error_naming_step_cell_and_quantity():
    sw = TranslatingHump(nan_at_step=7)
    with pytest.raises(InstabilityError) as info:
        run_offshore(sw, duration=2.0, snapshot_every=0.2, progress=False)
    e = info.value
    assert isinstance(e, RuntimeError)
    # steps of 0.07 s cut to land on the 0.2 s snapshots: 3 steps to 0.2, 3 to 0.4, then 0.47
    assert e.step == 7 and e.time == pytest.approx(0.47)
    assert e.quantity == "surface_water__x_velocity"
    assert (e.x, e.y) == (sw.grid.x_of_node[17], sw.grid.y_of_node[17])
    assert "step 7" in str(e) and "surface_water__x_velocity" in str(e)
    # last good snapshots kept: t = 0, 0.2, 0.4 (step 7 ends at 0.49)
    assert e.result.times.tolist() == [0.0, 0.2, 0.4] and not e.result.completed


def test_progress_bar_runs_and_bad_arguments_are_refused(capsys):
    res = run_offshore(TranslatingHump(), duration=0.3, progress=True)
    assert res.completed
    with pytest.raises(ValueError, match="duration"):
        run_offshore(TranslatingHump(), duration=-1.0, progress=False)
    with pytest.raises(ValueError, match="snapshot_every"):
        run_offshore(TranslatingHump(), duration=1.0, snapshot_every=0.0, progress=False)


def test_gauge_bilinear_weights_reproduce_a_bilinear_field_exactly():
    x = np.array([0.0, 1.0, 2.5, 4.0])
    y = np.array([-1.0, 0.5, 2.0])
    X, Y = np.meshgrid(x, y)
    f = 0.3 + 0.2 * X - 0.7 * Y + 0.05 * X * Y
    gx, gy = [0.0, 0.4, 3.9, 4.0, 1.7], [-1.0, 1.9, 0.0, 2.0, 0.5]
    g = Gauges(list("abcde"), gx, gy, x, y)
    got = g.sample(f, 2 * f, f.ravel())
    want = 0.3 + 0.2 * np.array(gx) - 0.7 * np.array(gy) + 0.05 * np.array(gx) * np.array(gy)
    assert np.allclose(got[0], want, rtol=0, atol=1e-15)
    assert np.allclose(got[1], 2 * want, rtol=0, atol=1e-15)
    assert np.allclose(got[2], want, rtol=0, atol=1e-15)
    with pytest.raises(ValueError, match="'far'"):
        Gauges(["far"], [5.0], [0.0], x, y)
