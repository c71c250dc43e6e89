"""Any sequence of time steps leaves water at rest at rest (EISPH._pressure, alpha_step).

The lagged sweep hands p^n, whose impulsive part ~ rho0 div/dt belongs to its own step, to
the next one; and the relaxation alpha (rho0 - rho)/dt^2 corrects a share alpha of the
density error per step with a velocity ~ 1/dt.  Without care, one step of 1e-6 s in a
resting tank leaves the water moving at ~0.07-0.6 sqrt(g H).
"""
import math

import pytest

from nearshore import eisph
from nearshore.eisph import EISPH, EISPHParams
from nearshore.setup import build_particles

H = 0.2
DX = 0.01


@pytest.fixture(scope="module")
def settled_tank_state():
    """A 2D tank at rest, settled 0.4 s from the hydrostatic lattice start (the lattice's
    start transient has decayed below 1e-3 sqrt(g H) by then: test_stability)."""
    P = build_particles(2, DX, [0, 0], [0.3, 0.3], fluid=[{"min": [0, 0], "max": [0.3, H]}])
    s = EISPH(P, EISPHParams(2, DX))
    while s.time < 0.4:
        s.step()
    return s.state()


def _resume(state):
    s = EISPH(build_particles(2, DX, [0, 0], [0.3, 0.3],
                              fluid=[{"min": [0, 0], "max": [0.3, H]}]), EISPHParams(2, DX))
    s.load_state(state)
    return s


@pytest.mark.parametrize("short", ["1e-6 s", "0.1 dt"])
def test_one_short_step_leaves_a_tank_at_rest_at_rest(settled_tank_state, short):
    s = _resume(settled_tank_state)
    limit = 1e-3 * math.sqrt(9.81 * H)
    assert s.diagnostics()["max_speed"] < limit      # settled before the short step
    dt = s.stable_dt()[0]
    s.step(1e-6 if short == "1e-6 s" else 0.1 * dt)
    worst = 0.0
    for _ in range(20):
        s.step()
        worst = max(worst, s.diagnostics()["max_speed"])
    assert worst <= limit, worst / math.sqrt(9.81 * H)
    # the short step and the one after it were solved, not swept once
    assert s.pressure_solves >= 2


def test_steps_of_the_natural_length_are_swept_once(settled_tank_state):
    s = _resume(settled_tank_state)
    for _ in range(5):
        s.step()
    assert s.pressure_solves == 0 and s.start_sweeps == 0


def test_the_run_loops_half_steps_are_swept_once_and_leave_the_tank_at_rest(settled_tank_state):
    """The run loop lands on an output time with two steps of half its dt (nearshore.model
    _next_dt), then steps dt again: ratios of 2, below DT_JUMP, so swept once -- and the
    tank stays at rest through ten such landings."""
    s = _resume(settled_tank_state)
    limit = 1e-3 * math.sqrt(9.81 * H)
    dt = s.stable_dt()[0]
    worst = 0.0
    for _ in range(10):
        s.step(0.5 * dt)
        s.step(0.5 * dt)
        for _ in range(3):
            s.step()
        worst = max(worst, s.diagnostics()["max_speed"])
    assert s.pressure_solves == 0
    assert worst <= limit, worst / math.sqrt(9.81 * H)


def test_without_the_solve_one_short_step_sets_the_water_moving(settled_tank_state,
                                                                 monkeypatch):
    """The control: with the jump detection off (DT_JUMP = inf) the same 1e-6 s step, swept
    once, leaves the water moving at more than 1 % of sqrt(g H) (measured 7 %)."""
    s = _resume(settled_tank_state)
    monkeypatch.setattr(eisph, "DT_JUMP", math.inf)
    s.step(1e-6)
    worst = 0.0
    for _ in range(20):
        s.step()
        worst = max(worst, s.diagnostics()["max_speed"])
    assert worst > 1e-2 * math.sqrt(9.81 * H)


def test_a_short_step_relaxes_the_density_at_the_natural_rate(settled_tank_state):
    """alpha (rho0 - rho)/(dt tau), tau the step stable_dt would take: a step of 1e-6 s
    carries alpha 1e-6/tau, the natural step alpha itself."""
    s = _resume(settled_tank_state)
    tau = s.stable_dt()[0]
    s.step(1e-6)
    assert s.alpha_step == pytest.approx(s.prm.alpha * 1e-6 / tau, rel=1e-3)
    s.step()
    assert s.alpha_step == s.prm.alpha
