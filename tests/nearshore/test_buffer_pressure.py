"""Inflow buffer (kind 2) pressure: hydrostatic, not solved; the bed under it keeps its
hydrostatic increment (nearshore.eisph: buffer_hydrostatic, wall_extrapolate).

The tank: 0.4 x 0.1 m of water at rest (dx = 0.01 m), open at the top and at +x, its last 4
columns at +x made kinematic buffer particles held at u = 0 (the seaward face of a coupled
run with a still sea).  Before the fix (solved buffer pressure, (u* - g dt).n for every
neighbour in the wall extrapolation), after 0.5 s: 2 particles below the floor (one falling
at 1.67 sqrt(g H)), the wall row under the strip at 0.82, 0.63, 0.44, 0.60 of rho0 g (H - z).
After: none below, 1.001, 1.000, 1.000, 1.000, fastest fluid particle 4.0e-3 sqrt(g H) (a
bounded circulation at the strip's inner face, see the xfail test; closed tank: 6.7e-4).
"""
import math

import numpy as np
import pytest

from nearshore.eisph import EISPH, EISPHParams, buffer_bins, buffer_hydrostatic
from nearshore.particles import FLUID, INFLOW, WALL
from nearshore.setup import build_particles

RHO0, G = 1000.0, 9.81


def _tank(dim=2, dx=0.01, L=0.4, H=0.1, layers=4, W=0.06):
    lo = [0.0] * dim
    hi = [L, 0.2] if dim == 2 else [L, W, 0.2]
    top = [L, H] if dim == 2 else [L, W, H]
    P = build_particles(dim, dx, lo, hi, fluid=[{"min": lo, "max": top}], open=("top", "east"))
    n = P.n
    buf = (P.kind[:n] == FLUID) & (P.position[:n, 0] > L - layers * dx)
    P.kind[:n][buf] = INFLOW
    return P, EISPH(P, EISPHParams(dim, dx))


def _run(s, T):
    P = s.p
    while s.time < T:
        s.step()
        # the imposed velocity of a still sea (what coupling.inflow's step 3 does)
        P.velocity[: P.n][P.kind[: P.n] == INFLOW] = 0.0


def _wall_row_under_strip(P, dx, L, layers, H, W=0.06):
    n = P.n
    x = P.position[:n]
    z = x[:, -1]
    row = (P.kind[:n] == WALL) & (np.abs(z + 0.5 * dx) < 1e-9) & (x[:, 0] > L - layers * dx)
    if P.dim == 3:      # the floor, not the side walls' foot
        row &= (x[:, 1] > 0.0) & (x[:, 1] < W)
    return P.pressure[:n][row] / (RHO0 * G * (H - z[row]))


@pytest.mark.parametrize("dim", [2, 3])
def test_buffer_hydrostatic_kernel_gives_rho0_g_depth_plus_half_spacing(dim):
    """p_i = rho0 g (z_top - z_i + dx/2), z_top the highest fluid or buffer particle of the
    spacing-wide bin; fluid and walls untouched; a column whose top is fluid counts it."""
    dx = 0.01
    rng = np.random.default_rng(1)
    cols = [(0.005 + dx * i, 0.005 + dx * j) for i in range(4) for j in range(3 if dim == 3 else 1)]
    pos, kind, want = [], [], []
    for c, (cx, cy) in enumerate(cols):
        nz = 5 + c % 3
        ztop = (nz - 0.5) * dx
        for k in range(nz):
            z = (k + 0.5) * dx
            # the column's top particle is fluid in the first column (the inner face)
            kd = FLUID if (c == 0 and k == nz - 1) else INFLOW
            jit = rng.uniform(-0.3, 0.3, 2) * dx
            p = [cx + jit[0], cy + jit[1], z] if dim == 3 else [cx + jit[0], z]
            pos.append(p)
            kind.append(kd)
            want.append(RHO0 * G * (ztop - z + 0.5 * dx) if kd == INFLOW else -1.0)
    pos.append([0.005, 0.005, -0.005] if dim == 3 else [0.005, -0.005])   # a wall
    kind.append(WALL)
    want.append(-1.0)
    x = np.ascontiguousarray(pos, dtype=float)
    kind = np.array(kind, dtype=np.int8)
    p = np.full(len(kind), -1.0)
    cnt, bx0, nbx, by0, nby = buffer_bins(x, kind, len(kind), dim, 1.0 / dx)
    assert cnt == int((kind == INFLOW).sum())
    assert nbx == 4 and nby == (3 if dim == 3 else 1)
    top = np.empty(nbx * nby)
    buffer_hydrostatic(x, kind, len(kind), dim, 1.0 / dx, dx, RHO0 * G, bx0, nbx, by0, nby,
                       top, p)
    np.testing.assert_allclose(p, np.array(want), rtol=1e-12, atol=1e-9)


def test_still_water_does_not_leak_through_the_bed_under_the_buffer():
    """0.5 s at rest: no particle below the floor, the interface column keeps its place, the
    wall row under the strip within 2% of rho0 g (H - z), the buffer exactly hydrostatic."""
    dx, L, H, layers = 0.01, 0.4, 0.1, 4
    P, s = _tank(2, dx, L, H, layers)
    _run(s, 0.5)
    n = P.n
    x = P.position[:n]
    water = P.kind[:n] != WALL
    assert x[water, 1].min() > 0.4 * dx, "a particle went into the bed"
    ratio = _wall_row_under_strip(P, dx, L, layers, H)
    assert ratio.size == layers
    assert np.all(np.abs(ratio - 1.0) < 0.02), ratio
    # the fluid column at the inner face: its top stays on the still-water top layer
    f = P.kind[:n] == FLUID
    inner = f & (np.abs(x[:, 0] - (L - layers * dx - 0.5 * dx)) < 0.3 * dx)
    assert abs(x[inner, 1].max() - (H - 0.5 * dx)) < 0.1 * dx
    # the sweep leaves the buffer alone: hydrostatic at its (unmoved) positions
    b = P.kind[:n] == INFLOW
    np.testing.assert_allclose(P.pressure[:n][b], RHO0 * G * (H - x[b, 1]), rtol=1e-12)
    v = np.sqrt((P.velocity[:n][f] ** 2).sum(axis=1)).max()
    assert v < 1e-2 * math.sqrt(G * H), v      # measured 4.0e-3 (before: 1.67, a falling particle)


@pytest.mark.xfail(strict=True, reason="the fluid's discrete equilibrium sits 0.04-0.09 rho0 g dx "
                   "above the analytic hydrostatic profile the buffer holds: a bounded "
                   "circulation of ~4e-3 sqrt(gH) at the inner face (closed tank: 6.7e-4)")
def test_still_water_next_to_the_buffer_stays_below_1e_3_sqrt_gH():
    dx, H = 0.01, 0.1
    P, s = _tank(2, dx, 0.4, H, 4)
    _run(s, 0.5)
    f = P.kind[: P.n] == FLUID
    v = np.sqrt((P.velocity[: P.n][f] ** 2).sum(axis=1)).max()
    assert v < 1e-3 * math.sqrt(G * H)


def test_buffer_in_3d_holds_the_bed_pressure():
    """3D (a 0.06 m wide tank, dx = 0.02): a few steps keep the bed under the strip
    hydrostatic and the buffer exactly so."""
    dx, L, H, layers = 0.02, 0.3, 0.1, 3
    P, s = _tank(3, dx, L, H, layers, W=0.06)
    _run(s, 0.05)
    n = P.n
    ratio = _wall_row_under_strip(P, dx, L, layers, H)
    assert ratio.size == layers * 3
    assert np.all(np.abs(ratio - 1.0) < 0.03), ratio
    b = P.kind[:n] == INFLOW
    np.testing.assert_allclose(P.pressure[:n][b], RHO0 * G * (H - P.position[:n][b, 2]),
                               rtol=1e-12)
    assert P.position[:n][P.kind[:n] != WALL, 2].min() > 0.4 * dx
