"""Inflow buffer: discharge, depth, books, withdrawal, reflected wave, restart (coarse)."""
import numpy as np
import pytest

from cases.checks import coupling as cc
from coupling.inflow import InflowBuffer
from nearshore.setup import build_particles


def test_steady_supercritical_inflow_carries_the_prescribed_discharge_and_depth():
    # Fr = 1.43: a uniform stream is the exact solution; 10 particles over h
    r = cc.steady_inflow_check(spacing=0.005, duration=0.75, t_steady=0.4, t_ramp=0.2)
    assert r["discharge_error"] < 0.02, r
    # the depth just inside the buffer follows the ramp h(t - travel time) to the lattice's
    # resolution (half a spacing)
    assert r["depth_error_m"] <= r["depth_tolerance_m"] + 1e-12, r
    # books: fluid + buffer mass change = created - removed - taken by the sink, exactly
    assert r["books_error_kg"] <= 1e-9 * r["mass_created"], r


def test_withdrawal_empties_the_buffer_with_nothing_left_behind_or_made():
    r = cc.withdrawal_check(spacing=0.005, duration=1.2)
    assert r["particles_made"] == 0 and r["mass_created"] == 0.0
    assert r["buffer_left"] == 0
    assert r["fluid_left_fraction"] < 0.01, r          # the beach has drained through the face
    assert r["books_error_kg"] <= 1e-9 * r["mass_removed"]


def test_characteristic_face_lets_a_reflected_wave_out():
    """Interior dh = 0.02 m above the series' level h0 = 0.1 m: linear theory drains all of
    the excess through an absorbing face within 2 L / c (excess left 0 after 1.1 of that);
    a face imposing (h, u) = (h0, 0) keeps all of it (1). The lattice resolves a level to
    dx/2 (0.25 of this excess); measured: -0.050 (6 particles of 120 drained below h0, the
    same -0.058 after 1.5 and 2 periods: no refill), bound 0.1: a face that lets out
    less than 90 % of the wave fails."""
    a = cc.reflection_check(spacing=0.01, reflection="characteristic", L=0.6, h0=0.1, dh=0.02)
    b = cc.reflection_check(spacing=0.01, reflection="none", L=0.6, h0=0.1, dh=0.02)
    assert abs(a["excess_left"]) <= 0.1, a
    assert b["excess_left"] > 0.95, b


def test_a_still_sea_on_a_sloping_beach_draws_nothing_through_the_face():
    # the series is at rest (h = the face's still depth, u = 0) on coupled_beach's 1:19.85
    # slope: the face must neither draw in nor drain. A drift of 5e-3 sqrt(g h) carries 0.8 %
    # of coupled_beach's shoreward volume per second. Measured over 7 face positions: mean
    # u_b -1.3e-3 .. -3.9e-3 sqrt(g h); with the depth read at the strip, not carried to the
    # face (the bed 2.5 mm higher there): -6.7e-3 .. -9.2e-3, one or two rows drawn in
    r = cc.still_sea_check(spacing=0.01, duration=2.0)
    assert abs(r["mean_ub"]) < 5e-3 * r["c"], r
    assert r["rms_ub"] < 1e-2 * r["c"], r
    assert abs(r["particles_net"]) <= 10, r           # at most one row of 10 either way


def test_restart_split_run_equals_unbroken_run_bitwise():
    r = cc.restart_check(spacing=0.01, steps=60)
    assert r["created"] > 0                     # the split falls while rows are being made
    assert r["passed"], r


def test_state_round_trip_restores_the_buffer():
    P = build_particles(2, 0.01, [0.0, 0.0], [0.3, 0.2], fluid=[{"min": [0, 0], "max": [0.3, 0.1]}],
                        open=("top", "east"))
    buf = InflowBuffer(P, 0.3, 1.0, 0.01, lambda t, y: (0.1, -0.2, 0.0), bed=0.0, z_min=0.0,
                       reflection="none")
    for k in range(1, 8):
        P.position[: P.n][P.kind[: P.n] == 2] += 0.01 * P.velocity[: P.n][P.kind[: P.n] == 2]
        buf(0.01 * k, P)
    d = buf.state()
    other = InflowBuffer(P, 0.3, 1.0, 0.01, lambda t, y: (0.1, -0.2, 0.0), bed=0.0, z_min=0.0)
    other.load_state(d)
    for k in d:
        a, b = np.asarray(other.state()[k]), np.asarray(d[k])
        assert np.array_equal(a, b, equal_nan=a.dtype.kind == "f"), k
    assert buf.created > 0


@pytest.mark.parametrize("kw, name", [({"layers": 2}, "layers"), ({"profile": "parabolic"}, "profile"),
                                      ({"reflection": "sponge"}, "reflection"), ({"spacing": -1.0}, "spacing")])
def test_bad_parameters_are_refused_by_name(kw, name):
    P = build_particles(2, 0.01, [0.0, 0.0], [0.3, 0.2], fluid=[{"min": [0, 0], "max": [0.3, 0.1]}],
                        open=("top", "east"))
    args = dict(face_x=0.3, width=1.0, spacing=0.01, series_fn=lambda t, y: (0.1, 0.0, 0.0))
    args.update(kw)
    with pytest.raises(ValueError, match=name):
        InflowBuffer(P, **args)


def test_inflow_in_3d_fills_every_column_to_the_series_depth():
    dx = 0.02
    P = build_particles(3, dx, [0.0, 0.0, 0.0], [0.2, 0.1, 0.2],
                        fluid=[{"min": [0, 0, 0], "max": [0.2, 0.1, 0.1]}], open=("top", "east"))
    n0 = P.n
    buf = InflowBuffer(P, 0.2, 0.1, dx, lambda t, y: (0.12 + 0 * y, -0.5 + 0 * y, 0 * y), bed=0.0,
                       z_min=0.0, reflection="none")
    assert buf.ncol == 5
    for k in range(1, 5):                     # 4 steps of 0.01 s at 0.5 m/s: one row of room
        m = P.kind[: P.n] == 2
        P.position[: P.n][m] += 0.01 * P.velocity[: P.n][m]
        buf(0.01 * k, P)
    assert buf.created == 5 * 6                # 5 columns x levels z_k < 0.12: 6 of 0.02
    assert P.n == n0 + 30
    new = P.kind[: P.n] == 2
    assert np.allclose(P.velocity[: P.n][new][:, 0], -0.5)
