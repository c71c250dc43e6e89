"""The loads stage: wall pressures of the SPH run become quasi-static loads on each building
face, and scikit-fem computes the building's response (DESIGN.md §3: loads.nc, structure.vtu).

Definitions used (and written into loads.nc's attributes):
- force history of a face: F(t) = sum over the face's wall particles of p_j A_j (the force
  probes of nearshore.probes, sampled every step);
- quasi-static load of a face: the maximum of F(t) after the running-median filter of
  coupling.loads.quasi_static_load, which removes every spike shorter than
  `loads.spike_duration` (s); the raw peak is kept beside it;
- which force: `loads.face_force` = "wall" (default: probes.nc `force`, the wall particles'
  sum p+ A) or "fluid" (`force_fluid`, the fluid's pair forces on the face's wall
  particles); loads.nc's attribute `face_force` names it;
- the load given to the FEM model, at t* (when the building's filtered total load
  sum_faces |F| peaks): on each face its filtered force F(t*), spread over the face as its
  wall particles' pressures averaged over the filter window around t* are (a particle
  wetted now and then has a zero median but a mean that says where the load acts); so the
  FEM's applied load is the sum of the quasi-static face forces at t*, and the structure
  sees one consistent, quasi-static snapshot. A building whose faces carry no quasi-static
  load gets no FEM response and the summary says why;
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

    Made from the full particle set (before a distributed run scatters it; or from every
    rank's piece, ``comm``, its recorded walls gathered), so ``ids``,
    ``position`` and ``face`` list every recorded wall particle on every rank. In a
    distributed run (the solver has a ``halo``) each rank records only the wall particles it
    owns, as (row in ``ids``, p) per step -- a wall particle's owner changes when the
    balancer moves a boundary -- and :meth:`gather` assembles on rank 0 the (steps, walls)
    table a single process records: every wall particle is owned by exactly one rank at
    every step, so the sum over the ranks of the tables, zero where a rank does not own
    the particle, is that table exactly (x + 0 = x)."""

    GATHER_CHUNK = 1 << 22          # table entries per reduction (16 MiB of float32)

    def __init__(self, particles, buildings: list[str], every: int = 1, comm=None):
        """``comm``: ``particles`` is this rank's piece of a set built piece by piece
        (``nearshore.setup.build_particles_on_ranks``; collective): the recorded walls of
        every rank are gathered, so ``ids``, ``position`` and ``face`` are the whole set's."""
        self.every = max(int(every), 1)
        faces = particles.faces
        self.face_ids = np.array([i for i, f in enumerate(faces) if f["building"] in buildings],
                                 dtype=np.int32)
        n = particles.n_owned
        sel = np.isin(particles.face[:n], self.face_ids)
        ids = particles.id[:n][sel]
        position = particles.position[:n][sel]
        face = particles.face[:n][sel]
        if comm is not None and comm.size > 1:
            from nearshore.exchange import allgather_rows
            ids = allgather_rows(comm, np.ascontiguousarray(ids))
            position = allgather_rows(comm, np.ascontiguousarray(position))
            face = allgather_rows(comm, np.ascontiguousarray(face))
        order = np.argsort(ids)
        self.ids = ids[order].copy()
        self.position = position[order].copy()
        self.face = face[order].copy()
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
        # the load pressure (Particles.load_pressure: the fluid's pressure carried to the wall
        # surface), not the wall particle's own p_w: p_w is the value the fluid's gradient
        # needs and carries up to 12x the fluid's pressure at an impact (issue 15)
        p = particles.load_pressure[:n][sel][order].astype(np.float32)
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

    # checkpointed with the nearshore run, per rank: its times, its pressures per step (a
    # distributed rank's steps hold only the walls it owned then, so they are stored flat
    # with their lengths) and, distributed, the rows of ``ids`` they belong to
    def state(self):
        lengths = np.array([len(p) for p in self.p], dtype=np.int64)
        d = {"t": np.asarray(self.t, dtype=np.float64), "p_lengths": lengths,
             "p": np.concatenate(self.p).astype(np.float32) if self.p else np.zeros(0, np.float32),
             "calls": int(self.calls), "distributed": self.rows is not None}
        if self.rows is not None:
            d["rows"] = np.concatenate(self.rows).astype(np.int32) if self.rows \
                else np.zeros(0, np.int32)
        return d

    def load_state(self, d):
        self.t = [float(v) for v in np.asarray(d["t"], dtype=np.float64)]
        self.calls = int(d["calls"])
        flat = np.asarray(d["p"])
        if "p_lengths" not in d:            # the (steps, walls) table of one process
            self.p = [np.asarray(r, np.float32).copy() for r in flat]
            self.rows = None
            return
        cut = np.cumsum(np.asarray(d["p_lengths"], dtype=np.int64))
        if len(cut) != len(self.t) or (len(cut) and cut[-1] != flat.size):
            raise ValueError(f"wall pressure record: {len(self.t)} times, {len(cut)} steps of "
                             f"pressures and {flat.size} values do not fit together")
        self.p = [a.astype(np.float32).copy() for a in np.split(flat, cut[:-1])] if len(cut) else []
        if d.get("distributed"):
            rows = np.asarray(d["rows"], dtype=np.int32)
            self.rows = [a.copy() for a in np.split(rows, cut[:-1])] if len(cut) else []
        else:
            self.rows = None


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

    # checkpointed with the nearshore run (the maxima are global: the same on every rank)
    def state(self):
        names = list(self.boxes)
        return {"names": names, "h_max": np.array([self.h_max[k] for k in names], float),
                "hu2_max": np.array([self.hu2_max[k] for k in names], float)}

    def load_state(self, d):
        names = [str(k) for k in d["names"]]
        if names != list(self.boxes):
            raise ValueError(f"front-flow monitor state: buildings {names}, this scene loads "
                             f"{list(self.boxes)}")
        self.h_max = {k: float(v) for k, v in zip(names, np.asarray(d["h_max"], float))}
        self.hu2_max = {k: float(v) for k, v in zip(names, np.asarray(d["hu2_max"], float))}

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


def load_hooks(scene: Scene, particles, comm=None) -> tuple[list, list[dict]]:
    """The callbacks and extra force probes the nearshore stage needs for the loads stage
    (``comm``: ``particles`` is this rank's piece, ``WallPressureRecorder``)."""
    names = list(scene.loads.buildings)
    rec = WallPressureRecorder(particles, names, every=1, comm=comm)
    mon = FrontFlowMonitor(scene, names)
    probes = [{"name": f["name"], "kind": "force", "building": f["building"], "face": f["name"]}
              for f in particles.faces if f["building"] in names and f["side"] != "inner_wall"]
    return [rec, mon], probes


_SIDE_AXIS = {"west": (0, -1.0), "east": (0, 1.0), "south": (1, -1.0), "north": (1, 1.0),
              "roof": (2, 1.0)}


def mesh_face_of(sph_face: str) -> str | None:
    """The FEM mesh boundary (coupling.structure.building_mesh) of an SPH face
    "B1.east.outer" -> "east", "B1.east.inner" -> "east_inner", "B1.roof.inner" ->
    "roof_inner"; None for a face the mesh has not (an inner wall's)."""
    parts = sph_face.split(".")
    if len(parts) < 3 or parts[-2] not in _SIDE_AXIS:
        return None
    side, half = parts[-2], parts[-1]
    return side if half == "outer" else f"{side}_inner"


def face_normal(sph_face: str) -> np.ndarray:
    """Unit normal of an SPH face, out of the wall into the water that loads it."""
    side, half = sph_face.split(".")[-2:]
    axis, sign = _SIDE_AXIS[side]
    n = np.zeros(3)
    n[axis] = sign if half == "outer" else -sign
    return n


def _window_mean(t, p, t_star, half):
    """Per wall particle: the mean of p+(t) over |t - t*| <= half (the filter window around
    t*). The mean, not the median: a particle wetted in only some of the window's samples
    has a zero median though it carries load in them (issue 15: the plant's main building
    got [0, 0, 0] that way); the face's median is then carried by the face force, and the
    particles' means give only where on the face it acts."""
    t = np.asarray(t)
    m = np.abs(t - t_star) <= half * (1.0 + 1e-9)
    if not m.any():
        m[np.argmin(np.abs(t - t_star))] = True
    return np.asarray(p)[m].mean(axis=0)


def face_pressures(building, rec: WallPressureRecorder, shape, faces_table, targets: dict,
                   mesh, order: int) -> tuple[dict, dict]:
    """The FEM's pressure on each mesh face: the face's quasi-static force at t* spread by the
    particles' filtered pressure distribution,

        p_k(x) = F_k(t*) s_k(x) / int_k s_k dA,

    s_k the inverse-distance interpolation of the window-mean p+ of face k's wall particles
    (coupling.loads.particle_pressure), the integral on the FEM's own facet quadrature (so
    int_k p_k dA = F_k(t*) to round-off); a uniform F_k / A_k where s_k vanishes on the mesh.
    targets: {SPH face name: F_k(t*)}. Returns ({mesh face: p_k}, {mesh face: how})."""
    from coupling.loads import particle_pressure
    from coupling.structure import face_loads

    spacing = rec_spacing(rec)
    fns, how = {}, {}
    for name, F in targets.items():
        mf = mesh_face_of(name)
        if mf is None or F == 0.0 or mf not in (mesh.boundaries or {}):
            continue
        ids = [i for i, f in enumerate(faces_table) if f["name"] == name]
        sel = np.isin(rec.face, ids)
        s_fn = None
        if sel.any() and np.any(shape[sel] > 0):
            s_fn = particle_pressure(rec.position[sel], shape[sel], k=4, max_distance=3 * spacing)
            integral = face_loads(mesh, s_fn, [mf], intorder=2 * order + 1)[mf]["force"]
            if not integral > 0:
                s_fn = None
        if s_fn is None:
            area = face_loads(mesh, lambda x, y, z: np.ones(np.shape(x)), [mf],
                              intorder=2 * order + 1)[mf]["area"]
            if not area > 0:
                continue
            fns[mf] = (lambda x, y, z, q=F / area: np.full(np.shape(x), q))
            how[mf] = "uniform (no particle pressure on the face over the window)"
        else:
            fns[mf] = (lambda x, y, z, f=s_fn, c=F / integral: c * f(x, y, z))
            how[mf] = "particle distribution"
    return fns, how


def _no_load_reason(bname, faces, idx, peak, qs, mon, spike) -> str:
    reached = [faces[k] for k in idx if peak[k] > 0]
    if reached:
        top = max(idx, key=lambda k: peak[k])
        return (f"reached by the water (raw peak {peak[top]:.4g} N on {faces[top]}) but its "
                f"quasi-static load is zero: every wet spell on its faces is shorter than "
                f"spike_duration = {spike:g} s; no structural response computed")
    if mon.h_max.get(bname, 0.0) > 0:
        return (f"water in front of it (h_max = {mon.h_max[bname]:.3g} m) but no force on its "
                "faces; no structural response computed")
    return "not reached by the water; no structural response computed"


def rec_spacing(rec: WallPressureRecorder) -> float:
    pts = rec.position
    if len(pts) < 2:
        return 1.0
    from scipy.spatial import cKDTree
    d, _ = cKDTree(pts).query(pts[: min(len(pts), 200)], k=2)
    return float(np.median(d[:, 1]))


#: loads.face_force -> the probes.nc series the loads are made of
FACE_FORCES = {"wall": ("force", "the wall particles' pressures, sum p+ A over the face's wet "
                        "layer (probes.nc force)"),
               "fluid": ("force_fluid", "the fluid's pair forces on the face's wall particles "
                         "(probes.nc force_fluid)")}


def run_loads_stage(scene: Scene, out: pathlib.Path, context: dict, summary: dict,
                    comm=None) -> dict:
    """The loads stage. With ``comm`` of N > 1 ranks every rank calls it: the wall pressures
    recorded per rank are gathered on rank 0 (:meth:`WallPressureRecorder.gather`), which
    alone runs the FEM and writes loads.nc and structure.vtu; the force probes and the
    front-flow maxima are global already (reduced every step). The others return a stub.

    Per building: t* = argmax_t sum_faces |M[F_face](t)| (M the running median); the FEM
    is loaded on each face with M[F_face](t*) spread by the particles' window-mean pressure
    (:func:`face_pressures`), so its applied load is -sum_faces M[F_face](t*) n_face (the
    summary's ``applied_error`` says how well). A building whose faces carry no
    quasi-static load gets no FEM solve: the summary says why (``loaded`` false,
    ``reason``), loads.nc holds NaN for its response."""
    from coupling.loads import fema_p646_estimates, quasi_static_load, write_loads
    from coupling.structure import building_mesh_from_scene, building_response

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
    which = getattr(loads, "face_force", "wall")
    var, described = FACE_FORCES[which]
    force = ds[var].values                         # (time, face)
    force_wall = ds["force"].values
    force_fluid = ds["force_fluid"].values if "force_fluid" in ds else np.full_like(force_wall, np.nan)
    qs, peak = [], []
    filtered = {}
    for k, f in enumerate(faces):
        r = quasi_static_load(times, force[:, k], loads.spike_duration)
        qs.append(r["quasi_static"])
        peak.append(r["raw_peak"])
        filtered[f] = r
    buildings = {b.name: b for b in scene.nearshore.buildings}
    disp_max, vm_max, reactions, per_building, areas = [], [], [], {}, {}
    at_t_star = np.full(len(faces), np.nan)
    for bname in loads.buildings:
        b = buildings[bname]
        idx = [k for k, f in enumerate(faces) if f.startswith(bname + ".")]
        total = np.zeros_like(times)
        for k in idx:
            total += np.abs(filtered[faces[k]]["filtered"])
        it = int(np.argmax(total)) if len(times) else 0
        t_star = float(times[it]) if len(times) else 0.0
        window = filtered[faces[idx[0]]]["window_s"] if idx else loads.spike_duration
        targets = {faces[k]: float(filtered[faces[k]]["filtered"][it]) for k in idx}
        for k in idx:
            at_t_star[k] = targets[faces[k]]
        expected = -sum((F * face_normal(f) for f, F in targets.items()
                         if mesh_face_of(f) is not None), np.zeros(3))
        entry = {"t_star": t_star, "face_force": var,
                 "face_force_at_t_star_n": targets,
                 "face_force_sum_n": expected.tolist(),
                 "h_max_front_m": mon.h_max[bname], "hu2_max_front_m3s2": mon.hu2_max[bname],
                 "quasi_static_force_n": {faces[k]: qs[k] for k in idx},
                 "raw_peak_force_n": {faces[k]: peak[k] for k in idx}}
        width = b.max[1] - b.min[1]
        entry["fema_p646"] = fema_p646_estimates(mon.h_max[bname], mon.hu2_max[bname], width,
                                                 Cd=loads.Cd)
        loaded = any(F != 0.0 for f, F in targets.items() if mesh_face_of(f) is not None)
        mesh = building_mesh_from_scene(b.as_dict(), size=loads.mesh_size, order=loads.order)
        for k in idx:
            mf = mesh_face_of(faces[k])
            if mf in (mesh.boundaries or {}):
                from coupling.structure import face_loads
                areas[faces[k]] = face_loads(mesh, lambda x, y, z: np.ones(np.shape(x)), [mf],
                                             intorder=2 * loads.order + 1)[mf]["area"]
        if not loaded:
            entry.update(loaded=False, reason=_no_load_reason(bname, faces, idx, peak, qs, mon,
                                                              loads.spike_duration),
                         displacement_max_m=None, von_mises_max_pa=None, reaction_n=None,
                         applied_n=[0.0, 0.0, 0.0])
            per_building[bname] = entry
            disp_max.append(np.nan)
            vm_max.append(np.nan)
            reactions.append(np.full(3, np.nan))
            continue
        half = 0.5 * window
        shape = _window_mean(rec.t, rec.p, t_star, half) if rec.p else np.zeros(len(rec.ids))
        fns, how = face_pressures(b, rec, np.asarray(shape, float), res.particles.faces,
                                  targets, mesh, loads.order)
        result, face_fem = building_response(
            b.as_dict(), {"E": loads.E, "nu": loads.nu}, fns, size=loads.mesh_size,
            order=loads.order, vtu=out / "structure.vtu" if bname == loads.buildings[0] else
            out / f"structure_{bname}.vtu", png=out / f"structure_{bname}.png")
        applied = np.asarray(result.applied, float)
        scale = max(float(np.linalg.norm(expected)), 1e-300)
        disp_max.append(result.displacement_max)
        vm_max.append(result.von_mises_max)
        reactions.append(np.asarray(result.reactions_total, float).reshape(-1)[:3])
        entry.update(loaded=True, displacement_max_m=result.displacement_max,
                     von_mises_max_pa=result.von_mises_max, dofs=result.dofs,
                     reaction_n=reactions[-1].tolist(), applied_n=applied.tolist(),
                     applied_error=float(np.linalg.norm(applied - expected) / scale),
                     fem_face_force_n={mf: v["force"] for mf, v in face_fem.items()},
                     load_spread=how,
                     unloaded_mesh_faces=sorted(set(mesh.boundaries or {}) - set(fns) - {"base"}))
        per_building[bname] = entry
    # face-mean pressure = F / A, A the face's area in the FEM mesh (openings excluded)
    area = np.array([areas.get(f, np.nan) for f in faces])
    write_loads(out / "loads.nc", faces, times, force, force / area, np.array(qs), np.array(peak),
        np.array(disp_max), np.array(vm_max), np.array(reactions),
        attrs={"scene": scene.name, "quasi_static_definition":
               f"max of the running-median-filtered force history, spikes shorter than "
               f"{loads.spike_duration} s removed", "buildings": ",".join(loads.buildings),
               "face_force": var, "face_force_definition": described,
               "fem_load": "each face's running-median force at the building's t*, spread by "
                           "its wall particles' window-mean pressure"},
        force_wall=force_wall, force_fluid=force_fluid, load_at_t_star=at_t_star)
    return {"ran": True, "wall_s": time.perf_counter() - t0, "steps": 1,
            "buildings": per_building, "order": loads.order, "face_force": var,
            "spike_duration_s": loads.spike_duration}
