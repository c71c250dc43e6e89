"""The loads stage's on_step recorders (``cases.stage_loads.load_hooks`` builds them): the
wall pressures of the loaded buildings streamed to HDF5 in chunks as the run goes
(:class:`WallPressureRecorder`; the loads stage reads back only each building's window
around t*), and the flow's depth and momentum flux in front of each building for the FEMA
P-646 estimates (:class:`FrontFlowMonitor`). Both are checkpointed with the run."""
from __future__ import annotations

import pathlib

import numpy as np

from .scene import Scene
from .site import site_bed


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
        self.boxes = {}
        for b in near.buildings:
            if b.name in buildings:
                lo, hi = np.array(b.min), np.array(b.max)
                self.boxes[b.name] = (hi[0], hi[0] + 3 * near.spacing, lo[1], hi[1])
        # the bed z_t at each band's centre, from the site's terrain (slope or DEM; none: a flat
        # floor at 0). A DEM was once read as 0: the plant's 2 m platform then stood in the
        # flow depth, h_max 4.94 m for ~2.9 m of water
        bed = site_bed(near)
        self.ground = {name: 0.0 if bed is None else
                       float(np.ravel(bed(np.array([[0.5 * (x0 + x1), 0.5 * (y0 + y1)]])))[0])
                       for name, (x0, x1, y0, y1) in self.boxes.items()}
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
            h = float(top + 0.5 * self.dp - self.ground[name])
            u = float(u)
            self.h_max[name] = max(self.h_max[name], h)
            self.hu2_max[name] = max(self.hu2_max[name], h * u * u)
