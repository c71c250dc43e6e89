"""Probes: pressure at a point, water level at a plan position, force on a building face.

The maths of each reading sits with its numba kernels: the pressure at a point, the
sensor's low-pass and the water level in :mod:`nearshore.probe_points`; the force on a
building face from its wall particles' load pressure, and which faces a spec names, in
:mod:`nearshore.probe_faces`. Here: ``Probes``, which samples them during a run (reduced
over the MPI ranks), the face force from the fluid side, and ``probes.nc``.

**Fluid-side reading.** A pressure probe on a wall or obstacle face has ``normal`` (unit,
out of the solid into the water; the nearshore stage takes it from the nearest face of the
scene geometry within one spacing, :func:`wall_normal_at`, or the spec gives it). Beside the
face value at x it reports the same clamped fit at x + n dx/2, half a spacing into the
water (the centre of the first fluid layer on the initial lattice): the wall value is an
extrapolation to the face, the fluid-side one an interpolation among the fluid
(``pressure_fluid_side``; NaN for a probe without a normal).

**The face force from the fluid side** (``force_fluid``): the pair forces of the fluid on
the face's wall particles, the momentum the fluid loses to that face, from the corrector's
own pair terms (:mod:`nearshore.wallforce`, which defines the wall particles and the fluid
of a face: the wet layer's plane, every layer behind it within the extent and the ground
under the face's foot; the fluid in front), evaluated on the state after the step (positions, pressures, masses, the step's
free-surface flags from its density, the solver's lattice moment M)::

    F_fluid,n = - n . sum_(j in face) sum_(fluid i) (m_i / rho0) V_j c_ij grad_i W_ij / M

positive when the water pushes on the face. No clipping: it is what the fluid feels,
suction included. Without a solver (``sample(..., solver=None)``) the EISPH defaults
stand in for its forms and M is computed from dim, dx and h.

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

from .cf import INSTITUTION as _INSTITUTION
from .cf import TIME_ATTRS as _TIME_ATTRS
from .cf import history as _history
from .probe_faces import _face_extents, _face_planes, _face_pressure_sums, _resolve_faces
from .probe_points import _low_pass, _point_finish, _point_partials

KINDS = ("pressure", "water_level", "force")


def _arr(particles, name):
    view = getattr(particles, "view", None)
    if view is not None:
        return view(name)
    return getattr(particles, name)[: particles.n]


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
        self.fluid_forces_on(particles, n_owned, rows, solver, self._targets, self._face_top,
                             self._face_lo, self._face_hi, self._face_fluid)

    def fluid_forces_on(self, particles, n_owned, rows, solver, targets, top, lo, hi, out,
                        pressure=None, reach=None):
        """out[k] = this rank's share of the fluid's force on the walls of face target k:
        face ``targets[k]`` (an index into the particles' faces) cut to the plane ``top[k]``
        and the extent [lo[k], hi[k]] (nearshore.wallforce.face_fluid_forces; ``reach``
        beyond it, one spacing by default), with ``pressure`` in place of the particles'
        (a diagnostic: benchmarks/face_force_surge.py --strips)."""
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
        p = particles.pressure[:rows] if pressure is None else pressure[:rows]
        face_fluid_forces(pos, p, particles.mass[:rows], dens, kind, free,
                          n_owned, dim, cl.lo, cl.inv_cs, cl.nc, 2, cl.cell_start, cl.sorted_idx,
                          h, kid, rho0, inv_m, form, free_form, group, self._building_of[targets],
                          np.ascontiguousarray(self._normal[targets]), top, lo, hi,
                          0.5 * self.spacing, self.spacing if reach is None else reach, out)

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

