"""Solitary wave H/d = 0.0185 on a 1:19.85 plane beach against Synolakis' (1987) run-up law."""

import pytest

from offshore import analytic
from cases.checks.offshore import run_runup


def test_synolakis_law_value():
    assert analytic.synolakis_runup(0.0185, 19.85) == pytest.approx(0.08606, rel=1e-4)


def test_fv2_runup_within_two_percent_of_synolakis_law():
    # dx = 0.1 m puts 17 cells across the run-up excursion of 1.7 m; measured +1.75 %
    # (+1.06 % at 0.05, +0.83 % at 0.025)
    res = run_runup(0.1, "fv2", t_end=22.0)
    assert res["error"] <= 0.02
    assert res["runup"] > 0.0


@pytest.mark.slow
def test_full_resolution_runup_within_two_percent():
    from cases.checks import offshore as checks

    row = checks.solitary_runup()
    assert row["passed"], row
