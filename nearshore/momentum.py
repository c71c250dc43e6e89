"""The EISPH step's momentum loops (numba gathers): SPS eddy viscosity, the predictor
(viscosity + gravity), the corrector (pressure gradient) and particle shifting.

Every loop is a gather: prange over receiving particles i, neighbours j from the cell list
or the density pass's neighbour list (the loop written once in ``nearshore.neighbours``),
results written to index i only, so there are no races. Positions are read from x (r^n) or
xs (the predicted r*). The equations and the choices behind them are in
:mod:`nearshore.eisph`, which drives these loops.
"""
from __future__ import annotations

import math

from numba import njit, prange

from .kernels import f_q, kernel_norm, w_q
from .neighbours import beyond, cell_row, cell_rows, neighbour_rows, row_span
from .particles import FLUID, WALL

# contract: let LLVM fuse a*b + c into FMAs (round-off only; no reassociation, so the
# neighbour sums keep their order and a run is reproducible)
FM_CONTRACT = {"contract"}
_FM = FM_CONTRACT


@njit(cache=True, parallel=True, fastmath=_FM)
def sps_viscosity(x, vel, kind, mass, n, dim, lo, inv_cs, nc, nr, cs, srt, h, kid, rho0,
                  inv_m, cs2dx2, nut):
    """Smagorinsky sub-particle-scale eddy viscosity (Gotoh et al. 2001, Dalrymple & Rogers
    2006) of each fluid particle, nu_t,i = (C_s dx)^2 |S_i|, |S| = sqrt(2 S_ab S_ab),
    S = (G + G^T)/2 from the SPH velocity gradient
        G_ab,i = (1/M) sum_j V_j (u_j,a - u_i,a) (grad_i W_ij)_b   (walls: u_j = 0, no slip),
    M the lattice gradient moment (exact for a linear field on the lattice).  nut = 0 for
    walls and buffers.  cs2dx2 = (C_s dx)^2."""
    ih = 1.0 / h
    sf = kernel_norm(h, kid, dim) * ih * ih
    r2max = 4.0 * h * h
    irho0 = 1.0 / rho0
    for i in prange(n):
        if kind[i] != FLUID:
            nut[i] = 0.0
            continue
        g00 = 0.0
        g01 = 0.0
        g02 = 0.0
        g10 = 0.0
        g11 = 0.0
        g12 = 0.0
        g20 = 0.0
        g21 = 0.0
        g22 = 0.0
        xi0 = x[i, 0]
        xi1 = x[i, 1]
        xi2 = x[i, 2] if dim == 3 else 0.0
        ui0 = vel[i, 0]
        ui1 = vel[i, 1]
        ui2 = vel[i, 2] if dim == 3 else 0.0
        rows = cell_rows(x, i, dim, lo, inv_cs, nc, nr)
        for rz in range(rows[5]):
            for ry in range(rows[3]):
                k_lo, k_hi = cell_row(rz, ry, rows, cs, nc)
                for kk in range(k_lo, k_hi):
                    j = srt[kk]
                    if j == i:
                        continue
                    e0 = xi0 - x[j, 0]
                    e1 = xi1 - x[j, 1]
                    e2 = xi2 - x[j, 2] if dim == 3 else 0.0
                    r2 = e0 * e0 + e1 * e1 + e2 * e2
                    if r2 >= r2max:
                        continue
                    f = mass[j] * irho0 * f_q(math.sqrt(r2) * ih, kid, sf)
                    if kind[j] == WALL:
                        d0 = -ui0
                        d1 = -ui1
                        d2 = -ui2
                    else:
                        d0 = vel[j, 0] - ui0
                        d1 = vel[j, 1] - ui1
                        d2 = vel[j, 2] - ui2 if dim == 3 else 0.0
                    g00 += f * d0 * e0
                    g01 += f * d0 * e1
                    g10 += f * d1 * e0
                    g11 += f * d1 * e1
                    if dim == 3:
                        g02 += f * d0 * e2
                        g12 += f * d1 * e2
                        g20 += f * d2 * e0
                        g21 += f * d2 * e1
                        g22 += f * d2 * e2
        s01 = 0.5 * (g01 + g10)
        s02 = 0.5 * (g02 + g20)
        s12 = 0.5 * (g12 + g21)
        ss = g00 * g00 + g11 * g11 + g22 * g22 + 2.0 * (s01 * s01 + s02 * s02 + s12 * s12)
        nut[i] = cs2dx2 * math.sqrt(2.0 * ss) * inv_m



@njit(cache=True, parallel=True, fastmath=_FM)
def predict(x, vel, kind, mass, n, dim, lo, inv_cs, nc, nr, cs, srt, nst, ncnt, nidx, n_listed,
            lo_a, inv_cs_a, nc_a, cs_a, srt_a, n_app,
            h, kid, rho0, nu, eta2, g, dt, nrm, dx, nu_mol, wall_fn, av, sps, nut, inv_k, xs, us):
    # nu arrives already divided by the lattice Laplacian constant K (eisph.lattice_moments)
    """u* = u + dt (nu lap u + g) (Morris 1997 Laplacian, walls no-slip u_w = 0);
    r* = r + dt u* for fluid; walls keep r, buffers move with their prescribed u.
    sps = 1: the pair viscosity is nu + (nu_t,i + nu_t,j)/2 (Morris' variable-viscosity
    form with the arithmetic mean; nut the SPS eddy viscosity, nut_w = 0 on walls).
    Neighbours: for i < n_listed the last density pass's list, which still holds every j <
    n_listed within 2h at x (``NeighbourList.holds``), and the n_app rows appended since in
    their own grid (lo_a .. srt_a); for the others the cells around i."""
    ih = 1.0 / h
    sf = kernel_norm(h, kid, dim) * ih * ih
    irho0 = 1.0 / rho0
    r2max = 4.0 * h * h
    for i in prange(n):
        k_i = kind[i]
        if k_i == WALL:
            for d in range(dim):
                xs[i, d] = x[i, d]
                us[i, d] = 0.0
            continue
        if k_i != FLUID:
            for d in range(dim):
                us[i, d] = vel[i, d]
                xs[i, d] = x[i, d] + dt * vel[i, d]
            continue
        l0 = 0.0
        l1 = 0.0
        l2 = 0.0
        dmin = 1e30
        jw = -1
        v0 = 0.0
        v1 = 0.0
        v2 = 0.0
        xi0 = x[i, 0]
        xi1 = x[i, 1]
        xi2 = x[i, 2] if dim == 3 else 0.0
        ui0 = vel[i, 0]
        ui1 = vel[i, 1]
        ui2 = vel[i, 2] if dim == 3 else 0.0
        nut_i = 0.5 * nut[i] * inv_k if sps else 0.0
        listed = i < n_listed
        for part in range(2):
            # part 0: the list or the cells; part 1: the appended rows of a listed i
            if part == 0:
                rows = neighbour_rows(x, i, dim, lo, inv_cs, nc, nr, listed)
                ids = nidx if listed else srt
            elif listed and n_app > 0 and not beyond(x, i, dim, lo_a, inv_cs_a, nc_a, 2.0 * h):
                rows = cell_rows(x, i, dim, lo_a, inv_cs_a, nc_a, nr)
                ids = srt_a
            else:
                break
            for rz in range(rows[5]):
                for ry in range(rows[3]):
                    if part == 0:
                        k_lo, k_hi = row_span(i, rz, ry, rows, listed, nst, ncnt, cs, nc)
                    else:
                        k_lo, k_hi = cell_row(rz, ry, rows, cs_a, nc_a)
                    for kk in range(k_lo, k_hi):
                        j = ids[kk]
                        if j == i:
                            continue
                        e0 = xi0 - x[j, 0]
                        e1 = xi1 - x[j, 1]
                        e2 = xi2 - x[j, 2] if dim == 3 else 0.0
                        r2 = e0 * e0 + e1 * e1 + e2 * e2
                        if r2 >= r2max:
                            continue
                        fr = f_q(math.sqrt(r2) * ih, kid, sf)       # (dW/dr)/r
                        vj = mass[j] * irho0
                        a = 2.0 * vj * fr * r2 / (r2 + eta2)
                        if sps:
                            a *= nu + nut_i + 0.5 * nut[j] * inv_k
                        wall_j = kind[j] == WALL
                        if av > 0.0:
                            # Monaghan (1992) viscosity on approaching pairs, av = alpha_v h c
                            uj0 = 0.0
                            uj1 = 0.0
                            uj2 = 0.0
                            if not wall_j:
                                uj0 = vel[j, 0]
                                uj1 = vel[j, 1]
                                if dim == 3:
                                    uj2 = vel[j, 2]
                            ur = (ui0 - uj0) * e0 + (ui1 - uj1) * e1 + (ui2 - uj2) * e2
                            if ur < 0.0:
                                fa = vj * av * ur / (r2 + eta2) * fr
                                v0 += fa * e0
                                v1 += fa * e1
                                v2 += fa * e2
                        if wall_j:
                            if r2 < dmin:
                                dmin = r2
                                jw = j
                            l0 += a * ui0
                            l1 += a * ui1
                            l2 += a * ui2
                        else:
                            l0 += a * (ui0 - vel[j, 0])
                            l1 += a * (ui1 - vel[j, 1])
                            if dim == 3:
                                l2 += a * (ui2 - vel[j, 2])
        cv = 1.0 if sps else nu     # sps: the pair viscosities are inside l already
        us[i, 0] = ui0 + dt * (cv * l0 + g[0] + v0)
        us[i, 1] = ui1 + dt * (cv * l1 + g[1] + v1)
        if dim == 3:
            us[i, 2] = ui2 + dt * (cv * l2 + g[2] + v2)
        if wall_fn and jw >= 0:
            # wall function: distance y to the wall surface (half a spacing in front of the
            # first wall layer along its normal); only the first fluid layer (y < dx)
            y = 0.0
            for d in range(dim):
                y += (x[i, d] - x[jw, d]) * nrm[jw, d]
            y -= 0.5 * dx
            if 0.0 < y < dx:
                un = 0.0
                for d in range(dim):
                    un += us[i, d] * nrm[jw, d]
                ut2 = 0.0
                for d in range(dim):
                    t = us[i, d] - un * nrm[jw, d]
                    ut2 += t * t
                ut = math.sqrt(ut2)
                if ut > 0.0:
                    # log law u_t / u_tau = ln(E y u_tau / nu) / kappa (E = 9.8, kappa = 0.41),
                    # viscous sublayer u_tau^2 = nu u_t / y below y+ = 11.2
                    utau = math.sqrt(nu_mol * ut / y)
                    if utau * y / nu_mol > 11.2:
                        for _ in range(8):
                            utau = 0.41 * ut / math.log(9.8 * y * utau / nu_mol)
                    # the stress rho u_tau^2 on the particle's wall area dx^(dim-1)
                    dv = dt * utau * utau / dx
                    fac = max(0.0, 1.0 - dv / ut)
                    for d in range(dim):
                        t = us[i, d] - un * nrm[jw, d]
                        us[i, d] = un * nrm[jw, d] + fac * t
        for d in range(dim):
            xs[i, d] = x[i, d] + dt * us[i, d]



@njit(cache=True, parallel=True, fastmath=_FM)
def correct(xs, us, p, kind, mass, rho, n, dim, lo, inv_cs, nc, nr, cs, srt,
            nst, ncnt, nidx, use_list, h, kid, rho0, dt,
            symmetric, inv_m, cmat, free, free_form, x, vel):
    """u^{n+1} = u* - dt/rho0 <grad p>_i and r^{n+1} = r^n + dt u^{n+1} (fluid only).
    symmetric = 1: <grad p>_i = rho0 sum_j m_j (p_i/rho_i^2 + p_j/rho_j^2) grad W_ij;
    symmetric = 0: <grad p>_i = C_i^-1 sum_j m_j/rho0 (p_j - p_i) grad W_ij (corrected,
    exact for linear p also at the free surface and walls);
    symmetric = 2: the same without correction, divided by the lattice moment M;
    symmetric = 4: sum_j m_j/rho0 (p_i + p_j) grad W_ij / M (default).
    free_form 7 ("surface_mirror"): within 2h of a flagged particle the cut-off support
    holds ghosts at -p_s (p_s the W-weighted flagged pressure around i), giving
    sum_j V_j (p_j - p_i) grad W_ij + (p_i + p_s) gamma_i, gamma_i = sum_j V_j grad W_ij;
    elsewhere the chosen form.  Other free forms: a flagged particle (free[i] = 1) uses
    form 3 (ghosts at p = 0) or 4 (ghosts at -p_i)."""
    ih = 1.0 / h
    sg = kernel_norm(h, kid, dim)
    sf = sg * ih * ih
    irho0 = 1.0 / rho0
    r2max = 4.0 * h * h
    for i in prange(n):
        if kind[i] != FLUID:
            if kind[i] != WALL:
                for d in range(dim):
                    x[i, d] = xs[i, d]
            continue
        g0 = 0.0
        g1 = 0.0
        g2 = 0.0
        p_i = p[i]
        pi_ = p_i / (rho[i] * rho[i])
        form = symmetric
        sws = 0.0
        sps = 0.0
        gam0 = 0.0
        gam1 = 0.0
        gam2 = 0.0
        if free_form == 7:
            form = 7
            if free[i] == 1:
                w0 = w_q(0.0, kid, sg)
                sws = w0
                sps = w0 * p_i
        elif free[i] == 1 and symmetric != 0:
            form = free_form
        xi0 = xs[i, 0]
        xi1 = xs[i, 1]
        xi2 = xs[i, 2] if dim == 3 else 0.0
        # neighbours: the density pass's list (one range of nidx), or the cell rows
        # around i (ranges of srt) when the list is off
        rows = neighbour_rows(xs, i, dim, lo, inv_cs, nc, nr, use_list)
        ids = nidx if use_list else srt
        for rz in range(rows[5]):
            for ry in range(rows[3]):
                k_lo, k_hi = row_span(i, rz, ry, rows, use_list, nst, ncnt, cs, nc)
                for kk in range(k_lo, k_hi):
                    j = ids[kk]
                    if j == i:
                        continue
                    e0 = xi0 - xs[j, 0]
                    e1 = xi1 - xs[j, 1]
                    e2 = xi2 - xs[j, 2] if dim == 3 else 0.0
                    r2 = e0 * e0 + e1 * e1 + e2 * e2
                    # the list's part these passes read holds only j within 2h (one at 2h
                    # to round-off has W = (dW/dr)/r = 0: w_q, f_q), so no test there
                    if r2 >= r2max and not use_list:
                        continue
                    q = math.sqrt(r2) * ih
                    fg = mass[j] * irho0 * f_q(q, kid, sf)     # V_j (dW/dr)/r
                    if form == 7:
                        f = fg * (p[j] - p_i)
                        gam0 += fg * e0
                        gam1 += fg * e1
                        gam2 += fg * e2
                        if free[j] == 1:
                            wv = w_q(q, kid, sg)
                            sws += wv
                            sps += wv * p[j]
                    elif form == 1:
                        rj = rho[j] if kind[j] != WALL else rho0
                        f = rho0 * rho0 * fg * (pi_ + p[j] / (rj * rj))
                    elif form == 3:
                        f = fg * p[j]
                    elif form == 4:
                        f = fg * (p[j] + p_i)
                    else:
                        f = fg * (p[j] - p_i)
                    g0 += f * e0
                    g1 += f * e1
                    g2 += f * e2
        if form == 7 and sws > 0.0:
            # ghosts at p = -p_s fill the cut support: sum_ghost V grad W = -gamma_i
            q = p_i + sps / sws
            g0 += q * gam0
            g1 += q * gam1
            g2 += q * gam2
        elif form == 7:
            if symmetric == 0:
                form = 0        # away from the surface: the corrected gradient
            elif symmetric == 4:
                q = 2.0 * p_i   # sum (p_i + p_j) grad W = sum (p_j - p_i) grad W + 2 p_i gamma
                g0 += q * gam0
                g1 += q * gam1
                g2 += q * gam2
        if form == 0:
            if dim == 2:
                t0 = cmat[i, 0] * g0 + cmat[i, 1] * g1
                g1 = cmat[i, 2] * g0 + cmat[i, 3] * g1
                g0 = t0
            else:
                t0 = cmat[i, 0] * g0 + cmat[i, 1] * g1 + cmat[i, 2] * g2
                t1 = cmat[i, 3] * g0 + cmat[i, 4] * g1 + cmat[i, 5] * g2
                g2 = cmat[i, 6] * g0 + cmat[i, 7] * g1 + cmat[i, 8] * g2
                g0 = t0
                g1 = t1
            c = dt / rho0
        else:
            c = dt / rho0 * inv_m
        vel[i, 0] = us[i, 0] - c * g0
        vel[i, 1] = us[i, 1] - c * g1
        if dim == 3:
            vel[i, 2] = us[i, 2] - c * g2
        for d in range(dim):
            x[i, d] = x[i, d] + dt * vel[i, d]



@njit(cache=True, parallel=True, fastmath=_FM)
def shift_compute(x, kind, mass, free, n, dim, lo, inv_cs, nc, nr, cs, srt, h, kid, rho0, coef,
                  dmax, out):
    """Particle shifting (Lind et al. 2012): dr_i = -coef h^2 sum_j V_j grad_i W_ij for fluid
    particles away from the free surface (walls included, so they push), each component
    capped at dmax.  out[i] holds dr_i (0 for others).  "Away" is: neither flagged free
    nor with a flagged neighbour in its support -- the layer under the surface band has
    the missing particles above in reach, and its grad C pushed it up by the cap every
    step (a tank at rest reached 0.17 sqrt(g H) in 1 s)."""
    ih = 1.0 / h
    sf = kernel_norm(h, kid, dim) * ih * ih
    irho0 = 1.0 / rho0
    r2max = 4.0 * h * h
    for i in prange(n):
        for d in range(dim):
            out[i, d] = 0.0
        if kind[i] != FLUID or free[i] != 0:
            continue
        near_surface = False
        g0 = 0.0
        g1 = 0.0
        g2 = 0.0
        xi0 = x[i, 0]
        xi1 = x[i, 1]
        xi2 = x[i, 2] if dim == 3 else 0.0
        rows = cell_rows(x, i, dim, lo, inv_cs, nc, nr)
        for rz in range(rows[5]):
            for ry in range(rows[3]):
                k_lo, k_hi = cell_row(rz, ry, rows, cs, nc)
                for kk in range(k_lo, k_hi):
                    j = srt[kk]
                    if j == i:
                        continue
                    e0 = xi0 - x[j, 0]
                    e1 = xi1 - x[j, 1]
                    e2 = xi2 - x[j, 2] if dim == 3 else 0.0
                    r2 = e0 * e0 + e1 * e1 + e2 * e2
                    if r2 >= r2max:
                        continue
                    if kind[j] == FLUID and free[j] != 0:
                        near_surface = True
                    f = mass[j] * irho0 * f_q(math.sqrt(r2) * ih, kid, sf)
                    g0 += f * e0
                    g1 += f * e1
                    g2 += f * e2
        if near_surface:
            continue
        c = -coef * h * h
        out[i, 0] = min(dmax, max(-dmax, c * g0))
        out[i, 1] = min(dmax, max(-dmax, c * g1))
        if dim == 3:
            out[i, 2] = min(dmax, max(-dmax, c * g2))

