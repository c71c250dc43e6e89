"""Nonlinear and friction terms only where depth and amplitude call for them (``nonlinear``
scheme, ``nonlinear_depth`` h_nl, ``friction_depth`` h_f; criteria in ``offshore.effects``)."""

import math

import numpy as np
import pytest

from offshore.bathymetry import make_grid
from cases.checks.offshore import rough_bed_with_islands, run_runup
from offshore.effects import friction_depth, green_amplitude, nonlinear_depth
from offshore.shallow_water import ShallowWater

FIELDS = ("surface_water__depth", "surface_water__x_velocity", "surface_water__y_velocity",
          "water_surface__elevation")


def _wet_dry_run(manning_n=0.03, steps=60, **kw):
    """A hump and a shear flow over the rough bed with a dry island, open east and north: every
    branch of the nonlinear scheme (wet/dry, advection, friction).  Returns (solver, fields)."""
    grid = rough_bed_with_islands(0.05)
    z = grid.at_node["topographic__elevation"]
    x, y = grid.x_of_node, grid.y_of_node
    h = np.maximum(-z + 0.05 * np.exp(-((x - 0.5) ** 2 + (y - 0.5) ** 2) / 0.02), 0.0)
    grid.add_field("surface_water__depth", h, at="node", clobber=True)
    grid.add_field("surface_water__x_velocity", 0.1 * np.sin(3 * y) * (h > 0), at="node",
                   clobber=True)
    grid.add_field("surface_water__y_velocity", 0.05 * np.cos(2 * x) * (h > 0), at="node",
                   clobber=True)
    sw = ShallowWater(grid, scheme="nonlinear", manning_n=manning_n,
                      boundaries={"east": "open", "north": "open"}, **kw)
    for _ in range(steps):
        sw.run_one_step(sw.calc_time_step())
    return sw, np.stack([grid.at_node[k].copy() for k in FIELDS])


def test_thresholds_deeper_than_the_sea_are_the_whole_nonlinear_scheme_bit_for_bit():
    """h_nl, h_f above the deepest cell select every face, as inf (the default) does: the
    regions cost the old scheme nothing, not even round-off."""
    sw_inf, ref = _wet_dry_run()
    deepest = float(np.maximum(-sw_inf.grid.at_node["topographic__elevation"], 0.0).max())
    sw, got = _wet_dry_run(nonlinear_depth=2 * deepest, friction_depth=2 * deepest)
    np.testing.assert_array_equal(got, ref)
    assert sw.nonlinear_face_fraction() == 1.0 == sw_inf.nonlinear_face_fraction()


def test_zero_friction_depth_is_the_frictionless_run_bit_for_bit():
    """h_f = 0: no face lies shallower than 0 m, so Manning acts nowhere: the run is n = 0's."""
    _, masked = _wet_dry_run(friction_depth=0.0)
    _, smooth = _wet_dry_run(manning_n=0.0)
    _, rough = _wet_dry_run()
    np.testing.assert_array_equal(masked, smooth)
    assert not np.array_equal(masked, rough)


def _hump(scheme, dt=None, **kw):
    """Gaussian hump A = 1 mm on a flat 1 m deep, walled 8 m x 6 m basin (no wet/dry): 80 steps
    of a fixed dt (0.9 of the nonlinear scheme's first CFL step when None).  Returns
    (solver, eta, dt)."""
    grid = make_grid((0.0, 8.0, 0.0, 6.0), 0.1, {"profile": "flat", "depth": 1.0})
    x, y = grid.x_of_node, grid.y_of_node
    grid.add_field("surface_water__depth", 1.0 + 1e-3 * np.exp(-((x - 3) ** 2 + (y - 2.5) ** 2)),
                   at="node", clobber=True)
    sw = ShallowWater(grid, scheme=scheme, **kw)
    dt = 0.9 * sw.calc_time_step() if dt is None else dt
    for _ in range(80):
        sw.run_one_step(dt)
    return sw, grid.at_node["water_surface__elevation"].copy(), dt


def test_zero_nonlinear_depth_in_a_deep_basin_is_the_linear_scheme():
    """h_nl = 0 with no land: every face is linear, so the nonlinear scheme becomes the linear
    long-wave equations, the same arithmetic but for eta carried as h - d (round-off of 1 m:
    1e-15 m, against the linear eta of 1e-3 m)."""
    sw, eta, dt = _hump("nonlinear", nonlinear_depth=0.0)
    _, eta_lin, _ = _hump("linear", dt=dt)
    _, eta_nl, _ = _hump("nonlinear", dt=dt)
    assert sw.nonlinear_face_fraction() == 0.0
    np.testing.assert_allclose(eta, eta_lin, rtol=0, atol=1e-14)
    # while the whole scheme's nonlinear terms, O(a/h) = 1e-3 of the wave, do show (9e-4)
    assert np.abs(eta_nl - eta_lin).max() > 1e-4 * np.abs(eta_lin).max()


def test_auto_threshold_on_a_shoaling_wave_changes_runup_by_under_one_percent():
    """Solitary wave H/d = 0.005 onto a 1:19.85 beach (Synolakis 1987).  The criterion a(h)/h >
    0.01 with Green's law gives h_nl = (100 H d^(1/4))^(4/5) = 0.574 m: the nonlinear terms run
    only shoreward of x = h_nl cot(beta) = 11.4 m (and on land), 22 % of the faces.  Measured at
    dx = 0.1 m: run-up -0.56 % against the scheme nonlinear everywhere (+4.9 % above Synolakis'
    law at both); linear down to the shoreline (h_nl = 0, only wet/dry faces nonlinear) +7.8 %."""
    H, d, cot = 0.005, 1.0, 19.85
    h_nl = nonlinear_depth(H, d)
    assert h_nl == pytest.approx((100 * H * d ** 0.25) ** 0.8, rel=1e-15)
    assert green_amplitude(H, d, h_nl) / h_nl == pytest.approx(0.01, rel=1e-12)
    full = run_runup(0.1, "nonlinear", H=H, t_end=30.0)
    auto = run_runup(0.1, "nonlinear", H=H, t_end=30.0, nonlinear_depth=h_nl)
    linear = run_runup(0.1, "nonlinear", H=H, t_end=30.0, nonlinear_depth=0.0)
    assert abs(auto["runup"] / full["runup"] - 1) <= 0.01
    assert abs(linear["runup"] / full["runup"] - 1) >= 0.05
    # faces with a cell shallower than h_nl: the grid runs from x = -5 m to 70 m
    expected = (h_nl * cot + 5.0) / 75.0
    assert auto["nonlinear_faces"] == pytest.approx(expected, abs=2 * 0.1 / 75.0)
    assert full["nonlinear_faces"] == 1.0


def test_friction_depth_follows_its_criterion():
    """g n^2 a(h) c / (w h^(7/3)) = 0.01 at h_f, with a(h) from Green's law and w = k0 sqrt(g h0)
    conserved (the inertia term w M against the Manning term g n^2 |u| M / h^(7/3))."""
    a0, h0, k0, n = 1.0, 4000.0, 2 * math.pi / 100e3, 0.025
    h_f = friction_depth(a0, h0, k0, n)
    g = 9.81
    w = k0 * math.sqrt(g * h0)
    ratio = g * n ** 2 * green_amplitude(a0, h0, h_f) * math.sqrt(g * h_f) / (w * h_f ** (7 / 3))
    assert ratio == pytest.approx(0.01, rel=1e-12)
    assert friction_depth(a0, h0, k0, 0.0) == 0.0


@pytest.mark.parametrize("key", ["nonlinear_depth", "friction_depth"])
def test_regions_belong_to_the_nonlinear_scheme_only(key):
    grid = make_grid((0.0, 1.0, 0.0, 1.0), 0.25, {"profile": "flat", "depth": 1.0})
    for scheme in ("linear", "fv2"):
        with pytest.raises(ValueError, match=f"{key} = 5.0: only the 'nonlinear' scheme"):
            ShallowWater(grid, scheme=scheme, **{key: 5.0})
    with pytest.raises(ValueError, match=f"{key} = -1.0"):
        ShallowWater(grid, scheme="nonlinear", **{key: -1.0})
