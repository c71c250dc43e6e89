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

import pathlib
import time

import numpy as np

from .scene import Scene
from .stage_context import StageContext


class WallPressureRecorder:
    """on_step callback: pressures of the named buildings' wall particles (by id), every k
    steps, streamed to an HDF5 file as the run goes (issue 16: memory does not grow with the
    run's length; the plant at 0.30 m held 7.3 GB of them).

    Made from the full particle set (before a distributed run scatters it; or from every
    rank's piece, ``comm``, its recorded walls gathered), so ``ids``, ``position`` and
    ``face`` list every recorded wall particle on every rank. In a distributed run (the
    solver has a ``halo``) each rank records only the wall particles it owns, as (row in
    ``ids``, p) per step -- a wall particle's owner changes when the balancer moves a
    boundary -- in its own file. :meth:`window_mean` reads back only the steps of one window
    and sums over the ranks: every wall particle is owned by exactly one rank at every step,
    so the ranks' sums are the single process's sum (checked: each particle counted once a
    step).

    The file (``path``; a distributed rank's ``wall_pressures_rNNNN.h5``) holds ``t``
    (steps), ``length`` (values a step), ``p`` (float32, the steps' values one after
    another, ``length[k]`` of them for step k) and, distributed, ``rows`` (their rows of
    ``ids``); attributes ``ids`` and ``distributed``. Buffered in memory up to ``FLUSH``
    values, and flushed at every checkpoint, whose state says how much of the file is the
    run's (a resumed run cuts the file back to it)."""

    FLUSH = 1 << 20                 # values buffered before a write (4 MiB of float32)
    READ_CHUNK = 1 << 22            # values read back at once by window_mean

    def __init__(self, particles, buildings: list[str], every: int = 1, comm=None,
                 path=None):
        """``comm``: ``particles`` is this rank's piece of a set built piece by piece
        (``nearshore.setup.build_particles_on_ranks``; collective): the recorded walls of
        every rank are gathered, so ``ids``, ``position`` and ``face`` are the whole set's.
        ``path``: the stream's file (default: a temporary file, removed with the object)."""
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
        self.calls = 0
        self.distributed: bool | None = None    # decided at the first recorded step
        if path is None:
            import tempfile
            self._tmp = tempfile.TemporaryDirectory(prefix="sojo_walls_")
            path = pathlib.Path(self._tmp.name) / "wall_pressures.h5"
        self.path = pathlib.Path(path)
        self._file = None
        self._written = (0, 0)          # (steps, values) in the file
        self._clear_buffer()

    @property
    def steps(self) -> int:
        """Recorded steps, in the file and the buffer."""
        return self._written[0] + len(self._bt)

    def _clear_buffer(self):
        self._bt, self._bl, self._bp, self._br = [], [], [], []
        self._buffered = 0

    def __call__(self, t, particles, solver):
        self.calls += 1
        if (self.calls - 1) % self.every:
            return
        halo = getattr(solver, "halo", None)
        n = particles.n_owned           # owned rows only; the ghosts after them are copies
        sel = np.isin(particles.face[:n], self.face_ids)
        ids = particles.id[:n][sel]
        order = np.argsort(ids)
        if self.distributed is None:
            self.distributed = halo is not None and halo.comm.size > 1
        # the load pressure (Particles.load_pressure: the fluid's pressure carried to the wall
        # surface), not the wall particle's own p_w: p_w is the value the fluid's gradient
        # needs and carries up to 12x the fluid's pressure at an impact (issue 15)
        p = particles.load_pressure[:n][sel][order].astype(np.float32)
        if self.distributed:
            rows = np.searchsorted(self.ids, ids[order])
            if rows.size and (rows[-1] >= self.ids.size or
                              not np.array_equal(self.ids[rows], ids[order])):
                raise RuntimeError("WallPressureRecorder: a wall particle of a loaded building "
                                   "that was not there at the start")
            self._br.append(rows.astype(np.int32))
        elif p.size != self.ids.size:
            raise RuntimeError(f"WallPressureRecorder: {p.size} wall particles of the loaded "
                               f"buildings at t = {t:g} s, {self.ids.size} at the start")
        self._bt.append(float(t))
        self._bl.append(p.size)
        self._bp.append(p)
        self._buffered += p.size
        if self._buffered >= self.FLUSH:
            self.flush()

    # -- the file ---------------------------------------------------------------------------
    def _open(self, mode):
        import h5py
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = h5py.File(self.path, mode)
        return self._file

    def _datasets(self):
        f = self._file if self._file is not None else self._open("w")
        if "t" not in f:
            f.attrs["ids"] = self.ids
            f.attrs["distributed"] = bool(self.distributed)
            for name, dtype in (("t", np.float64), ("length", np.int64), ("p", np.float32)) + \
                    ((("rows", np.int32),) if self.distributed else ()):
                f.create_dataset(name, shape=(0,), maxshape=(None,), dtype=dtype,
                                 chunks=(1 << 16,), compression="gzip", compression_opts=1,
                                 shuffle=True)
        return f

    def flush(self) -> None:
        """Write the buffered steps to the file (and the file to disk)."""
        if not self._bt:
            if self._file is not None:
                self._file.flush()
            return
        f = self._datasets()
        ns, nv = self._written
        add = {"t": np.asarray(self._bt, np.float64), "length": np.asarray(self._bl, np.int64),
               "p": np.concatenate(self._bp)}
        if self.distributed:
            add["rows"] = np.concatenate(self._br)
        for name, a in add.items():
            at = ns if name in ("t", "length") else nv
            f[name].resize((at + a.size,))
            f[name][at:] = a
        self._written = (ns + add["t"].size, nv + add["p"].size)
        self._clear_buffer()
        f.flush()

    def close(self) -> None:
        self.flush()
        if self._file is not None:
            self._file.close()
            self._file = None

    def times(self) -> np.ndarray:
        """The recorded steps' times."""
        self.flush()
        if self._file is None or "t" not in self._file:
            return np.zeros(0)
        return self._file["t"][...]

    def window_mean(self, t_star: float, half: float, comm=None) -> np.ndarray:
        """Per wall particle (rows of ``ids``): the mean of p+(t) over the recorded steps
        with |t - t*| <= half (the filter window around t*; the nearest step where none is
        within it), read back from the file step range by step range. The mean, not the
        median: a particle wetted in only some of the window's samples has a zero median
        though it carries load in them (issue 15: the plant's main building got [0, 0, 0]
        that way); the face's median is then carried by the face force, and the particles'
        means give only where on the face it acts. With ``comm`` of N > 1 ranks
        (collective; every rank recorded the same times) the ranks' sums are reduced on
        rank 0, which alone gets the mean (the others get None)."""
        nw = self.ids.size
        t = self.times()
        if t.size == 0:
            return np.zeros(nw)
        m = np.abs(t - t_star) <= half * (1.0 + 1e-9)
        if not m.any():
            m[np.argmin(np.abs(t - t_star))] = True
        ks = np.flatnonzero(m)           # t rises step by step: the window is one range
        k0, k1 = int(ks[0]), int(ks[-1]) + 1
        offsets = np.concatenate([[0], np.cumsum(self._file["length"][...])])
        total = np.zeros(nw)
        seen = np.zeros(nw, dtype=np.int64)
        per = max(1, self.READ_CHUNK // max(nw, 1))
        for a in range(k0, k1, per):
            b = min(k1, a + per)
            p = self._file["p"][offsets[a]:offsets[b]].astype(np.float64)
            if self.distributed:
                rows = self._file["rows"][offsets[a]:offsets[b]]
                total += np.bincount(rows, weights=p, minlength=nw)
                seen += np.bincount(rows, minlength=nw)
            else:
                total += p.reshape(b - a, nw).sum(axis=0)
                seen += b - a
        if comm is not None and comm.size > 1:
            from mpi4py import MPI
            both = np.concatenate([total, seen.astype(np.float64)])
            got = np.zeros_like(both) if comm.rank == 0 else None
            comm.Reduce(both, got, op=MPI.SUM, root=0)
            if comm.rank != 0:
                return None
            total, seen = got[:nw], got[nw:]
        if not np.all(seen == k1 - k0):
            bad = int(np.flatnonzero(seen != k1 - k0)[0])
            raise RuntimeError(f"WallPressureRecorder: wall particle {int(self.ids[bad])} "
                               f"recorded {int(seen[bad])} times over the ranks in the "
                               f"{k1 - k0} steps of the window around t* = {t_star:g} s")
        return total / (k1 - k0)

    # checkpointed with the nearshore run, per rank: how much of the file is the run's
    # (written at the checkpoint; a resumed run cuts the file back to it)
    def state(self):
        self.flush()
        return {"calls": int(self.calls), "steps": int(self._written[0]),
                "values": int(self._written[1]),
                "distributed": -1 if self.distributed is None else int(self.distributed),
                "file": self.path.name}

    def load_state(self, d):
        if "steps" not in d:
            raise ValueError("wall pressure record: this checkpoint keeps the pressures in "
                             "itself (an older sojo); run the scene again without --restart")
        steps, values = int(d["steps"]), int(d["values"])
        self.calls = int(d["calls"])
        dist = int(d["distributed"])
        self.distributed = None if dist < 0 else bool(dist)
        self._clear_buffer()
        self._written = (0, 0)
        if self._file is not None:
            self._file.close()
            self._file = None
        if steps == 0:
            return
        if not self.path.is_file():
            raise ValueError(f"wall pressure record: the checkpoint needs {steps} steps of "
                             f"{self.path}, which is missing")
        f = self._open("r+")
        have = (f["t"].shape[0], f["p"].shape[0]) if "t" in f and "p" in f else (0, 0)
        if have[0] < steps or have[1] < values or \
                not np.array_equal(f.attrs.get("ids", np.zeros(0)), self.ids):
            f.close()
            self._file = None
            raise ValueError(f"wall pressure record: {self.path} holds {have[0]} steps and "
                             f"{have[1]} values of other walls or fewer than the checkpoint's "
                             f"{steps} and {values}")
        for name in ("t", "length"):
            f[name].resize((steps,))
        for name in ("p",) + (("rows",) if self.distributed else ()):
            f[name].resize((values,))
        self._written = (steps, values)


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


def load_hooks(scene: Scene, particles, comm=None, path=None) -> tuple[list, list[dict]]:
    """The callbacks and extra force probes the nearshore stage needs for the loads stage
    (``comm``: ``particles`` is this rank's piece; ``path``: the wall pressures' stream,
    ``WallPressureRecorder``)."""
    names = list(scene.loads.buildings)
    rec = WallPressureRecorder(particles, names, every=1, comm=comm, path=path)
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


def run_loads_stage(scene: Scene, out: pathlib.Path, context: StageContext, summary: dict,
                    comm=None) -> dict:
    """The loads stage. With ``comm`` of N > 1 ranks every rank calls it: rank 0 finds each
    building's t* from the force probes (global already: reduced every step), and the
    wall pressures of the window around it are read back from every rank's stream and
    summed on rank 0 (:meth:`WallPressureRecorder.window_mean`), which alone runs the FEM
    and writes loads.nc and structure.vtu. The others return a stub.

    Per building: t* = argmax_t sum_faces |M[F_face](t)| (M the running median); the FEM
    is loaded on each face with M[F_face](t*) spread by the particles' window-mean pressure
    (:func:`face_pressures`), so its applied load is -sum_faces M[F_face](t*) n_face (the
    summary's ``applied_error`` says how well). A building whose faces carry no
    quasi-static load gets no FEM solve: the summary says why (``loaded`` false,
    ``reason``), loads.nc holds NaN for its response."""
    t0 = time.perf_counter()
    near_ctx = context.nearshore
    rec, mon = near_ctx.load_hooks
    distributed = comm is not None and comm.size > 1
    if distributed and comm.rank != 0:
        for window in comm.bcast(None, root=0):
            rec.window_mean(*window, comm=comm)
        rec.close()
        return {"ran": True, "rank": comm.rank, "note": "FEM on rank 0"}
    try:
        return _loads_on_rank0(scene, out, near_ctx, rec, mon, comm if distributed else None,
                               t0)
    finally:
        rec.close()


def _t_star(bname, faces, filtered, times, spike_duration) -> dict:
    """A building's t* = argmax_t sum_faces |M[F_face](t)|, its faces' filtered forces
    there, the filter's window and whether any face the FEM mesh has carries a load."""
    idx = [k for k, f in enumerate(faces) if f.startswith(bname + ".")]
    total = np.zeros_like(times)
    for k in idx:
        total += np.abs(filtered[faces[k]]["filtered"])
    it = int(np.argmax(total)) if len(times) else 0
    targets = {faces[k]: float(filtered[faces[k]]["filtered"][it]) for k in idx}
    return {"idx": idx, "t_star": float(times[it]) if len(times) else 0.0, "targets": targets,
            "window": filtered[faces[idx[0]]]["window_s"] if idx else spike_duration,
            "loaded": any(F != 0.0 for f, F in targets.items() if mesh_face_of(f) is not None)}


def _loads_on_rank0(scene, out, near_ctx, rec, mon, comm, t0):
    from coupling.loads import fema_p646_estimates, quasi_static_load, write_loads
    from coupling.structure import building_mesh_from_scene, building_response

    loads = scene.loads
    res = near_ctx.result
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
    at = {bname: _t_star(bname, faces, filtered, times, loads.spike_duration)
          for bname in loads.buildings}
    # the loaded buildings' windows around t*: read back from the streams (every rank's,
    # summed here) before any FEM is run
    windows = [(v["t_star"], 0.5 * v["window"]) for v in at.values() if v["loaded"]]
    if comm is not None:
        comm.bcast(windows, root=0)
    means = [rec.window_mean(t_star, half, comm=comm) for t_star, half in windows]
    shapes = dict(zip([bname for bname, v in at.items() if v["loaded"]], means))
    disp_max, vm_max, reactions, per_building, areas = [], [], [], {}, {}
    at_t_star = np.full(len(faces), np.nan)
    for bname in loads.buildings:
        b = buildings[bname]
        idx, t_star, targets, loaded = (at[bname][k] for k in ("idx", "t_star", "targets",
                                                               "loaded"))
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
        fns, how = face_pressures(b, rec, np.asarray(shapes[bname], float), res.particles.faces,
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
