"""Hard cases stay stable or are refused up front; instabilities are diagnosed."""
import math

import numpy as np
import pytest

from nearshore.eisph import ALPHA_MAX, EISPH, EISPHParams, InstabilityError
from nearshore.particles import FLUID
from nearshore.setup import build_particles


def _tank(dx=0.01, H=0.2):
    return build_particles(2, dx, [0, 0], [0.3, 0.3], fluid=[{"min": [0, 0], "max": [0.3, H]}])


def _inside(P, lo, hi):
    """No fluid particle through a wall: beside the tank below the wall tops, or below the
    floor (water thrown over a wall top is not a leak)."""
    x = P.position[: P.n][P.kind[: P.n] == FLUID]
    below_top = x[:, 1] < hi[1]
    through_side = below_top & ((x[:, 0] < lo[0]) | (x[:, 0] > hi[0]))
    return bool(not through_side.any() and np.all(x[:, 1] > lo[1]))


def _hydrostatic_error(P, H, dx, rho0=1000.0, g=9.81):
    """max |p - rho0 g (H - z)| / (rho0 g H) over the fluid below the top two layers."""
    f = P.kind[: P.n] == FLUID
    z, p = P.position[: P.n][f, 1], P.pressure[: P.n][f]
    deep = z < H - 2 * dx
    return float(np.abs(p[deep] - rho0 * g * (H - z[deep])).max() / (rho0 * g * H))


def test_tank_just_below_the_pressure_limit_stays_at_rest_and_hydrostatic():
    """Still water stepped at 0.9 x the explicit-pressure limit for 150 steps: at rest (the
    exact answer is u = 0; the lattice start's surface transient measured 1.3e-3 sqrt(gH),
    bound 5e-3), hydrostatic (p = rho0 g (H - z) within the 2 % of cases.checks.nearshore.hydrostatic;
    measured 0.3 %), energy not rising (a dissipative system; 1e-5 e0 is ~1/1000 of the
    kinetic energy of a tank moving at 0.1 sqrt(gH); measured -5.8e-5 e0) and no leak."""
    P = _tank()
    s = EISPH(P, EISPHParams(2, 0.01))
    e0 = s.diagnostics()["energy"]
    for _ in range(150):
        s.step(0.9 * s.dt_pressure_limit())
    d = s.diagnostics()
    assert d["max_speed"] < 5e-3 * math.sqrt(9.81 * 0.2)
    assert _hydrostatic_error(P, 0.2, 0.01) < 0.02
    assert d["energy"] <= e0 + 1e-5 * abs(e0)
    assert _inside(P, [0, 0], [0.3, 0.3])


def test_dt_well_above_the_pressure_limit_is_refused_up_front():
    P = _tank()
    s = EISPH(P, EISPHParams(2, 0.01))
    before = P.position[: P.n].copy()
    with pytest.raises(ValueError, match="explicit-pressure stability limit"):
        s.step(3.0 * s.dt_pressure_limit())
    assert np.array_equal(before, P.position[: P.n]) and s.step_count == 0


def test_violent_impact_on_a_wall_keeps_every_particle_inside():
    dx = 0.01
    P = build_particles(2, dx, [0, 0], [0.5, 0.5], fluid=[{"min": [0, 0], "max": [0.15, 0.3]}])
    P.velocity[: P.n][P.kind[: P.n] == FLUID] = [3.0, 0.0]
    s = EISPH(P, EISPHParams(2, dx))
    while s.time < 0.25:
        s.step()
    assert _inside(P, [0, 0], [0.5, 0.5])
    assert np.all(np.isfinite(P.velocity[: P.n]))


@pytest.mark.parametrize("terrain_walls", ["lattice", "following"])
def test_thin_film_on_a_steep_slope_stays_on_the_slope(terrain_walls):
    dx = 0.01
    terrain = {"slope": 0.5, "shore_x": 0.5}      # z = 0.5 (0.5 - x)
    P = build_particles(2, dx, [0, -0.1], [0.7, 0.4], terrain=terrain,
                        fluid=[{"min": [0.0, 0.0], "max": [0.25, 0.4]}],
                        terrain_walls=terrain_walls)
    s = EISPH(P, EISPHParams(2, dx))
    while s.time < 0.2:
        s.step()
    x = P.position[: P.n][P.kind[: P.n] == FLUID]
    assert np.all(x[:, 1] > 0.5 * (0.5 - x[:, 0]) - 0.5 * dx)   # none below the bed
    assert np.all(np.isfinite(x))


@pytest.mark.parametrize("alpha", [0.0, ALPHA_MAX])
def test_alpha_zero_and_largest_alpha_keep_the_tank_at_rest_and_hydrostatic(alpha):
    """Both ends of the allowed alpha: still water stays still (measured max speed after
    0.2 s 2.1e-3 and 1.9e-3 sqrt(gH); bound 5e-3 sqrt(gH)) and hydrostatic within 2 %
    (measured 0.9 %, 0.8 %)."""
    P = _tank(dx=0.02)
    s = EISPH(P, EISPHParams(2, 0.02, alpha=alpha))
    for _ in range(100):
        s.step()
    assert s.diagnostics()["max_speed"] < 5e-3 * math.sqrt(9.81 * 0.2)
    assert _hydrostatic_error(P, 0.2, 0.02) < 0.02


def test_alpha_beyond_its_bound_is_refused():
    with pytest.raises(ValueError, match="alpha"):
        EISPHParams(2, 0.01, alpha=2 * ALPHA_MAX)


def test_runaway_speed_raises_instability_error_with_diagnosis():
    P = _tank(dx=0.02)
    s = EISPH(P, EISPHParams(2, 0.02, max_speed=1.0))
    i = int(np.flatnonzero(P.kind[: P.n] == FLUID)[5])
    P.velocity[i] = [50.0, 0.0]
    kicked = int(P.id[i])
    with pytest.raises(InstabilityError) as e:
        s.step()
    # the diagnosis names the particle that was kicked (by id: the step may reorder rows),
    # the step, the quantity and where it is
    assert e.value.particle_id == kicked and e.value.step == 1
    assert e.value.quantity.startswith("speed 4") and "runaway limit 1 m/s" in e.value.quantity
    where = P.position[int(np.flatnonzero(P.id[: P.n] == kicked)[0])]
    np.testing.assert_allclose(e.value.position, where, rtol=0, atol=0.05)
    assert f"particle id {kicked}" in str(e.value) and isinstance(e.value, RuntimeError)


def test_linearised_sweep_is_neutral_at_alpha_zero_and_grows_beyond_alpha_max():
    from cases.checks.nearshore import sweep_amplification
    assert abs(sweep_amplification(0.0, nk=41) - 1.0) < 1e-9
    assert sweep_amplification(7 * ALPHA_MAX, nk=61) > 1.001
