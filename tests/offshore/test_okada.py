"""Okada (1985) surface deformation: the published check list, symmetry, decay, frames."""
import csv
import pathlib

import numpy as np
import pytest

from cases.checks.offshore import reference_path
from offshore.okada import COMPONENTS, fault_displacement, okada85

CHECKLIST = pathlib.Path(reference_path("okada1985_checklist.csv"))   # package data
UNIT = {"strike": (1.0, 0.0, 0.0), "dip": (0.0, 1.0, 0.0), "tensile": (0.0, 0.0, 1.0)}


def _rows():
    with CHECKLIST.open() as fh:
        return list(csv.DictReader(line for line in fh if not line.startswith("#")))


ROWS = _rows()


def test_the_check_list_holds_all_nine_rows_of_table_2():
    assert [(r["case"], r["component"]) for r in ROWS] == [
        (c, k) for c in "234" for k in ("strike", "dip", "tensile")]


@pytest.mark.parametrize("row", ROWS, ids=[f"case{r['case']}-{r['component']}" for r in ROWS])
def test_okada_1985_table2_check_values_to_4_significant_digits(row):
    f = {k: float(row[k]) for k in ("x", "y", "d", "dip", "L", "W")}
    got = okada85(f["x"], f["y"], f["d"], f["dip"], f["L"], f["W"], *UNIT[row["component"]])
    for c in COMPONENTS:
        ref = float(row[c])
        tol = 5e-7 if ref == 0.0 else 5e-4 * abs(ref)
        assert abs(float(got[c]) - ref) <= tol, (c, ref, float(got[c]))
        if ref != 0.0:
            # and it rounds to the printed value: within half a unit of the 4th digit
            half_unit = 0.5 * 10.0 ** (np.floor(np.log10(abs(ref))) - 3)
            assert abs(float(got[c]) - ref) <= half_unit * (1 + 1e-9), (c, ref, float(got[c]))


def test_pure_dip_slip_uplift_is_symmetric_about_fault_centre_along_strike():
    L, W, d = 10.0, 4.0, 6.0
    xs = np.linspace(-15.0, 25.0, 41)
    ys = np.linspace(-12.0, 12.0, 25)
    X, Y = np.meshgrid(xs, ys)
    for dip in (30.0, 90.0):
        r = okada85(X, Y, d, dip, L, W, 0.0, 1.0, 0.0)
        mirror = okada85(L - X, Y, d, dip, L, W, 0.0, 1.0, 0.0)
        assert np.max(np.abs(r["uz"] - mirror["uz"])) < 1e-13
        assert np.max(np.abs(r["ux"] + mirror["ux"])) < 1e-13   # ux is odd about the centre
    # a vertical fault with pure dip slip: uz is odd across the fault plane y = 0
    r = okada85(X, Y, d, 90.0, L, W, 0.0, 1.0, 0.0)
    m = okada85(X, -Y, d, 90.0, L, W, 0.0, 1.0, 0.0)
    assert np.max(np.abs(r["uz"] + m["uz"])) < 1e-13


def test_far_field_uplift_decays_at_least_as_r_to_minus_2():
    # A point-like fault seen from far: |uz| r^2 must not grow with r (dislocation
    # sources decay as r^-2 for a buried double couple; dip slip here)
    L, W, d, dip = 2.0, 2.0, 5.0, 45.0
    r = np.geomspace(200.0, 20000.0, 12)
    ang = np.deg2rad(35.0)
    x = L / 2 + r * np.cos(ang)
    y = r * np.sin(ang)
    uz = np.abs(okada85(x, y, d, dip, L, W, 0.0, 1.0, 0.0)["uz"])
    scaled = uz * r ** 2
    assert np.all(np.diff(scaled) <= 1e-9 * scaled[0])
    # and measured slope in log-log is <= -2 (within 2 %)
    slope = np.polyfit(np.log(r), np.log(uz), 1)[0]
    assert slope <= -2.0 * 0.98


def test_derivatives_match_finite_differences_of_displacement():
    x = np.array([2.3, -4.0, 7.5])
    y = np.array([1.1, 3.0, -2.5])
    h = 1e-5
    for dip in (70.0, 90.0, -90.0):
        d = 4.0 if dip != -90.0 else 4.0
        for U in UNIT.values():
            r = okada85(x, y, d, dip, 3.0, 2.0, *U)
            for u in ("ux", "uy", "uz"):
                fx = (okada85(x + h, y, d, dip, 3.0, 2.0, *U)[u]
                      - okada85(x - h, y, d, dip, 3.0, 2.0, *U)[u]) / (2 * h)
                fy = (okada85(x, y + h, d, dip, 3.0, 2.0, *U)[u]
                      - okada85(x, y - h, d, dip, 3.0, 2.0, *U)[u]) / (2 * h)
                assert np.allclose(r[f"d{u}_dx"], fx, rtol=1e-6, atol=1e-9)
                assert np.allclose(r[f"d{u}_dy"], fy, rtol=1e-6, atol=1e-9)


def _thrust(**kw):
    f = dict(x=0.0, y=0.0, depth=5e3, length=60e3, width=20e3, strike=0.0, dip=20.0,
             rake=90.0, slip=2.0)
    f.update(kw)
    return f


def test_thrust_uplift_is_positive_above_hanging_wall_and_rotates_with_strike():
    xs = np.arange(-60e3, 60e3 + 1, 2e3)
    X, Y = np.meshgrid(xs, xs)
    # strike north, dipping east: the hanging wall lies east of the top edge x = 0
    _, _, uz0 = fault_displacement(X, Y, [_thrust(strike=0.0)])
    jmax, imax = np.unravel_index(np.argmax(uz0), uz0.shape)
    assert uz0.max() > 0.2
    w_cos = 20e3 * np.cos(np.deg2rad(20.0))
    assert 0.0 <= X[jmax, imax] <= w_cos          # over the fault, hanging-wall side
    assert abs(Y[jmax, imax]) <= 2e3              # at the middle along strike
    assert uz0[30, 30 + 5] > 0.0                  # x = +10 km, above the fault
    up = np.where(uz0 > 0, uz0, 0.0)
    assert np.sum(up * X) / np.sum(up) > 0.0      # the uplifted volume lies over the hanging wall
    jmin, imin = np.unravel_index(np.argmin(uz0), uz0.shape)
    assert uz0.min() < 0 and X[jmin, imin] > w_cos   # subsidence beyond the deep edge
    # strike east (90 deg), dipping south: the field is the strike-0 field rotated by -90 deg,
    # i.e. uz90(x, y) = uz0(-y, x); on this symmetric grid a transpose with a flip.
    _, _, uz90 = fault_displacement(X, Y, [_thrust(strike=90.0)])
    assert np.max(np.abs(uz90 - uz0.T[::-1, :])) < 1e-12 * np.abs(uz0).max() + 1e-14


def test_fault_split_in_two_halves_along_strike_sums_to_the_whole():
    xs = np.linspace(-50e3, 80e3, 27)
    ys = np.linspace(-70e3, 40e3, 23)
    X, Y = np.meshgrid(xs, ys)
    strike, L = 35.0, 40e3
    whole = _thrust(strike=strike, length=L, rake=60.0, x=5e3, y=-3e3)
    s = np.array([np.sin(np.deg2rad(strike)), np.cos(np.deg2rad(strike))])
    halves = [dict(whole, length=L / 2, x=whole["x"] + sgn * L / 4 * s[0],
                   y=whole["y"] + sgn * L / 4 * s[1]) for sgn in (-1.0, 1.0)]
    a = fault_displacement(X, Y, [whole])
    b = fault_displacement(X, Y, halves)
    for ua, ub in zip(a, b):
        assert np.max(np.abs(ua - ub)) < 1e-12 * np.max(np.abs(a[2]))


def test_top_centre_convention_places_top_edge_at_given_point_and_depth():
    # Vertical strike-slip fault, strike north, trace on x = 0: the along-strike (north)
    # displacement is odd across the trace (antiplane shear).
    xs = np.linspace(-20e3, 20e3, 41)
    X, Y = np.meshgrid(xs, xs + 7e3)
    f = dict(x=0.0, y=7e3, depth=1e3, length=30e3, width=10e3, strike=0.0, dip=90.0,
             rake=0.0, slip=1.0)
    ux, uy, uz = fault_displacement(X, Y, [f])
    assert np.max(np.abs(uy + uy[:, ::-1])) < 1e-12
    # rake 0 is left-lateral: seen from the west block, the east block moves left (north)
    assert uy[20, 25] > 0 > uy[20, 15]
    # with depth = 0 the top edge is at the surface: across the trace, at mid-length, the
    # surface offset tends to the full slip (Okada's solution is discontinuous there)
    f0 = dict(f, depth=0.0)
    e = 1e-3
    _, north, _ = fault_displacement(np.array([e, -e]), np.array([7e3, 7e3]), [f0])
    assert abs((north[0] - north[1]) - 1.0) < 1e-6


def test_bad_fault_parameters_are_refused_with_names():
    with pytest.raises(ValueError, match="faults\\[0\\].width"):
        fault_displacement(0.0, 0.0, [_thrust(width=-1.0)])
    with pytest.raises(ValueError, match="missing key"):
        fault_displacement(0.0, 0.0, [{"x": 0.0}])
    with pytest.raises(ValueError, match="dip"):
        okada85(0.0, 0.0, 1.0, 120.0, 1.0, 1.0, 1.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="above the surface"):
        okada85(0.0, 0.0, 1.0, 90.0, 1.0, 2.0, 1.0, 0.0, 0.0)


def test_validate_okada_reports_all_values_passing():
    from cases.checks.offshore import validate_okada

    r = validate_okada(CHECKLIST)
    assert r["passed"] and r["values"] == 9 * len(ROWS) and r["max_rel_error"] < 5e-4


def test_vertical_fault_limit_formulas_continue_the_general_ones():
    # cos(dip) = 0 uses Okada's separate limits (29), (35), (41).  Approaching 90 deg, the
    # general formulas must converge to them linearly in the dip difference.
    x = np.array([2.0, -1.5, 4.5, 0.7])
    y = np.array([3.0, -2.0, 0.5, 1.2])
    for U in UNIT.values():
        a = okada85(x, y, 4.0, 90.0, 3.0, 2.0, *U)
        diffs = []
        for delta in (1e-1, 1e-2):
            b = okada85(x, y, 4.0, 90.0 - delta, 3.0, 2.0, *U)
            diffs.append(max(np.max(np.abs(a[c] - b[c])) for c in COMPONENTS))
        assert diffs[1] < 1e-3
        assert 8.0 < diffs[0] / diffs[1] < 12.0      # first order in the dip difference
        # inside 1e-5 rad of vertical the limits are used: identical results
        c_ = okada85(x, y, 4.0, 90.0 - 1e-4, 3.0, 2.0, *U)
        assert all(np.array_equal(a[c], c_[c]) for c in COMPONENTS)


def test_compiled_fault_sum_equals_reference_array_code():
    rng = np.random.default_rng(7)
    X = rng.uniform(-80e3, 80e3, 500)
    Y = rng.uniform(-80e3, 80e3, 500)
    faults = [dict(x=rng.uniform(-20e3, 20e3), y=rng.uniform(-20e3, 20e3),
                   depth=rng.uniform(0.0, 10e3), length=rng.uniform(5e3, 50e3),
                   width=rng.uniform(5e3, 30e3), strike=rng.uniform(0, 360),
                   dip=dip, rake=rng.uniform(-180, 180), slip=rng.uniform(0.1, 5.0))
              for dip in (5.0, 30.0, 60.0, 90.0)]
    fast = fault_displacement(X, Y, faults, method="numba")
    ref = fault_displacement(X, Y, faults, method="numpy")
    scale = np.max(np.abs(ref[2]))
    for a, b in zip(fast, ref):
        assert np.max(np.abs(a - b)) < 1e-12 * scale
