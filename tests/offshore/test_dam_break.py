"""Dam breaks on [-50, 50] m, h_l = 1 m, t = 5 s, against Ritter (dry) and Stoker (wet, h_r = 0.1).

L1 relative error = sum |h - h_exact| / sum |h_exact| over the cells.  A solution with a
discontinuity (the bore, the dry front, the rarefaction's kinks) converges at first order in L1,
so a bound at dx follows from the issue's target at 0.125 m (0.12 %) scaled by dx / 0.125.
"""

import csv
import math
import pathlib

import numpy as np
import pytest

from offshore import analytic
from cases.checks.offshore import convergence, run_dam_break



def test_stoker_middle_state_reproduces_the_published_table():
    from cases.checks.offshore import reference_path
    REFERENCE = pathlib.Path(reference_path("stoker_1957.csv"))
    rows = [r for r in csv.reader(line for line in REFERENCE.open() if not line.startswith("#"))]
    header, rows = rows[0], rows[1:]
    assert header == ["h_right", "h_m", "c_m", "u_m", "S"]
    for hr, hm, cm, um, s in ((float(v) for v in r) for r in rows):
        got = analytic.stoker_middle_state(1.0, hr, 9.81)
        np.testing.assert_allclose(got, (hm, um, cm, s), atol=2e-6)


def test_exact_dam_breaks_conserve_volume():
    x = np.linspace(-50, 50, 200001)
    dxs = x[1] - x[0]
    for h in (analytic.ritter(x, 5.0)[0], analytic.stoker(x, 5.0, h_r=0.1)[0]):
        h0 = np.where(x < 0, 1.0, h[-1])
        assert abs(h.sum() - h0.sum()) * dxs < 1e-3


@pytest.mark.parametrize("case", ["ritter", "stoker"])
def test_fv2_dam_break_depth_within_first_order_bound(case):
    dx = 0.5
    res = run_dam_break(case, dx, "fv2")
    assert res["error"] <= 1.2e-3 * dx / 0.125          # 0.48 %; measured 0.38 / 0.44 %


@pytest.mark.parametrize("case", ["ritter", "stoker"])
def test_nonlinear_leapfrog_dam_break_converges(case):
    # first-order upwind advection and a first-order wet/dry rule, no limiter: no published
    # target, so this guards what was measured (0.92 % / 0.93 % at dx = 0.5, order 0.72 / 0.66
    # from dx = 1), i.e. within 1 % and converging at better than order 0.5
    coarse = run_dam_break(case, 1.0, "nonlinear")["error"]
    fine = run_dam_break(case, 0.5, "nonlinear")["error"]
    assert fine <= 1.0e-2
    assert math.log2(coarse / fine) >= 0.5


def test_stoker_bore_middle_depth_and_position():
    res = run_dam_break("stoker", 0.25, "fv2")
    h_m, u_m, c_m, s = analytic.stoker_middle_state(1.0, 0.1)
    x, h = res["x"], res["h"]
    plateau = (x > (u_m - c_m) * 5 + 1.0) & (x < s * 5 - 1.0)
    assert np.abs(h[plateau] - h_m).max() < 0.01 * h_m
    # the bore: where h crosses (h_m + h_r)/2, within one cell of S t
    front = x[np.argmax(h < 0.5 * (h_m + 0.1))]
    assert abs(front - s * 5.0) <= 0.25


def test_fv2_ritter_converges_at_first_order():
    res = convergence("fv2", "ritter", dxs=(1.0, 0.5))
    assert res["order"] >= 0.9                         # measured 1.02


@pytest.mark.slow
@pytest.mark.parametrize("name", ["ritter", "stoker"])
def test_full_resolution_dam_break_meets_issue_target(name):
    from cases.checks import offshore as checks

    row = checks.ALL[name]()
    assert row["error"] <= row["tolerance"] == 1.2e-3


@pytest.mark.slow
def test_fv2_stoker_converges_at_first_order():
    res = convergence("fv2", "stoker")
    assert min(res["orders"]) >= 0.8
