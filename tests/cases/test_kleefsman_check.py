"""The 3D dam break on Kleefsman et al.'s (2005) box at a CI size (cases/checks/kleefsman.py):
the impact's time, the sensors' readings within the pressures they read, the peak's order."""
import pytest

from cases.checks.kleefsman import H, run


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
