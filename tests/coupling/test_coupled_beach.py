"""The bundled coupled_beach scene: leaked particles booked apart, run-up like for like."""
import math

import numpy as np
import pytest

from cases.checks import coupled_beach as cb
from coupling.inflow import InflowBuffer
from nearshore.setup import build_particles


def test_a_particle_below_the_floor_is_removed_and_booked_as_lost():
    # a fluid particle that has leaked under the bed (below the domain's floor z_min) falls
    # freely and sets the CFL step; the buffer takes it out and books it apart from the
    # water that left through the face: M(t) - M0 = created - removed - lost exactly
    dx = 0.01
    P = build_particles(2, dx, [0.0, 0.0], [0.3, 0.2], fluid=[{"min": [0, 0], "max": [0.3, 0.1]}],
                        open=("top", "east"))
    buf = InflowBuffer(P, 0.3, 1.0, dx, lambda t, y: (0.1, -0.2, 0.0), bed=0.0, z_min=0.0,
                       reflection="none")
    fluid = np.flatnonzero(P.kind[: P.n] == 0)
    i = fluid[np.argmin(P.position[fluid, 0])]
    P.position[i, 1] = -0.5                      # under the floor's wall layers
    m0 = float(P.mass[: P.n][P.kind[: P.n] != 1].sum())
    buf(0.01, P)
    m1 = float(P.mass[: P.n][P.kind[: P.n] != 1].sum())
    assert buf.lost == 1 and buf.mass_lost == pytest.approx(1000.0 * dx * dx)
    assert np.all(P.position[: P.n, 1][P.kind[: P.n] != 1] > 0.0)
    assert abs((m1 - m0) - (buf.mass_created - buf.mass_removed - buf.mass_lost)) < 1e-9 * m0
    b = buf.books()
    assert b["particles_lost"] == 1 and b["volume_lost"] == pytest.approx(dx * dx)
    # the lost books survive a restart; a state saved before they existed reads as none lost
    d = buf.state()
    assert d["lost"] == 1
    old = {k: v for k, v in d.items() if k not in ("lost", "mass_lost")}
    other = InflowBuffer(P, 0.3, 1.0, dx, lambda t, y: (0.1, -0.2, 0.0), bed=0.0, z_min=0.0)
    other.load_state(old)
    assert other.lost == 0 and other.mass_lost == 0.0


def test_offshore_runup_counts_only_water_deeper_than_the_threshold():
    # a beach z = 0.05 (-x) whose maximum depth thins linearly to 0 at x = -2 m: the run-up
    # at depth delta is where the film is delta deep, z = 0.05 (2 - delta / 0.01)
    x = np.linspace(-3.0, 1.0, 401)
    z = -0.05 * x
    maxd = np.clip(0.01 * (x + 2.0), 0.0, None)
    for delta in (1e-3, 5e-3, 1e-2):
        expect = 0.05 * (2.0 - delta / 0.01)
        assert cb.offshore_runup(maxd, z, delta) == pytest.approx(expect, abs=0.05 * 0.01 + 1e-12)
    assert cb.offshore_runup(maxd, z, 1.0) == -math.inf


def test_depth_tracker_reads_a_lattice_wedge_as_the_offshore_grid_would():
    # still water z < 0 on a 1:20 lattice beach: the binned depth is the wedge's depth at the
    # bin (to a row), and the run-up at depth delta the bed where the wedge is delta deep
    from nearshore.walls import terrain_height
    dx, slope = 0.01, 0.05
    terr = {"slope": slope, "shore_x": 0.0}
    P = build_particles(2, dx, [-1.0, -0.1], [2.0, 0.1], terrain=terr, open=("top", "east"),
                        still_water_level=0.0)
    tr = cb.DepthTracker(terrain_height(terr, 2), dx, -1.0, 2.0)
    tr(0.0, P)
    xc = -1.0 + (np.arange(tr.nb) + 0.5) * tr.bw
    exact = np.clip(slope * xc, 0.0, None)
    assert np.max(np.abs(tr.max_depth - exact)[xc > 0.1]) <= 0.5 * dx + 1e-12
    for delta in (0.01, 0.02, 0.05):
        assert tr.runup(delta) == pytest.approx(-delta, abs=slope * tr.bw + 0.5 * dx)


@pytest.fixture(scope="module")
def beach():
    return cb.coupled_beach_check()


@pytest.mark.slow
def test_coupled_beach_runs_up_to_the_offshore_run_up_and_to_synolakis_law(beach):
    """The bundled scene end to end (dx = 0.005 m, inviscid like both references; 1-3 CPU
    minutes on two threads, 2026-12-24; too long for CI: the unshifted CI check against an
    experiment is tests/nearshore/test_dam_break.py's Martin & Moyce point): the SPH run-up
    within 10% of the offshore-only run-up, both counted where the water (volume over width)
    was at least one spacing deep (measured +8.7 %; +3.6 % at 0.01 m), and the SPH shoreline
    (the landward-most particle on the bed) within 10% of Synolakis' (1987) law (measured
    -3.6 %, 0.1088 m; -5.0 % at 0.01 m), no nearer the sea than the offshore run-up at one
    spacing deep. With water's nu = 1e-6 the no-slip bed holds the film's front back: -16.6 %
    (README). Before the floors' fix a lone particle the walls pushed up the slope read
    0.151 m, +33.7 % (nearshore.pressure.floor_wall)."""
    r = beach
    assert r["runup_error_vs_offshore"] <= 0.10, r
    assert r["runup_tip_error_vs_law"] <= 0.10, r
    # the tip between the two shorelines the data bracket it by: the offshore run-up at one
    # spacing deep and the law's h -> 0 shoreline (the lone particle pushed up the slope read
    # 0.151 m, past the law)
    assert r["runup_offshore_like"] <= r["runup_sph_tip"] <= r["runup_law"], r
    assert r["runup_offshore_like"] < r["runup_offshore"] < 1.05 * r["runup_law"]
    assert r["particles_lost"] == 0


@pytest.mark.slow
def test_coupled_beach_volume_entered_matches_the_volume_through_the_line(beach):
    """End to end on the bundled scene (dx = 0.005 m): the volume that crossed the line
    shoreward in the offshore model = the volume the SPH model let in, within 2 % (measured
    -0.33 % inviscid, -0.50 % with nu = 1e-6; +3.4 % before the strip's depth was carried to the face, coupling/inflow.py)."""
    assert abs(beach["entered_error"]) <= 0.02, beach
    assert beach["particles_lost"] == 0


@pytest.mark.slow      # ~200 s on 2 cores; `sojo validate coupled_beach_balance` runs it
def test_coupled_beach_books_balance_at_a_coarse_spacing():
    """The same hand-over at dx = 0.01 m (20 s on 2 threads): the volume entered within 2 %
    of the volume through the line (measured -1.0 %; +8.0 % with the depth read at the
    strip, +5.9 % with the strip's volume depth uncarried)."""
    r = cb.coupled_beach_check(spacing=0.01)
    assert abs(r["entered_error"]) <= 0.02, r
    assert r["particles_lost"] == 0
