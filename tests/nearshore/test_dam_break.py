"""2D dam break (Martin & Moyce 1952): surge front against the a = 2.25 in series."""
import math

import numpy as np
import pytest

from cases.checks.nearshore import dam_break_2d, front_against_martin_moyce


@pytest.fixture(scope="module")
def front_a20():
    """The column a = 0.2 m at a/20 (dx = 0.01 m), released from its t = 0+ pressure."""
    return dam_break_2d(a=0.2, spacing=0.01)


def test_dam_break_front_never_ahead_of_ritter_and_no_leak_and_where_the_experiment_is(front_a20):
    """No leak, never ahead of Ritter's 2 sqrt(g H) t, and the surge where Martin & Moyce
    (1952, a = 2.25 in) measured it at their last point of the window (T = 3.345, Z = 4.134),
    unshifted, within the check's 10 %. Of the series' points the last is the one a
    difference in the time origin (the experiment's release) moves least: dT dZ/dT / Z falls
    as Z grows."""
    r = front_a20
    assert r["leaked"] == 0
    assert r["ritter_excess_over_a"] <= 0.0
    assert r["T"][-1] == pytest.approx(3.345) and r["Z_ref"][-1] == pytest.approx(4.134)
    assert abs(r["Z_model"][-1] / r["Z_ref"][-1] - 1.0) <= 0.10, (r["Z_model"], r["Z_ref"])


def test_dam_break_front_matches_martin_moyce_up_to_one_time_shift(front_a20):
    """What the data can tell (Martin & Moyce 1952, a = 2.25 in): the surge's speed dZ/dT from
    T = 2.0 to 3.345 within 5 % of theirs (1.366; over the same stretch of the tank, measured
    -0.5 %; read at the data's times +3.9 %), and one time shift of
    0 .. 0.3 in T -- the experiment's release, not the surge -- brings every point up to
    T = 3.35 within 3 % (measured dT = 0.22, 1.9 %).  Unshifted the front is ahead by up to
    16.5 % (T = 1.22), reported, not asserted: the gate's lifting is not in the model."""
    r = front_a20
    assert abs(r["speed_error"]) <= 0.05, r["speed_error"]
    assert 0.0 <= r["shift_T"] <= 0.3
    assert r["error_after_shift"] <= 0.03, r["error_after_shift"]
    assert r["passed"] and r["error"] == r["error_after_shift"]      # sojo validate's row


@pytest.mark.slow
def test_dam_break_front_converges_a20_against_a40(front_a20):
    """a/20 and a/40 fronts within 2 % of each other at the Martin & Moyce times from
    T = 1.22 on (measured 1.2-1.6 %; ~10 min on 2 cores).  At T = 0.83 they differ by 3.3 %,
    which the a/20 front cannot decide: it is read as the foremost particle + dx/2, a
    resolution of dx/2 = a/40, 1.9 % of Z = 1.35 there."""
    import numpy as np
    fine = dam_break_2d(a=0.2, spacing=0.005)
    T = np.array(front_a20["T"])
    diff = np.abs(np.array(front_a20["Z_model"]) / np.array(fine["Z_model"]) - 1)
    resolvable = T > 1.0
    assert resolvable.sum() == T.size - 1
    assert diff[resolvable].max() <= 0.02, diff


def test_closed_tank_energy_never_rises_above_start_and_mass_is_exact():
    from cases.checks.nearshore import energy_bounded
    r = energy_bounded(dim=2, spacing=0.01, t_end=0.4)
    assert r["mass_change"] == 0.0 and r["count_change"] == 0
    assert r["error"] <= 1e-9


@pytest.mark.slow
def test_kleefsman_box_impact_at_the_right_time_and_of_the_right_order():
    """3D dam break on Kleefsman's box (spacing 0.04 m, ~4 min on one core): first contact
    between the 2 sqrt(gH) and sqrt(gH) arrival times, peak fluid pressure at P1 between
    0.3 and 5 rho0 g H (measured 4.13, 22 kPa from the converged start; 2.97, 16 kPa from
    p = 0; SPHERIC test 2: ~10 kPa), level falling."""
    from cases.checks.nearshore import dam_break_3d_kleefsman
    r = dam_break_3d_kleefsman(spacing=0.04, t_end=0.6)
    assert r["passed"], r


def test_the_front_series_are_read_and_an_unknown_one_is_refused():
    from cases.checks.nearshore import front_series
    T, Z = front_series("martin_moyce")
    assert T[0] == pytest.approx(0.832) and Z[0] == pytest.approx(1.217) and T.size == 15
    T, Z = front_series("koshizuka_oka")
    assert T[0] > 0 and T.size == 8      # the start (0, 1) left out
    with pytest.raises(ValueError, match="reference='ritter'.*koshizuka_oka"):
        front_series("ritter")


def test_the_surge_speed_does_not_depend_on_the_time_origin():
    """The speed criterion is the surge once released: the same front started 0.2 in T
    later or earlier reads the same speed (to the sampling's 1e-6). The data's surge
    accelerates (dZ/dT 1.28, then 1.43 over its last two intervals), so dZ/dT read at the
    data's times moves with the origin -- by several per cent for this front, which the
    check had reported as the speed (speed_error_same_T)."""
    a, g = 0.2, 9.81
    scale = math.sqrt(2 * g / a)
    T = np.linspace(0.0, 4.0, 4001)
    Z = 1.0 + 0.08 * T + 0.27 * T ** 2           # accelerating, Martin & Moyce's Z at T ~ 2-3.3
    base = front_against_martin_moyce(T / scale, a * Z, a)
    for dT in (-0.2, 0.2):
        moved = front_against_martin_moyce((T + dT) / scale, a * Z, a)
        assert moved["speed_error"] == pytest.approx(base["speed_error"], abs=1e-6)
        assert abs(moved["speed_error_same_T"] - base["speed_error_same_T"]) > 0.03
