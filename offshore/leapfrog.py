r"""Numba kernels of the two staggered leapfrog schemes (C-grid).

Grid: eta (or h) at cell centres (ny, nx); the volume fluxes M = h u at x-faces (ny, nx + 1) and
N = h v at y-faces (ny + 1, nx); face f of a row lies between cells f - 1 and f, faces 0 and nx are
on the boundary.  Time is staggered (forward-backward): fluxes first, from eta^n, then the
continuity equation with the new fluxes.

Linear long-wave equations (still depth d = max(0, -z), faces next to land are closed):

    M^{n+1} = [M^n - dt g D (eta_i - eta_{i-1}) / dx] / (1 + f),   D = (d_{i-1} + d_i)/2
    eta^{n+1} = eta^n - dt [(M_E - M_W)/dx + (N_N - N_S)/dy]

Nonlinear (TUNAMI-N2 / JAGURS family): total depth at a face D = max(eta_L, eta_R) - max(z_L, z_R)
(closed when D <= h_dry: the TUNAMI wet/dry rule: water passes a face only if the wet side's level
stands above the dry side's bed), first-order upwind advection of the fluxes,

    M^{n+1} = [M^n - dt g D (eta_i - eta_{i-1})/dx - dt (M^2/D)_x - dt (M N/D)_y] / (1 + f)

and f = dt g n^2 sqrt(M^2 + N^2) / D^(7/3) (semi-implicit Manning).  The continuity step scales each
cell's outgoing fluxes by r = min(1, h / outflow) (the donor cell's factor on every face), so h stays
>= 0 and the volume is conserved exactly.

Regions of the nonlinear scheme (thresholds h_nl, h_f in metres of still depth; infinite = the
whole scheme everywhere).  A face whose two cells both lie deeper than h_nl, min(d_L, d_R) > h_nl,
takes the linear update, still depth D = (d_L + d_R)/2 and no advection (where a/h << 1 the
advective terms are O(a/h) of the pressure gradient); Manning friction acts only on faces with
min(d_L, d_R) < h_f.  ``cases.planner`` derives h_nl and h_f from the source.

Coriolis (f-plane, f = 2 Omega sin(latitude), both schemes):

    M_t = ... + f N_bar,    N_t = ... - f M_bar

N_bar the mean of the four N around an x-face, M_bar of the four M around a y-face.  Forward-
backward in time (Sielecki 1968, as COMCOT/TUNAMI): M^{n+1} from N^n, then N^{n+1} from the new
M^{n+1}.  For a uniform flow the update is [[1, a], [-a, 1 - a^2]] (a = f dt), determinant 1 and
eigenvalues e^{+-i w dt} with cos(w dt) = 1 - a^2/2: neutral for f dt < 2 (no energy added, none
removed: the quadratic form M^2 + N^2 + a M N is kept exactly), period 2 pi / w = 2 pi / f
(1 - a^2/24 + ...).  It is local and explicit: the trapezoidal (exactly |u|-preserving) form
couples every face to its neighbours through the averages, a solve per step.  f = 0 skips every
Coriolis branch: the arithmetic is then the same as without it, bit for bit.

Boundaries: wall (M = 0 on the face), open (radiation of a plane wave leaving at the angle theta
to the normal: M = +-sqrt(g D) eta cos(theta) of the edge cell, cos(theta) = |q_n| / |q| from the
fluxes next to the face, the inner face's normal flux and the edge cell's mean tangential flux; 1
at rest), series (M = h_b u_b prescribed).  Why the angle: the normal-incidence Sommerfeld form
M = +-sqrt(g D) eta drains a wave that runs *along* an open side (a source spanning the domain's
width, as the plant's): a hump running between two open sides of a 4 m channel kept 3.5 % of its
crest; with cos(theta) 85 % (linear) and 81 % (nonlinear) -- not all, because the little the side
lets out at rest turns the flux next to it outward; fv2's zero-gradient ghosts keep 100 %.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .watch import first_bad, watch_cell

WALL, OPEN, SERIES = 0, 1, 2


@njit(inline="always", cache=True)
def _cos_incidence(qn, qt):
    """cos(theta) = |q_n| / |q| of the flux next to an open face (1 where the water is at rest)."""
    q2 = qn * qn + qt * qt
    return abs(qn) / math.sqrt(q2) if q2 > 0.0 else 1.0


@njit(cache=True)
def boundary_fluxes(M, N, eta, depth, g, kinds, bh, bu, bv):
    """Set the boundary-face fluxes (depth: the depth a radiating wave travels in, per cell);
    an open face reads the fluxes next to it for the wave's angle of incidence."""
    ny, nx = eta.shape
    for side in range(4):
        kind = kinds[side]
        n = ny if side < 2 else nx
        for k in range(n):
            if side == 0:
                d = depth[k, 0]
                val = 0.0
                if kind == OPEN:
                    c = _cos_incidence(M[k, 1] if nx > 1 else 0.0, 0.5 * (N[k, 0] + N[k + 1, 0]))
                    val = -math.sqrt(g * max(d, 0.0)) * eta[k, 0] * c
                elif kind == SERIES:
                    val = max(bh[0, k], 0.0) * bu[0, k]
                M[k, 0] = val
            elif side == 1:
                d = depth[k, nx - 1]
                val = 0.0
                if kind == OPEN:
                    c = _cos_incidence(M[k, nx - 1] if nx > 1 else 0.0,
                                       0.5 * (N[k, nx - 1] + N[k + 1, nx - 1]))
                    val = math.sqrt(g * max(d, 0.0)) * eta[k, nx - 1] * c
                elif kind == SERIES:
                    val = max(bh[1, k], 0.0) * bu[1, k]
                M[k, nx] = val
            elif side == 2:
                d = depth[0, k]
                val = 0.0
                if kind == OPEN:
                    c = _cos_incidence(N[1, k] if ny > 1 else 0.0, 0.5 * (M[0, k] + M[0, k + 1]))
                    val = -math.sqrt(g * max(d, 0.0)) * eta[0, k] * c
                elif kind == SERIES:
                    val = max(bh[2, k], 0.0) * bv[2, k]
                N[0, k] = val
            else:
                d = depth[ny - 1, k]
                val = 0.0
                if kind == OPEN:
                    c = _cos_incidence(N[ny - 1, k] if ny > 1 else 0.0,
                                       0.5 * (M[ny - 1, k] + M[ny - 1, k + 1]))
                    val = math.sqrt(g * max(d, 0.0)) * eta[ny - 1, k] * c
                elif kind == SERIES:
                    val = max(bh[3, k], 0.0) * bv[3, k]
                N[ny, k] = val


@njit(parallel=True, cache=True)
def linear_momentum(M, N, eta, d, dt, dx, dy, g, n2, fcor):
    """Interior faces of the linear scheme, in place: each M face reads only eta, itself and N
    (not yet updated: Coriolis from N^n); the N faces then read the new M (forward-backward)."""
    ny, nx = eta.shape
    for j in prange(ny):
        for f in range(1, nx):
            D = 0.5 * (d[j, f - 1] + d[j, f])
            if d[j, f - 1] <= 0.0 or d[j, f] <= 0.0:
                M[j, f] = 0.0
                continue
            m = M[j, f] - dt * g * D * (eta[j, f] - eta[j, f - 1]) / dx
            if fcor != 0.0:
                m += dt * fcor * 0.25 * (N[j, f - 1] + N[j, f] + N[j + 1, f - 1] + N[j + 1, f])
            if n2 > 0.0:
                m /= 1.0 + dt * g * n2 * abs(M[j, f]) / D ** (7.0 / 3.0)
            M[j, f] = m
    for f in prange(1, ny):
        for i in range(nx):
            D = 0.5 * (d[f - 1, i] + d[f, i])
            if d[f - 1, i] <= 0.0 or d[f, i] <= 0.0:
                N[f, i] = 0.0
                continue
            m = N[f, i] - dt * g * D * (eta[f, i] - eta[f - 1, i]) / dy
            if fcor != 0.0:
                m -= dt * fcor * 0.25 * (M[f - 1, i] + M[f - 1, i + 1] + M[f, i] + M[f, i + 1])
            if n2 > 0.0:
                m /= 1.0 + dt * g * n2 * abs(N[f, i]) / D ** (7.0 / 3.0)
            N[f, i] = m


@njit(parallel=True, cache=True)
def linear_continuity(M, N, eta, d, z, dt, dx, dy, h_dry, h, h_f, eta_f, u_f, v_f, eta_max,
                      arrival, max_speed2, bad_rows, runup_rows, par):
    """eta -= dt div(M, N) on wet cells, then h = eta + d and the grid fields (flat) h, eta,
    u, v in the same sweep, watched there (``offshore.watch.watch_cell`` on the arrays from
    eta_max to par, a ``Watch.mon``; nothing with ``watch.OFF``); returns the boundary outflow
    rate (m^3/s)."""
    ny, nx = eta.shape
    watching = bad_rows.size > 0
    for j in prange(ny):
        acc = 0.0
        ru = -np.inf
        for i in range(nx):
            k = j * nx + i
            if d[j, i] > 0.0:
                e = eta[j, i] - dt * ((M[j, i + 1] - M[j, i]) / dx + (N[j + 1, i] - N[j, i]) / dy)
                eta[j, i] = e
                hh = e + d[j, i]
                h[j, i] = hh
                ee = hh + z[j, i]
                if hh > h_dry:
                    uu = 0.5 * (M[j, i] + M[j, i + 1]) / hh
                    vv = 0.5 * (N[j, i] + N[j + 1, i]) / hh
                else:
                    uu = 0.0
                    vv = 0.0
            else:
                hh = 0.0
                h[j, i] = 0.0
                ee = z[j, i]
                uu = 0.0
                vv = 0.0
            h_f[k] = hh
            eta_f[k] = ee
            u_f[k] = uu
            v_f[k] = vv
            if watching:
                acc, ru = watch_cell(eta_max, arrival, max_speed2, par, k, hh, ee, uu, vv,
                                     acc, ru)
        if watching:
            bad_rows[j] = -1 if math.isfinite(acc) else \
                first_bad(h_f, u_f, v_f, eta_f, j * nx, (j + 1) * nx)
            runup_rows[j] = ru
    out = 0.0
    for j in range(ny):
        out += (M[j, nx] - M[j, 0]) * dy
    for i in range(nx):
        out += (N[ny, i] - N[0, i]) * dx
    return out


@njit(inline="always", cache=True)
def _face_depth(eL, eR, zL, zR):
    """Total depth at a face: the mean of the two cells' depths where both are wet (so that
    g D (eta_R - eta_L) = g/2 (h_R^2 - h_L^2) on a flat bed and bores move at the right speed),
    the TUNAMI rule max(eta) - max(z) where one side is dry (<= 0 closes the face)."""
    hL = eL - zL
    hR = eR - zR
    if hL > 0.0 and hR > 0.0:
        return 0.5 * (hL + hR)
    return max(eL, eR) - max(zL, zR)


@njit(inline="always", cache=True)
def _linear_face(m, q4, d_eta, D0, dt, ds, g, n2, fcor):
    """Linear update of one face of the nonlinear scheme (deep water, min(d_L, d_R) > h_nl):

        m^{n+1} = [m - dt g D0 d_eta / ds + dt f q4 / 4] / (1 + dt g n^2 |q| / D0^(7/3))

    D0 the face's still depth, d_eta the level difference across it, q4 the sum of the four
    transverse fluxes around it (signed so that f q4 / 4 is the face's Coriolis term, +f N_bar
    on x-faces, -f M_bar on y-faces), |q| = sqrt(m^2 + (q4/4)^2) the flux magnitude of Manning's
    law (n2 = 0 where the face lies deeper than h_f)."""
    mm = m - dt * g * D0 * d_eta / ds
    qt = 0.25 * q4
    if fcor != 0.0:
        mm += dt * fcor * qt
    if n2 > 0.0:
        mm /= 1.0 + dt * g * n2 * math.sqrt(m * m + qt * qt) / D0 ** (7.0 / 3.0)
    return mm


@njit(parallel=True, cache=True)
def nonlinear_momentum(M, N, Mn, Nn, h, z, dt, dx, dy, g, n2, h_dry, d, h_nl, h_f, fcor):
    """Interior faces of the nonlinear scheme: reads M, N (old), writes Mn, Nn (new).

    d: still depth max(0, -z) per cell; faces with min(d_L, d_R) > h_nl take the linear update,
    friction acts where min(d_L, d_R) < h_f; fcor: Coriolis parameter f (s^-1), M from N^n and
    N from M^{n+1} (module docstring)."""
    ny, nx = h.shape
    if fcor != 0.0:
        # the N faces' Coriolis reads the new M around them, boundary faces included
        for j in range(ny):
            Mn[j, 0] = M[j, 0]
            Mn[j, nx] = M[j, nx]
    for j in prange(ny):
        for f in range(1, nx):
            eL = h[j, f - 1] + z[j, f - 1]
            eR = h[j, f] + z[j, f]
            d_min = min(d[j, f - 1], d[j, f])
            if d_min > h_nl:
                Mn[j, f] = _linear_face(M[j, f], N[j, f - 1] + N[j, f] + N[j + 1, f - 1]
                                        + N[j + 1, f], eR - eL, 0.5 * (d[j, f - 1] + d[j, f]),
                                        dt, dx, g, n2 if d_min < h_f else 0.0, fcor)
                continue
            D = _face_depth(eL, eR, z[j, f - 1], z[j, f])
            if D <= h_dry:
                Mn[j, f] = 0.0
                continue
            m = M[j, f]
            # transverse flux at this x-face: mean of the four N around it
            nb = 0.25 * (N[j, f - 1] + N[j, f] + N[j + 1, f - 1] + N[j + 1, f])
            adv = 0.0
            # (M^2/D)_x, upwind
            if m >= 0.0:
                if f - 1 >= 1:
                    Dm = _face_depth(h[j, f - 2] + z[j, f - 2], eL, z[j, f - 2], z[j, f - 1])
                    if Dm > h_dry:
                        adv += (m * m / D - M[j, f - 1] ** 2 / Dm) / dx
            else:
                if f + 1 <= nx - 1:
                    Dp = _face_depth(eR, h[j, f + 1] + z[j, f + 1], z[j, f], z[j, f + 1])
                    if Dp > h_dry:
                        adv += (M[j, f + 1] ** 2 / Dp - m * m / D) / dx
            # (M N/D)_y, upwind in the sign of the transverse flux
            if nb >= 0.0:
                if j >= 1:
                    Ds = _face_depth(h[j - 1, f - 1] + z[j - 1, f - 1], h[j - 1, f] + z[j - 1, f],
                                     z[j - 1, f - 1], z[j - 1, f])
                    if Ds > h_dry:
                        ns = 0.25 * (N[j - 1, f - 1] + N[j - 1, f] + N[j, f - 1] + N[j, f])
                        adv += (m * nb / D - M[j - 1, f] * ns / Ds) / dy
            else:
                if j + 1 <= ny - 1:
                    Dn = _face_depth(h[j + 1, f - 1] + z[j + 1, f - 1], h[j + 1, f] + z[j + 1, f],
                                     z[j + 1, f - 1], z[j + 1, f])
                    if Dn > h_dry:
                        nn = 0.25 * (N[j + 1, f - 1] + N[j + 1, f] + N[j + 2, f - 1] + N[j + 2, f])
                        adv += (M[j + 1, f] * nn / Dn - m * nb / D) / dy
            mm = m - dt * g * D * (eR - eL) / dx - dt * adv
            if fcor != 0.0:
                mm += dt * fcor * nb
            if n2 > 0.0 and d_min < h_f:
                mm /= 1.0 + dt * g * n2 * math.sqrt(m * m + nb * nb) / D ** (7.0 / 3.0)
            Mn[j, f] = mm
    for f in prange(1, ny):
        for i in range(nx):
            eS = h[f - 1, i] + z[f - 1, i]
            eN = h[f, i] + z[f, i]
            d_min = min(d[f - 1, i], d[f, i])
            if d_min > h_nl:
                Nn[f, i] = _linear_face(N[f, i], -(Mn[f - 1, i] + Mn[f - 1, i + 1] + Mn[f, i]
                                                   + Mn[f, i + 1]), eN - eS,
                                        0.5 * (d[f - 1, i] + d[f, i]), dt, dy, g,
                                        n2 if d_min < h_f else 0.0, fcor)
                continue
            D = _face_depth(eS, eN, z[f - 1, i], z[f, i])
            if D <= h_dry:
                Nn[f, i] = 0.0
                continue
            m = N[f, i]
            mb = 0.25 * (M[f - 1, i] + M[f - 1, i + 1] + M[f, i] + M[f, i + 1])
            adv = 0.0
            if m >= 0.0:
                if f - 1 >= 1:
                    Dm = _face_depth(h[f - 2, i] + z[f - 2, i], eS, z[f - 2, i], z[f - 1, i])
                    if Dm > h_dry:
                        adv += (m * m / D - N[f - 1, i] ** 2 / Dm) / dy
            else:
                if f + 1 <= ny - 1:
                    Dp = _face_depth(eN, h[f + 1, i] + z[f + 1, i], z[f, i], z[f + 1, i])
                    if Dp > h_dry:
                        adv += (N[f + 1, i] ** 2 / Dp - m * m / D) / dy
            if mb >= 0.0:
                if i >= 1:
                    Dw = _face_depth(h[f - 1, i - 1] + z[f - 1, i - 1], h[f, i - 1] + z[f, i - 1],
                                     z[f - 1, i - 1], z[f, i - 1])
                    if Dw > h_dry:
                        mw = 0.25 * (M[f - 1, i - 1] + M[f - 1, i] + M[f, i - 1] + M[f, i])
                        adv += (m * mb / D - N[f, i - 1] * mw / Dw) / dx
            else:
                if i + 1 <= nx - 1:
                    De = _face_depth(h[f - 1, i + 1] + z[f - 1, i + 1], h[f, i + 1] + z[f, i + 1],
                                     z[f - 1, i + 1], z[f, i + 1])
                    if De > h_dry:
                        me = 0.25 * (M[f - 1, i + 1] + M[f - 1, i + 2] + M[f, i + 1] + M[f, i + 2])
                        adv += (N[f, i + 1] * me / De - m * mb / D) / dx
            nn = m - dt * g * D * (eN - eS) / dy - dt * adv
            if fcor != 0.0:
                nn -= dt * fcor * 0.25 * (Mn[f - 1, i] + Mn[f - 1, i + 1] + Mn[f, i] + Mn[f, i + 1])
            if n2 > 0.0 and d_min < h_f:
                nn /= 1.0 + dt * g * n2 * math.sqrt(m * m + mb * mb) / D ** (7.0 / 3.0)
            Nn[f, i] = nn


@njit(parallel=True, cache=True)
def nonlinear_continuity(M, N, h, r, dt, dx, dy):
    """Positivity-limited continuity step; returns the boundary outflow rate (m^3/s).

    r (ny, nx) is work space: each cell's outflow factor, applied by the donor on every face.
    """
    ny, nx = h.shape
    for j in prange(ny):
        for i in range(nx):
            out = dt * ((max(M[j, i + 1], 0.0) - min(M[j, i], 0.0)) / dx
                        + (max(N[j + 1, i], 0.0) - min(N[j, i], 0.0)) / dy)
            r[j, i] = h[j, i] / out if out > h[j, i] else 1.0
    for j in prange(ny):
        for f in range(nx + 1):
            m = M[j, f]
            if m > 0.0 and f >= 1:
                M[j, f] = m * r[j, f - 1]
            elif m < 0.0 and f <= nx - 1:
                M[j, f] = m * r[j, f]
    for f in prange(ny + 1):
        for i in range(nx):
            m = N[f, i]
            if m > 0.0 and f >= 1:
                N[f, i] = m * r[f - 1, i]
            elif m < 0.0 and f <= ny - 1:
                N[f, i] = m * r[f, i]
    for j in prange(ny):
        for i in range(nx):
            hn = h[j, i] - dt * ((M[j, i + 1] - M[j, i]) / dx + (N[j + 1, i] - N[j, i]) / dy)
            h[j, i] = hn if hn > 0.0 else 0.0
    out = 0.0
    for j in range(ny):
        out += (M[j, nx] - M[j, 0]) * dy
    for i in range(nx):
        out += (N[ny, i] - N[0, i]) * dx
    return out


@njit(parallel=True, cache=True)
def faces_from_cells(h, u, v, M, N):
    """Initial face fluxes from cell-centred h u, h v (mean of the two cells)."""
    ny, nx = h.shape
    for j in prange(ny):
        for f in range(1, nx):
            M[j, f] = 0.5 * (h[j, f - 1] * u[j, f - 1] + h[j, f] * u[j, f])
    for f in prange(1, ny):
        for i in range(nx):
            N[f, i] = 0.5 * (h[f - 1, i] * v[f - 1, i] + h[f, i] * v[f, i])


@njit(parallel=True, cache=True)
def max_speed_rate(h, u, v, g, dx, dy, use_y):
    """max over wet cells of (|u| + c)/dx and (|v| + c)/dy combined as sqrt(rx^2 + ry^2)."""
    ny, nx = h.shape
    rows = np.zeros(ny)
    for j in prange(ny):
        m = 0.0
        for i in range(nx):
            hh = h[j, i]
            if hh <= 0.0:
                continue
            c = math.sqrt(g * hh)
            rx = (abs(u[j, i]) + c) / dx
            ry = (abs(v[j, i]) + c) / dy if use_y else 0.0
            m = max(m, math.sqrt(rx * rx + ry * ry))
        rows[j] = m
    return rows.max()


@njit(parallel=True, cache=True)
def max_face_rate(M, N, h, z, g, dx, dy, h_dry, use_y):
    """CFL rate of the nonlinear scheme from face velocities |M|/D (D the face depth) and the
    cell celerity sqrt(g h): max over cells of sqrt(rx^2 + ry^2), rx = (|u| + c)/dx."""
    ny, nx = h.shape
    rows = np.zeros(ny)
    for j in prange(ny):
        m = 0.0
        for i in range(nx):
            c = math.sqrt(g * max(h[j, i], 0.0))
            ux = 0.0
            for f in range(i, i + 2):
                if 1 <= f <= nx - 1:
                    D = _face_depth(h[j, f - 1] + z[j, f - 1], h[j, f] + z[j, f],
                                    z[j, f - 1], z[j, f])
                    if D > h_dry:
                        ux = max(ux, abs(M[j, f]) / D + math.sqrt(g * D))
                elif h[j, i] > h_dry:
                    ux = max(ux, abs(M[j, f]) / h[j, i] + c)
            uy = 0.0
            if use_y:
                for f in range(j, j + 2):
                    if 1 <= f <= ny - 1:
                        D = _face_depth(h[f - 1, i] + z[f - 1, i], h[f, i] + z[f, i],
                                        z[f - 1, i], z[f, i])
                        if D > h_dry:
                            uy = max(uy, abs(N[f, i]) / D + math.sqrt(g * D))
                    elif h[j, i] > h_dry:
                        uy = max(uy, abs(N[f, i]) / h[j, i] + c)
            rx = max(ux, c) / dx
            ry = max(uy, c) / dy if use_y else 0.0
            m = max(m, math.sqrt(rx * rx + ry * ry))
        rows[j] = m
    return rows.max()


@njit(parallel=True, cache=True)
def store(M, N, h, z, h_dry, h_f, eta_f, u_f, v_f):
    """Cell state -> grid fields (flat, row-major): h, eta = h + z, u, v from the face fluxes."""
    ny, nx = h.shape
    for j in prange(ny):
        for i in range(nx):
            k = j * nx + i
            hh = h[j, i]
            h_f[k] = hh
            eta_f[k] = hh + z[j, i]
            if hh <= h_dry:
                u_f[k] = 0.0
                v_f[k] = 0.0
            else:
                u_f[k] = 0.5 * (M[j, i] + M[j, i + 1]) / hh
                v_f[k] = 0.5 * (N[j, i] + N[j + 1, i]) / hh


@njit(parallel=True, cache=True)
def depth_from_eta(eta, d, h):
    """h = eta + d on wet cells (d > 0), 0 on land (linear scheme)."""
    ny, nx = eta.shape
    for j in prange(ny):
        for i in range(nx):
            h[j, i] = eta[j, i] + d[j, i] if d[j, i] > 0.0 else 0.0
