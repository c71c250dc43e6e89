"""The ShallowWater component: contract, well-balancing, positivity, conservation, boundaries."""

import math

import numpy as np
import pytest

from offshore.bathymetry import make_grid
from cases.checks.offshore import rough_bed_with_islands, run_lake_at_rest, run_standing_wave
from offshore.shallow_water import SCHEMES, ShallowWater


def test_info_declares_every_field_completely():
    keys = {"dtype", "intent", "optional", "units", "mapping", "doc"}
    assert ShallowWater._name == "ShallowWater" and ShallowWater._unit_agnostic is False
    for name, meta in ShallowWater._info.items():
        assert set(meta) == keys, name
        assert meta["mapping"] == "node" and meta["doc"]
    assert ShallowWater._info["topographic__elevation"]["intent"] == "in"
    assert ShallowWater._info["water_surface__elevation"]["intent"] == "out"
    assert ShallowWater._info["surface_water__x_velocity"]["units"] == "m/s"


def _grid():
    return make_grid((0.0, 1.0, 0.0, 1.0), 0.25, {"profile": "flat", "depth": 1.0})


@pytest.mark.parametrize("kwargs, words", [
    ({"scheme": "upwind"}, ["upwind", "fv2"]),
    ({"boundaries": {"west": "absorbing"}}, ["absorbing", "open"]),
    ({"boundaries": {"up": "wall"}}, ["up", "west"]),
    ({"boundaries": {"east": "series"}}, ["boundary_series"]),
    ({"manning_n": -0.01}, ["manning_n"]),
    ({"cfl": 0.9}, ["cfl"]),
    ({"limiter": "superbee"}, ["superbee", "minmod"]),
])
def test_bad_parameters_are_refused_naming_value_and_choices(kwargs, words):
    with pytest.raises(ValueError) as err:
        ShallowWater(_grid(), **kwargs)
    for w in words:
        assert w in str(err.value)


def test_a_time_step_beyond_the_cfl_limit_is_refused():
    sw = ShallowWater(_grid())
    dt = sw.calc_time_step()
    assert math.isclose(dt, 0.45 / (2 * math.sqrt(9.81) / 0.25))
    with pytest.raises(ValueError, match="dt"):
        sw.run_one_step(2 * dt)


@pytest.mark.parametrize("scheme", SCHEMES)
def test_lake_at_rest_stays_at_rest_over_rough_bed_with_dry_island(scheme):
    res = run_lake_at_rest(scheme, dx=0.1, steps=100)
    assert res["dry_cells"] > 0
    assert res["error"] <= 1e-12
    assert res["mass_error"] <= 1e-12


@pytest.mark.parametrize("scheme", ["fv2", "nonlinear"])
def test_closed_basin_conserves_mass_and_keeps_depth_nonnegative(scheme):
    # a hump of water over a rough bed with an island: wet/dry fronts everywhere, walls all round
    grid = rough_bed_with_islands(dx=0.1)
    z = grid.at_node["topographic__elevation"]
    x, y = grid.x_of_node, grid.y_of_node
    eta0 = 0.3 * np.exp(-((x - 0.4) ** 2 + (y - 0.4) ** 2) / 0.02)
    grid.add_field("surface_water__depth", np.maximum(eta0 - z, 0.0), at="node")
    sw = ShallowWater(grid, scheme=scheme, manning_n=0.02)
    v0 = sw.volume()
    h = grid.at_node["surface_water__depth"]
    for _ in range(200):
        sw.run_one_step(sw.calc_time_step())
        assert h.min() >= 0.0
    assert np.all(np.isfinite(grid.at_node["surface_water__x_velocity"]))
    assert abs(sw.volume() / v0 - 1.0) <= 1e-12
    assert sw.boundary_outflow == 0.0


@pytest.mark.parametrize("scheme", SCHEMES)
def test_open_boundaries_balance_volume_with_outflow(scheme):
    grid = make_grid((0.0, 4.0, 0.0, 2.0), 0.1, {"profile": "flat", "depth": 1.0})
    x, y = grid.x_of_node, grid.y_of_node
    grid.add_field("surface_water__depth",
                   1.0 + 0.05 * np.exp(-((x - 2) ** 2 + (y - 1) ** 2) / 0.1), at="node")
    sides = {s: "open" for s in ("west", "east", "south", "north")}
    sw = ShallowWater(grid, scheme=scheme, boundaries=sides)
    v0 = sw.volume()
    sw.run_for(2.0)
    assert sw.boundary_outflow > 0.0
    assert abs(sw.volume() + sw.boundary_outflow - v0) <= 1e-12 * v0
    # the hump has left: what remains is within a few % of its height (radiating boundaries)
    assert np.abs(grid.at_node["water_surface__elevation"] + 0.0).max() < 0.05 * 0.2


@pytest.mark.parametrize("scheme", SCHEMES)
def test_series_boundary_feeds_prescribed_inflow(scheme):
    # 1D channel of still water, depth 1 m; the west side prescribes the state of a simple wave
    # moving east with u_b = 0.1 m/s: its outgoing Riemann invariant u - 2c equals that of the
    # still water, so c_b = c0 + u_b/2, and the discharge entering is h_b u_b
    grid = make_grid((0.0, 20.0, 0.0, 0.2), 0.2, {"profile": "flat", "depth": 1.0})
    u_b = 0.1
    h_b = (math.sqrt(9.81) + 0.5 * u_b) ** 2 / 9.81
    sw = ShallowWater(grid, scheme=scheme, boundaries={"west": "series"},
                      boundary_series={"west": lambda t: (h_b, u_b, 0.0)})
    v0 = sw.volume()
    sw.run_for(2.0)
    inflow = -sw.boundary_outflow
    assert abs(sw.volume() - v0 - inflow) <= 1e-12 * v0
    width = grid.number_of_node_rows * grid.dy
    assert inflow / (2.0 * width) == pytest.approx(h_b * u_b, rel=0.01)


@pytest.mark.parametrize("scheme, tol, min_order", [("linear", 7e-4, 1.9),
                                                   ("nonlinear", 1.5e-3, 1.9),
                                                   ("fv2", 6e-3, 1.9)])
def test_standing_wave_matches_linear_theory_at_second_order(scheme, tol, min_order):
    coarse = run_standing_wave(0.5, scheme)["error"]
    fine = run_standing_wave(0.25, scheme)["error"]
    # second-order schemes: at 20 and 40 cells per half wavelength the leapfrog phase error is
    # (k dx)^2 (1 - cfl^2) w t / 24 ~ 1e-3 (measured 6.7e-4 linear at cfl 0.8, 1.4e-3 nonlinear
    # at cfl 0.5); the fv2 limiter clips the crests a little more (measured 5.6e-3)
    assert fine <= tol
    assert math.log2(coarse / fine) >= min_order


@pytest.mark.slow
def test_full_resolution_lake_at_rest_every_scheme():
    from cases.checks import offshore as checks

    row = checks.lake_at_rest()
    assert row["passed"], row


@pytest.mark.parametrize("scheme", ["linear", "nonlinear"])
def test_open_sides_let_a_wave_run_along_them(scheme):
    """A long hump uniform in y runs along x between two open sides of a 4 m channel. A plane
    wave at 90 degrees to a side's normal carries no flux through it: the leapfrog radiates
    sqrt(gD) eta cos(theta) with the angle from the fluxes next to the face, and the crest
    keeps 85 % (linear) / 81 % (nonlinear) of its height between walls after 6 s (19 m);
    the normal-incidence form sqrt(gD) eta kept 3.5 %. Across an open end it still leaves
    (test_open_boundaries_balance_volume_with_outflow)."""
    def crest(sides):
        grid = make_grid((0.0, 40.0, 0.0, 4.0), 0.2, {"profile": "flat", "depth": 1.0})
        x = grid.x_of_node
        grid.add_field("surface_water__depth", 1.0 + 0.01 * np.exp(-((x - 10.0) / 2.0) ** 2),
                       at="node")
        sw = ShallowWater(grid, scheme=scheme, boundaries={"west": "wall", "east": "wall",
                                                           **sides})
        sw.run_for(6.0)
        return grid.at_node["water_surface__elevation"].max()
    walled = crest({"south": "wall", "north": "wall"})
    opened = crest({"south": "open", "north": "open"})
    assert walled > 0.004                     # half the hump goes each way
    assert opened > 0.75 * walled
