"""The EISPH step's density and pressure loops (numba gathers): the kernel-sum density and
free-surface test, the neighbour-list refill, the wall pressure extrapolation, the inflow
buffer's hydrostatic pressure and the explicit pressure sweep, eq. (6).

Gathers like :mod:`nearshore.momentum` (prange over receivers, neighbours by the loop of
``nearshore.neighbours``); the equations and the choices behind them are in :mod:`nearshore.eisph`.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .kernels import f_q, kernel_norm, w_q
from .momentum import FM_CONTRACT as _FM
from .neighbours import (beyond, cell_row, cell_rows, list_close, list_put, neighbour_rows,
                         row_span)
from .particles import FLUID, INFLOW, WALL


@njit(cache=True, parallel=True, fastmath=_FM)
def density(x, kind, mass, n, dim, lo, inv_cs, nc, nr, cs, srt, h, kid, rho0, thr, inv_lat,
            m_lat, free_code, rho, free, cmat, want_c, nst, ncnt, nnear, nidx, use_list, r_list,
            lo_f, inv_cs_f, nc_f, cs_f, srt_f, rho_w, walls_known):
    """<rho_i> = sum_j m_j W_ij / S (walls included), S = dx^dim sum_lattice W the kernel sum
    of a full lattice (1.0105 for Wendland C2, h = 1.3 dx, 2D), so that water at rest on the
    initial lattice has rho = rho0 exactly; free[i] = 1 where rho_i < thr rho0.
    want_c = 1 (only the "corrected" gradient reads it): cmat[i] = C_i^-1 for non-wall i,
    C_i = -sum_j m_j/rho0 dW/dr / r  r_ij (x) r_ij (Bonet & Lok 1999 kernel
    gradient correction), so that C_i^-1 sum_j V_j (p_j - p_i) grad W_ij is exact for a linear
    p even where the support is cut by the free surface; where C_i is near singular
    (det < 0.05 M^dim, isolated spray) C_i^-1 = I / M.
    Neighbour list (read by the wall extrapolation, the sweep and the corrector, which see
    the same r*, and by the next step's predictor while no row has moved by more than
    (r_list - 2h)/2: NeighbourList.holds): the j != i within r_list >= 2h (the grid's cells
    must reach it) in search order -- for a wall i only the non-wall j -- at
    nidx[nst[i] : nst[i] + ncnt[i]], the nnear[i] within 2h first, then the skin's
    (``neighbours.list_put``: each part in search order, so that the passes at these
    positions read nidx[nst[i] : nst[i] + nnear[i]] and sum the pairs a search would, in its
    order); ncnt[i] counts all of them, also beyond the room nst[i+1] - nst[i] planned for i
    (the caller then moves i to a larger room and refills its list: list_refill).  The next
    step's predictor reads all ncnt[i] and skips the j beyond 2h.
    A wall's sum splits in rho_w,i = sum_{j wall} m_j W_ij (kept in rho_w) and the rest; the
    walls do not move, so for the walls i < walls_known (NeighbourList.walls_kept: the same
    wall rows, each where it was; the walls appended since added by walls_extend) rho_w,i is
    known and the wall searches only the grid of the other particles (lo_f .. srt_f, the same
    cells' edge): in a tank most of a wall's neighbours are walls (3.4 M of the 3.9 M
    candidates of the 3D dam break's walls)."""
    ih = 1.0 / h
    sg = kernel_norm(h, kid, dim)
    sf = sg * ih * ih
    irho0 = 1.0 / rho0
    r2max = 4.0 * h * h
    r2list = max(r_list * r_list, r2max)
    for i in prange(n):
        s = 0.0
        c00 = 0.0
        c01 = 0.0
        c02 = 0.0
        c11 = 0.0
        c12 = 0.0
        c22 = 0.0
        xi0 = x[i, 0]
        xi1 = x[i, 1]
        xi2 = x[i, 2] if dim == 3 else 0.0
        wall_i = kind[i] == WALL
        wc = want_c and not wall_i
        k0 = nst[i] if use_list else 0
        room = nst[i + 1] - k0 if use_list else 0
        m = 0           # the listed j within 2h, and (ms) those of the skin
        ms = 0
        sw = 0.0
        known = wall_i and i < walls_known
        if known:
            rows = cell_rows(x, i, dim, lo_f, inv_cs_f, nc_f, nr)
            if beyond(x, i, dim, lo_f, inv_cs_f, nc_f, r_list):
                rows = (0, 0, 0, 0, 0, 0)     # no other particle within reach
        else:
            rows = cell_rows(x, i, dim, lo, inv_cs, nc, nr)
        ids = srt_f if known else srt
        for rz in range(rows[5]):
            for ry in range(rows[3]):
                if known:
                    k_lo, k_hi = cell_row(rz, ry, rows, cs_f, nc_f)
                else:
                    k_lo, k_hi = cell_row(rz, ry, rows, cs, nc)
                for kk in range(k_lo, k_hi):
                    j = ids[kk]
                    a0 = xi0 - x[j, 0]
                    a1 = xi1 - x[j, 1]
                    a2 = xi2 - x[j, 2] if dim == 3 else 0.0
                    r2 = a0 * a0 + a1 * a1 + a2 * a2
                    if r2 >= r2list:
                        continue
                    if use_list and j != i and not (wall_i and kind[j] == WALL):
                        m, ms = list_put(nidx, k0, room, m, ms, j, r2 < r2max)
                    if r2 < r2max:
                        q = math.sqrt(r2) * ih
                        if wall_i and kind[j] == WALL:
                            sw += mass[j] * w_q(q, kid, sg)
                        else:
                            s += mass[j] * w_q(q, kid, sg)
                        if wc and r2 > 0.0:
                            f = -mass[j] * irho0 * f_q(q, kid, sf)
                            c00 += f * a0 * a0
                            c01 += f * a0 * a1
                            c11 += f * a1 * a1
                            if dim == 3:
                                c02 += f * a0 * a2
                                c12 += f * a1 * a2
                                c22 += f * a2 * a2
        if use_list:
            list_close(nidx, k0, room, m, ms)
            ncnt[i] = m + ms
            nnear[i] = m
        if wall_i:
            if known:
                sw = rho_w[i]
            else:
                rho_w[i] = sw
            s = sw + s
        s *= inv_lat
        rho[i] = s
        free[i] = free_code if (kind[i] != WALL and s < thr * rho0) else 0
        if not wc:
            continue
        for k in range(dim * dim):
            cmat[i, k] = 0.0
        if dim == 2:
            det = c00 * c11 - c01 * c01
            if det > 0.05 * m_lat * m_lat:
                cmat[i, 0] = c11 / det
                cmat[i, 1] = -c01 / det
                cmat[i, 2] = -c01 / det
                cmat[i, 3] = c00 / det
            else:
                cmat[i, 0] = 1.0 / m_lat
                cmat[i, 3] = 1.0 / m_lat
        else:
            i00 = c11 * c22 - c12 * c12
            i01 = c02 * c12 - c01 * c22
            i02 = c01 * c12 - c02 * c11
            det = c00 * i00 + c01 * i01 + c02 * i02
            if det > 0.05 * m_lat * m_lat * m_lat:
                cmat[i, 0] = i00 / det
                cmat[i, 1] = i01 / det
                cmat[i, 2] = i02 / det
                cmat[i, 3] = i01 / det
                cmat[i, 4] = (c00 * c22 - c02 * c02) / det
                cmat[i, 5] = (c02 * c01 - c00 * c12) / det
                cmat[i, 6] = i02 / det
                cmat[i, 7] = (c02 * c01 - c00 * c12) / det
                cmat[i, 8] = (c00 * c11 - c01 * c01) / det
            else:
                cmat[i, 0] = 1.0 / m_lat
                cmat[i, 4] = 1.0 / m_lat
                cmat[i, 8] = 1.0 / m_lat



@njit(cache=True, fastmath=_FM)
def walls_extend(x, kind, mass, first, n, dim, lo, inv_cs, nc, nr, cs, srt, h, kid, rho_w):
    """rho_w,i += m_j W_ij for every wall j in [first, n) (appended since the walls' sums were
    kept) and every wall i < first within 2h of it (density's rho_w); one j after another, so
    that no two add to one i at once."""
    ih = 1.0 / h
    sg = kernel_norm(h, kid, dim)
    r2max = 4.0 * h * h
    for j in range(first, n):
        if kind[j] != WALL:
            continue
        rows = cell_rows(x, j, dim, lo, inv_cs, nc, nr)
        for rz in range(rows[5]):
            for ry in range(rows[3]):
                k_lo, k_hi = cell_row(rz, ry, rows, cs, nc)
                for kk in range(k_lo, k_hi):
                    i = srt[kk]
                    if i >= first or kind[i] != WALL:
                        continue
                    r2 = 0.0
                    for d in range(dim):
                        t = x[j, d] - x[i, d]
                        r2 += t * t
                    if r2 < r2max:
                        rho_w[i] += mass[j] * w_q(math.sqrt(r2) * ih, kid, sg)


@njit(cache=True, parallel=True)
def list_refill(x, kind, over, k, dim, lo, inv_cs, nc, nr, cs, srt, h, nst, ncnt, nnear, nidx,
                r_list):
    """The neighbour lists of the particles over[:k] (moved to new rooms by
    NeighbourList.overflowed), written as the density pass writes them: same search order,
    same rule (j != i within r_list >= 2h; a wall keeps only non-wall j), the j within 2h
    first (nnear[i] of them).  Each room is ncnt[i] long, the count the density pass found
    (NeighbourList._relocate)."""
    r2list = max(r_list * r_list, 4.0 * h * h)
    r2max = 4.0 * h * h
    for m in prange(k):
        i = over[m]
        wall_i = kind[i] == WALL
        k0 = nst[i]
        room = ncnt[i]
        c_ = 0
        cs_ = 0
        xi0 = x[i, 0]
        xi1 = x[i, 1]
        xi2 = x[i, 2] if dim == 3 else 0.0
        rows = cell_rows(x, i, dim, lo, inv_cs, nc, nr)
        for rz in range(rows[5]):
            for ry in range(rows[3]):
                k_lo, k_hi = cell_row(rz, ry, rows, cs, nc)
                for kk in range(k_lo, k_hi):
                    j = srt[kk]
                    a0 = xi0 - x[j, 0]
                    a1 = xi1 - x[j, 1]
                    a2 = xi2 - x[j, 2] if dim == 3 else 0.0
                    r2 = a0 * a0 + a1 * a1 + a2 * a2
                    if r2 < r2list and j != i and not (wall_i and kind[j] == WALL):
                        c_, cs_ = list_put(nidx, k0, room, c_, cs_, j, r2 < r2max)
        list_close(nidx, k0, room, c_, cs_)
        nnear[i] = c_



@njit(cache=True, inline="always")
def floor_wall(ng, gg, no_normal):
    """A floor: a wall whose normal n (into the water) lies within 30 deg of -g, i.e.
    n.g <= -cos(30 deg) |g|: a bed water can run along. Its extrapolation takes the
    hydrostatic increment along n only, rho0 (g.n)(n.(r_w - r_f)): along a bed the pressure
    follows the water's depth, not g, and a film parallel to a sloping bed has none along it.
    The increment along the bed, rho0 g.t (t.(r_w - r_f)), gave the walls downslope of a
    particle more pressure than those upslope: a lone particle launched up coupled_beach's
    1:19.85 bed, inviscid, slowed at 0.645 of g sin b cos b (dx = 0.01 m), 1.001 without it
    (tests/nearshore/test_wall_slope.py). Still water hardly feels the
    change: around a wall with water on both sides along the bed the increments cancel in
    the W-weighted sum. Steeper walls keep the increment in every direction (Adami: a wall
    above the water gets less pressure, not the pressure of the water beside it), and so do
    the 45 deg normals at a floor's end or corner, where the water lies on one side."""
    return (not no_normal) and ng < 0.0 and ng * ng > 0.75 * gg


@njit(cache=True, inline="always")
def wall_ud(e0, e1, e2, u0, u1, u2, kinematic, g0, g1, g2, n0, n1, n2, ng, floor, dt):
    """The velocity-like term ud_wf of a wall w's sum over its fluid f (rho0/dt ud_wf is what
    p_w adds to p_f; wall_extrapolate, and the PPE's wall rows, nearshore.ppe), e = r_w - r_f:
    the hydrostatic increment dt g.e -- on a floor (``floor_wall``) dt (g.n)(n.e) -- plus the
    normal velocity the wall must remove, (u*_f - g dt).n (n.e); a kinematic f (kind 2, 3:
    u*_f = u_f imposed) has no g dt in it, so at rest the wall keeps its increment under the
    strip. Returns (ud, n.e)."""
    en = n0 * e0 + n1 * e1 + n2 * e2
    ud = (ng * en if floor else g0 * e0 + g1 * e1 + g2 * e2) * dt
    if kinematic:
        un = u0 * n0 + u1 * n1 + u2 * n2
    else:
        un = (u0 - g0 * dt) * n0 + (u1 - g1 * dt) * n1 + (u2 - g2 * dt) * n2
    return ud + un * en, en


@njit(cache=True, parallel=True, fastmath=_FM)
def wall_extrapolate(x, us, p, kind, n, dim, lo, inv_cs, nc, nr, cs, srt,
                     nst, ncnt, nidx, use_list, h, kid, rho0, dt,
                     g, nrm, wall_suction, free, p_out, half_dx, p_load):
    """Wall pressure and velocity from the fluid around each wall particle w
    (Adami et al. 2012 with the required acceleration (u*_f - u_w^{n+1})/dt in place of
    g - a_w, u_w^{n+1} = 0 for fixed walls):
        p_w  = max(0, sum_f W_wf [p_f + rho0 g.(r_w - r_f)
                                   + rho0/dt ((u*_f - g dt).n_w)(n_w.(r_w - r_f))] / sum_f W_wf)
    (for a kinematic neighbour f -- kind 2, 3: u*_f = u_f imposed, no g dt in it -- the
    velocity term is rho0/dt (u*_f.n_w)(n_w.(r_w - r_f)), so at rest the wall keeps the
    hydrostatic increment) with n_w the wall normal: the hydrostatic part in every
    direction (Adami: wall particles above the water get less pressure, not the pressure
    of the water beside them) -- on a floor (``floor_wall``) along n_w only, g.(r_w - r_f)
    -> (g.n_w)(n_w.(r_w - r_f)) -- and the normal velocity the wall must remove in the
    normal direction only (tangential flow along a wall must not raise its pressure)
        u*_w = sum_f W_wf u*_f / sum_f W_wf   (so walls add no spurious div u*).
    p_w is the value across the wall that makes the fluid stop there within the step (a
    ghost value, an impulse ~ rho0 u_n d/dt at an impact), not what loads the wall: the load
    is the fluid's own pressure carried to the wall's surface r_s = r_w + (dx/2) n_w,
        p_load,w = max(0, sum_f W_wf [p_f + rho0 g.(r_s - r_f)] / sum_f W_wf),
    over the fluid f on the wall's own side, n_w.(r_f - r_w) >= 0 (a wall thinner than the
    support 2h = 2.8 dx has the other side's water in reach: a 2 dx wall between water 0.3
    and 0.1 m deep read 0.84x and 1.3-2.1x its two sides' hydrostatic pressure with it;
    tests/nearshore/test_wall_load.py), which is the momentum the fluid gives the wall: summed over a face it equals the pair
    forces of the fluid on the face's wall particles (the reaction of the corrector's
    pressure gradient) within a few percent (tests: test_wall_load.py), where sum p_w A
    overstates an impact 1.5-3x."""
    ih = 1.0 / h
    sg = kernel_norm(h, kid, dim)
    r2max = 4.0 * h * h
    rdt = rho0 / dt
    g2 = g[2] if dim == 3 else 0.0
    for i in prange(n):
        if kind[i] != WALL:
            continue
        sw = 0.0
        sp = 0.0
        sl = 0.0
        swl = 0.0
        sws = 0.0
        sps = 0.0
        u0 = 0.0
        u1 = 0.0
        u2 = 0.0
        xi0 = x[i, 0]
        xi1 = x[i, 1]
        xi2 = x[i, 2] if dim == 3 else 0.0
        n0 = nrm[i, 0]
        n1 = nrm[i, 1]
        n2 = nrm[i, 2] if dim == 3 else 0.0
        no_normal = n0 * n0 + n1 * n1 + n2 * n2 == 0.0
        ng = n0 * g[0] + n1 * g[1] + n2 * g2
        gg = g[0] * g[0] + g[1] * g[1] + g2 * g2
        side = ng * ng < 0.25 * gg
        floor = floor_wall(ng, gg, no_normal)
        # neighbours: the density pass's list (one range of nidx), or the cell rows
        # around i (ranges of srt) when the list is off
        rows = neighbour_rows(x, i, dim, lo, inv_cs, nc, nr, use_list)
        ids = nidx if use_list else srt
        for rz in range(rows[5]):
            for ry in range(rows[3]):
                k_lo, k_hi = row_span(i, rz, ry, rows, use_list, nst, ncnt, cs, nc)
                for kk in range(k_lo, k_hi):
                    j = ids[kk]
                    if kind[j] == WALL:
                        continue
                    e0 = xi0 - x[j, 0]
                    e1 = xi1 - x[j, 1]
                    e2 = xi2 - x[j, 2] if dim == 3 else 0.0
                    r2 = e0 * e0 + e1 * e1 + e2 * e2
                    # the list's part these passes read holds only j within 2h (one at 2h
                    # to round-off has W = (dW/dr)/r = 0: w_q, f_q), so no test there
                    if r2 >= r2max and not use_list:
                        continue
                    uj0 = us[j, 0]
                    uj1 = us[j, 1]
                    uj2 = us[j, 2] if dim == 3 else 0.0
                    ud, en = wall_ud(e0, e1, e2, uj0, uj1, uj2, kind[j] != FLUID, g[0], g[1],
                                     g2, n0, n1, n2, ng, floor, dt)
                    wv = w_q(math.sqrt(r2) * ih, kid, sg)
                    sw += wv
                    sp += wv * (p[j] + rdt * ud)
                    # the surface point r_s = r_w + (dx/2) n: g.(r_s - r_j) = gt + g.n dx/2,
                    # from the water on the wall's own side (n.(r_j - r_w) >= 0): a wall
                    # thinner than the support 2h has the other side's water in reach
                    if en <= 0.0 or no_normal:
                        swl += wv
                        gt = g[0] * e0 + g[1] * e1 + g2 * e2
                        sl += wv * (p[j] + rho0 * (gt + half_dx * ng))
                    if free[j] == 1:
                        sws += wv
                        sps += wv * p[j]
                    u0 += wv * uj0
                    u1 += wv * uj1
                    u2 += wv * uj2
        if sw > 0.0:
            # walls above the water hold the mirror value -p_s of the surface ghosts (a
            # wall next to the top layer must look like the ghosts beside it); elsewhere
            # no suction
            fl = -sps / sws if (sws > 0.0 and side and wall_suction) else 0.0
            p_out[i] = max(fl, sp / sw)
            p_load[i] = max(0.0, sl / swl) if swl > 0.0 else 0.0
            us[i, 0] = u0 / sw
            us[i, 1] = u1 / sw
            if dim == 3:
                us[i, 2] = u2 / sw
        else:
            p_out[i] = 0.0
            p_load[i] = 0.0
            for d in range(dim):
                us[i, d] = 0.0



@njit(cache=True)
def buffer_bins(x, kind, n, dim, inv_dx):
    """The bins (spacing-wide in x, and y in 3D: floor(x/dx), floor(y/dx), as
    setup.hydrostatic_pressure bins its columns) the inflow buffer (kind 2) of rows [0, n)
    occupies: returns (count, bx0, nbx, by0, nby), the buffer count and the bin ranges
    [bx0, bx0 + nbx) x [by0, by0 + nby) (nby = 1 in 2D)."""
    cnt = 0
    bx0 = 0
    bx1 = -1
    by0 = 0
    by1 = 0
    for i in range(n):
        if kind[i] != INFLOW:
            continue
        bx = int(math.floor(x[i, 0] * inv_dx))
        by = int(math.floor(x[i, 1] * inv_dx)) if dim == 3 else 0
        if cnt == 0:
            bx0 = bx
            bx1 = bx
            by0 = by
            by1 = by
        else:
            bx0 = min(bx0, bx)
            bx1 = max(bx1, bx)
            by0 = min(by0, by)
            by1 = max(by1, by)
        cnt += 1
    return cnt, bx0, bx1 - bx0 + 1, by0, by1 - by0 + 1



@njit(cache=True)
def buffer_hydrostatic(x, kind, n, dim, inv_dx, dx, rho0g, bx0, nbx, by0, nby, top, p):
    """Hydrostatic pressure of the inflow buffer (kind 2):
        p_i = rho0 g (z_top,i - z_i) + rho0 g dx/2,
    z_top,i the highest fluid or buffer particle in i's bin (buffer_bins; the column's top
    layer then carries the rho0 g dx/2 of its own half layer, as the fluid's does and as
    setup.hydrostatic_pressure starts it).  The buffer's kernel support is cut off at the
    outer face, so a solved buffer pressure falls to ~0.1 rho0 g h there, and the bed under
    the strip with it: the fluid at the inner face then sank through the bed (module
    docstring of coupling.inflow, step 5).  Rows [0, n); top (>= nbx nby) is work space.
    Serial (a max over bins): the loop is a scatter."""
    nb = nbx * nby
    for b in range(nb):
        top[b] = -np.inf
    zc = dim - 1
    for i in range(n):
        k = kind[i]
        if k != FLUID and k != INFLOW:
            continue
        bx = int(math.floor(x[i, 0] * inv_dx)) - bx0
        if bx < 0 or bx >= nbx:
            continue
        by = int(math.floor(x[i, 1] * inv_dx)) - by0 if dim == 3 else 0
        if by < 0 or by >= nby:
            continue
        b = bx + nbx * by
        if x[i, zc] > top[b]:
            top[b] = x[i, zc]
    for i in range(n):
        if kind[i] != INFLOW:
            continue
        bx = int(math.floor(x[i, 0] * inv_dx)) - bx0
        by = int(math.floor(x[i, 1] * inv_dx)) - by0 if dim == 3 else 0
        p[i] = rho0g * (top[bx + nbx * by] - x[i, zc] + 0.5 * dx)



@njit(cache=True, parallel=True, fastmath=_FM)
def pressure_sweep(x, us, p_old, kind, mass, rho, free, n, dim, lo, inv_cs, nc, nr, cs, srt,
                   nst, ncnt, nidx, use_list,
                   h, kid, rho0, alpha, eta2, dt, inv_m, lat_k, a_full, free_virtual, omega,
                   p_new):
    """One explicit sweep of the PPE (Ogasawara et al. 2017, eq. 6):
        p_i^{n+1} = (B_i + sum_j A_ij p_j^n) / sum_j A_ij,
        A_ij = m_j (2/rho0) (r_ij . grad W_ij) / (r_ij^2 + eta^2)   (< 0),
        B_i  = rho0/dt <div u*_i> + alpha (rho0 - <rho_i>)/dt^2,
        <div u*_i> = sum_j m_j/rho0 (u*_j - u*_i) . grad_i W_ij.
    The divergence is divided by the lattice gradient moment M and the Laplacian
    sum_j A_ij (p_i - p_j) by the lattice Laplacian constant K (both exact on the initial
    lattice, see eisph.lattice_moments): the PPE sum_j A_ij (p_i - p_j) = K B_i, so
        p_i = (K B_i + sum_j A_ij p_j) / sum_j A_ij
    and p = q |x|^2/(2 dim) with B = q is a fixed point to round-off (tests:
    test_pressure_sweep.py).  a_full = sum_j A_ij over a full lattice (eisph.lattice_moments'
    A).
    Free surface: for a free-surface particle (free[i] = 1) the empty part of its kernel
    support counts as neighbours at p = 0, i.e. the diagonal sum_j A_ij is replaced by its
    full-lattice value a_full (< 0); so p = 0 holds on the virtual particles just outside the
    water, half a spacing above the top layer, and the top layer carries the ~rho0 g dx/2 of
    its own half-layer (free[i] = 2: strict p_i = 0 instead, Asai et al. 2012).
    Negative pressures are cut to 0, walls and inflow buffers (kind 2, hydrostatic:
    buffer_hydrostatic) keep p_old.  omega < 1 under-relaxes the sweep,
    p_new = omega p_sweep + (1 - omega) p_old (damped Jacobi: the checkerboard mode of the
    lagged sweep, eigenvalue 1 - L/D -> -1, becomes 1 - omega L/D >= 1 - 2 omega)."""
    ih = 1.0 / h
    sg = kernel_norm(h, kid, dim)
    sf = sg * ih * ih
    irho0 = 1.0 / rho0
    r2max = 4.0 * h * h
    for i in prange(n):
        if kind[i] == WALL or kind[i] == INFLOW:
            # walls: extrapolated; inflow buffer: hydrostatic (buffer_hydrostatic)
            p_new[i] = p_old[i]
            continue
        if free[i] == 2:
            p_new[i] = 0.0
            continue
        aii = 0.0
        s = 0.0
        div = 0.0
        sws = 0.0
        sps = 0.0
        alpha_i = alpha
        if free[i] == 1:
            w0 = w_q(0.0, kid, sg)
            sws = w0
            sps = w0 * p_old[i]
        xi0 = x[i, 0]
        xi1 = x[i, 1]
        xi2 = x[i, 2] if dim == 3 else 0.0
        ui0 = us[i, 0]
        ui1 = us[i, 1]
        ui2 = us[i, 2] if dim == 3 else 0.0
        # neighbours: the density pass's list (one range of nidx), or the cell rows
        # around i (ranges of srt) when the list is off
        rows = neighbour_rows(x, i, dim, lo, inv_cs, nc, nr, use_list)
        ids = nidx if use_list else srt
        for rz in range(rows[5]):
            for ry in range(rows[3]):
                k_lo, k_hi = row_span(i, rz, ry, rows, use_list, nst, ncnt, cs, nc)
                for kk in range(k_lo, k_hi):
                    j = ids[kk]
                    if j == i:
                        continue
                    e0 = xi0 - x[j, 0]
                    e1 = xi1 - x[j, 1]
                    e2 = xi2 - x[j, 2] if dim == 3 else 0.0
                    r2 = e0 * e0 + e1 * e1 + e2 * e2
                    # the list's part these passes read holds only j within 2h (one at 2h
                    # to round-off has W = (dW/dr)/r = 0: w_q, f_q), so no test there
                    if r2 >= r2max and not use_list:
                        continue
                    q = math.sqrt(r2) * ih
                    f = mass[j] * irho0 * f_q(q, kid, sf)      # V_j (dW/dr)/r
                    a = 2.0 * f * r2 / (r2 + eta2)
                    aii += a
                    s += a * p_old[j]
                    if free_virtual == 3 and free[j] == 1:
                        wv = w_q(q, kid, sg)
                        sws += wv
                        sps += wv * p_old[j]
                    du = (us[j, 0] - ui0) * e0 + (us[j, 1] - ui1) * e1
                    if dim == 3:
                        du += (us[j, 2] - ui2) * e2
                    div += f * du
        if free_virtual == 3:
            # surface mirror: the support the free surface cuts off holds p = -p_s, p_s the
            # W-weighted pressure of the flagged (top-layer) particles around i: the
            # antisymmetric image of the top layer about the surface, exact for the first
            # ghost row of every particle within 2h of the surface
            if sws > 0.0 and aii > a_full:
                s -= (a_full - aii) * (sps / sws)
                aii = a_full
                # the band's kernel sum is short by its cut support, not compressed: the
                # density relaxation would read it as expansion and pull the surface down
                # (a tank at rest: -0.1 rho0 g dx under the surface, the mean density
                # +0.16 % in 0.3 s); the ghosts hold the surface instead
                alpha_i = 0.0
        elif free_virtual and aii > a_full:
            if free_virtual == 2:
                # mirror ghosts: the missing support holds p = -p_i^n, so p = 0 lies half a
                # spacing above the top layer, where the water surface is
                s -= (a_full - aii) * p_old[i]
            aii = a_full
        if aii == 0.0:
            p_new[i] = 0.0
            continue
        b = rho0 / dt * div * inv_m + alpha_i * (rho0 - rho[i]) / (dt * dt)
        p_new[i] = omega * max(0.0, (b * lat_k + s) / aii) + (1.0 - omega) * p_old[i]

