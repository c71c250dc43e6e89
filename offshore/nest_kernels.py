r"""Numba kernels of the two-way nesting (``offshore.nesting``): prolongation into a nest's ghost
cells, restriction of a nest onto its parent, and the refluxing that makes the interface
conservative.  Plain loops over plain arrays; the states are ``offshore.fv``'s padded
(ny + 2G, nx + 2G) arrays, so cell (j, i) of a level is element [j + G, i + G].

Notation: a nest refines its parent by r; it covers parent cells i0..i1, j0..j1; the parent's
cells are dX, dY (m), the nest's dX/r, dY/r.

Prolongation (``fill_ghosts``).  The parent state is linear in time between its saved window at
t0 and its state after its step at t1 (h, q_x, q_y, w = (t - t0)/(t1 - t0)).  A ghost cell at
parent-cell coordinates X (its parent cell P = round(X), offset d = X - P in [-1/2, 1/2]) takes

    eta_g = eta_P + s_x d_x + s_y d_y,   u_g, v_g likewise,   h_g = max(0, eta_g - z_g),

with minmod slopes over P's neighbours, a dry neighbour (h <= h_dry) counting as no slope: the
surface, not the depth, is interpolated, so a lake at rest (eta = 0) gives h_g = max(0, -z_g),
the nest's own still water (well-balanced), and a shoreline does not drag the sea level up the
beach.  A dry P gives a dry ghost over the bed max(z_g, z_P): no water that the parent does not
hold is drawn out of it, and at rest (z_P >= 0) no flow runs into it.

Restriction (``restrict``): each parent cell under the nest takes the mean of its r x r cells'
h, q_x, q_y, so the parent's water under the nest is the nest's, to round-off.

Refluxing (``reflux``).  Over the parent's step the parent cell just outside the nest's west edge
lost F_P dY through the interface face (F_P = int F dt per unit length, as the parent's update
used it: ``offshore.fv.stage``'s records); over the same time the nest's cells along that face
lost sum_k W_k dY/r (its own sub-steps' records).  The parent cell takes

    h += (F_P - (1/r) sum_k W_k) / dX       (west; east, south, north alike with their signs),

so it lost what the nest's cells gained: with the restriction, the water in the whole hierarchy
changes only through the base grid's own boundaries.  Should the correction leave it below zero
(the nest drew more than the parent cell held), the deficit is taken back from the nest's cells
under the neighbouring parent cell, in proportion to their water, and what those lack from the
whole nest (``reflux``'s second pass), so h >= 0 and the sum stays exact.  Momentum is not refluxed: with a bed it is not conserved by the
scheme either (the bed source), and refluxing its hydrostatic part would break the lake at rest.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from .fv import G, _velocity

WEST, EAST, SOUTH, NORTH = 0, 1, 2, 3


@njit(inline="always", cache=True)
def _minmod(a, b):
    if a * b <= 0.0:
        return 0.0
    return a if abs(a) < abs(b) else b


@njit(cache=True)
def window_prims(w, ho, qxo, qyo, hn, qxn, qyn, wz, h_dry, oj, oi, nj, ni, band, we, wu, wv,
                 wwet):
    """Primitives eta, u, v and wetness (h > h_dry) of the parent window, linear in time between
    the old and new states at weight w; only the cells within ``band`` cells of the nest's edge
    (covered cells [oj, oj + nj) x [oi, oi + ni) of the window), which the ghosts read."""
    mj, mi = wz.shape
    a = 1.0 - w
    for j in range(mj):
        inner_row = oj + band <= j < oj + nj - band
        for i in range(mi):
            if inner_row and oi + band <= i < oi + ni - band:
                continue
            hh = a * ho[j, i] + w * hn[j, i]
            we[j, i] = hh + wz[j, i]
            wu[j, i] = _velocity(hh, a * qxo[j, i] + w * qxn[j, i], h_dry)
            wv[j, i] = _velocity(hh, a * qyo[j, i] + w * qyn[j, i], h_dry)
            wwet[j, i] = hh > h_dry


@njit(inline="always", cache=True)
def _ghost(J, I, h, qx, qy, zp, zg, r, oj, oi, we, wu, wv, wwet, wz):
    """Fill ghost cell (J, I) of a nest (padded indices) from the window's primitives."""
    mj, mi = wz.shape
    X = oi - 0.5 + (I - G + 0.5) / r
    Y = oj - 0.5 + (J - G + 0.5) / r
    P = int(math.floor(X + 0.5))
    Q = int(math.floor(Y + 0.5))
    dX = X - P
    dY = Y - Q
    P = min(max(P, 0), mi - 1)
    Q = min(max(Q, 0), mj - 1)
    if not wwet[Q, P]:
        h[J, I] = 0.0
        qx[J, I] = 0.0
        qy[J, I] = 0.0
        zp[J, I] = max(zg[J, I], wz[Q, P])
        return
    e0, u0, v0 = we[Q, P], wu[Q, P], wv[Q, P]
    # slopes from the two neighbours each way (a dry one or none: no slope)
    sxe = sxu = sxv = 0.0
    if 0 < P < mi - 1 and wwet[Q, P - 1] and wwet[Q, P + 1]:
        sxe = _minmod(e0 - we[Q, P - 1], we[Q, P + 1] - e0)
        sxu = _minmod(u0 - wu[Q, P - 1], wu[Q, P + 1] - u0)
        sxv = _minmod(v0 - wv[Q, P - 1], wv[Q, P + 1] - v0)
    sye = syu = syv = 0.0
    if 0 < Q < mj - 1 and wwet[Q - 1, P] and wwet[Q + 1, P]:
        sye = _minmod(e0 - we[Q - 1, P], we[Q + 1, P] - e0)
        syu = _minmod(u0 - wu[Q - 1, P], wu[Q + 1, P] - u0)
        syv = _minmod(v0 - wv[Q - 1, P], wv[Q + 1, P] - v0)
    eta = e0 + sxe * dX + sye * dY
    hg = max(0.0, eta - zg[J, I])
    h[J, I] = hg
    qx[J, I] = hg * (u0 + sxu * dX + syu * dY)
    qy[J, I] = hg * (v0 + sxv * dX + syv * dY)
    zp[J, I] = zg[J, I]


@njit(cache=True)
def fill_ghosts(h, qx, qy, zp, zg, nest_sides, r, oj, oi, we, wu, wv, wwet, wz):
    """The ghost cells of a nest's padded state (h, qx, qy) on its sides with
    ``nest_sides[k]`` true (k: west, east, south, north) from the parent window's primitives
    (``window_prims``; the nest's first covered parent cell at window (oj, oi)); the padded
    bed ``zp``'s ghosts get the bed the ghost state lies on (``zg``, or max(zg, z_P) over a dry
    parent cell).  The corner ghosts are filled by the x-sides."""
    ny = h.shape[0] - 2 * G
    nx = h.shape[1] - 2 * G
    for J in range(ny + 2 * G):
        if nest_sides[WEST]:
            for I in range(G):
                _ghost(J, I, h, qx, qy, zp, zg, r, oj, oi, we, wu, wv, wwet, wz)
        if nest_sides[EAST]:
            for I in range(nx + G, nx + 2 * G):
                _ghost(J, I, h, qx, qy, zp, zg, r, oj, oi, we, wu, wv, wwet, wz)
    for I in range(G, nx + G):
        if nest_sides[SOUTH]:
            for J in range(G):
                _ghost(J, I, h, qx, qy, zp, zg, r, oj, oi, we, wu, wv, wwet, wz)
        if nest_sides[NORTH]:
            for J in range(ny + G, ny + 2 * G):
                _ghost(J, I, h, qx, qy, zp, zg, r, oj, oi, we, wu, wv, wwet, wz)


@njit(cache=True)
def copy_window(h, qx, qy, wj0, wi0, wh, wqx, wqy):
    """Parent cells [wj0, wj0 + mj) x [wi0, wi0 + mi) of the padded state into the window."""
    mj, mi = wh.shape
    for j in range(mj):
        for i in range(mi):
            wh[j, i] = h[G + wj0 + j, G + wi0 + i]
            wqx[j, i] = qx[G + wj0 + j, G + wi0 + i]
            wqy[j, i] = qy[G + wj0 + j, G + wi0 + i]


@njit(cache=True)
def restrict(hc, qxc, qyc, r, hp, qxp, qyp, j0, i0, nj, ni):
    """Parent cells (j0 + a, i0 + b), a < nj, b < ni, take the mean of the nest's r x r cells
    under them (h, q_x, q_y); a fixed summation order, so the result is reproducible."""
    inv = 1.0 / (r * r)
    for a in range(nj):
        for b in range(ni):
            sh = 0.0
            sx = 0.0
            sy = 0.0
            for p in range(r):
                J = G + a * r + p
                for q in range(r):
                    I = G + b * r + q
                    sh += hc[J, I]
                    sx += qxc[J, I]
                    sy += qyc[J, I]
            hp[G + j0 + a, G + i0 + b] = sh * inv
            qxp[G + j0 + a, G + i0 + b] = sx * inv
            qyp[G + j0 + a, G + i0 + b] = sy * inv


@njit(cache=True)
def _borrow(hc, qxc, qyc, under, j0, j1, i0, i1, need):
    """Take the volume ``need`` (in nest-cell depth units: m summed over cells) from the nest's
    cells [j0, j1) x [i0, i1) not under a nest of its own (``under``: their restriction would
    put it back), in proportion to their water; returns what could not be taken (0 unless they
    hold less)."""
    have = 0.0
    for j in range(j0, j1):
        for i in range(i0, i1):
            if not under[j, i]:
                have += hc[G + j, G + i]
    if have <= 0.0:
        return need
    f = min(need / have, 1.0)
    keep = 1.0 - f
    for j in range(j0, j1):
        for i in range(i0, i1):
            if not under[j, i]:
                hc[G + j, G + i] *= keep
                qxc[G + j, G + i] *= keep
                qyc[G + j, G + i] *= keep
    return max(need - f * have, 0.0)      # round-off may leave -1e-19


@njit(cache=True)
def reflux(hp, qxp, qyp, fxp, fyp, hc, qxc, qyc, under, west, east, south, north, nest_sides,
           r, i0, i1, j0, j1, dxp, dyp):
    """Refluxing of one nest into its parent (module docstring): the parent's outside cells
    along the nest's ``nest_sides`` take (F_P - mean of the nest's fluxes) / d, the nest's
    fluxes being its edge records ``west``, ``east`` (ny_c,), ``south``, ``north`` (nx_c,)
    summed over its sub-steps.  A cell left below zero is emptied and the deficit is taken
    from the nest's cells under the neighbouring parent cell, and what they lack from the whole
    nest, in proportion to the water (never from cells ``under`` a nest of the nest's own).

    Returns (cells that borrowed, volume borrowed in m^3, volume that could not be borrowed in
    m^3: 0 unless the nest's cells there held less)."""
    inv = 1.0 / r
    area_c = (dxp * inv) * (dyp * inv)
    nb = 0
    borrowed = 0.0
    short = 0.0
    for side in range(4):
        if not nest_sides[side]:
            continue
        n = (j1 - j0 + 1) if side < 2 else (i1 - i0 + 1)
        for k in range(n):
            s = 0.0
            if side == WEST:
                for p in range(r):
                    s += west[k * r + p]
                jp, ip = j0 + k, i0 - 1
                dh = (fxp[jp, i0] - s * inv) / dxp
                a, b = k, 0
            elif side == EAST:
                for p in range(r):
                    s += east[k * r + p]
                jp, ip = j0 + k, i1 + 1
                dh = (s * inv - fxp[jp, i1 + 1]) / dxp
                a, b = k, i1 - i0
            elif side == SOUTH:
                for p in range(r):
                    s += south[k * r + p]
                jp, ip = j0 - 1, i0 + k
                dh = (fyp[j0, ip] - s * inv) / dyp
                a, b = 0, k
            else:
                for p in range(r):
                    s += north[k * r + p]
                jp, ip = j1 + 1, i0 + k
                dh = (s * inv - fyp[j1 + 1, ip]) / dyp
                a, b = j1 - j0, k
            J = G + jp
            I = G + ip
            hn = hp[J, I] + dh
            if hn >= 0.0:
                hp[J, I] = hn
                continue
            # the nest drew more than the parent cell held: take the rest back from the nest
            need = -hn * (dxp * dyp) / area_c            # in nest-cell depth units
            left = _borrow(hc, qxc, qyc, under, a * r, a * r + r, b * r, b * r + r, need)
            if left > 0.0:
                nyc = hc.shape[0] - 2 * G
                nxc = hc.shape[1] - 2 * G
                left = _borrow(hc, qxc, qyc, under, 0, nyc, 0, nxc, left)
            hp[J, I] = 0.0
            qxp[J, I] = 0.0
            qyp[J, I] = 0.0
            nb += 1
            borrowed += (need - left) * area_c
            short += left * area_c
    return nb, borrowed, short


@njit(cache=True)
def store_window(h, qx, qy, z_f, h_dry, g, dx, dy, use_y, j0, j1, i0, i1, h_f, eta_f, u_f, v_f):
    """``offshore.fv.store`` over the cells [j0, j1] x [i0, i1] only (the parent cells the
    restriction and refluxing changed): their grid fields, and their CFL rate (returned)."""
    ny = h.shape[0] - 2 * G
    nx = h.shape[1] - 2 * G
    m = 0.0
    for j in range(max(j0, 0), min(j1, ny - 1) + 1):
        for i in range(max(i0, 0), min(i1, nx - 1) + 1):
            k = j * nx + i
            hh = h[j + G, i + G]
            uu = _velocity(hh, qx[j + G, i + G], h_dry)
            vv = _velocity(hh, qy[j + G, i + G], h_dry)
            h_f[k] = hh
            eta_f[k] = hh + z_f[k]
            u_f[k] = uu
            v_f[k] = vv
            if hh > 0.0:
                c = math.sqrt(g * hh)
                rr = (abs(uu) + c) / dx
                if use_y:
                    rr += (abs(vv) + c) / dy
                m = max(m, rr)
    return m


def padded_zeros(ny: int, nx: int) -> np.ndarray:
    return np.zeros((ny + 2 * G, nx + 2 * G))
