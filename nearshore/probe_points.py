"""Numba kernels of the point probes (``nearshore.probes``): the pressure at a point, the
sensor's low-pass of its readings, the water level at a plan position.

Symbols: r_j particle position, p_j pressure, m_j mass, rho_j density, V_j = m_j / rho_j
particle volume, W(r, h) the smoothing kernel with support radius ``support * h``,
dx the particle spacing (diameter). Only fluid particles (kind 0) are sampled for the
point probes; buffers are boundary conditions, walls are sampled by the force probes.

**Pressure at a point x** (first-order moving-least-squares fit, clamped)::

    p_S(x) = sum_j p_j w_j / sum_j w_j,        w_j = V_j W(|x - r_j|, h)

over fluid particles within the support is Shepard's average. The plain SPH sum (without
the denominator) assumes the kernel support is full of particles; a gauge sits on a wall or
near the free surface, where part of the support holds no fluid, and the plain sum then
reads low by the missing fraction (up to one half at a wall). Dividing by the kernel sum
makes the interpolation exact for a constant field whatever the truncation. For a linear
field (hydrostatic pressure) Shepard's value is still off by one gradient times the shift of
the neighbours' weighted centroid from x -- O(h) where the support is truncated:
measured 1.3 % of rho g (H - z) half a spacing above a bed. So the reading starts from the
first-order fit ``p(x) = c_0`` with ``c`` minimising
``sum_j w_j (p_j - c_0 - c_1 . (r_j - x)/h)^2``, which reproduces linear fields
exactly, truncated or not; its zeroth row is Shepard's sum. Where the neighbours are too
few or nearly coplanar for the fit (a pivot of the moment matrix below 1e-3 of the
kernel sum: a single layer near the surface) the reading falls back to Shepard's p_S.

The reading is then **clamped to [min_j p_j, max_j p_j]** over the particles in the support
(w_j > 0): a probe never reads outside the pressures it interpolates. Why clamp and not
fall back to Shepard where x lies outside the neighbour cloud: a probe on a wall always
lies at the edge of its cloud (all its fluid is on one side), so that fallback would read
Shepard's O(h)-biased value at every wall probe, hydrostatic water included; the clamp
leaves the fit alone wherever it interpolates (a linear field along the wall, the
hydrostatic check) and acts only where it extrapolates past its data -- at an impact on
Kleefsman's box face the unclamped fit, with 2-17 one-sided neighbours in the floor corner,
exceeded every pressure of its support in 62 of 158 wet samples and read -7.3 kPa at P3
where every particle pressure was >= 0 (issue 15). Clamped, such a reading is the largest
(smallest) particle pressure next to the wall; the same neighbours' min and max are written
beside it (``pressure_support_min``/``_max``) so a check can see the clamp act.

**Sensor bandwidth.** A probe with ``bandwidth_hz = f_c`` reads through a causal
first-order low-pass (an RC sensor, time constant tau = 1 / (2 pi f_c), -3 dB at f_c,
-20 dB per decade above), applied to the readings as they are sampled (every step; the
steps need not be equal)::

    y_k = y_(k-1) + (1 - exp(-(t_k - t_(k-1)) / tau)) (x_k - y_(k-1)),    y_0 = x_0,

the exact response of that sensor to the reading held over each step (zero-order hold),
so it does not depend on how the steps are cut. ``pressure`` and ``pressure_fluid_side``
are the filtered readings where a bandwidth is given, ``pressure_unfiltered`` the raw ones.
The kernel's constant cancels: only its shape (Wendland C2, ``(1 - q/2)^4 (2q + 1)``
for q = r/h <= 2, the same in 2D and 3D) and its support matter. A point with no fluid
within the support is dry and reads 0 (gauge pressure of the air).

**Water level at a plan position (x, y)** (2D: x)::

    eta(x, y) = max { z_j + dx/2 : fluid j with |(x_j, y_j) - (x, y)| <= R }

with R = h (the horizontal search radius, ``level_radius`` to change it): the top of the
highest fluid particle above the point, a particle being a cube/square of side dx
centred on r_j. It is the level of the free surface where the water column is
continuous, and it counts splashes above the point (that is what a wave gauge sees).
Where no fluid lies within R the point is dry and reads NaN. The definition takes the
highest particle, so water on a roof above an indoor gauge counts as that gauge's level. Pressure probes also report
the water level above their plan position.
"""
from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def _wendland_c2_shape(q):
    if q >= 2.0:
        return 0.0
    a = 1.0 - 0.5 * q
    return a * a * a * a * (2.0 * q + 1.0)


@njit(cache=True)
def _solve_small(a, b, tol):
    """Solve a x = b in place (Gauss, partial pivoting); False when a pivot is below tol."""
    m = a.shape[0]
    for c in range(m):
        piv = c
        for r in range(c + 1, m):
            if abs(a[r, c]) > abs(a[piv, c]):
                piv = r
        if abs(a[piv, c]) < tol:
            return False
        if piv != c:
            for k in range(m):
                a[c, k], a[piv, k] = a[piv, k], a[c, k]
            b[c], b[piv] = b[piv], b[c]
        for r in range(c + 1, m):
            f = a[r, c] / a[c, c]
            for k in range(c, m):
                a[r, k] -= f * a[c, k]
            b[r] -= f * b[c]
    for c in range(m - 1, -1, -1):
        s = b[c]
        for k in range(c + 1, m):
            s -= a[c, k] * b[k]
        b[c] = s / a[c, c]
    return True


@njit(cache=True)
def _point_partials(position, pressure, mass, density, kind, n, points, h, support,
                    level_points, level_radius, half_dx, mom, rhs, top, pmin, pmax):
    """This rank's share of the point probes' sums. One pass over the particles; probes
    are few, so every particle checks each probe.

    Per pressure point the weighted moments M = sum_j w_j b_j b_j^T and
    f = sum_j w_j p_j b_j, with b_j = [1, (r_j - x)/h] and w_j = V_j W_j, and the range
    [pmin, pmax] of the p_j with w_j > 0; per level probe the highest top z_j + dx/2
    (-inf when none).
    """
    dim = position.shape[1]
    npts = points.shape[0]
    nlev = level_points.shape[0]
    m = dim + 1
    mom[:] = 0.0
    rhs[:] = 0.0
    top[:] = -np.inf
    pmin[:] = np.inf
    pmax[:] = -np.inf
    b = np.zeros(m)
    rmax2 = (support * h) ** 2
    rl2 = level_radius * level_radius
    for j in range(n):
        if kind[j] != 0:
            continue
        vol = mass[j] / density[j]
        for k in range(npts):
            d2 = 0.0
            for c in range(dim):
                d = position[j, c] - points[k, c]
                d2 += d * d
            if d2 < rmax2:
                w = vol * _wendland_c2_shape(np.sqrt(d2) / h)
                if w <= 0.0:
                    continue
                pj = pressure[j]
                if pj < pmin[k]:
                    pmin[k] = pj
                if pj > pmax[k]:
                    pmax[k] = pj
                b[0] = 1.0
                for c in range(dim):
                    b[c + 1] = (position[j, c] - points[k, c]) / h
                for r in range(m):
                    rhs[k, r] += w * pj * b[r]
                    for c in range(m):
                        mom[k, r, c] += w * b[r] * b[c]
        for k in range(nlev):
            d2 = 0.0
            for c in range(dim - 1):
                d = position[j, c] - level_points[k, c]
                d2 += d * d
            if d2 <= rl2:
                z = position[j, dim - 1] + half_dx
                if z > top[k]:
                    top[k] = z


@njit(cache=True)
def _point_finish(mom, rhs, top, pmin, pmax, out_pressure, out_level, out_shepard):
    """M c = f gives the linear fit, p(x) = c_0, clamped to [pmin, pmax]; Shepard's value
    f_0 / M_00 where the fit is ill-posed; 0 where dry. Level: the top, NaN where dry."""
    npts, m = rhs.shape
    a = np.zeros((m, m))
    f = np.zeros(m)
    for k in range(npts):
        m00 = mom[k, 0, 0]
        if m00 <= 0.0:
            out_pressure[k] = 0.0
            out_shepard[k] = 0.0
            continue
        out_shepard[k] = rhs[k, 0] / m00
        for r in range(m):
            f[r] = rhs[k, r]
            for c in range(m):
                a[r, c] = mom[k, r, c]
        # a pivot below 1e-3 M_00 means the neighbours nearly lie on a line/plane:
        # the fit would extrapolate wildly, Shepard is the safe reading
        if _solve_small(a, f, 1e-3 * m00):
            v = f[0]
        else:
            v = rhs[k, 0] / m00
        # never outside the data: the fit extrapolates where the point lies at the edge
        # of its cloud (a wall probe at an impact) -- module docstring
        out_pressure[k] = min(max(v, pmin[k]), pmax[k])
    for k in range(top.shape[0]):
        out_level[k] = top[k] if top[k] > -np.inf else np.nan


@njit(cache=True)
def _low_pass(prev, raw, dt, tau, out):
    """One step of the first-order sensor (module docstring): out = prev + (1 - e^(-dt/tau))
    (raw - prev) where tau > 0 and both are finite; the raw value elsewhere."""
    for k in range(raw.shape[0]):
        if tau[k] > 0.0 and np.isfinite(prev[k]) and np.isfinite(raw[k]):
            out[k] = prev[k] + (1.0 - np.exp(-dt / tau[k])) * (raw[k] - prev[k])
        else:
            out[k] = raw[k]
