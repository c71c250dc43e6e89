"""The lagged sweep as a slightly compressible fluid (cases.checks.sweep_acoustics): the
ringing of a wall's pressure obeys the acoustics of a water column, and the checkerboard
mode dies out."""
import math

import pytest

from cases.checks.sweep_acoustics import checkerboard, water_hammer


@pytest.fixture(scope="module")
def hammers():
    return {cp: water_hammer(pressure_cfl=cp, t_end=0.6) for cp in (0.1, 0.05)}


def test_stopped_column_jumps_by_joukowskys_rho_c_u(hammers):
    # c from the measured ringing period (quarter-wave column, c = 4 H f), not from the sweep
    for r in hammers.values():
        assert r["first_peak"] == pytest.approx(r["joukowsky"], rel=0.05), r


def test_stopped_column_rings_about_the_hydrostatic_pressure(hammers):
    # incompressible theory: after the impulse, rho0 g H exactly; the ringing averages out
    for r in hammers.values():
        assert abs(r["mean_excess"]) < 0.005 * r["hydrostatic"], r


def test_halving_the_step_doubles_the_sound_speed_and_the_ringing(hammers):
    a, b = hammers[0.1], hammers[0.05]
    assert b["dt"] == pytest.approx(a["dt"] / 2, rel=0.02)
    assert b["c"] / a["c"] == pytest.approx(2.0, rel=0.1)
    assert b["first_peak"] / a["first_peak"] == pytest.approx(2.0, rel=0.1)


@pytest.mark.parametrize("dim,dx,limit", [(2, 0.02, 0.5), (3, 0.04, 0.3)])
def test_checkerboard_pressure_dies_out_in_a_tank_at_rest(dim, dx, limit):
    r = checkerboard(dim=dim, dx=dx, steps=10)
    # one step hands on a negative share of the mode (nearest neighbours alone: -1 forever)
    assert -limit < r["factor"] < 0, r["factor"]
    assert r["after"] < 1e-3, r["amplitudes"]
    # the symmetric gradient hardly feels it: a few percent of what a smooth pressure
    # difference of the same size would give
    assert r["max_speed"] - r["max_speed_without"] < 0.05 * r["smooth_kick"], r


def test_a_pressure_solved_every_step_stops_the_column_at_once_and_leaves_no_ring():
    """What the ring is: the sweep's finite sound speed. With the sweep's fixed point solved
    on every step (SolvedEveryStep, an incompressible projection) the stop is the
    incompressible one: the floor takes the whole pressure impulse rho0 U H (Cooker &
    Peregrine 1995; a column stopped by its floor) within the step that stops it, p = rho0 U
    H / dt (measured -1.2 %), and then holds rho0 g H (measured: spread 0.1 Pa about it where
    the sweep rings +-500 Pa, 2D, dx = 0.02)."""
    r = water_hammer(t_end=0.3, pressure_solve="every_step")
    impulse = 1000.0 * r["speed"] * r["depth"]
    assert r["first_peak"] * r["dt"] == pytest.approx(impulse, rel=0.05)
    late = r["t"] > 0.1
    assert float(r["excess"][late].std()) < 0.01 * r["hydrostatic"]
    assert math.isnan(r["period"])


def test_an_unknown_pressure_solve_is_refused_before_the_run():
    with pytest.raises(ValueError, match="pressure_solve='implicit'.*every_step"):
        water_hammer(pressure_solve="implicit")
