"""A sloping bed's wall pressure pushes water along the bed only as the water's depth does
(pressure.wall_extrapolate, floor_wall).

Adami's extrapolation adds the hydrostatic increment rho0 g.(r_w - r_f) in every direction.
Along a bed that is right for still water, whose surface is level, and wrong for a film,
whose surface follows the bed: on a slope the walls downslope of a film particle got
rho0 g sin(b) s more pressure than those upslope, a push up the beach. A lone particle
launched up the coupled_beach bed (1:19.85, terrain-following walls, no bed stress)
decelerated at 0.645 g sin b cos b inviscid (dx = 0.01 m; 0.66 and, at 0.005 m, 0.72 with
water's viscosity), and coupled_beach's
tip particle ran up 0.151 m, 34 % past Synolakis' law, alone, with no neighbour within
4 dx for its last 3 s (benchmarks note, 2026-12-24). Floors now take the increment along
their normal only.
"""
import math

import numpy as np
import pytest

from nearshore.eisph import EISPH, EISPHParams
from nearshore.particles import FLUID
from nearshore.setup import build_particles

SLOPE = 0.050378      # coupled_beach's 1:19.85


def _lone_particle_on_the_beach(dim, dx, u0, nu=0.0):
    terr = {"slope": SLOPE, "shore_x": 0.0}
    lo, hi = ([-1.2, -0.1], [0.3, 0.15]) if dim == 2 else ([-1.2, 0.0, -0.1], [0.3, 0.06, 0.15])
    P = build_particles(dim, dx, lo, hi, terrain=terr, open=("top", "east"),
                        still_water_level=0.0, terrain_walls="following")
    n = P.n
    f = np.flatnonzero(P.kind[:n] == FLUID)
    if dim == 3:        # the middle row across the channel, away from its side walls
        f = f[np.abs(P.position[f, 1] - 0.035) < 0.3 * dx]
    keep = f[np.argmin(P.position[f, 0])]        # the first layer's landward-most particle
    drop = P.kind[:n] == FLUID
    drop[keep] = False
    P.remove(drop)
    b = math.atan(SLOPE)
    i = int(np.flatnonzero(P.kind[: P.n] == FLUID)[0])
    P.velocity[i] = 0.0
    P.velocity[i, 0] = -u0 * math.cos(b)       # up the beach, along it
    P.velocity[i, -1] = u0 * math.sin(b)
    return P, EISPH(P, EISPHParams(dim, dx, alpha=0.0002, wall_function=False, nu=nu))


@pytest.mark.parametrize("dim", [2, 3])
def test_a_lone_particle_slides_up_a_frictionless_beach_like_a_block_on_an_incline(dim):
    """u_x(t) of the particle, fitted after the first 0.1 s, against the frictionless
    block's du/dt = g sin b cos b, inviscid (nu = 0): measured 1.001 of it at dx = 0.01 m,
    u0 = 1 m/s, in 2D (0.645 before) and 1.0007 in 3D (0.569 before); 1.000 at 0.005 and
    0.0025 m in 2D. With water's nu = 1e-6 the no-slip walls' laminar shear adds ~nu u / dx^2
    (1.017, 1.065, 1.24 of it at 0.01, 0.005, 0.0025 m; on a flat floor -0.011, -0.045,
    -0.17 m/s^2 at 1 m/s)."""
    dx, u0 = 0.01, 1.0
    P, s = _lone_particle_on_the_beach(dim, dx, u0)
    t, u, gap = [], [], []
    while s.time < 1.5:
        s.step()
        i = int(np.flatnonzero(P.kind[: P.n] == FLUID)[0])
        if P.velocity[i, 0] >= 0.0:                 # it has turned back
            break
        t.append(s.time)
        u.append(P.velocity[i, 0])
        gap.append(P.position[i, -1] - SLOPE * (0.0 - P.position[i, 0]))
    t, u, gap = map(np.asarray, (t, u, gap))
    assert t[-1] > 1.0                               # it slid for most of the 2 s it can
    assert np.all((gap > 0.0) & (gap < dx))          # on the bed, neither in nor off it
    b = math.atan(SLOPE)
    block = 9.81 * math.sin(b) * math.cos(b)
    late = t > 0.1
    dudt = np.polyfit(t[late], u[late], 1)[0]
    assert abs(dudt / block - 1.0) < 0.01, dudt / block
