"""Thacker's planar oscillation in a paraboloid (a = 1, h0 = 0.1, sigma = 0.5), coarse grid.

The error norm is the relative L1 of depth; wet/dry fronts make the error O(dx^1.5): measured
5.2e-2 at dx = 0.1, 1.7e-2 at 0.05, 6.2e-3 at 0.025 (fv2).
"""

import math

import numpy as np
import pytest

from offshore import analytic
from cases.checks.offshore import run_thacker


def test_exact_solution_satisfies_the_momentum_equation():
    a, h0, s, g = 1.0, 0.1, 0.5, 9.81
    w = math.sqrt(2 * g * h0) / a
    t, dt = 0.7, 1e-6
    _, u1, _ = analytic.thacker_planar(0.0, 0.0, t - dt)
    _, u2, _ = analytic.thacker_planar(0.0, 0.0, t + dt)
    # du/dt = -g d(eta)/dx, eta = s h0/a^2 (2 x cos wt + ...)
    assert (u2 - u1) / (2 * dt) == pytest.approx(-g * s * h0 / a ** 2 * 2 * math.cos(w * t))


def test_fv2_planar_oscillation_after_one_period():
    res = run_thacker(0.1, "fv2")
    assert res["error"] <= 6e-2
    assert res["mass_error"] <= 1e-12
    assert res["min_depth"] >= 0.0
    # the water body's centre of mass moves on the circle (s cos wt, s sin wt): back to (s, 0)
    xc, yc = res["centroid"]
    assert math.hypot(xc - 0.5, yc) <= 0.03          # measured 0.018: 0.18 dx


def test_fv2_planar_oscillation_quarter_period_centroid():
    res = run_thacker(0.1, "fv2", periods=0.25)
    xc, yc = res["centroid"]
    assert math.hypot(xc, yc - 0.5) <= 0.03


@pytest.mark.slow
def test_full_resolution_thacker():
    from cases.checks import offshore as checks

    row = checks.thacker()
    assert row["passed"], row
