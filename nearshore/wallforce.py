"""The force of the fluid on wall particles, from the corrector's own pair terms.

Symbols as in :mod:`nearshore.eisph`: r_i, p_i, m_i, V_j = m_j / rho0, W_ij, e_ij = r_i - r_j,
grad_i W_ij = (dW/dr / r) e_ij, M the full-lattice gradient moment (``EISPH.lattice_m``).

The corrector (:func:`nearshore.momentum.correct`) gives fluid particle i the pressure
acceleration a_i = -(1/rho0) <grad p>_i / M with, for every form except "corrected",
a sum of pair terms

    <grad p>_i = sum_j V_j c_ij grad_i W_ij,

so neighbour j pushes i with m_i a_i's j-th term and, by Newton's third law, i pushes j with

    F_(i->j) = + (m_i / rho0) V_j c_ij grad_i W_ij / M.

Summed over fluid i and over a face's wall particles j this is the momentum the fluid loses
to that face per unit time: the force of the water on the face as the fluid sees it.
c_ij per form, as ``correct`` evaluates it (walls enter as ordinary neighbours j with their
extrapolated pressure p_j and V_j = m_j / rho0):

  * free_surface = "surface_mirror" (the default; free_form 7): a fluid particle of the
    surface band (a flagged particle -- itself included -- within 2h, ``sws > 0``) has its
    cut support filled with ghosts at -p_s,i, which turns its sum into
    sum_j V_j (p_j - p_i) grad W + (p_i + p_s,i) gamma_i = sum_j V_j (p_j + p_s,i) grad W:
    c_ij = p_j + p_s,i, p_s,i = (sum_{flagged k} W_ik p_k) / (sum_{flagged k} W_ik)
    (k = i counted with W(0)). Outside the band: c_ij = p_i + p_j for "symmetric_rho0"
    (the default gradient), p_j - p_i for "difference" and "symmetric" (form 7 adds
    nothing to them there).
  * other free-surface forms (``free_form`` 1, 3, 4 for flagged i, else the gradient's
    form): "symmetric" rho0^2 (p_i / rho_i^2 + p_j / rho0^2) (a wall's density is rho0
    in it), "virtual" p_j, "symmetric_rho0" p_i + p_j, "difference" p_j - p_i.
  * "corrected" (C_i^-1 sum_j V_j (p_j - p_i) grad W_ij) is not a sum of pair forces (C_i
    mixes the directions of all of i's neighbours): the kernel reports NaN.

With "symmetric_rho0" the fluid-fluid pair terms of two particles outside the band are
equal and opposite (c_ij = c_ji, grad_i W_ij = -grad_j W_ji), so the fluid's total
pressure force is minus the sum of the F_(i->j) on all walls; the band's ghosts add the
surface's own (atmospheric) terms. tests/nearshore/test_wallforce.py checks both against
``correct`` itself.

Which wall particles and which fluid belong to a face (``face_fluid_forces``): target t
has a normal n_t (out of the wall into the water), the plane s_t = max r . n_t of its wet
layer (``nearshore.probe_faces``), an extent [lo_t, hi_t] and a group (the building). Its wall
particles are those of that group, and of the ground (walls of no building: floor,
terrain, GROUND), with r_j . n_t <= s_t + dx/2 (the wet layer and every layer behind it)
within ``reach`` of the extent along the directions across n_t; its fluid is the fluid in
front of the wet layer, r_i . n_t > s_t. The ground under the face's foot is in because
the water at the foot pushes it sideways too (that is part of the face's load; without it
a face in still water read 2.8 % below 1/2 rho g H^2 at H = 20 dx, with it 0.4 %, as the
tank's side wall). The fluid clause matters for walls thinner than the kernel support:
water in a room reaches the second layer of a 3 dx wall whose outer face is loaded from
outside, and it pushes that layer the other way.
A target with n_t = 0 takes every wall particle of its group and all the fluid (the total
force on the walls: used by the conservation test).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from .kernels import f_q, kernel_norm, w_q
from .neighbours import cell_row, cell_rows
from .particles import FLUID, WALL

#: the gradient forms of ``EISPHParams.pressure_gradient`` (nearshore.forms.GRADIENT_FORMS)
#: whose force is a sum of pair terms
PAIRWISE_FORMS = (1, 2, 3, 4)
#: the group of wall particles that belong to no building (floor, terrain, domain walls):
#: a building face takes those behind its plane within its extent (the ground under its foot)
GROUND = -2


@njit(cache=True)
def free_flags(kind, density, n, thr_rho, code, out):
    """The free-surface flags the step's density pass set: ``code`` where a non-wall
    particle's kernel-sum density is below thr_rho (= threshold * rho0), else 0
    (nearshore.pressure.density stores that density in ``Particles.density``)."""
    for i in range(n):
        out[i] = code if (kind[i] != WALL and density[i] < thr_rho) else 0


@njit(cache=True, inline="always")
def _member(x, j, t, dim, group, tgroup, tnormal, ttop, tlo, thi, half_dx, reach, tflat):
    """Wall particle j belongs to target t (see the module docstring)."""
    if group[j] != tgroup[t] and not (group[j] == GROUND and tgroup[t] >= 0):
        return False
    if tflat[t]:
        return True
    s = 0.0
    for c in range(dim):
        s += x[j, c] * tnormal[t, c]
    if s > ttop[t] + half_dx:
        return False
    for c in range(dim):
        if abs(tnormal[t, c]) < 0.5:
            if x[j, c] < tlo[t, c] - reach or x[j, c] > thi[t, c] + reach:
                return False
    return True


@njit(cache=True)
def face_fluid_forces(x, p, mass, rho, kind, free, n_owned, dim, lo, inv_cs, nc, nr, cs, srt,
                      h, kid, rho0, inv_m, form_id, free_form, group, tgroup, tnormal, ttop,
                      tlo, thi, half_dx, reach, out):
    """out[t, :] = sum over owned fluid i in front of target t and wall particles j of t of
    F_(i->j) (module docstring); NaN for the "corrected" gradient (form_id 0). x, p, mass,
    rho, kind, free over all rows [0, n) (ghosts after the owned rows: they are
    neighbours); the cell list (lo, inv_cs, nc, nr, cs, srt) over the same x, cells of
    edge 2h / nr. Each pair (i, j) is counted by i's owner only, so a sum of ``out`` over
    the ranks is the global force. Serial: only fluid within reach of a target is visited."""
    nt = out.shape[0]
    for t in range(nt):
        for c in range(dim):
            out[t, c] = 0.0
    ih = 1.0 / h
    sg = kernel_norm(h, kid, dim)
    sf = sg * ih * ih
    irho0 = 1.0 / rho0
    r2max = 4.0 * h * h
    w0 = w_q(0.0, kid, sg)
    tflat = np.zeros(nt, dtype=np.bool_)
    for t in range(nt):
        s = 0.0
        for c in range(dim):
            s += tnormal[t, c] * tnormal[t, c]
        tflat[t] = s == 0.0
    pad = 2.0 * h + reach
    front = np.zeros(nt, dtype=np.bool_)
    for i in range(n_owned):
        if kind[i] != FLUID:
            continue
        # which targets can i reach at all: in front of the plane, within one support of it
        # and of the extent (cheap; most of the fluid is far from every face)
        anyt = False
        for t in range(nt):
            ok = True
            if not tflat[t]:
                s = 0.0
                for c in range(dim):
                    s += x[i, c] * tnormal[t, c]
                if s <= ttop[t] or s > ttop[t] + half_dx + 2.0 * h:
                    ok = False
                else:
                    for c in range(dim):
                        if abs(tnormal[t, c]) < 0.5 and (x[i, c] < tlo[t, c] - pad
                                                         or x[i, c] > thi[t, c] + pad):
                            ok = False
            front[t] = ok
            anyt = anyt or ok
        if not anyt:
            continue
        if form_id == 0:
            for t in range(nt):
                if front[t]:
                    for c in range(dim):
                        out[t, c] = np.nan
            continue
        p_i = p[i]
        rows = cell_rows(x, i, dim, lo, inv_cs, nc, nr)
        # the form correct uses for i, and the surface band's p_s,i
        form = form_id
        ps = 0.0
        band = False
        if free_form == 7:
            sws = 0.0
            sps = 0.0
            if free[i] == 1:
                sws = w0
                sps = w0 * p_i
            for rz in range(rows[5]):
                for ry in range(rows[3]):
                    k_lo, k_hi = cell_row(rz, ry, rows, cs, nc)
                    for kk in range(k_lo, k_hi):
                        j = srt[kk]
                        if j == i or free[j] != 1:
                            continue
                        e0 = x[i, 0] - x[j, 0]
                        e1 = x[i, 1] - x[j, 1]
                        e2 = x[i, 2] - x[j, 2] if dim == 3 else 0.0
                        r2 = e0 * e0 + e1 * e1 + e2 * e2
                        if r2 >= r2max:
                            continue
                        wv = w_q(math.sqrt(r2) * ih, kid, sg)
                        sws += wv
                        sps += wv * p[j]
            if sws > 0.0:
                band = True
                ps = sps / sws
        elif free[i] == 1:
            form = free_form
        pi_rho = p_i / (rho[i] * rho[i])
        ci = mass[i] * irho0 * inv_m
        for rz in range(rows[5]):
            for ry in range(rows[3]):
                k_lo, k_hi = cell_row(rz, ry, rows, cs, nc)
                for kk in range(k_lo, k_hi):
                    j = srt[kk]
                    if j == i or kind[j] != WALL:
                        continue
                    e0 = x[i, 0] - x[j, 0]
                    e1 = x[i, 1] - x[j, 1]
                    e2 = x[i, 2] - x[j, 2] if dim == 3 else 0.0
                    r2 = e0 * e0 + e1 * e1 + e2 * e2
                    if r2 >= r2max:
                        continue
                    if band:
                        cij = p[j] + ps
                    elif free_form == 7:
                        cij = p[j] + p_i if form_id == 4 else p[j] - p_i
                    elif form == 1:
                        cij = rho0 * rho0 * (pi_rho + p[j] * irho0 * irho0)
                    elif form == 3:
                        cij = p[j]
                    elif form == 4:
                        cij = p[j] + p_i
                    else:
                        cij = p[j] - p_i
                    f = ci * mass[j] * irho0 * f_q(math.sqrt(r2) * ih, kid, sf) * cij
                    for t in range(nt):
                        if front[t] and _member(x, j, t, dim, group, tgroup, tnormal, ttop,
                                                tlo, thi, half_dx, reach, tflat):
                            out[t, 0] += f * e0
                            out[t, 1] += f * e1
                            if dim == 3:
                                out[t, 2] += f * e2


def solver_forms(solver=None):
    """(form_id, free_form, free flag code, threshold) of a solver's parameters, or of the
    EISPH defaults ("symmetric_rho0", "surface_mirror", 0.95) without one."""
    from .eisph import EISPHParams
    from .forms import FREE_SURFACE_FORMS, GRADIENT_FORMS
    prm = solver.prm if solver is not None else None
    grad = prm.pressure_gradient if prm is not None else EISPHParams.pressure_gradient
    free = prm.free_surface if prm is not None else EISPHParams.free_surface
    thr = prm.free_surface_threshold if prm is not None else EISPHParams.free_surface_threshold
    flag, _, free_form = FREE_SURFACE_FORMS[free]
    return GRADIENT_FORMS[grad], free_form, flag, thr


def lattice_gradient_moment(dim, spacing, h, kernel="wendland"):
    """M of ``EISPH.lattice_m`` for a solver-less caller (it depends on dim, dx, h and the
    kernel only)."""
    from .eisph import lattice_moments
    from .kernels import kernel_id
    return lattice_moments(dim, spacing, h, kernel_id(kernel), 0.0)[1]
