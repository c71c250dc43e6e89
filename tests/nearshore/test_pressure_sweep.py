"""The explicit pressure sweep, eq. (6), against fields whose discrete PPE is known exactly.

The sweep p_i = (K B_i + sum_j A_ij p_j) / sum_j A_ij (nearshore.pressure.pressure_sweep)
is the Jacobi update of sum_j A_ij (p_i - p_j) / K = B_i, the lattice-normalised Laplacian
of eq. (2) (eisph.lattice_moments: K makes it exact for x^2/2 on the lattice).  So on a
lattice a quadratic field p with Laplacian q is a fixed point of the sweep when B_i = q
everywhere: B comes from u* = c r, whose normalised divergence <div u*>/M = dim c is exact
on the lattice, so rho0/dt dim c = q.
"""
import numpy as np
import pytest

from nearshore.eisph import EISPH, EISPHParams
from nearshore.forms import FREE_SURFACE_FORMS as _FREE
from nearshore.particles import FLUID, WALL, Particles
from nearshore.pressure import pressure_sweep

RHO0 = 1000.0
DX = 0.01
DT = 1.0e-3
Q = 2.0e5          # Pa/m^2: the Laplacian of the test field


def _lattice(dim, n_side, lo=None):
    ax = (np.arange(n_side) - n_side // 2) * DX
    g = np.meshgrid(*([ax] * dim), indexing="ij")
    return np.stack([gg.ravel() for gg in g], axis=1)


def _field(r):
    """p = P0 + b.r + q x^2/2 (Laplacian q, any linear part)."""
    b = np.array([300.0, -700.0, 450.0])[: r.shape[1]]
    return 5.0e3 + r @ b + 0.5 * Q * r[:, 0] ** 2


def _sweep(pos, kind, p_old, us, free, free_surface="surface_mirror"):
    """One pressure_sweep on the given state (rho = rho0: the alpha term is nil)."""
    dim = pos.shape[1]
    P = Particles(dim, capacity=len(pos))
    P.add(pos, kind=FLUID, mass=RHO0 * DX ** dim)
    P.kind[: P.n] = kind
    s = EISPH(P, EISPHParams(dim=dim, spacing=DX, g=0.0))
    n = P.n
    s.xs[:n] = pos
    s.us[:n] = us
    P.density[:n] = RHO0
    s.free[:n] = free
    s.p_old[:n] = p_old
    s.grid.build(s.xs, n)
    nl = s.nlist
    out = np.array(p_old, dtype=float)
    pressure_sweep(s.xs, s.us, s.p_old, P.kind, P.mass, P.density, s.free, n, dim,
                   *s._cell_args(), nl.start, nl.count, nl.index, 0, s.h, s.kid, RHO0, 0.0,
                   s.eta2, DT, 1.0 / s.lattice_m, s.lattice_k, s.lattice_a,
                   _FREE[free_surface][1], 1.0, out)
    return out, s


def _u_star(r):
    return Q * DT / (RHO0 * r.shape[1]) * r


def _support_full(pos, i, reach):
    """True where particle i's whole kernel support (radius reach) lies inside the set."""
    lo, hi = pos.min(0), pos.max(0)
    return np.all(pos[i] - reach >= lo - 1e-12) and np.all(pos[i] + reach <= hi + 1e-12)


@pytest.mark.parametrize("dim", [2, 3])
def test_quadratic_field_is_a_fixed_point_of_the_sweep_in_the_interior(dim):
    pos = _lattice(dim, 13 if dim == 2 else 11)
    p = _field(pos)
    out, s = _sweep(pos, FLUID, p, _u_star(pos), 0)
    inner = np.array([_support_full(pos, i, 2 * s.h) for i in range(len(pos))])
    assert inner.sum() >= (9 if dim == 3 else 25)
    assert np.abs(out - p)[inner].max() < 1e-9 * Q * DX ** 2


@pytest.mark.parametrize("dim", [2, 3])
def test_quadratic_field_is_a_fixed_point_next_to_a_wall(dim):
    """Fluid on a bed of three wall layers that hold the field's own values (as the wall
    extrapolation gives them for this field's linear part): the fluid rows next to the bed
    see walls as neighbours and stay a fixed point."""
    pos = _lattice(dim, 13 if dim == 2 else 11)
    z = pos[:, -1]
    kind = np.where(z < z.min() + 2.5 * DX, WALL, FLUID).astype(np.int8)
    p = _field(pos)
    out, s = _sweep(pos, kind, p, _u_star(pos), 0)
    lateral = np.abs(pos[:, :-1]).max(axis=1) <= pos[:, 0].max() - 2 * s.h + 1e-12
    near_wall = (kind == FLUID) & (z < z.min() + 2.5 * DX + 2 * s.h) & lateral
    assert near_wall.sum() >= 3
    assert np.abs(out - p)[near_wall].max() < 1e-9 * Q * DX ** 2
    # and the wall particles keep what they were given (they are extrapolated, not swept)
    assert np.array_equal(out[kind == WALL], p[kind == WALL])


@pytest.mark.parametrize("dim", [2, 3])
def test_surface_ghosts_are_the_full_missing_support(dim):
    """A surface-band particle's cut support is filled with ghosts at p = -p_s,i (eisph
    docstring).  The sweep must give the value it gives when those ghosts are real
    particles on the lattice sites above the water, holding -p_s,i and moving with u*_i
    (so they add nothing to the divergence): the implicit ghosts' weight (a_full - sum_j
    A_ij) is the whole missing lattice sum, not a K-scaled share of it."""
    n_side = 13 if dim == 2 else 11
    full = _lattice(dim, n_side)
    z = full[:, -1]
    water = z <= 0.0 + 1e-12                 # the upper half of the lattice is air
    pos = full[water]
    p = _field(pos) + 2.0e4 * (-pos[:, -1])  # deeper is higher, as under a surface
    us = _u_star(pos)
    top = np.isclose(pos[:, -1], 0.0)
    free = np.where(top, 1, 0).astype(np.int8)
    out, s = _sweep(pos, FLUID, p, us, free)
    from nearshore.kernels import w_k
    h = s.h
    lateral = np.abs(pos[:, :-1]).max(axis=1) <= pos[:, 0].max() - 2 * h + 1e-12
    band = lateral & (pos[:, -1] > -2 * h) & (pos[:, -1] > pos[:, -1].min() + 2 * h)
    checked = 0
    for i in np.flatnonzero(band):
        d = np.linalg.norm(pos - pos[i], axis=1)
        near = (d < 2 * h) & (free == 1)
        w = np.array([w_k(r, h, s.kid, dim) for r in d[near]])
        p_s = float((w * p[near]).sum() / w.sum())
        air = full[~water]
        da = np.linalg.norm(air - pos[i], axis=1)
        ghosts = air[da < 2 * h]
        if ghosts.shape[0] == 0:
            continue
        pos2 = np.vstack([pos, ghosts])
        p2 = np.concatenate([p, np.full(len(ghosts), -p_s)])
        us2 = np.vstack([us, np.repeat(us[i][None, :], len(ghosts), axis=0)])
        out2, _ = _sweep(pos2, FLUID, p2, us2, 0)
        assert abs(out2[i] - out[i]) < 1e-9 * max(abs(out2[i]), Q * DX ** 2), (i, out[i], out2[i])
        checked += 1
    assert checked >= 3
