"""Probes: pressure at a point, water level at a plan position, force on a building face.

Symbols: r_j particle position, p_j pressure, m_j mass, rho_j density, V_j = m_j / rho_j
particle volume, W(r, h) the smoothing kernel with support radius ``support * h``,
dx the particle spacing (diameter). Only fluid particles (kind 0) are sampled for the
point probes; buffers are boundary conditions, walls are sampled by the force probes.

**Pressure at a point x** (Shepard-normalised SPH interpolation with a linear correction)::

    p_S(x) = sum_j p_j w_j / sum_j w_j,        w_j = V_j W(|x - r_j|, h)

over fluid particles within the support. The plain SPH sum (without the denominator)
assumes the kernel support is full of particles; a gauge sits on a wall or near the
free surface, where part of the support holds no fluid, and the plain sum then reads low
by the missing fraction (up to one half at a wall). Dividing by the kernel sum makes the
interpolation exact for a constant field whatever the truncation. For a linear field
(hydrostatic pressure) Shepard's value is still off by one gradient times the shift of
the neighbours' weighted centroid from x -- O(h) where the support is truncated:
measured 1.3 % of rho g (H - z) half a spacing above a bed. So the reading is the
first-order (moving-least-squares) fit ``p(x) = c_0`` with ``c`` minimising
``sum_j w_j (p_j - c_0 - c_1 . (r_j - x)/h)^2``, which reproduces linear fields
exactly, truncated or not; its zeroth row is Shepard's sum. Where the neighbours are too
few or nearly coplanar for the fit (a pivot of the moment matrix below 1e-3 of the
kernel sum: a single layer near the surface) the reading falls back to Shepard's p_S.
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

    F_n = sum_j p_j+ A_j             (scalar, positive when the water pushes on the face)
    F   = - sum_j p_j+ A_j n         (vector on the building; n the face's outward normal)

with p+ = max(p, 0): side-wall particles above the waterline hold the negative mirror
pressure that keeps the free surface in place (nearshore.eisph), not a suction on the wall.

A spec's ``face`` is the side (``"west"``) or the full face name (``"B1.west.outer"``);
a side selects the outer face(s) of that side when the building has outer and inner ones.

``sample(particles, time)`` appends one row to preallocated arrays that double when
full; ``write(path)`` writes ``probes.nc``: ``water_level(time, probe)``,
``pressure(time, probe)`` (NaN for water-level probes), ``force(time, face)``,
``force_vector(time, face, component)``, string coordinates ``probe`` and ``face``.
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
                    level_points, level_radius, half_dx, mom, rhs, top):
    """This rank's share of the point probes' sums. One pass over the particles; probes
    are few, so every particle checks each probe.

    Per pressure probe the weighted moments M = sum_j w_j b_j b_j^T and
    f = sum_j w_j p_j b_j, with b_j = [1, (r_j - x)/h] and w_j = V_j W_j; per level
    probe the highest top z_j + dx/2 (-inf when none).
    """
    dim = position.shape[1]
    npts = points.shape[0]
    nlev = level_points.shape[0]
    m = dim + 1
    mom[:] = 0.0
    rhs[:] = 0.0
    top[:] = -np.inf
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
                b[0] = 1.0
                for c in range(dim):
                    b[c + 1] = (position[j, c] - points[k, c]) / h
                for r in range(m):
                    rhs[k, r] += w * pressure[j] * b[r]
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
def _point_finish(mom, rhs, top, out_pressure, out_level):
    """M c = f gives the linear fit, p(x) = c_0; Shepard's value f_0 / M_00 where the fit
    is ill-posed; 0 where dry. Level: the top, NaN where dry."""
    npts, m = rhs.shape
    a = np.zeros((m, m))
    f = np.zeros(m)
    for k in range(npts):
        m00 = mom[k, 0, 0]
        if m00 <= 0.0:
            out_pressure[k] = 0.0
            continue
        for r in range(m):
            f[r] = rhs[k, r]
            for c in range(m):
                a[r, c] = mom[k, r, c]
        # a pivot below 1e-3 M_00 means the neighbours nearly lie on a line/plane:
        # the fit would extrapolate wildly, Shepard is the safe reading
        if _solve_small(a, f, 1e-3 * m00):
            out_pressure[k] = f[0]
        else:
            out_pressure[k] = rhs[k, 0] / m00
    for k in range(top.shape[0]):
        out_level[k] = top[k] if top[k] > -np.inf else np.nan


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
    """Pass 3: out[t] = sum of p_j over every wall particle of the same building in the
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
                # max(p, 0): side-wall particles above the waterline carry the negative
                # mirror pressure that holds the free surface (eisph.side_wall_mirror); it is
                # a numerical device, not a suction on the wall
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
            self.point_names.append(name)
            self.point_kinds.append(kind)
            points.append(at if kind == "pressure" else np.append(at, np.nan))
            level_points.append(at[: self.dim - 1])
        npt = len(self.point_names)
        self._pressure_idx = np.array([i for i, k in enumerate(self.point_kinds) if k == "pressure"],
                                      dtype=np.int64)
        allpts = np.array(points, dtype=np.float64).reshape(npt, self.dim)
        self._points = np.ascontiguousarray(allpts[self._pressure_idx])
        self._level_points = np.ascontiguousarray(
            np.array(level_points, dtype=np.float64).reshape(npt, self.dim - 1))
        self.positions = allpts          # NaN vertical for water-level probes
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
        self._p_row = np.zeros(len(self._pressure_idx))
        self._mom = np.zeros((len(self._pressure_idx), self.dim + 1, self.dim + 1))
        self._rhs = np.zeros((len(self._pressure_idx), self.dim + 1))
        self._top = np.zeros(npt)
        self._lvl_row = np.zeros(npt)
        self.count = 0
        self._alloc(max(1, int(capacity)))

    def _alloc(self, cap):
        npt, nfc = len(self.point_names), len(self.face_names)
        old = getattr(self, "time", None)
        new = {
            "time": np.zeros(cap),
            "pressure": np.full((cap, npt), np.nan),
            "water_level": np.full((cap, npt), np.nan),
            "force": np.zeros((cap, nfc)),
            "force_vector": np.zeros((cap, nfc, self.dim)),
        }
        if old is not None:
            for key, arr in new.items():
                arr[: self.count] = getattr(self, key)[: self.count]
        for key, arr in new.items():
            setattr(self, key, arr)

    def __len__(self):
        return len(self.point_names) + len(self.face_names)

    def sample(self, particles, time, comm=None):
        """Append the probes' values at ``time``.

        With MPI pass ``comm``: each rank gives its own particles (no ghosts) and the
        partial sums are reduced over the ranks (sums, maxima of the levels and face
        planes, the face extents), so every rank gets the values a single process would.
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
                            self._mom, self._rhs, self._top)
            red.sum(self._mom)
            red.sum(self._rhs)
            red.max(self._top)
            _point_finish(self._mom, self._rhs, self._top, self._p_row, self._lvl_row)
            self.pressure[k, self._pressure_idx] = self._p_row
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
            _face_pressure_sums(face, pos, _arr(particles, "pressure"), n, self._normal,
                                self._building_of, self._targets, half, self._face_top,
                                self._face_lo, self._face_hi, self._face_p)
            red.sum(self._face_p)
            pa = self._face_p * self._area[self._targets]       # sum_j p_j A_j per face
            nrm = self._normal[self._targets]
            for i, members in enumerate(self._target_members):
                self.force[k, i] = pa[members].sum()
                self.force_vector[k, i] = -(pa[members, None] * nrm[members]).sum(axis=0)
        self.count += 1

    def state(self):
        c = self.count
        return {"count": c, "time": self.time[:c].copy(), "pressure": self.pressure[:c].copy(),
                "water_level": self.water_level[:c].copy(), "force": self.force[:c].copy(),
                "force_vector": self.force_vector[:c].copy()}

    def load_state(self, state):
        c = int(state["count"])
        self.count = 0
        self._alloc(max(1, c, self.time.shape[0]))
        for key in ("time", "pressure", "water_level", "force", "force_vector"):
            getattr(self, key)[:c] = np.asarray(state[key])
        self.count = c

    def to_dataset(self):
        import xarray as xr
        c = self.count
        comps = ["x", "y", "z"] if self.dim == 3 else ["x", "z"]
        ds = xr.Dataset(
            {
                "water_level": (("time", "probe"), self.water_level[:c],
                                {"units": "m", "long_name": "water level (top of the highest "
                                 "fluid particle within level_radius); NaN when dry"}),
                "pressure": (("time", "probe"), self.pressure[:c],
                             {"units": "Pa", "long_name": "Shepard-interpolated gauge pressure; "
                              "NaN for water-level probes"}),
                "force": (("time", "face"), self.force[:c],
                          {"units": "N" if self.dim == 3 else "N m-1",
                           "long_name": "normal force of the water on the face, sum p A"}),
                "force_vector": (("time", "face", "component"), self.force_vector[:c],
                                 {"units": "N" if self.dim == 3 else "N m-1",
                                  "long_name": "force vector on the building, -sum p A n"}),
                "probe_kind": (("probe",), np.array(self.point_kinds, dtype=object)),
                "probe_position": (("probe", "component"), self.positions,
                                   {"units": "m", "long_name": "probe point (vertical NaN for "
                                    "water-level probes)"}),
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
