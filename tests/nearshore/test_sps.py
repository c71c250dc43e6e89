"""Smagorinsky sub-particle-scale (SPS) eddy viscosity nu_t = (C_s dx)^2 |S|, |S| = sqrt(2 S:S).

Analytic checks on a lattice interior (the SPH velocity gradient, divided by the lattice
moment M, is exact there for a linear field): zero for a rigid translation and a rigid
rotation (S = 0), (C_s dx)^2 |gamma| for a simple shear u = gamma z (|S| = |gamma|);
the viscous dt limit includes max nu_t; a dam break with sps=True stays stable and its
energy in the closed tank never rises above the start.
"""
import itertools
import math

import numpy as np
import pytest

from nearshore.eisph import EISPH, EISPHParams
from nearshore.particles import FLUID, Particles
from nearshore.setup import build_particles


def _lattice(dim, dx, m):
    """m^dim fluid particles on a lattice of spacing dx, no walls."""
    ax = (np.arange(m) + 0.5) * dx
    pts = np.array(list(itertools.product(*([ax] * dim))), dtype=float)
    P = Particles(dim, capacity=len(pts), rho0=1000.0)
    P.add(pts, kind=FLUID, mass=1000.0 * dx ** dim)
    return P


def _interior(P, dx, m, h):
    """Particles whose whole support 2h lies inside the block."""
    x = P.position[: P.n]
    lo, hi = 2 * h, m * dx - 2 * h
    return np.all((x > lo - 1e-12) & (x < hi + 1e-12), axis=1)


def _nut(P, dim, dx, velocity, cs=0.12):
    P.velocity[: P.n] = velocity(P.position[: P.n])
    s = EISPH(P, EISPHParams(dim, dx, g=0.0, sps=True, sps_cs=cs))
    s._sps_update()
    return s, s.nut[: P.n].copy()


@pytest.mark.parametrize("dim", [2, 3])
def test_rigid_translation_has_no_eddy_viscosity(dim):
    dx, m = 0.01, 14 if dim == 2 else 10
    P = _lattice(dim, dx, m)
    u0 = np.array([0.7, -0.3, 0.2][:dim])
    _, nut = _nut(P, dim, dx, lambda x: np.tile(u0, (len(x), 1)))
    assert np.all(nut == 0.0)          # u_j - u_i = 0 exactly, everywhere (edges included)


@pytest.mark.parametrize("dim", [2, 3])
def test_rigid_rotation_has_no_eddy_viscosity_in_the_interior(dim):
    dx, m, om = 0.01, 14 if dim == 2 else 10, 5.0
    P = _lattice(dim, dx, m)
    c = 0.5 * m * dx

    def rot(x):
        u = np.zeros_like(x)
        u[:, 0] = -om * (x[:, 1] - c)           # rotation about the last axis (2D: z)
        u[:, 1] = om * (x[:, 0] - c)
        return u
    s, nut = _nut(P, dim, dx, rot)
    inner = _interior(P, dx, m, s.h)
    assert inner.sum() > 0
    scale = (0.12 * dx) ** 2 * om
    assert np.max(nut[inner]) < 1e-9 * scale     # round-off of a lattice sum


@pytest.mark.parametrize("dim", [2, 3])
def test_simple_shear_gives_cs_dx_squared_gamma(dim):
    dx, m, gamma, cs = 0.01, 14 if dim == 2 else 10, 3.0, 0.12
    P = _lattice(dim, dx, m)

    def shear(x):
        u = np.zeros_like(x)
        u[:, 0] = gamma * x[:, -1]              # u = gamma z: S_xz = gamma/2, |S| = gamma
        return u
    s, nut = _nut(P, dim, dx, shear, cs)
    inner = _interior(P, dx, m, s.h)
    expect = (cs * dx) ** 2 * abs(gamma)
    assert inner.sum() > 0
    np.testing.assert_allclose(nut[inner], expect, rtol=1e-9)
    # the viscous time-step limit sees the eddy viscosity
    assert s.dt_viscous_limit() == pytest.approx(0.125 * s.h ** 2 / (s.prm.nu + nut.max()),
                                                 rel=1e-12)


def test_sps_cs_outside_its_range_is_refused():
    for bad in (0.0, -0.1, 0.6):
        with pytest.raises(ValueError, match="sps_cs"):
            EISPHParams(2, 0.01, sps=True, sps_cs=bad)


def test_walls_carry_no_eddy_viscosity_and_dam_break_with_sps_stays_stable():
    dx = 0.01
    P = build_particles(2, dx, [0, 0], [0.5, 0.4], fluid=[{"min": [0, 0], "max": [0.12, 0.24]}],
                        hydrostatic=False)
    s = EISPH(P, EISPHParams(2, dx, sps=True))
    e0 = s.diagnostics()["energy"]
    emax, nut_max = e0, 0.0
    while s.time < 0.3:
        s.step()
        emax = max(emax, s.diagnostics()["energy"])
        nut_max = max(nut_max, s._nut_max)
    n = P.n
    fluid = P.kind[:n] == FLUID
    assert np.all(s.nut[:n][~fluid] == 0.0)
    assert nut_max > 0.0                          # the term is active in the collapse
    assert np.all(np.isfinite(P.velocity[:n])) and np.all(np.isfinite(P.position[:n]))
    assert emax <= e0 + 1e-9 * abs(e0)            # closed tank: energy never above the start
    x = P.position[:n][fluid]
    assert np.all(x[:, 1] > 0) and np.all((x[:, 0] > 0) & (x[:, 0] < 0.5))
    # nu_t is of the order (C_s dx)^2 |S|, |S| <~ sqrt(g H)/dx: far below the viscous limit
    assert nut_max < (0.12 * dx) ** 2 * 10 * math.sqrt(9.81 * 0.24) / dx
