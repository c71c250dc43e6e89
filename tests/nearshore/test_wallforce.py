"""The fluid's force on walls from the corrector's pair terms (nearshore.wallforce):
momentum conservation against nearshore.momentum.correct itself, and the hydrostatic
force 1/2 rho g b H^2 on a tank's side wall at rest."""
import numpy as np
import pytest

from nearshore.eisph import EISPH, EISPHParams
from nearshore.forms import FREE_SURFACE_FORMS as _FREE
from nearshore.forms import GRADIENT_FORMS as _GRAD_FORMS
from nearshore.momentum import correct
from nearshore.particles import FLUID, WALL
from nearshore.setup import build_particles
from nearshore.wallforce import free_flags

from .wall_tools import sample_between, wall_forces

RHO, G = 1000.0, 9.81


def _pressure_accelerations(s, mass):
    """m_i a_i of the fluid from ``correct`` itself (u* = 0, dt = 1: u^{n+1} = a), on the
    step's r*, pressures and free-surface flags."""
    P, dim, n = s.p, s.prm.dim, s.p.n
    x, v = P.position.copy(), np.zeros_like(P.velocity)
    nl = s.nlist
    correct(s.xs, np.zeros_like(P.velocity), P.pressure, P.kind, mass, P.density, n, dim,
            *s._cell_args(), nl.start, nl.count, nl.index, 0, s.h, s.kid, RHO, 1.0,
            _GRAD_FORMS[s.prm.pressure_gradient], 1.0 / s.lattice_m, s.cmat, s.free,
            _FREE[s.prm.free_surface][2], x, v)
    f = P.kind[:n] == FLUID
    return (P.mass[:n][f, None] * v[:n][f]).sum(axis=0)


def _lattice_after_steps(dim, closed):
    dx = 0.02
    hi = [0.2] * (dim - 1) + [0.16]
    top = 0.16 if closed else 0.1
    P = build_particles(dim, dx, [0.0] * dim, hi, fluid=[{"min": [0.0] * dim, "max": hi[:-1] + [top]}],
                        open=[] if closed else ["top"])
    s = EISPH(P, EISPHParams(dim, dx))
    for _ in range(3):
        s.step()
    # any pressures will do for a conservation law: make them uneven
    n = P.n
    f = P.kind[:n] == FLUID
    P.pressure[:n][f] += np.random.default_rng(1).random(int(f.sum())) * 500.0
    return s


@pytest.mark.parametrize("dim", [2, 3])
def test_fluid_pressure_force_is_minus_the_force_on_the_walls_in_a_full_closed_box(dim):
    """No free surface (a closed box full of water): correct's fluid-fluid pair terms cancel
    (symmetric_rho0), so sum_i m_i a_i = - sum over walls of F_(i->j) to round-off."""
    s = _lattice_after_steps(dim, closed=True)
    assert not np.any(s.free[: s.p.n] == 1)           # no surface band: pure pair forces
    total = _pressure_accelerations(s, s.p.mass)
    walls = wall_forces(s, s.xs, s.free, [(None, 0, 0, 0)])[0]
    assert np.abs(total).max() > 10.0                 # a real force, not 0 = 0
    assert walls == pytest.approx(-total, rel=1e-9, abs=1e-9 * np.abs(total).max())


@pytest.mark.parametrize("dim", [2, 3])
def test_force_on_the_walls_is_the_momentum_the_fluid_loses_to_them_with_a_free_surface(dim):
    """With a free surface the band's ghosts add forces of their own, so the fluid's total
    is not minus the walls'; the walls' part is what ``correct`` gives less what it gives
    with the walls' volumes V_j = m_j / rho0 set to zero (the band's p_s does not depend
    on them): that difference is - sum F_(i->j), term by term."""
    s = _lattice_after_steps(dim, closed=False)
    assert np.any(s.free[: s.p.n] == 1)                # the band is there
    n = s.p.n
    no_walls = s.p.mass.copy()
    no_walls[:n][s.p.kind[:n] == WALL] = 0.0
    lost = _pressure_accelerations(s, s.p.mass) - _pressure_accelerations(s, no_walls)
    walls = wall_forces(s, s.xs, s.free, [(None, 0, 0, 0)])[0]
    assert np.abs(lost).max() > 10.0
    assert walls == pytest.approx(-lost, rel=1e-9, abs=1e-9 * np.abs(lost).max())


def test_side_wall_of_a_tank_at_rest_carries_half_rho_g_b_h2_from_the_fluid_side():
    """2D tank 0.3 m wide, still water H = 0.2 m at dx = 0.01 (20 layers), run 0.3 s from the
    hydrostatic start: the fluid's pair forces on the east wall (all its layers, the corner
    columns within one dx) against the exact 1/2 rho g H^2 per unit width and against the
    wall particles' sum p+ dx over the wet layer (the `force` probe's definition).
    Measured (this branch): force_fluid/exact 0.997, force/force_fluid 1.009 (at dx = 0.02,
    10 layers: 0.980 and 1.034 -- the fluid side converges with resolution)."""
    dx, depth, width = 0.01, 0.2, 0.3
    P = build_particles(2, dx, [0.0, 0.0], [width, 0.3], fluid=[{"min": [0.0, 0.0], "max": [width, depth]}])
    s = EISPH(P, EISPHParams(2, dx))
    east = (-1.0, 0.0), -(width + 0.5 * dx), (0.0, 0.5 * dx), (0.0, 0.3 - 0.5 * dx)

    def read():
        n = P.n
        free = np.zeros(n, np.int8)
        free_flags(P.kind, P.density, n, 0.95 * RHO, 1, free)
        out = wall_forces(s, P.position, free, [east])[0]
        pos, kind = P.position[:n], P.kind[:n]
        wet = (kind == WALL) & (np.abs(pos[:, 0] - (width + 0.5 * dx)) < 1e-9) & (pos[:, 1] > 0)
        # - F . n with n = -x; the wall particles' sum p+ dx over the wet layer
        return -out[0] * -1.0, np.maximum(P.pressure[:n][wet], 0.0).sum() * dx

    fluid_side, wall_side = zip(*sample_between(s, 0.15, 0.3, read))
    exact = 0.5 * RHO * G * depth ** 2
    ff, fw = np.mean(fluid_side), np.mean(wall_side)
    assert abs(ff / exact - 1.0) < 0.01, (ff, exact)
    # the target for the wall particles against the fluid (issue 15)
    assert abs(fw / ff - 1.0) < 0.05, (fw, ff)
