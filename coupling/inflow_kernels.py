"""The inflow buffer's numba loops over the particle arrays (``coupling.inflow``): the strip's
reclassification, the particles that leaked below the floor, the rows trimmed to the
boundary depth, the imposed velocity profile and the characteristic measure of depth and
discharge per column (the B-spline-weighted sums of step 3). Each is the step of
``InflowBuffer`` its name says; the equations are that module's docstring."""
from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def _classify(pos, vel, kind, mass, n, dim, x_in, x_face, remove):
    """Step 2: kind changes at the inner face, removal flags at the outer face.
    Returns (number to remove, mass to remove, buffer particles turned fluid, fluid
    particles turned buffer)."""
    nrem = 0
    mrem = 0.0
    nconv = 0
    nback = 0
    for i in range(n):
        remove[i] = False
        k = kind[i]
        x = pos[i, 0]
        if k == 2:
            if x >= x_face:
                remove[i] = True
                nrem += 1
                mrem += mass[i]
            elif x < x_in:
                kind[i] = 0
                nconv += 1
        elif k == 0 and x > x_in:
            kind[i] = 2
            nback += 1
    return nrem, mrem, nconv, nback


@njit(cache=True)
def _sink(pos, kind, mass, n, dim, z_sink, remove):
    """Step 5: flags fluid and buffer particles below z_sink (under the floor's wall
    layers: leaked through the bed). Returns (number, mass) flagged."""
    nrem = 0
    mrem = 0.0
    for i in range(n):
        remove[i] = False
        if kind[i] != 1 and pos[i, dim - 1] < z_sink:
            remove[i] = True
            nrem += 1
            mrem += mass[i]
    return nrem, mrem


@njit(cache=True, inline="always")
def _column(pos, i, dim, y0, dx, ncol):
    """The boundary column of particle i: its spacing-wide bin in y (3D), clipped; 0 in 2D."""
    if dim != 3:
        return 0
    j = int(math.floor((pos[i, 1] - y0) / dx))
    return min(max(j, 0), ncol - 1)


@njit(cache=True)
def _trim(pos, kind, mass, n, dim, y0, dx, ncol, zb, hb, ub, remove):
    """Under seaward flow (u_b > 0) the buffer holds the boundary depth: its particles at
    z >= z_b + h_b leave (the rule rows are filled by). Returns (number, mass) flagged."""
    nrem = 0
    mrem = 0.0
    for i in range(n):
        remove[i] = False
        if kind[i] != 2:
            continue
        j = _column(pos, i, dim, y0, dx, ncol)
        if ub[j] > 0.0 and pos[i, dim - 1] >= zb[j] + hb[j]:
            remove[i] = True
            nrem += 1
            mrem += mass[i]
    return nrem, mrem


@njit(cache=True)
def _impose(pos, vel, kind, n, dim, y0, dx, ncol, zb, hb, ub, vb, dzdx, prof):
    """Step 3: velocity of the buffer particles from their column's boundary state."""
    for i in range(n):
        if kind[i] != 2:
            continue
        j = _column(pos, i, dim, y0, dx, ncol)
        h = hb[j]
        zeta = (pos[i, dim - 1] - zb[j]) / h if h > 0 else 1.0
        zeta = min(max(zeta, 0.0), 1.0)
        f = 1.0
        if prof == 1:
            f = math.log(max(zeta, 2 * 0.01) / 0.01) / (math.log(1 / 0.01) - 1.0)
        vel[i, 0] = ub[j] * f
        if dim == 3:
            vel[i, 1] = vb[j] * f
        vel[i, dim - 1] = ub[j] * dzdx[j] * (1.0 - zeta)


@njit(cache=True, inline="always")
def _bspline2(s):
    """Quadratic B-spline on unit knots, support |s| < 3/2: sum_k B(s - k) = 1 for any s."""
    a = abs(s)
    if a < 0.5:
        return 0.75 - a * a
    if a < 1.5:
        return 0.5 * (1.5 - a) ** 2
    return 0.0


@njit(cache=True)
def _measure(pos, vel, kind, mass, n, dim, y0, dx, ncol, x_c, rho0, depth, usum):
    """The fluid's depth and depth-summed u next to the buffer, per column:
        h = sum_i V_i B((x_i - x_c)/dx) / (dx b),   U = sum_i V_i B(...) u_i / (dx b),
    V_i = m_i / rho0 (its volume; an area in 2D), B the quadratic B-spline (support
    [x_c - 3dx/2, x_c + 3dx/2]), b the column's width (dx in 3D; 1 in 2D, per unit width)."""
    for j in range(ncol):
        depth[j] = 0.0
        usum[j] = 0.0
    for i in range(n):
        j, v = _term(pos, kind, mass, i, dim, y0, dx, ncol, x_c, rho0)
        if j >= 0:
            depth[j] += v
            usum[j] += v * vel[i, 0]


@njit(cache=True, inline="always")
def _term(pos, kind, mass, i, dim, y0, dx, ncol, x_c, rho0):
    """Row i's share of ``_measure``'s sums: (column, v = V_i B / (dx b)), column -1 when
    it adds nothing (not fluid, outside the spline's support or the columns)."""
    if kind[i] != 0:
        return -1, 0.0
    w = _bspline2((pos[i, 0] - x_c) / dx)
    if w == 0.0:
        return -1, 0.0
    j = 0
    b = 1.0
    if dim == 3:
        j = int(math.floor((pos[i, 1] - y0) / dx))
        if j < 0 or j >= ncol:
            return -1, 0.0
        b = dx
    return j, mass[i] / rho0 * w / (dx * b)


@njit(cache=True)
def _measure_terms(pos, vel, kind, mass, n, dim, y0, dx, ncol, x_c, rho0):
    """``_measure``'s terms, one per row it adds: (row, column, v, v u)."""
    rows = np.empty(n, np.int64)
    col = np.empty(n, np.int64)
    v_ = np.empty(n)
    vu = np.empty(n)
    k = 0
    for i in range(n):
        j, v = _term(pos, kind, mass, i, dim, y0, dx, ncol, x_c, rho0)
        if j < 0:
            continue
        rows[k] = i
        col[k] = j
        v_[k] = v
        vu[k] = v * vel[i, 0]
        k += 1
    return rows[:k], col[:k], v_[:k], vu[:k]


@njit(cache=True)
def _add_terms(col, terms, depth, usum):
    """``_measure``'s sums from its terms, added in the order given."""
    for j in range(depth.shape[0]):
        depth[j] = 0.0
        usum[j] = 0.0
    for k in range(col.shape[0]):
        depth[col[k]] += terms[k, 0]
        usum[col[k]] += terms[k, 1]
