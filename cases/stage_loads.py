"""The loads stage: wall pressures of the SPH run become quasi-static loads on each building
face, and scikit-fem computes the building's response (DESIGN.md §3: loads.nc, structure.vtu).

Definitions used (and written into loads.nc's attributes):
- force history of a face: F(t) = sum over the face's wall particles of p_j A_j (the force
  probes of nearshore.probes, sampled every step);
- quasi-static load of a face: the maximum of F(t) after the running-median filter of
  coupling.loads.quasi_static_load, which removes every spike shorter than
  `loads.spike_duration` (s); the raw peak is kept beside it;
- the pressure field given to the FEM model: each wall particle's own pressure history,
  median-filtered the same way, taken at t*, the time when the building's filtered total
  load sum_faces |F| peaks. So the structure sees one consistent, quasi-static snapshot;
- FEMA P-646 estimates from the SPH run's own depth and velocity in front of the building
  (the band one building-width long and 3 spacings deep on its seaward, +x side).
"""
from __future__ import annotations

import math
import pathlib
import time

import numpy as np

from .scene import Scene


class WallPressureRecorder:
    """on_step callback: pressures of the named buildings' wall particles (by id), every k steps.

    Made from the full particle set (before a distributed run scatters it), so ``ids``,
    ``position`` and ``face`` list every recorded wall particle on every rank. In a
    distributed run (the solver has a ``halo``) each rank records only the wall particles it
    owns, as (row in ``ids``, p) per step -- a wall particle's owner changes when the
    balancer moves a boundary -- and :meth:`gather` assembles on rank 0 the (steps, walls)
    table a single process records: every wall particle is owned by exactly one rank at
    every step, so the sum over the ranks of the tables, zero where a rank does not own
    the particle, is that table exactly (x + 0 = x)."""

    GATHER_CHUNK = 1 << 22          # table entries per reduction (16 MiB of float32)

    def __init__(self, particles, buildings: list[str], every: int = 1):
        self.every = max(int(every), 1)
        faces = particles.faces
        self.face_ids = np.array([i for i, f in enumerate(faces) if f["building"] in buildings],
                                 dtype=np.int32)
        n = particles.n_owned
        sel = np.isin(particles.face[:n], self.face_ids)
        order = np.argsort(particles.id[:n][sel])
        self.ids = particles.id[:n][sel][order].copy()
        self.position = particles.position[:n][sel][order].copy()
        self.face = particles.face[:n][sel][order].copy()
        self.t: list[float] = []
        self.p: list[np.ndarray] = []
        self.rows: list[np.ndarray] | None = None    # distributed: rows of self.ids per step
        self.calls = 0

    def __call__(self, t, particles, solver):
        self.calls += 1
        if (self.calls - 1) % self.every:
            return
        halo = getattr(solver, "halo", None)
        n = particles.n_owned           # owned rows only; the ghosts after them are copies
        sel = np.isin(particles.face[:n], self.face_ids)
        ids = particles.id[:n][sel]
        order = np.argsort(ids)
        self.t.append(t)
        # max(p, 0): the negative mirror pressure of side-wall particles above the waterline
        # holds the fluid's free surface (nearshore.eisph); it is not a load on the wall
        p = np.maximum(particles.pressure[:n][sel][order], 0.0).astype(np.float32)
        if halo is not None and halo.comm.size > 1:
            if self.rows is None:
                self.rows = []
            rows = np.searchsorted(self.ids, ids[order])
            if rows.size and (rows[-1] >= self.ids.size or
                              not np.array_equal(self.ids[rows], ids[order])):
                raise RuntimeError("WallPressureRecorder: a wall particle of a loaded building "
                                   "that was not there at the start")
            self.rows.append(rows.astype(np.int32))
        self.p.append(p)

    def gather(self, comm) -> None:
        """Distributed run: make rank 0's ``p`` the full (steps, walls) table (one ``Reduce``
        per chunk of steps; a check that each wall particle was recorded once per step).
        Collective: every rank calls it; the other ranks' tables are dropped."""
        if comm is None or comm.size == 1 or self.rows is None:
            return
        from mpi4py import MPI
        nw, ns = self.ids.size, len(self.t)
        per = max(1, self.GATHER_CHUNK // max(nw, 1))
        table = np.zeros((ns, nw), dtype=np.float32) if comm.rank == 0 else None
        seen = np.array([r.size for r in self.rows], dtype=np.int64)
        total = np.zeros_like(seen) if comm.rank == 0 else None
        comm.Reduce(seen, total, op=MPI.SUM, root=0)
        for k0 in range(0, ns, per):
            k1 = min(ns, k0 + per)
            part = np.zeros((k1 - k0, nw), dtype=np.float32)
            for k in range(k0, k1):
                part[k - k0, self.rows[k]] = self.p[k]
            comm.Reduce(part, table[k0:k1] if comm.rank == 0 else None, op=MPI.SUM, root=0)
        if comm.rank == 0:
            if not np.all(total == nw):
                bad = int(np.flatnonzero(total != nw)[0])
                raise RuntimeError(f"WallPressureRecorder.gather: step {bad} recorded "
                                   f"{int(total[bad])} wall particles over the ranks, not {nw}")
            self.p = list(table)
        else:
            self.p = []
        self.rows = None

    def state(self):
        return {"t": np.array(self.t), "p": np.array(self.p) if self.p else np.zeros((0, 0)),
                "calls": self.calls}

    def load_state(self, d):
        self.t = list(np.asarray(d["t"]))
        self.p = list(np.asarray(d["p"]))
        self.calls = int(d["calls"])


class FrontFlowMonitor:
    """on_step callback: flow depth h and h u^2 in the band just seaward of each building."""

    def __init__(self, scene: Scene, buildings: list[str]):
        near = scene.nearshore
        self.dp = near.spacing
        self.terrain = near.terrain
        self.boxes = {}
        for b in near.buildings:
            if b.name in buildings:
                lo, hi = np.array(b.min), np.array(b.max)
                self.boxes[b.name] = (hi[0], hi[0] + 3 * near.spacing, lo[1], hi[1])
        self.h_max = {k: 0.0 for k in self.boxes}
        self.hu2_max = {k: 0.0 for k in self.boxes}

    def ground(self, x):
        if self.terrain and "slope" in self.terrain:
            return self.terrain["slope"] * (self.terrain.get("shore_x", 0.0) - x)
        return 0.0

    def __call__(self, t, particles, solver):
        halo = getattr(solver, "halo", None)
        comm = halo.comm if halo is not None and halo.comm.size > 1 else None
        n = particles.n_owned           # owned rows only; the ghosts after them are copies
        pos, vel = particles.position[:n], particles.velocity[:n]
        fluid = particles.kind[:n] == 0
        names = list(self.boxes)
        # per box: top z, sum of u, count (the count's sign is all a max needs to know)
        part = np.zeros((len(names), 3))
        for b, name in enumerate(names):
            x0, x1, y0, y1 = self.boxes[name]
            m = fluid & (pos[:, 0] >= x0) & (pos[:, 0] <= x1) & (pos[:, 1] >= y0) & (pos[:, 1] <= y1)
            k = int(np.count_nonzero(m))
            if comm is None:
                part[b] = (pos[m, 2].max(), np.mean(vel[m, 0]), k) if k else (-np.inf, 0.0, 0)
            else:
                part[b] = (pos[m, 2].max() if k else -np.inf, vel[m, 0].sum(), k)
        if comm is not None:
            # one Allgather of every rank's partials: the same combination on every rank
            got = np.empty((comm.size,) + part.shape)
            comm.Allgather(np.ascontiguousarray(part), got)
            cnt = got[:, :, 2].sum(axis=0)
            part = np.stack([got[:, :, 0].max(axis=0),
                             got[:, :, 1].sum(axis=0) / np.maximum(cnt, 1.0), cnt], axis=1)
        for b, name in enumerate(names):
            top, u, k = part[b]
            if k == 0:
                continue
            x0, x1 = self.boxes[name][:2]
            zb = self.ground(0.5 * (x0 + x1))
            h = float(top + 0.5 * self.dp - zb)
            u = float(u)
            self.h_max[name] = max(self.h_max[name], h)
            self.hu2_max[name] = max(self.hu2_max[name], h * u * u)


def load_hooks(scene: Scene, particles) -> tuple[list, list[dict]]:
    """The callbacks and extra force probes the nearshore stage needs for the loads stage."""
    names = list(scene.loads.buildings)
    rec = WallPressureRecorder(particles, names, every=1)
    mon = FrontFlowMonitor(scene, names)
    probes = [{"name": f["name"], "kind": "force", "building": f["building"], "face": f["name"]}
              for f in particles.faces if f["building"] in names and f["side"] != "inner_wall"]
    return [rec, mon], probes


def _median_at(t, p, t_star, window):
    """Per particle: the median of p(t) over |t - t*| <= window (the filter at one instant)."""
    m = np.abs(np.asarray(t) - t_star) <= window
    if not m.any():
        m[np.argmin(np.abs(np.asarray(t) - t_star))] = True
    return np.median(np.asarray(p)[m], axis=0)


def _pressure_by_face(building, rec: WallPressureRecorder, pressure, faces_table):
    """pressure_fn(x, y, z) for the FEM model: each query point takes the interpolated
    pressure of the SPH face whose plane it lies on (outer or inner side of each wall)."""
    from coupling.loads import particle_pressure

    lo, hi, w = np.array(building.min), np.array(building.max), building.wall
    planes = []   # (axis, coordinate, interpolator)
    for side, axis, upper in (("west", 0, False), ("east", 0, True), ("south", 1, False),
                              ("north", 1, True), ("roof", 2, True)):
        for half in ("outer", "inner"):
            name = f"{building.name}.{side}.{half}"
            ids = [i for i, f in enumerate(faces_table) if f["name"] == name]
            sel = np.isin(rec.face, ids)
            if not sel.any():
                continue
            coord = (hi[axis] if upper else lo[axis]) + (0.0 if half == "outer" else
                                                         (-w if upper else w))
            planes.append((axis, coord, particle_pressure(rec.position[sel], pressure[sel], k=4,
                                                          max_distance=3 * rec_spacing(rec))))

    def p(x, y, z):
        q = np.stack([np.asarray(x, float), np.asarray(y, float), np.asarray(z, float)])
        dist = np.stack([np.abs(q[a] - c) for a, c, _ in planes])
        which = np.argmin(dist, axis=0)
        out = np.zeros(q.shape[1:])
        for k, (_, _, fn) in enumerate(planes):
            m = which == k
            if m.any():
                out[m] = fn(q[0][m], q[1][m], q[2][m])
        return out

    return p


def rec_spacing(rec: WallPressureRecorder) -> float:
    pts = rec.position
    if len(pts) < 2:
        return 1.0
    from scipy.spatial import cKDTree
    d, _ = cKDTree(pts).query(pts[: min(len(pts), 200)], k=2)
    return float(np.median(d[:, 1]))


def run_loads_stage(scene: Scene, out: pathlib.Path, context: dict, summary: dict,
                    comm=None) -> dict:
    """The loads stage. With ``comm`` of N > 1 ranks every rank calls it: the wall pressures
    recorded per rank are gathered on rank 0 (:meth:`WallPressureRecorder.gather`), which
    alone runs the FEM and writes loads.nc and structure.vtu; the force probes and the
    front-flow maxima are global already (reduced every step). The others return a stub."""
    from coupling.loads import fema_p646_estimates, quasi_static_load, write_loads
    from coupling.structure import building_response

    t0 = time.perf_counter()
    loads = scene.loads
    near_ctx = context["nearshore"]
    res = near_ctx["result"]
    rec, mon = near_ctx["load_hooks"]
    if comm is not None and comm.size > 1:
        rec.gather(comm)
        if comm.rank != 0:
            return {"ran": True, "rank": comm.rank, "note": "FEM on rank 0"}
    probes = res.probes
    ds = probes.to_dataset()
    faces = [f for f in ds["face"].values.tolist()]
    times = ds["time"].values.astype(float)
    force = ds["force"].values                     # (time, face)
    qs, peak = [], []
    filtered = {}
    for k, f in enumerate(faces):
        r = quasi_static_load(times, force[:, k], loads.spike_duration)
        qs.append(r["quasi_static"])
        peak.append(r["raw_peak"])
        filtered[f] = r
    buildings = {b.name: b for b in scene.nearshore.buildings}
    disp_max, vm_max, reactions, per_building, areas = [], [], [], {}, {}
    for bname in loads.buildings:
        b = buildings[bname]
        idx = [k for k, f in enumerate(faces) if f.startswith(bname + ".")]
        total = np.zeros_like(times)
        for k in idx:
            r = filtered[faces[k]]
            total += np.abs(np.interp(times, np.linspace(times[0], times[-1], len(r["filtered"])),
                                      r["filtered"]))
        t_star = float(times[int(np.argmax(total))]) if len(times) else 0.0
        window = filtered[faces[idx[0]]]["window_s"] if idx else loads.spike_duration
        pressure = _median_at(rec.t, rec.p, t_star, window) if rec.p else np.zeros(len(rec.ids))
        pfn = _pressure_by_face(b, rec, np.asarray(pressure, float), res.particles.faces)
        result, face_loads = building_response(
            b.as_dict(), {"E": loads.E, "nu": loads.nu}, pfn, size=loads.mesh_size,
            order=loads.order, vtu=out / "structure.vtu" if bname == loads.buildings[0] else
            out / f"structure_{bname}.vtu", png=out / f"structure_{bname}.png")
        for mesh_face, fl in face_loads.items():
            side, _, inner = mesh_face.partition("_")
            areas[f"{bname}.{side}.{'inner' if inner == 'inner' else 'outer'}"] = fl["area"]
        disp_max.append(result.displacement_max)
        vm_max.append(result.von_mises_max)
        reactions.append(np.asarray(result.reactions_total, float).reshape(-1)[:3])
        width = b.max[1] - b.min[1]
        fema = fema_p646_estimates(mon.h_max[bname], mon.hu2_max[bname], width, Cd=loads.Cd)
        per_building[bname] = {
            "t_star": t_star, "displacement_max_m": result.displacement_max,
            "von_mises_max_pa": result.von_mises_max, "dofs": result.dofs,
            "reaction_n": reactions[-1].tolist(), "applied_n": np.asarray(result.applied).tolist(),
            "h_max_front_m": mon.h_max[bname], "hu2_max_front_m3s2": mon.hu2_max[bname],
            "fema_p646": fema,
            "quasi_static_force_n": {faces[k]: qs[k] for k in idx},
            "raw_peak_force_n": {faces[k]: peak[k] for k in idx}}
    # face-mean pressure = F / A, A the face's area in the FEM mesh (openings excluded)
    area = np.array([areas.get(f, np.nan) for f in faces])
    write_loads(out / "loads.nc", faces, times, force, force / area, np.array(qs), np.array(peak),
        np.array(disp_max), np.array(vm_max), np.array(reactions),
        attrs={"scene": scene.name, "quasi_static_definition":
               f"max of the running-median-filtered force history, spikes shorter than "
               f"{loads.spike_duration} s removed", "buildings": ",".join(loads.buildings)})
    return {"ran": True, "wall_s": time.perf_counter() - t0, "steps": 1,
            "buildings": per_building, "order": loads.order,
            "spike_duration_s": loads.spike_duration}

