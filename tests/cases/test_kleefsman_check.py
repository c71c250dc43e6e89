"""The 3D dam break on Kleefsman et al.'s (2005) box at a CI size (cases/checks/kleefsman.py):
the impact's time, the sensors' readings within the pressures they read, the peak's order."""
import math

import numpy as np
import pytest

from cases.checks.kleefsman import H, ring_above, ringing, run


@pytest.fixture(scope="module")
def coarse():
    # spacing 0.055 m, up to 0.5 s: past the onset (0.41-0.42 s at C_p 0.025-0.1)
    return run(spacing=0.055, t_end=0.5)


def test_kleefsman_impact_arrives_between_the_2sqrtgH_and_sqrtgH_fronts(coarse):
    r = coarse
    assert r["t_onset_P1"] is not None
    assert r["t_fast_2sqrtgH"] <= r["t_onset_P1"] <= r["t_slow_sqrtgH"], r["t_onset_P1"]
    assert r["arrival_ok"]


def test_kleefsman_sensors_read_within_the_pressures_they_interpolate(coarse):
    assert coarse["probe_samples_wet"] > 0
    assert coarse["probes_within_range"]


def test_kleefsman_p1_peak_is_below_the_stagnation_pressure_of_the_fastest_front(coarse):
    """P1's peak load pressure between 0.5 and 2.5 rho0 g H: the stagnation pressure of a
    front at Ritter's 2 sqrt(g H) is rho0 (2 sqrt(g H))^2 / 2 = 2 rho0 g H (+25 %); SPHERIC
    test 2 measured ~10 kPa = 1.9 rho0 g H. Measured 0.9 rho0 g H at this spacing (C_p 0.1;
    1.7 at C_p 0.025: not converged in dt, README). The wall particles' own p_w, which the
    loads summed before issue 15, reached 108 kPa = 20 rho0 g H there and fails it."""
    rgh = 1000.0 * 9.81 * H
    assert 0.5 * rgh <= coarse["P1_peak"] <= 2.5 * rgh, coarse["P1_peak"] / rgh


def test_the_ring_above_10_hz_is_told_from_the_flows_slow_change():
    """A plateau of 4 kPa with a 26 Hz ring of 300 Pa (the sweep's, the particles') on a
    5 Hz swell of 600 Pa (the flow's own change, which a cubic over 0.3 s cannot follow):
    ring_above reads the 300 Pa, ringing the two together."""
    t = np.arange(0.45, 0.85, 0.002)
    p = 4000.0 + 300.0 * np.sin(2 * math.pi * 26.0 * t) + 600.0 * np.sin(2 * math.pi * 5.0 * t)
    assert ring_above(t, p) == pytest.approx(300.0, rel=0.05)
    amp, _, mean = ringing(t, p)
    assert amp > 1.5 * ring_above(t, p) and mean == pytest.approx(4000.0, rel=0.05)


def test_kleefsman_refuses_an_unknown_pressure_solve_before_building_anything():
    with pytest.raises(ValueError, match="pressure_solve='jacobi'"):
        run(pressure_solve="jacobi")
