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
    assert np.allclose(out["filtered"], ramp)
    assert out["quasi_static"] == pytest.approx(13.0)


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
