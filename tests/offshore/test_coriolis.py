"""Coriolis on the f-plane (q_t = ... + f (q_y, -q_x)) in the three schemes, against the inertial
oscillation and the Kelvin wave, both exact solutions of the rotating shallow-water equations."""

import math

import numpy as np
import pytest

from offshore.bathymetry import make_grid
from cases.checks.offshore import run_lake_at_rest
from offshore.shallow_water import SCHEMES, ShallowWater

G = 9.81
F = 1e-4            # s^-1: the Coriolis parameter at 43.3 N
H = 10.0            # m: c = sqrt(g H) = 9.9 m/s, Rossby radius c / f = 99 km
U0 = 0.1            # m/s


def _inertial(scheme, fcor=F):
    """Uniform flow u0 in a walled 2000 km square basin; the walls send gravity waves inwards at
    c = 9.9 m/s, 620 km in one inertial period: the central 400 km square does not hear of them
    within that period and oscillates as an unbounded sea.  Fixed dt, 2 pi / f an integer
    number of steps.  Returns (dt, times, u, v) of the centre, one period."""
    L = 2.0e6
    grid = make_grid((-L / 2, L / 2, -L / 2, L / 2), 40e3, {"profile": "flat", "depth": H})
    grid.add_field("surface_water__x_velocity", np.full(grid.number_of_nodes, U0), at="node",
                   clobber=True)
    sw = ShallowWater(grid, scheme=scheme, coriolis_f=fcor)
    period = 2 * math.pi / F
    steps = math.ceil(period / (0.98 * sw.calc_time_step()))
    dt = period / steps
    centre = (np.abs(grid.x_of_node) <= 200e3) & (np.abs(grid.y_of_node) <= 200e3)
    f = grid.at_node
    t, u, v = [], [], []
    for _ in range(steps):
        sw.run_one_step(dt)
        uc, vc = f["surface_water__x_velocity"][centre], f["surface_water__y_velocity"][centre]
        assert np.ptp(uc) < 1e-3 * U0 and np.ptp(vc) < 1e-3 * U0   # still uniform there
        t.append(sw.time)
        u.append(uc.mean())
        v.append(vc.mean())
    return dt, np.array(t), np.array(u), np.array(v)


def test_fv2_inertial_oscillation_is_the_exact_rotation():
    """u = u0 cos(f t), v = -u0 sin(f t) (clockwise for f > 0): a uniform state has no flux
    divergence, so the Strang-split rotations R(f dt/2) are all that act, exact to round-off."""
    dt, t, u, v = _inertial("fv2")
    np.testing.assert_allclose(u, U0 * np.cos(F * t), rtol=0, atol=1e-12 * U0)
    np.testing.assert_allclose(v, -U0 * np.sin(F * t), rtol=0, atol=1e-12 * U0)


@pytest.mark.parametrize("scheme", ["linear", "nonlinear"])
def test_leapfrog_inertial_oscillation_keeps_its_speed_and_period(scheme):
    """Forward-backward Coriolis (a = f dt) keeps M^2 + N^2 + a M N exactly; from the first half
    step (a/2) that form is u0^2 (1 - a^2/4), so |u|/u0 stays in [sqrt(1 - a/2), sqrt(1 + a/2)]
    for ever (neutral: no energy gained or lost).  Its period is 2 pi / f times
    a / (2 asin(a/2)) = 1 - a^2/24 + ...; the half period between the zero crossings of u
    (linearly interpolated, an error below a^2/24 again) is within a^2/12 of pi / f."""
    dt, t, u, v = _inertial(scheme)
    a = F * dt
    speed = np.hypot(u, v) / U0
    assert speed.min() >= math.sqrt(1 - a / 2) - 1e-12
    assert speed.max() <= math.sqrt(1 + a / 2) + 1e-12
    assert v[len(v) // 4] < -0.9 * U0          # clockwise: v = -u0 at a quarter period
    k = np.flatnonzero(np.sign(u[:-1]) != np.sign(u[1:]))
    assert len(k) == 2
    crossings = t[k] - u[k] * (t[k + 1] - t[k]) / (u[k + 1] - u[k])
    half = crossings[1] - crossings[0]
    assert abs(half / (math.pi / F) - 1) <= a * a / 12


def _kelvin(scheme, fcor=F, t_end=5e4, dx=10e3):
    """A Kelvin wave along the south wall y = 0 (coast on its right, f > 0): eta = A exp(-y/R)
    exp(-((x - x0 - c t)/w)^2), u = c eta / h, v = 0, R = c / f (Gill 1982, section 10.4),
    A/h = 1e-3.  Returns the crest column's cross-shore e-folding length (a fit of log eta over
    y <= 2R) over R, and max |eta - eta_exact| / A."""
    c = math.sqrt(G * H)
    R = c / F
    grid = make_grid((0.0, 2.0e6, 0.0, 5 * R), dx, {"profile": "flat", "depth": H})
    x, y = grid.x_of_node, grid.y_of_node
    A, x0, w = 0.01, 5e5, 1.5e5

    def exact(t):
        return A * np.exp(-y / R) * np.exp(-((x - x0 - c * t) / w) ** 2)

    eta = exact(0.0)
    grid.add_field("surface_water__depth", H + eta, at="node", clobber=True)
    grid.add_field("surface_water__x_velocity", c * eta / (H + eta), at="node", clobber=True)
    sw = ShallowWater(grid, scheme=scheme, coriolis_f=fcor)
    sw.run_for(t_end)
    ny, nx = grid.shape
    e = grid.at_node["water_surface__elevation"].reshape(ny, nx)
    ys = y.reshape(ny, nx)[:, 0]
    crest = e[:, np.argmax(e[0])]
    near = ys <= 2 * R
    r_fit = -1.0 / np.polyfit(ys[near], np.log(crest[near] / crest[0]), 1)[0]
    return r_fit / R, float(np.abs(e.ravel() - exact(t_end)).max() / A)


# max |eta - exact| / A over the field, measured at dx = 20, 10, 5 km (R/5 .. R/20):
# linear 1.12, 0.69, 0.41 %; nonlinear 0.80, 0.53, 0.44 %; fv2 9.8, 3.2, 1.05 % (its limiter
# clips the crest); the tests run at 10 km
KELVIN_TOL = {"linear": 0.01, "nonlinear": 0.01, "fv2": 0.05}


@pytest.mark.parametrize("scheme", SCHEMES)
def test_kelvin_wave_travels_along_the_wall_trapped_within_the_rossby_radius(scheme):
    ratio, err = _kelvin(scheme)
    assert abs(ratio - 1) <= 0.002          # measured < 0.1 % in all three
    assert err <= KELVIN_TOL[scheme]


def test_without_rotation_the_kelvin_profile_is_not_trapped():
    """The same initial state with f = 0 spreads offshore: its decay length is no longer R."""
    ratio, err = _kelvin("fv2", fcor=0.0)
    assert ratio > 2 and err > 0.3


@pytest.mark.parametrize("scheme", SCHEMES)
def test_lake_at_rest_stays_at_rest_under_rotation(scheme):
    """Well-balanced with Coriolis: at rest q = 0, and f (q_y, -q_x) = 0 (wet/dry island too)."""
    res = run_lake_at_rest(scheme, dx=0.1, steps=100, coriolis_f=1e-4)
    assert res["dry_cells"] > 0
    assert res["error"] <= 1e-12
    assert res["mass_error"] <= 1e-12


@pytest.mark.parametrize("scheme", SCHEMES)
def test_without_rotation_a_uniform_flow_keeps_its_direction(scheme):
    """f = 0 (the default) takes none of the Coriolis branches: the flow, uniform in y, never
    turns (v = 0 exactly), and the centre keeps u = u0 but for the leapfrog's precursors of the
    walls' gravity waves (< 1e-3 u0; fv2 exactly: a uniform state has no flux divergence)."""
    grid = make_grid((0.0, 1.0, 0.0, 1.0), 0.25, {"profile": "flat", "depth": 1.0})
    assert ShallowWater(grid, scheme=scheme).coriolis_f == 0.0
    dt, t, u, v = _inertial(scheme, fcor=0.0)
    np.testing.assert_array_equal(v, np.zeros_like(v))
    np.testing.assert_allclose(u, U0, rtol=0, atol=(0.0 if scheme == "fv2" else 1e-3) * U0)


def test_a_non_finite_coriolis_parameter_is_refused():
    grid = make_grid((0.0, 1.0, 0.0, 1.0), 0.25, {"profile": "flat", "depth": 1.0})
    with pytest.raises(ValueError, match="coriolis_f"):
        ShallowWater(grid, coriolis_f=float("nan"))
