"""The coupling boundary series (boundary.nc): written, read back, and sampled by
``BoundarySeries.at`` inside its times (linear in t and along the line: a field bilinear in
t and s is reproduced exactly) and outside them (held at the first and last sample, never
extrapolated); ``covers`` and ``volume_through`` against hand-computed values."""
import numpy as np
import pytest

from coupling.boundary import BoundarySeries, write_boundary

T = np.array([0.0, 0.5, 1.5, 3.0])          # uneven sampling
S = np.array([0.0, 0.4, 1.0])                # arc length of the three points


def _field(t, s, a):
    """a0 + a1 t + a2 s + a3 t s: bilinear, so the series' linear interpolation is exact."""
    t, s = np.broadcast_arrays(np.asarray(t, float)[..., None], np.asarray(s, float))
    return a[0] + a[1] * t + a[2] * s + a[3] * t * s


A_H, A_U, A_V = (0.1, 0.02, -0.01, 0.005), (-0.3, 0.1, 0.05, -0.02), (0.01, 0.0, 0.02, 0.01)


@pytest.fixture(scope="module")
def series(tmp_path_factory):
    path = tmp_path_factory.mktemp("b") / "boundary.nc"
    h, u, v = (_field(T, S, a) for a in (A_H, A_U, A_V))
    write_boundary(path, T, h, u, v, h - 0.1, np.full(3, 2.0), S, S)
    return BoundarySeries.open(path)


def test_written_series_reads_back_exactly(series):
    np.testing.assert_array_equal(series.times, T)
    np.testing.assert_array_equal(series.s, S)
    np.testing.assert_allclose(series.h, _field(T, S, A_H), rtol=0, atol=1e-15)
    np.testing.assert_array_equal(series.xs, np.full(3, 2.0))


@pytest.mark.parametrize("t", [0.0, 0.2, 0.5, 1.0, 1.49, 2.25, 3.0])
def test_at_inside_the_times_interpolates_linearly_in_time_and_along_the_line(series, t):
    s = np.array([0.0, 0.1, 0.4, 0.75, 1.0])
    for got, a in zip(series.at(t, s), (A_H, A_U, A_V)):
        np.testing.assert_allclose(got, _field(t, s, a), rtol=0, atol=1e-14)


def test_at_outside_the_times_and_the_line_holds_the_end_values(series):
    s = np.array([-0.5, 0.0, 0.4, 1.0, 2.0])
    clamp_s = np.clip(s, 0.0, 1.0)
    for t, t_end in ((-1.0, 0.0), (-1e-6, 0.0), (3.0 + 1e-6, 3.0), (10.0, 3.0)):
        for got, a in zip(series.at(t, s), (A_H, A_U, A_V)):
            np.testing.assert_allclose(got, _field(t_end, clamp_s, a), rtol=0, atol=1e-14)


def test_covers_and_volume_through_the_line(series):
    assert series.covers(0.0, 3.0) and series.covers(0.5, 1.5)
    assert not series.covers(-0.1, 1.0) and not series.covers(0.0, 3.1)
    # shoreward volume -int int h u ds dt of the sampled field, by the same trapezoids in s
    # and t done by hand on the samples
    t = T[(T >= 0.5) & (T <= 3.0)]
    q = -(_field(t, S, A_H) * _field(t, S, A_U))
    per_t = ((q[:, 1:] + q[:, :-1]) / 2 * np.diff(S)).sum(axis=1)
    want = float(((per_t[1:] + per_t[:-1]) / 2 * np.diff(t)).sum())
    assert series.volume_through(0.5, 3.0) == pytest.approx(want, rel=1e-13)
    assert want > 0                           # u < 0: water goes shoreward, towards -x


def test_a_missing_or_incomplete_series_is_refused(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        BoundarySeries.open(tmp_path / "none.nc")
    import xarray as xr
    xr.Dataset({"h": (("time", "point"), np.zeros((2, 3)))},
               coords={"time": [0.0, 1.0]}).to_netcdf(tmp_path / "bad.nc")
    with pytest.raises(ValueError, match="'u' is missing"):
        BoundarySeries.open(tmp_path / "bad.nc")
