"""Probes: pressure at a point, water level at a plan position, force on a building face.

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

**Fluid-side reading.** A pressure probe on a wall or obstacle face has ``normal`` (unit,
out of the solid into the water; the nearshore stage takes it from the nearest face of the
scene geometry within one spacing, :func:`wall_normal_at`, or the spec gives it). Beside the
face value at x it reports the same clamped fit at x + n dx/2, half a spacing into the
water (the centre of the first fluid layer on the initial lattice): the wall value is an
extrapolation to the face, the fluid-side one an interpolation among the fluid
(``pressure_fluid_side``; NaN for a probe without a normal).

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

**Force on a building face**: ``particles.face`` indexes ``particles.faces``; a face's tag
covers the outer (or inner) half of the wall thickness, several layers for a thick wall,
so only its wet layer counts: the plane ``r . n = s`` with s the largest ``r_j . n`` over
the tagged particles (n the face's normal, pointing out of the wall into the water), and
in it every wall particle of the same building within dx/2 of the plane and within one
dx of the tagged particles' extent. The last clause matters at the face's edges: the
tagging gives each edge particle to one face only (the nearest plane), so the tagged
layer alone misses one row per shared edge (a 0.8 m x 0.7 m face at dx = 0.05 m read
19 % low); an edge particle stands for dx^2 of both faces it bounds. Each wet-layer
particle stands for ``area_per_particle`` of the face (dx^2; dx per unit width in
2D), and::

    F_n = sum_j p_load,j A_j             (scalar, positive when the water pushes on the face)
    F   = - sum_j p_load,j A_j n         (vector on the building; n the face's outward normal)

with p_load the wall particle's load pressure (``Particles.load_pressure``: the fluid's
pressure carried to the wall surface r_w + n dx/2, >= 0; pressure.wall_extrapolate), not
the wall particle's own p_w: p_w is the value the fluid's pressure gradient needs, which
at an impact is up to 12x the fluid's pressure beside it (issue 15; a 2D column onto a
building: the impulse of sum p_w A is 1.54x the fluid's momentum loss, of sum p_load A
1.04x).

**The same force from the fluid side** (``force_fluid``): the pair forces of the fluid on
the face's wall particles, the momentum the fluid loses to that face, from the corrector's
own pair terms (:mod:`nearshore.wallforce`, which defines the wall particles and the fluid
of a face: the wet layer's plane, every layer behind it within the extent and the ground
under the face's foot; the fluid in front), evaluated on the state after the step (positions, pressures, masses, the step's
free-surface flags from its density, the solver's lattice moment M)::

    F_fluid,n = - n . sum_(j in face) sum_(fluid i) (m_i / rho0) V_j c_ij grad_i W_ij / M

positive when the water pushes on the face. No clipping: it is what the fluid feels,
suction included. Without a solver (``sample(..., solver=None)``) the EISPH defaults
stand in for its forms and M is computed from dim, dx and h.

A spec's ``face`` is the side (``"west"``) or the full face name (``"B1.west.outer"``);
a side selects the outer face(s) of that side when the building has outer and inner ones.

``sample(particles, time, comm, solver)`` appends one row to preallocated arrays that double
when full; ``write(path)`` writes ``probes.nc``: ``water_level(time, probe)``,
``pressure(time, probe)`` (NaN for water-level probes), ``pressure_fluid_side``,
``pressure_unfiltered``, ``pressure_shepard``, ``pressure_support_min``/``_max``
(time, probe),
``force(time, face)``, ``force_vector(time, face, component)``, ``force_fluid(time, face)``,
``force_fluid_vector(time, face, component)``, ``probe_normal(probe, component)``,
``bandwidth_hz(probe)``, string coordinates ``probe`` and ``face``.

**Where a probe may stand** (:func:`check_probe_sites`, run by the scene check before
anything runs): a pressure probe inside the domain and not inside a solid (an obstacle, a
building's walls or roof -- its openings are open --, an inner wall, below the terrain);
on a solid's face is allowed (that is where a wall sensor sits). A water-level probe's plan
position inside the domain. A refusal names the probe.
"""
from __future__ import annotations

import os
import pathlib

import numpy as np
from numba import njit

from .cf import INSTITUTION as _INSTITUTION
from .cf import TIME_ATTRS as _TIME_ATTRS
from .cf import history as _history

KINDS = ("pressure", "water_level", "force")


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


@njit(cache=True, inline="always")
def _along(position, j, normals, f):
    s = 0.0
    for c in range(position.shape[1]):
        s += position[j, c] * normals[f, c]
    return s


@njit(cache=True)
def _face_planes(face, position, n, normals, targets, top):
    """Pass 1: the plane of each face's wet layer, top = max r_j . n_f over its tagged particles."""
    top[:] = -np.inf
    for t in range(targets.shape[0]):
        f = targets[t]
        for j in range(n):
            if face[j] == f:
                top[t] = max(top[t], _along(position, j, normals, f))


@njit(cache=True)
def _face_extents(face, position, n, normals, targets, half_dx, top, lo, hi):
    """Pass 2: the extent [lo, hi] of the tagged particles in that plane."""
    lo[:] = np.inf
    hi[:] = -np.inf
    for t in range(targets.shape[0]):
        f = targets[t]
        for j in range(n):
            if face[j] == f and _along(position, j, normals, f) >= top[t] - half_dx:
                for c in range(position.shape[1]):
                    lo[t, c] = min(lo[t, c], position[j, c])
                    hi[t, c] = max(hi[t, c], position[j, c])


@njit(cache=True)
def _face_pressure_sums(face, position, pressure, n, normals, building_of, targets, half_dx,
                        top, lo, hi, out):
    """Pass 3: out[t] = sum of p_j (the load pressure) over every wall particle of the same building in the
    plane and within one dx of the extent -- the edge rows that the tagging gave to the
    neighbouring face belong to this face too."""
    dim = position.shape[1]
    nf = normals.shape[0]
    reach = 2.0 * half_dx * (1.0 + 1e-6)
    out[:] = 0.0
    for t in range(targets.shape[0]):
        f = targets[t]
        b = building_of[f]
        for j in range(n):
            g = face[j]
            if g < 0 or g >= nf or building_of[g] != b:
                continue
            if abs(_along(position, j, normals, f) - top[t]) > half_dx:
                continue
            inside = True
            for c in range(dim):
                if position[j, c] < lo[t, c] - reach or position[j, c] > hi[t, c] + reach:
                    inside = False
            if inside:
                # max(p, 0): a gauge pressure below the air's is no load (the load
                # pressure is >= 0 already; kept for callers that pass p_w)
                out[t] += max(pressure[j], 0.0)


def _arr(particles, name):
    view = getattr(particles, "view", None)
    if view is not None:
        return view(name)
    return getattr(particles, name)[: particles.n]


def _resolve_faces(spec, faces):
    """Indices into ``faces`` that make up the spec's face."""
    building, face = spec.get("building"), spec.get("face")
    if not building or not face:
        raise ValueError(f"probe '{spec.get('name')}': a force probe needs 'building' and 'face', "
                         f"got building={building!r}, face={face!r}")
    exact = [i for i, f in enumerate(faces) if f.get("name") == face and f.get("building") == building]
    if exact:
        return exact
    side = [i for i, f in enumerate(faces) if f.get("building") == building and f.get("side") == face]
    outer = [i for i in side if str(faces[i].get("name", "")).endswith(".outer")]
    found = outer or side
    if not found:
        known = sorted({f"{f.get('building')}.{f.get('side')}" for f in faces})
        raise ValueError(f"probe '{spec.get('name')}': no face '{face}' on building '{building}'; "
                         f"known faces: {known}")
    return found


class _Reducer:
    """In-place reductions over the ranks of ``comm`` (nothing on one process)."""

    def __init__(self, comm):
        self.comm = comm if comm is not None and comm.size > 1 else None

    def _do(self, arr, name):
        if self.comm is not None and arr.size:
            from .mpi import allreduce_max, allreduce_min, allreduce_sum
            fn = {"sum": allreduce_sum, "max": allreduce_max, "min": allreduce_min}[name]
            arr[...] = np.asarray(fn(arr.ravel(), self.comm)).reshape(arr.shape)

    def sum(self, arr):
        self._do(arr, "sum")

    def max(self, arr):
        self._do(arr, "max")

    def min(self, arr):
        self._do(arr, "min")


class Probes:
    """Point pressure, water level and face-force probes sampled during a run."""

    def __init__(self, specs, particles, spacing, h, support=2.0, level_radius=None,
                 capacity=256):
        if not spacing > 0:
            raise ValueError(f"spacing={spacing}: must be > 0")
        if not h > 0:
            raise ValueError(f"h={h}: must be > 0")
        if not support > 0:
            raise ValueError(f"support={support}: must be > 0 (kernel support radius in units of h)")
        self.dim = int(particles.dim)
        self.spacing = float(spacing)
        self.h = float(h)
        self.support = float(support)
        self.level_radius = float(h if level_radius is None else level_radius)
        if not self.level_radius > 0:
            raise ValueError(f"level_radius={level_radius}: must be > 0")
        faces = list(getattr(particles, "faces", []) or [])
        self.point_names, self.point_kinds, points, level_points = [], [], [], []
        normals, bands = [], []
        self.face_names, self.face_members = [], []
        seen = set()
        for spec in specs:
            spec = dict(spec)
            name = spec.get("name")
            if not isinstance(name, str) or not name:
                raise ValueError(f"probe {spec}: 'name' must be a non-empty string")
            if name in seen:
                raise ValueError(f"probe name '{name}' is used twice")
            seen.add(name)
            kind = spec.get("kind", "pressure")
            if kind not in KINDS:
                raise ValueError(f"probe '{name}': kind={kind!r}; allowed: {list(KINDS)}")
            if kind == "force":
                self.face_names.append(name)
                self.face_members.append(_resolve_faces(spec, faces))
                continue
            at = np.asarray(spec.get("at", ()), dtype=np.float64).ravel()
            want = self.dim if kind == "pressure" else self.dim - 1
            if at.size != want or not np.all(np.isfinite(at)):
                axes = ("x", "y", "z")[: self.dim] if self.dim == 3 else ("x", "z")
                need = list(axes) if kind == "pressure" else list(axes[:-1])
                raise ValueError(f"probe '{name}': at={spec.get('at')!r}; a {kind} probe in "
                                 f"{self.dim}D needs {need}")
            normal = np.full(self.dim, np.nan)
            band = np.nan
            if kind == "pressure":
                if spec.get("normal") is not None:
                    normal = np.asarray(spec["normal"], dtype=np.float64).ravel()
                    norm = float(np.linalg.norm(normal)) if normal.size == self.dim else 0.0
                    if normal.size != self.dim or not np.isfinite(norm) or norm == 0.0:
                        raise ValueError(f"probe '{name}': normal={spec['normal']!r}; a non-zero "
                                         f"vector of {self.dim} numbers (out of the wall into "
                                         "the water)")
                    normal = normal / norm
                if spec.get("bandwidth_hz") is not None:
                    band = float(spec["bandwidth_hz"])
                    if not (np.isfinite(band) and band > 0):
                        raise ValueError(f"probe '{name}': bandwidth_hz={spec['bandwidth_hz']!r}; "
                                         "a sensor bandwidth > 0 (Hz)")
            elif spec.get("normal") is not None or spec.get("bandwidth_hz") is not None:
                raise ValueError(f"probe '{name}': 'normal' and 'bandwidth_hz' belong to "
                                 "pressure probes")
            self.point_names.append(name)
            self.point_kinds.append(kind)
            points.append(at if kind == "pressure" else np.append(at, np.nan))
            level_points.append(at[: self.dim - 1])
            normals.append(normal)
            bands.append(band)
        npt = len(self.point_names)
        self._pressure_idx = np.array([i for i, k in enumerate(self.point_kinds) if k == "pressure"],
                                      dtype=np.int64)
        allpts = np.array(points, dtype=np.float64).reshape(npt, self.dim)
        self.normals = np.array(normals, dtype=np.float64).reshape(npt, self.dim)
        self.bandwidth_hz = np.array(bands, dtype=np.float64).reshape(npt)
        # the fit's points: every pressure probe's own, then the fluid-side ones (x + n dx/2)
        self._side_idx = np.array([i for i in self._pressure_idx if np.all(np.isfinite(self.normals[i]))],
                                  dtype=np.int64)
        side = allpts[self._side_idx] + 0.5 * self.spacing * self.normals[self._side_idx]
        self._points = np.ascontiguousarray(np.vstack([allpts[self._pressure_idx], side])
                                            .reshape(-1, self.dim))
        self._level_points = np.ascontiguousarray(
            np.array(level_points, dtype=np.float64).reshape(npt, self.dim - 1))
        self.positions = allpts          # NaN vertical for water-level probes
        with np.errstate(divide="ignore"):
            self._tau = np.where(np.isfinite(self.bandwidth_hz),
                                 1.0 / (2.0 * np.pi * self.bandwidth_hz), 0.0)
        nf = len(faces)
        self._nfaces_all = nf
        self._area = np.array([float(f.get("area_per_particle", 0.0)) for f in faces], dtype=np.float64)
        self._normal = np.array([np.asarray(f.get("normal", np.zeros(self.dim)), dtype=np.float64)
                                 for f in faces], dtype=np.float64).reshape(nf, self.dim)
        for i in sorted({i for m in self.face_members for i in m}):
            f = faces[i]
            nrm = np.linalg.norm(f.get("normal", np.zeros(self.dim)))
            # inner walls carry a zero normal (loaded from both sides): refused just below
            if abs(nrm - 1.0) > 1e-9 and nrm != 0.0:
                raise ValueError(f"face '{f.get('name')}': normal={f.get('normal')} is not a unit vector")
        # scratch, reused every sample
        for members in self.face_members:
            for i in members:
                if not np.any(self._normal[i]):
                    raise ValueError(f"face '{faces[i].get('name')}' has no normal (an inner wall "
                                     "loaded from both sides): no force probe on it")
        buildings = sorted({str(f.get("building")) for f in faces})
        self._building_of = np.array([buildings.index(str(f.get("building"))) for f in faces],
                                     dtype=np.int64)
        self._targets = np.array(sorted({i for m in self.face_members for i in m}), dtype=np.int64)
        where = {int(f): t for t, f in enumerate(self._targets)}
        self._target_members = [[where[i] for i in m] for m in self.face_members]
        nt = len(self._targets)
        self._face_p = np.zeros(nt)
        self._face_top = np.zeros(nt)
        self._face_lo = np.zeros((nt, self.dim))
        self._face_hi = np.zeros((nt, self.dim))
        self._face_fluid = np.zeros((nt, self.dim))
        self._cells = None
        npp = self._points.shape[0]
        self._p_row = np.zeros(npp)
        self._shep_row = np.zeros(npp)
        self._pmin = np.zeros(npp)
        self._pmax = np.zeros(npp)
        self._mom = np.zeros((npp, self.dim + 1, self.dim + 1))
        self._rhs = np.zeros((npp, self.dim + 1))
        self._top = np.zeros(npt)
        self._lvl_row = np.zeros(npt)
        self.count = 0
        self._alloc(max(1, int(capacity)))

    SERIES = ("time", "pressure", "pressure_fluid_side", "pressure_unfiltered",
              "pressure_fluid_side_unfiltered", "pressure_shepard", "pressure_support_min",
              "pressure_support_max",
              "water_level", "force", "force_vector", "force_fluid", "force_fluid_vector")

    def _alloc(self, cap):
        npt, nfc = len(self.point_names), len(self.face_names)
        old = getattr(self, "time", None)
        new = {
            "time": np.zeros(cap),
            "pressure": np.full((cap, npt), np.nan),
            "pressure_fluid_side": np.full((cap, npt), np.nan),
            "pressure_unfiltered": np.full((cap, npt), np.nan),
            "pressure_fluid_side_unfiltered": np.full((cap, npt), np.nan),
            "pressure_shepard": np.full((cap, npt), np.nan),
            "pressure_support_min": np.full((cap, npt), np.nan),
            "pressure_support_max": np.full((cap, npt), np.nan),
            "water_level": np.full((cap, npt), np.nan),
            "force": np.zeros((cap, nfc)),
            "force_vector": np.zeros((cap, nfc, self.dim)),
            "force_fluid": np.zeros((cap, nfc)),
            "force_fluid_vector": np.zeros((cap, nfc, self.dim)),
        }
        if old is not None:
            for key, arr in new.items():
                arr[: self.count] = getattr(self, key)[: self.count]
        for key, arr in new.items():
            setattr(self, key, arr)

    def __len__(self):
        return len(self.point_names) + len(self.face_names)

    def sample(self, particles, time, comm=None, solver=None, rows=None):
        """Append the probes' values at ``time``.

        With MPI pass ``comm``: each rank gives its own particles (no ghosts) and the
        partial sums are reduced over the ranks (sums, maxima of the levels and face
        planes, the face extents), so every rank gets the values a single process would.
        ``solver`` (an EISPH) gives the fluid-side face force its lattice moment M, kernel,
        gradient and free-surface forms and threshold; ``rows`` (MPI) is the row count
        with the ghosts after the owned ``particles.n``: the fluid-side force reads them as
        neighbours (each pair is counted by its fluid particle's owner).
        """
        if self.count == self.time.shape[0]:
            self._alloc(2 * self.count)
        k = self.count
        self.time[k] = time
        n = int(particles.n)
        red = _Reducer(comm)
        if len(self.point_names):
            _point_partials(_arr(particles, "position"), _arr(particles, "pressure"),
                            _arr(particles, "mass"), _arr(particles, "density"),
                            _arr(particles, "kind"), n, self._points, self.h, self.support,
                            self._level_points, self.level_radius, 0.5 * self.spacing,
                            self._mom, self._rhs, self._top, self._pmin, self._pmax)
            red.sum(self._mom)
            red.sum(self._rhs)
            red.max(self._top)
            red.min(self._pmin)
            red.max(self._pmax)
            _point_finish(self._mom, self._rhs, self._top, self._pmin, self._pmax,
                          self._p_row, self._lvl_row, self._shep_row)
            npr = len(self._pressure_idx)
            dry = ~np.isfinite(self._pmin)
            self.pressure_unfiltered[k, self._pressure_idx] = self._p_row[:npr]
            self.pressure_fluid_side_unfiltered[k, self._side_idx] = self._p_row[npr:]
            self.pressure_shepard[k, self._pressure_idx] = self._shep_row[:npr]
            self.pressure_support_min[k, self._pressure_idx] = np.where(dry[:npr], np.nan, self._pmin[:npr])
            self.pressure_support_max[k, self._pressure_idx] = np.where(dry[:npr], np.nan, self._pmax[:npr])
            for raw, out in (("pressure_unfiltered", "pressure"),
                             ("pressure_fluid_side_unfiltered", "pressure_fluid_side")):
                now = getattr(self, raw)[k]
                if k == 0:
                    getattr(self, out)[k] = now
                else:
                    _low_pass(getattr(self, out)[k - 1], now, float(time - self.time[k - 1]),
                              self._tau, getattr(self, out)[k])
            self.water_level[k] = self._lvl_row
        if self.face_names:
            face, pos = _arr(particles, "face"), _arr(particles, "position")
            half = 0.5 * self.spacing
            _face_planes(face, pos, n, self._normal, self._targets, self._face_top)
            red.max(self._face_top)
            _face_extents(face, pos, n, self._normal, self._targets, half, self._face_top,
                          self._face_lo, self._face_hi)
            red.min(self._face_lo)
            red.max(self._face_hi)
            _face_pressure_sums(face, pos, _arr(particles, "load_pressure"), n, self._normal,
                                self._building_of, self._targets, half, self._face_top,
                                self._face_lo, self._face_hi, self._face_p)
            red.sum(self._face_p)
            pa = self._face_p * self._area[self._targets]       # sum_j p_j A_j per face
            nrm = self._normal[self._targets]
            self._fluid_forces(particles, n, n if rows is None else int(rows), solver)
            red.sum(self._face_fluid)
            ff_n = -(self._face_fluid * nrm).sum(axis=1)        # pushes along -n: > 0
            for i, members in enumerate(self._target_members):
                self.force[k, i] = pa[members].sum()
                self.force_vector[k, i] = -(pa[members, None] * nrm[members]).sum(axis=0)
                self.force_fluid[k, i] = ff_n[members].sum()
                self.force_fluid_vector[k, i] = self._face_fluid[members].sum(axis=0)
        self.count += 1

    def _fluid_forces(self, particles, n_owned, rows, solver):
        """self._face_fluid[t] = this rank's share of the fluid's force on target t's walls
        (nearshore.wallforce) on the particles' state after the step."""
        from .kernels import kernel_id
        from .neighbours import CellList
        from .wallforce import (GROUND, face_fluid_forces, free_flags,
                                lattice_gradient_moment, solver_forms)
        dim = self.dim
        pos = particles.position[:rows]
        kind = particles.kind[:rows]
        dens = particles.density[:rows]
        face = particles.face[:rows]
        form, free_form, code, thr = solver_forms(solver)
        rho0 = float(getattr(solver.prm, "rho0", 1000.0)) if solver is not None else \
            float(getattr(particles, "rho0", 1000.0))
        if solver is not None:
            inv_m, kid, h = 1.0 / solver.lattice_m, solver.kid, solver.h
        else:
            if not hasattr(self, "_inv_m"):
                self._inv_m = 1.0 / lattice_gradient_moment(dim, self.spacing, self.h)
            inv_m, kid, h = self._inv_m, kernel_id("wendland"), self.h
        free = np.zeros(rows, dtype=np.int8)
        free_flags(kind, dens, rows, thr * rho0, code, free)
        if self._cells is None:
            self._cells = CellList(dim, h)      # cells of edge 2h / 2, two either side
        cl = self._cells
        cl.build(pos, rows)
        nf = self._nfaces_all
        group = np.where((face >= 0) & (face < nf),
                         self._building_of[np.clip(face, 0, max(nf - 1, 0))] if nf else -1,
                         GROUND).astype(np.int64)
        tgroup = self._building_of[self._targets]
        face_fluid_forces(pos, particles.pressure[:rows], particles.mass[:rows], dens, kind, free,
                          n_owned, dim, cl.lo, cl.inv_cs, cl.nc, 2, cl.cell_start, cl.sorted_idx,
                          h, kid, rho0, inv_m, form, free_form, group, tgroup,
                          np.ascontiguousarray(self._normal[self._targets]), self._face_top,
                          self._face_lo, self._face_hi, 0.5 * self.spacing, self.spacing,
                          self._face_fluid)

    def state(self):
        c = self.count
        return {"count": c, **{key: getattr(self, key)[:c].copy() for key in self.SERIES}}

    def load_state(self, state):
        c = int(state["count"])
        self.count = 0
        self._alloc(max(1, c, self.time.shape[0]))
        for key in self.SERIES:
            if key in state:        # a checkpoint of an older version lacks the new series
                getattr(self, key)[:c] = np.asarray(state[key])
        self.count = c

    def to_dataset(self):
        import xarray as xr
        c = self.count
        comps = ["x", "y", "z"] if self.dim == 3 else ["x", "z"]
        unit_f = "N" if self.dim == 3 else "N m-1"
        tp = ("time", "probe")
        ds = xr.Dataset(
            {
                "water_level": (tp, self.water_level[:c],
                                {"units": "m", "long_name": "water level (top of the highest "
                                 "fluid particle within level_radius); NaN when dry"}),
                "pressure": (tp, self.pressure[:c],
                             {"units": "Pa", "long_name": "gauge pressure at the probe: linear "
                              "MLS fit over the fluid clamped to its particles' range, low-passed "
                              "where bandwidth_hz is set; NaN for water-level probes"}),
                "pressure_fluid_side": (tp, self.pressure_fluid_side[:c],
                                        {"units": "Pa", "long_name": "the same half a spacing into "
                                         "the water along probe_normal; NaN without a normal"}),
                "pressure_unfiltered": (tp, self.pressure_unfiltered[:c],
                                        {"units": "Pa", "long_name": "pressure before the sensor's "
                                         "low-pass"}),
                "pressure_fluid_side_unfiltered": (tp, self.pressure_fluid_side_unfiltered[:c],
                                                   {"units": "Pa", "long_name": "pressure_fluid_side "
                                                    "before the sensor's low-pass"}),
                "pressure_shepard": (tp, self.pressure_shepard[:c],
                                     {"units": "Pa", "long_name": "Shepard's kernel average at the "
                                      "probe (unfiltered; for comparison)"}),
                "pressure_support_min": (tp, self.pressure_support_min[:c],
                                         {"units": "Pa", "long_name": "smallest fluid pressure in "
                                          "the probe's kernel support (NaN when dry)"}),
                "pressure_support_max": (tp, self.pressure_support_max[:c],
                                         {"units": "Pa", "long_name": "largest fluid pressure in "
                                          "the probe's kernel support (NaN when dry)"}),
                "force": (("time", "face"), self.force[:c],
                          {"units": unit_f,
                           "long_name": "normal force of the water on the face, sum p_load A "
                           "(wall particles' load pressure)"}),
                "force_vector": (("time", "face", "component"), self.force_vector[:c],
                                 {"units": unit_f,
                                  "long_name": "force vector on the building, -sum p A n"}),
                "force_fluid": (("time", "face"), self.force_fluid[:c],
                                {"units": unit_f, "long_name": "normal force on the face from the "
                                 "fluid side: the pair forces of the fluid on its wall particles"}),
                "force_fluid_vector": (("time", "face", "component"), self.force_fluid_vector[:c],
                                       {"units": unit_f, "long_name": "force vector of the fluid "
                                        "on the face's wall particles"}),
                "probe_kind": (("probe",), np.array(self.point_kinds, dtype=object)),
                "probe_position": (("probe", "component"), self.positions,
                                   {"units": "m", "long_name": "probe point (vertical NaN for "
                                    "water-level probes)"}),
                "probe_normal": (("probe", "component"), self.normals,
                                 {"units": "1", "long_name": "wall normal into the water of a "
                                  "probe on a face (NaN otherwise)"}),
                "bandwidth_hz": (("probe",), self.bandwidth_hz,
                                 {"units": "Hz", "long_name": "sensor bandwidth of the first-order "
                                  "low-pass (NaN: unfiltered)"}),
            },
            coords={"time": ("time", self.time[:c], _TIME_ATTRS),
                    "probe": ("probe", np.array(self.point_names, dtype=object),
                              {"long_name": "probe name", "cf_role": "timeseries_id"}),
                    "face": ("face", np.array(self.face_names, dtype=object),
                             {"long_name": "building face"}),
                    "component": ("component", np.array(comps, dtype=object),
                                  {"long_name": "vector component"})},
            attrs={"Conventions": "CF-1.11", "title": "sojo nearshore probes",
                   "source": "sojo nearshore EISPH model", "institution": _INSTITUTION,
                   "history": _history(), "kernel_support": self.support * self.h,
                   "level_radius": self.level_radius, "spacing": self.spacing},
        )
        ds["time"].encoding["_FillValue"] = None     # CF 2.5.1: none on a coordinate
        return ds

    def write(self, path):
        """Write ``probes.nc`` atomically (``.part`` then :func:`os.replace`)."""
        path = pathlib.Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        part = path.with_name(path.name + ".part")
        self.to_dataset().to_netcdf(part, engine="netcdf4")
        os.replace(part, path)
        return path

