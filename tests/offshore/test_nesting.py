"""Nested grids (offshore.nesting): the lake at rest across levels, water conserved to round-off
over the hierarchy with wet/dry fronts crossing the interfaces, a wave through an interface
(reflection, amplitude and phase inside against a uniform fine run), Synolakis' run-up with the
beach in a nest against the uniform fine run, the layout's refusals, and the gauges and the
coupling line reading the finest level.  The same checks at full resolution are `sojo validate`
rows (nest_*)."""
import math

import numpy as np
import pytest

from cases.checks import nests as nc
from offshore.bathymetry import make_grid
from offshore.nest_build import build_nested
from offshore.nest_layout import MARGIN, NestError, base_geometry, nest_layout
from offshore.nesting import NestedShallowWater, finest_level


# -- layout -------------------------------------------------------------------------------------
BASE = base_geometry((0.0, 100.0, 0.0, 60.0), 1.0, {"east": "open"})


def _refused(nests, key, words):
    with pytest.raises(NestError) as err:
        nest_layout(BASE, nests)
    assert err.value.key == key
    for w in words:
        assert w in str(err.value)
    return err.value


def test_a_nest_covers_whole_parent_cells_and_refines_them_by_its_ratio():
    lv = nest_layout(BASE, [{"name": "a", "extent": [20.0, 40.0, 10.0, 30.0]},
                            {"name": "b", "parent": "a", "extent": [25.0, 30.0, 15.0, 20.0],
                             "ratio": 2}])
    a, b = lv[1], lv[2]
    assert (a.i0, a.i1, a.j0, a.j1, a.nx, a.ny) == (20, 40, 10, 30, 63, 63)
    assert a.cell_extent == pytest.approx((19.5, 40.5, 9.5, 30.5))
    assert a.dx == pytest.approx(1 / 3) and b.dx == pytest.approx(1 / 6)
    assert b.parent == 1 and b.depth == 2 and a.sides == ("nest",) * 4
    # the nest's cells tile the parent's: its first node half its own cell inside the face
    assert a.x0 == pytest.approx(19.5 + 1 / 6)


def test_bad_nests_are_refused_with_the_key_named():
    _refused([{"name": "a", "extent": [20.0, 40.0, 10.0, 30.0], "ratio": 2.5}], "ratio",
             ["integer"])
    _refused([{"name": "a", "extent": [20.0, 140.0, 10.0, 30.0]}], "extent", ["leaves"])
    _refused([{"name": "a", "extent": [20.0, 40.0, 10.0, 30.0]},
              {"name": "b", "extent": [35.0, 60.0, 10.0, 30.0]}], "extent", ["overlaps", "'a'"])
    _refused([{"name": "a", "extent": [20.0, 40.0, 10.0, 30.0]},
              {"name": "b", "extent": [42.0, 60.0, 10.0, 30.0]}], "extent", ["sibling", "'a'"])
    # within MARGIN parent cells of the parent's (open or nested) edge
    _refused([{"name": "a", "extent": [20.0, 100.0 - MARGIN + 1, 10.0, 30.0]}], "extent",
             ["east edge", f"{MARGIN} parent cells"])
    # on the parent's open edge: refused; on its wall: allowed (a channel's nest)
    _refused([{"name": "a", "extent": [20.0, 100.0, 10.0, 30.0]}], "extent", ["'open'"])
    ok = nest_layout(BASE, [{"name": "a", "extent": [0.0, 40.0, 0.0, 30.0]}])
    assert ok[1].sides == ("wall", "nest", "wall", "nest")
    _refused([{"name": "a", "extent": [20.0, 40.0, 10.0, 30.0], "parent": "zz"}], "parent",
             ["another nest"])
    _refused([{"name": "a", "extent": [20.0, 40.0, 10.0, 30.0], "parent": "b"},
              {"name": "b", "extent": [20.0, 40.0, 10.0, 30.0], "parent": "a"}], "parent",
             ["loop"])
    _refused([{"name": "a b", "extent": [20.0, 40.0, 10.0, 30.0]}], "name", ["offshore_"])
    _refused([{"name": "a", "extent": [20.0, 20.4, 10.0, 30.0]}], "extent", ["at least"])


def test_the_leapfrog_schemes_cannot_be_nested():
    grid = make_grid((0.0, 20.0, 0.0, 20.0), 1.0, {"profile": "flat", "depth": 1.0})
    lv = nest_layout(base_geometry((0.0, 20.0, 0.0, 20.0), 1.0),
                     [{"name": "a", "extent": [6.0, 12.0, 6.0, 12.0]}])
    for scheme in ("linear", "nonlinear"):
        with pytest.raises(ValueError, match="fv2"):
            build_nested(grid, lv, scheme=scheme)


# -- well-balanced and conservative -------------------------------------------------------------
def test_a_lake_at_rest_stays_at_rest_on_every_level_over_a_rough_bed_with_dry_islands():
    r = nc.run_nested_lake(dx=0.05, steps=40)
    assert r["levels"] == 3 and r["dry_cells"] > 1000
    assert r["error"] <= 1e-12          # eta and speeds, m and m/s (exact rest: 0)
    assert r["mass_error"] <= 1e-13


def test_water_is_conserved_to_round_off_with_wet_dry_fronts_crossing_the_interfaces():
    r = nc.run_nested_basin(dx=0.05, t_end=1.2)
    assert r["front_flips"] > 20        # fronts did cross the nests' edges
    assert r["min_depth"] >= 0.0
    assert r["error"] <= 1e-13          # |V(t)/V(0) - 1| at every step (closed basin)


def test_the_base_volume_is_the_hierarchy_s_water():
    # the parent cells under a nest hold the nest's water: V_base = V_outside + V_nest
    grid = make_grid((0.0, 2.0, 0.0, 1.5), 0.05, {"profile": "flat", "depth": 1.0})
    x, y = grid.x_of_node, grid.y_of_node
    z = nc.basin_bed(x, y)
    grid.at_node["topographic__elevation"][:] = z
    hump = 0.1 * np.exp(-((x - 0.6) ** 2 + (y - 0.75) ** 2) / 0.02)   # across the nest's edge
    grid.add_field("surface_water__depth", np.maximum(hump - z, 0.0), at="node", clobber=True)
    lv = nest_layout(base_geometry((0.0, 2.0, 0.0, 1.5), 0.05),
                     [{"name": "a", "extent": [0.6, 1.6, 0.3, 1.2]}])
    hier = build_nested(grid, lv, bed_fns={1: nc.basin_bed}, scheme="fv2")
    for _ in range(20):
        hier.run_one_step(hier.calc_time_step())
    base, nest = hier.levels
    g = nest.geometry
    hb = base.sw.grid.at_node["surface_water__depth"].reshape(31, 41)
    outside = hb.sum() - hb[g.j0:g.j1 + 1, g.i0:g.i1 + 1].sum()
    v = outside * 0.05 ** 2 + nest.sw.volume()
    assert v == pytest.approx(hier.volume(), rel=1e-14)


# -- a wave through an interface, against uniform runs ------------------------------------------
def test_a_wave_crossing_a_nest_reflects_under_1pct_and_matches_the_uniform_fine_run_inside():
    r = nc.run_interface_wave(dx=0.5, sigma=10.0)
    assert r["reflection"] <= 0.01
    assert r["amplitude_error"] <= 0.01
    assert r["phase_error"] <= 0.01
    # what the nest inherits from the coarse path: no worse than the parent alone
    assert r["amplitude_error"] <= r["coarse_amplitude_error"]


def test_synolakis_runup_with_the_beach_in_a_nest_matches_the_uniform_fine_run():
    r = nc.run_nested_runup(dx=0.05)
    assert r["error"] <= 0.01
    # the nest does the work: the parent's grid alone is an order of magnitude further off
    assert r["error"] < r["coarse_error"] / 5
    assert r["cost_fraction_updates"] < 0.5
    assert r["law_error_nested"] <= 0.02     # Synolakis (1987), as the uniform run (issue 2)


# -- the finest level is read ----------------------------------------------------------------------
def _two_level(depth_nest):
    """A flat basin 1 m deep whose nest holds a 0.5 m shelf: the levels differ at a point."""
    ext = (0.0, 30.0, 0.0, 30.0)
    grid = make_grid(ext, 1.0, {"profile": "flat", "depth": 1.0})
    lv = nest_layout(base_geometry(ext, 1.0), [{"name": "a", "extent": [10.0, 20.0, 10.0, 20.0]}])
    return build_nested(grid, lv, bed_fns={1: lambda X, Y: np.full(X.shape, -depth_nest)},
                        state_fns={1: lambda x, y, z: (np.maximum(-z, 0.0) + 0.1, 0.0, 0.0)},
                        scheme="fv2")


def test_gauges_and_the_coupling_line_read_the_finest_level_over_them():
    from coupling.boundary import BoundarySampler
    from offshore.nest_gauges import LevelGauges

    hier = _two_level(0.5)
    assert list(finest_level(hier.levels, [5.0, 15.0, 9.6], [5.0, 15.0, 15.0])) == [0, 1, 0]
    gauges = LevelGauges(["out", "in"], [5.0, 15.0], [5.0, 15.0], hier)
    assert gauges.level_names == ["base", "a"]
    gauges.record(0.0)
    # the nest's depth is 0.6 m there (its own state); the base cell holds the nest's mean
    assert gauges.eta[0, 1] == pytest.approx(0.1)
    assert gauges.eta[0, 0] == pytest.approx(0.0)
    s = BoundarySampler([15.0, 5.0], [15.0, 5.0], [0.0, 1.0], hier.levels[0].geometry.x,
                        hier.levels[0].geometry.y, hierarchy=hier)
    s(0.0, hier)
    assert s._data[0, 0, 0] == pytest.approx(0.6)         # h on the nest
    assert s._data[0, 0, 1] == pytest.approx(1.0)         # h on the base grid


def test_the_hierarchy_refuses_a_plain_solver_as_a_nest():
    from offshore.shallow_water import ShallowWater
    hier = _two_level(0.5)
    with pytest.raises(ValueError, match="NestLevel"):
        NestedShallowWater([hier.levels[0].sw, ShallowWater(hier.levels[1].sw.grid)],
                           [hier.levels[0].geometry, hier.levels[1].geometry])
    assert math.isfinite(hier.calc_time_step())


def test_refluxing_that_would_empty_a_parent_cell_borrows_from_the_nest_and_conserves():
    # one nest (ratio 3) over parent cells 3..4 x 3..4 of a 8 x 8 parent; its west interface:
    # the parent's record says 1e-3 m^2 left the outside cell, the nest's edge records a mean
    # of 4e-3 m^2 that came in, but the outside cell holds 1e-4 m: the refluxing would leave
    # it at 1e-4 + 1e-3 - 4e-3 = -2.9e-3 m
    from offshore import nest_kernels as nk
    G, r = 2, 3
    hp, qxp, qyp = (np.zeros((8 + 2 * G, 8 + 2 * G)) for _ in range(3))
    hp[G + 3, G + 2] = 1e-4
    fxp, fyp = np.zeros((8, 9)), np.zeros((9, 8))
    fxp[3, 3] = 1e-3
    hc, qxc, qyc = (np.zeros((6 + 2 * G, 6 + 2 * G)) for _ in range(3))
    hc[G:-G, G:-G] = 1e-5                 # the block next to the face lacks the deficit
    hc[G + 3:G + 6, G + 3:G + 6] = 0.5    # the nest's water lies further in
    under = np.zeros((6, 6), dtype=np.bool_)
    under[4:6, 4:6] = True                # under a nest of the nest's own: not to be touched
    west = np.zeros(6)
    west[0:3] = 4e-3
    zeros = np.zeros(6)
    sides = np.array([True, False, False, False])
    v0 = hp.sum() * 1.0 + hc.sum() / 9.0          # parent cells 1 x 1 m, nest cells 1/3 m
    kept = hc[G + 4:G + 6, G + 4:G + 6].copy()
    nb, borrowed, short = nk.reflux(hp, qxp, qyp, fxp, fyp, hc, qxc, qyc, under, west, zeros,
                                    zeros, zeros, sides, r, 3, 4, 3, 4, 1.0, 1.0)
    assert nb == 1 and short == 0.0 and hp.min() == 0.0 and hc.min() >= 0.0
    assert borrowed == pytest.approx(2.9e-3 * 1.0)
    # the total changes by the correction alone, (F_P - mean of the nest's) x 1 m x 1 m: the
    # borrowing moved water, it made or lost none
    assert hp.sum() + hc.sum() / 9.0 == pytest.approx(v0 + (1e-3 - 4e-3), abs=1e-15)
    assert (hc[G + 4:G + 6, G + 4:G + 6] == kept).all()
