"""The EISPH step over MPI ranks on the slice grid (DESIGN.md §1.3): sleeve ghosts, migration,
global reductions and the distributed run loop.

Each rank owns the particles of its piece of the :class:`~nearshore.slicegrid.SliceGrid`,
indices [0, n_owned) of its :class:`~nearshore.particles.Particles`, and holds copies
("ghosts") of the other ranks' particles within its sleeve of width

    halo = support + skin,      support = 2 h (the kernel's support radius),

appended at [n_owned, n). The solver computes every phase for all n rows; the ghost rows
are garbage after a phase (their neighbourhoods are cut at the sleeve's edge) and
:meth:`Halo.sync` overwrites them with the owners' values (one ``Alltoallv`` per field with
the plan of the last rebuild), so an owned particle sees exactly the neighbour values a
single process would compute -- summed in another order, which is the only difference
(round-off, ~1e-16 relative per sum).

Exchanges per step (EISPH.step's hook points): xs, us after the predictor; rho, free after
the density; p, us after each wall-pressure extrapolation (two); p after the sweep; x, vel
after the corrector: 6 sync calls, 10 single-field ``Alltoallv`` (the second ``us`` is
redundant: the second extrapolation recomputes the same wall u* from unchanged fluid u*).
Reductions: one ``allreduce_min`` for dt, one ``allreduce_max`` of (max z, -min z) for the
fluid's vertical extent H (dt limit and artificial viscosity, through
``EISPH.fluid_height``), one ``allreduce_max`` of the displacement for the rebuild
test, one ``Allgather`` of (id counter, particles made) after the ``on_step`` callbacks
(:func:`renumber_new`: ids stay unique when callbacks make particles), then, where the
particles carry their box (``nearshore.escape``), :meth:`Halo.settle`'s ``allreduce_max``
(did any rank remove fluid that left the box? then the sleeve is rebuilt). Every
``balance_every`` steps one ``Allgather`` of the measured times. With an inflow buffer
(coupling.inflow) three more per step: its ``Allgather`` of the strip's measure, and
:meth:`Halo.settle`'s ``allreduce_max`` (did any rank change its particles?) followed
either by a sleeve rebuild (yes) or by one ``Alltoallv`` of the imposed velocities (no).

Rebuild (:meth:`Halo.rebuild`), every ``rebuild_every`` steps or when a particle may have
moved ``skin / 2`` since the last one (2 max |x - x_rebuild| >= skin, so two approaching
particles cannot have entered each other's support unseen): drop the ghosts, migrate the
owned particles to their owners (all of ``Particles.FIELDS``, ids kept), sort them by cell
for locality (the solver's own reorder is switched off, because it would invalidate the
plan's send list), exchange the new ghosts and keep the plan.
"""
from __future__ import annotations

import dataclasses
import math
import time as _time

import numpy as np
from numba import njit

from . import mpi as _mpi
from .eisph import fluid_z_bounds
from .exchange import halo_exchange, migrate, refresh_ghosts, sleeve_rebuild_due
from .neighbours import CellList, cell_order
from .particles import FLUID, WALL, Particles, copy_domain
from .slicegrid import SliceGrid


@njit(cache=True)
def max_displacement(x, x_ref, n, dim):
    """max_i |x_i - x_ref_i| over the first n particles."""
    m = 0.0
    for i in range(n):
        s = 0.0
        for d in range(dim):
            e = x[i, d] - x_ref[i, d]
            s += e * e
        if s > m:
            m = s
    return math.sqrt(m)


def _views(P, n):
    return {name: getattr(P, name)[:n] for name in P.FIELDS}


def _store(P, arrays, start):
    """Write the arrays (equal length) into P at rows [start, start + k); sets P.n."""
    k = next(iter(arrays.values())).shape[0]
    P.n = start
    P.reserve(start + k)
    for name, a in arrays.items():
        getattr(P, name)[start:start + k] = a
    P.n = start + k


class Halo:
    """Sleeve ghosts of one rank's particles; the ``EISPH.halo`` hook object.

    Parameters
    ----------
    comm : mpi4py communicator (or :class:`nearshore.mpi.SerialComm`).
    grid : the :class:`SliceGrid` (same on every rank); its ``halo`` must be >= support + skin.
    particles : this rank's :class:`Particles` (owned ones; ghosts are made here).
    solver : the ``EISPH`` (its ``halo`` is set to this object, its reorder switched off).
    skin : extra sleeve width beyond the support (m); the rebuild test uses it.
    rebuild_every : rebuild at least every that many steps (None: only by displacement).
    """

    def __init__(self, comm, grid: SliceGrid, particles: Particles, solver, skin: float,
                 rebuild_every: int | None = None):
        if not (np.isfinite(skin) and skin > 0):
            raise ValueError(f"skin={skin!r}: must be a length > 0 (m)")
        if rebuild_every is not None and (int(rebuild_every) != rebuild_every or rebuild_every < 1):
            raise ValueError(f"rebuild_every={rebuild_every!r}: must be None or an integer >= 1")
        support = float(solver.cells.cell_size)
        if grid.halo < support + skin - 1e-12:
            raise ValueError(f"grid.halo={grid.halo}: must be at least support + skin = {support + skin}")
        if grid.size != comm.size:
            raise ValueError(f"grid: {grid.size} pieces for {comm.size} ranks; need one piece per rank")
        self.comm, self.grid, self.p, self.solver = comm, grid, particles, solver
        self.skin, self.support = float(skin), support
        self.rebuild_every = rebuild_every
        self.reorder = bool(solver.prm.reorder_every)
        # the solver's own reorder would permute the owned rows under the plan's send list
        solver.prm = dataclasses.replace(solver.prm, reorder_every=0)
        solver.halo = self
        # EISPH.fluid_height asks global_z_extent for H (dt limit, artificial viscosity):
        # the water's top and bottom may lie on different ranks
        self._zr = np.zeros(2)
        self._zr_step = None
        self.plan = None
        self.rebuilds = 0
        self.steps_since = 0
        self.sync_s = 0.0       # wall time inside the halo's collectives (transfer + waiting)
        self.sync_cpu = 0.0     # CPU time there (MPICH polls while it waits, so it burns CPU)
        self._x_ref = np.zeros((0, particles.dim))
        self._cells = CellList(particles.dim, support)
        self.rebuild()

    # ------------------------------------------------------------------ hooks
    def sync(self, names):
        """Overwrite the ghost rows [n_owned, n) of ``solver.work[name]`` with the owners' values."""
        t0, c0 = _time.perf_counter(), _time.process_time()
        P = self.p
        no, n = P.n_owned, P.n
        work = self.solver.work
        for name in names:
            a = work[name]
            refresh_ghosts(self.comm, self.plan, a[:no], out=a[no:n])
        self.sync_s += _time.perf_counter() - t0
        self.sync_cpu += _time.process_time() - c0

    def reduce_min(self, x):
        t0, c0 = _time.perf_counter(), _time.process_time()
        out = _mpi.allreduce_min(x, self.comm)
        self.sync_s += _time.perf_counter() - t0
        self.sync_cpu += _time.process_time() - c0
        return out

    def global_z_extent(self) -> float:
        """max z - min z of the fluid over all ranks (one allreduce_max of (max z, -min z));
        positions only change inside a step, so it is computed once per step and cached."""
        s = self.solver
        if self._zr_step != s.step_count:
            P = self.p
            lo, hi = fluid_z_bounds(P.position, P.kind, P.n_owned, P.dim)
            self._zr[0], self._zr[1] = hi, -lo
            t0, c0 = _time.perf_counter(), _time.process_time()
            zr = _mpi.allreduce_max(self._zr, self.comm)
            self.sync_s += _time.perf_counter() - t0
            self.sync_cpu += _time.process_time() - c0
            self._extent = float(zr[0] + zr[1]) if zr[0] >= -zr[1] else 0.0
            self._zr_step = s.step_count
        return self._extent

    # ------------------------------------------------------------------ rebuild
    def rebuild_due(self) -> bool:
        """True on every rank when the sleeve must be rebuilt before the next step."""
        P = self.p
        no = P.n_owned
        if self._x_ref.shape[0] != no or P.n - no != self.plan.n_ghost:
            d = math.inf    # particles added or removed here (inflow, new walls), ghosts dropped
        else:
            d = max_displacement(P.position, self._x_ref, no, P.dim)
        if self.rebuild_every is not None and self.steps_since >= self.rebuild_every:
            d = math.inf
        t0, c0 = _time.perf_counter(), _time.process_time()
        due = sleeve_rebuild_due(self.comm, d, self.skin)
        self.sync_s += _time.perf_counter() - t0
        self.sync_cpu += _time.process_time() - c0
        return due

    def before_step(self):
        """Rebuild when due; call once before each ``solver.step``."""
        if self.rebuild_due():
            self.rebuild()
        self.steps_since += 1

    def rebuild(self):
        """Drop ghosts, migrate owned particles to their owners, cell-sort, make new ghosts."""
        t0, c0 = _time.perf_counter(), _time.process_time()
        P, comm = self.p, self.comm
        no = P.n_owned
        P.n = no
        P.n_owned = None
        dest = self.grid.owner(P.position[:no])
        views = _views(P, no)
        moved = migrate(comm, views, dest)
        if moved["id"] is not views["id"]:     # new arrays: copy them into the particle store
            _store(P, moved, 0)
        if self.reorder and P.n > 0:
            self._cells.build(P.position, P.n)
            P.reorder(cell_order(self._cells))
        no = P.n
        ghosts = halo_exchange(comm, _views(P, no), self.grid.halo_targets(P.position[:no]))
        _store(P, {name: ghosts[name] for name in P.FIELDS}, no)
        P.n_owned = no
        self.plan = ghosts.plan
        self._x_ref = P.position[:no].copy()
        self.steps_since = 0
        self.rebuilds += 1
        self.sync_s += _time.perf_counter() - t0
        self.sync_cpu += _time.process_time() - c0

    def settle(self, changed: bool, fields=("velocity",)) -> bool:
        """For an ``on_step`` callback that edits owned particles (an inflow buffer):
        collective, every rank calls it after the edit, ``changed`` True where this rank
        removed or added particles or changed a kind (having dropped its ghosts). Where any
        rank changed, the sleeve is rebuilt now on all ranks; where none did, only the
        particle arrays ``fields`` the callback set in place (a buffer's imposed velocity,
        which the next predictor's viscous term reads from the ghosts) are copied to the
        ghosts with the plan (one ``Alltoallv`` each). Returns whether it rebuilt."""
        t0, c0 = _time.perf_counter(), _time.process_time()
        any_changed = _mpi.allreduce_max(1.0 if changed else 0.0, self.comm) > 0.0
        self.sync_s += _time.perf_counter() - t0
        self.sync_cpu += _time.process_time() - c0
        if any_changed:
            self.rebuild()
            return True
        t0, c0 = _time.perf_counter(), _time.process_time()
        P = self.p
        no, n = P.n_owned, P.n
        for name in fields:
            a = getattr(P, name)
            refresh_ghosts(self.comm, self.plan, a[:no], out=a[no:n])
        self.sync_s += _time.perf_counter() - t0
        self.sync_cpu += _time.process_time() - c0
        return False

    @property
    def n_ghost(self) -> int:
        return self.p.n - self.p.n_owned


# ---------------------------------------------------------------------- scatter
def _meta(P):
    return {"dim": P.dim, "rho0": P.rho0, "next_id": P.next_id, "faces": [dict(f) for f in P.faces],
            "domain": copy_domain(getattr(P, "domain", None))}


# Starting weight of a wall particle against a fluid one for the time balancer's first grid:
# the per-particle step costs fitted on the 3D dam break (benchmarks/bench_scaling.py --front,
# idle machine, 2 ranks) were fluid 11.1, wall 0.62 us/step. Walls only receive the pressure
# extrapolation; fluid runs every kernel. A count split puts far too much work on the rank
# holding the water (first round 55 % imbalance on that run).
PRIOR_STEP_COSTS = (11.1e-6, 0.62e-6, 5.07e-6)   # s per (fluid, wall, ghost) particle-step
WALL_COST_WEIGHT = PRIOR_STEP_COSTS[1] / PRIOR_STEP_COSTS[0]
MAP_MIN_ROUNDS = 3      # rounds before the fitted costs (3 unknowns) replace the prior's ratios


def make_grid(comm, particles, decomposition, halo, domain=None, weigh_walls=False) -> SliceGrid:
    """The initial slice grid, computed on rank 0 from its particles (count quantiles of x, then
    of y per column, pieces at least ``halo`` wide) and broadcast, so every rank has the same.
    ``weigh_walls``: wall particles count ``WALL_COST_WEIGHT`` of a fluid one (the estimated
    cost quantiles the time balancer starts from)."""
    nx, ny = decomposition
    for name, v in (("decomposition[0] (nx)", nx), ("decomposition[1] (ny)", ny)):
        if int(v) != v or v < 1:
            raise ValueError(f"{name}={v!r}: must be an integer >= 1")
    if int(nx) * int(ny) != comm.size:
        raise ValueError(f"decomposition=({nx}, {ny}): nx * ny = {nx * ny} must equal the number "
                         f"of ranks {comm.size}")
    pieces = comm.allgather(getattr(particles, "piece_grid", None) is not None)
    if any(pieces):
        # built piece by piece (nearshore.setup.build_particles_on_ranks): its grid
        if not all(pieces):
            raise ValueError("particles: built as pieces (piece_grid) on some ranks only")
        grid = particles.piece_grid
        if (grid.nx, grid.ny) != (int(nx), int(ny)) or grid.halo < halo - 1e-12:
            raise ValueError(f"particles.piece_grid: {grid.nx} x {grid.ny} pieces with halo "
                             f"{grid.halo}, the run needs {nx} x {ny} with halo >= {halo}")
        return grid
    state = None
    if comm.rank == 0:
        pos = particles.position[:particles.n]
        w = None
        if weigh_walls:
            w = np.where(particles.kind[:particles.n] == WALL, WALL_COST_WEIGHT, 1.0)
        state = SliceGrid.initial(int(nx), int(ny), pos, halo, domain=domain, weights=w).state()
    state = comm.bcast(state, root=0)
    return SliceGrid(state["nx"], state["ny"], state["x_bounds"], state["y_bounds"], state["halo"])


def distribute(comm, particles, grid: SliceGrid) -> Particles:
    """This rank's share of the particles (no ghosts yet).

    Either rank 0 alone holds the full set (others pass None): it is scattered with one
    ``migrate``; or every rank holds the same full set (built deterministically): each keeps
    the particles it owns, with no communication; or every rank holds its piece
    (``nearshore.setup.build_particles_on_ranks``, ``P.piece_grid``, the grid
    :func:`make_grid` then returns), kept as it is. Ids are kept either way. The arrays
    are then compacted to the owned particles and the first sleeve's ghosts
    (:func:`headroom`): ``Particles.remove`` keeps the capacity, which left the whole
    set's arrays on every rank."""
    have = comm.allgather(particles is not None)
    if all(have):
        P = particles
        owner = grid.owner(P.position[:P.n])
        keep = owner == comm.rank
        if getattr(P, "piece_grid", None) is not None:
            # this rank's piece (nearshore.setup.build_particles_on_ranks), sized already
            if not keep.all():
                raise ValueError(f"particles: a piece holds {int((~keep).sum())} particles "
                                 "other ranks own")
            return P
        sleeve = sleeve_count(grid, comm.rank, P.position[:P.n][~keep])
        P.n_owned = None
        P.remove(~keep)
        P.compact(headroom(P.n, sleeve))
        return P
    if not have[0] or any(have[1:]):
        raise ValueError("particles: give the full set on rank 0 only (others None) or the same "
                         "full set on every rank")
    meta = comm.bcast(_meta(particles) if comm.rank == 0 else None, root=0)
    if comm.rank == 0:
        P = particles
        P.n_owned = None
        dest = grid.owner(P.position[:P.n])
    else:
        P = Particles(meta["dim"], capacity=16, rho0=meta["rho0"])
        P.next_id, P.faces, P.domain = meta["next_id"], meta["faces"], meta["domain"]
        dest = np.zeros(0, dtype=np.int32)
    views = _views(P, P.n)
    moved = migrate(comm, views, dest)
    if moved["id"] is not views["id"]:
        _store(P, moved, 0)
    del views, moved
    P.compact(headroom(P.n, 0))
    return P


def headroom(owned: int, sleeve: int) -> int:
    """The capacity a rank's particle arrays get at set-up: its owned particles and their
    ghosts-to-be (``sleeve``, the sleeve's count) with 5 % + 64 to spare, so the first
    sleeve rebuild does not double them (``Particles.reserve``)."""
    return max(16, int(1.05 * (owned + sleeve)) + 64)


def sleeve_count(grid: SliceGrid, rank: int, pos, weights=None) -> int:
    """How many of the points ``pos`` (other ranks' particles) lie in the rank's piece
    grown by the grid's halo: the ghosts its first sleeve will hold (``halo_targets``'s
    rule, the grid's outer edges at infinity); ``weights``: each point stands for that
    many (a plan column's particles: the rule reads x and y only)."""
    pos = np.asarray(pos)
    if pos.shape[0] == 0:
        return 0
    c, p = grid.column_piece(rank)
    h = grid.halo
    xb, yb = grid.x_bounds, grid.y_bounds[c]
    ok = np.ones(pos.shape[0], dtype=bool)
    if c > 0:
        ok &= pos[:, 0] >= xb[c] - h
    if c < grid.nx - 1:
        ok &= pos[:, 0] < xb[c + 1] + h
    if pos.shape[1] == 3:
        if p > 0:
            ok &= pos[:, 1] >= yb[p] - h
        if p < grid.ny - 1:
            ok &= pos[:, 1] < yb[p + 1] + h
    return int(ok.sum()) if weights is None else int(np.asarray(weights)[ok].sum())


def global_counts(comm, P) -> dict:
    """Global particle count, fluid count and fluid mass (owned particles only, allreduce_sum)."""
    no = P.n_owned
    kind = P.kind[:no]
    f = kind == FLUID
    v = np.array([no, np.count_nonzero(f), float(P.mass[:no][f].sum())], dtype=np.float64)
    s = _mpi.allreduce_sum(v, comm) if comm.size > 1 else v
    return {"n": int(round(s[0])), "n_fluid": int(round(s[1])), "fluid_mass": float(s[2])}


def renumber_new(comm, P, first_id: int) -> int:
    """Give the particles this rank made since its id counter stood at ``first_id`` ids
    unique over all ranks; returns how many were made on all ranks together.

    Every rank's counter ``P.next_id`` stands at the same value B at the start of a step
    (every rank builds the same particle set, or rank 0's counter is broadcast, and this
    call keeps them equal); rank r made k_r = P.next_id - B particles, numbered B .. B +
    k_r - 1 on every rank alike. One ``Allgather`` of (B, k_r) renumbers them B + sum_{q<r}
    k_q + (0 .. k_r - 1) (ranks in order) and sets every counter to B + sum_q k_q. The new
    particles must be owned rows (a callback that adds drops the ghosts first: ``P.n =
    P.n_owned``, ``P.n_owned = None``). Ghost copies made before this call (a callback's
    own sleeve rebuild, ``Halo.settle``) keep the provisional ids until the next rebuild;
    nothing reads a ghost's id (the solver, probes and writers use the owned rows)."""
    k = int(P.next_id - first_id)
    no = P.n_owned
    new = np.flatnonzero(P.id[:no] >= first_id) if k else np.zeros(0, dtype=np.int64)
    if new.size != k:
        raise RuntimeError(f"{k} particles were made on this rank since id {first_id}, but "
                           f"{new.size} owned rows carry such ids; a callback that adds "
                           "particles must drop the ghosts first (P.n = P.n_owned; "
                           "P.n_owned = None)")
    if comm.size == 1:
        return k
    mine = np.array([first_id, k], dtype=np.int64)
    got = np.empty(2 * comm.size, dtype=np.int64)
    comm.Allgather(mine, got)
    got = got.reshape(comm.size, 2)
    base = int(got[:, 0].max())
    total = int(got[:, 1].sum())
    if k:
        # in the order they were made (rows may have been sorted by a rebuild since)
        new = new[np.argsort(P.id[new], kind="stable")]
        P.id[new] = base + int(got[:comm.rank, 1].sum()) + np.arange(k, dtype=np.int64)
    P.next_id = base + total
    return total


def front_position(comm, P) -> float:
    """max x of the fluid particles over all ranks (the surge front of a dam break)."""
    no = P.n_owned
    f = P.kind[:no] == FLUID
    x = float(P.position[:no, 0][f].max()) if f.any() else -math.inf
    return _mpi.allreduce_max(x, comm) if comm.size > 1 else x


def grow_outer_bounds(grid: SliceGrid, particles, margin, comm) -> bool:
    """Expanding slice grid: move the grid's outer edges out to the water's plan box grown by
    ``margin`` (:func:`nearshore.expanding.covered_box`), never in. Ownership does not change
    (the edge pieces reach to infinity), but the balancer can then place boundaries over
    the whole flooded region. Returns True when an edge moved."""
    from .expanding import covered_box
    lo, hi = covered_box(particles, margin, comm)
    xb, yb = grid.x_bounds.copy(), grid.y_bounds.copy()
    if np.isfinite(lo[0]):
        xb[0], xb[-1] = min(xb[0], lo[0]), max(xb[-1], hi[0])
        if particles.dim == 3 and np.isfinite(lo[1]):
            yb[:, 0] = np.minimum(yb[:, 0], lo[1])
            yb[:, -1] = np.maximum(yb[:, -1], hi[1])
    moved = not (np.array_equal(xb, grid.x_bounds) and np.array_equal(yb, grid.y_bounds))
    if moved:
        grid.set_bounds(xb, yb)
    return moved


class owned_only:
    """Context: ``P.n`` reads ``n_owned`` inside (for writers and probes that loop to n)."""

    def __init__(self, P):
        self.P = P

    def __enter__(self):
        P = self.P
        self.n, self.no = P.n, P.n_owned
        P.n_owned = None
        P.n = self.no
        return P

    def __exit__(self, *exc):
        self.P.n = self.n
        self.P.n_owned = self.no
        return False


# ---------------------------------------------------------------------- run loop
BALANCE_MODES = ("time", "count", "off")
BALANCE_CLOCKS = ("cpu", "wall", "model")
MODEL_ROUNDS = 6        # rounds of (counts, CPU time) the cost fit of balance_clock="model" uses


def rank_path(path, rank: int):
    """The per-rank file of a checkpoint: ``DIR/checkpoint.h5`` -> ``DIR/checkpoint_r0003.h5``."""
    import pathlib
    p = pathlib.Path(path)
    return p.with_name(f"{p.stem}_r{int(rank):04d}{p.suffix or '.h5'}")


class _Books:
    """The distributed loop's counters and series; stateful so a restart continues them."""

    def __init__(self, mass_start):
        self.mass_start = float(mass_start)
        self.steps = 0
        self.wall, self.count, self.dts, self.loads = [], [], [], []
        self.imbalance, self.limits = [], {}
        self.round_times, self.round_counts, self.round_wall, self.round_cpu = [], [], [], []
        self.win = []             # per step of the window: load, wall, cpu, fluid, wall, ghosts
        self.round_feats, self.round_model, self.costs = [], [], []
        self.snapshot_times, self.snapshot_files = [], []
        self.k_next = 1
        self.t_load, self.n_load = 0.0, 0
        self.rebuilds = None      # the halo's sleeve rebuilds at the checkpoint (None: unknown)
        self.wall_before = 0.0    # wall time of the loop before a restart (s, this rank)
        self.wall_total = 0.0     # ... and up to the checkpoint, as written

    def state(self):
        return {"mass_start": self.mass_start, "steps": self.steps, "wall": np.array(self.wall),
                "count": np.array(self.count, dtype=np.int64), "dts": np.array(self.dts),
                "loads": np.array(self.loads), "imbalance": np.array(self.imbalance),
                "limits": dict(self.limits), "snapshot_times": np.array(self.snapshot_times),
                "snapshot_files": [str(f) for f in self.snapshot_files], "k_next": self.k_next,
                "t_load": self.t_load, "n_load": self.n_load,
                "round_times": np.array(self.round_times), "round_counts": np.array(self.round_counts),
                "win": np.array(self.win, dtype=np.float64).reshape(-1, 6),
                "round_feats": np.array(self.round_feats, dtype=np.float64).reshape(-1, 3),
                "round_cpu": np.array(self.round_cpu, dtype=np.float64),
                "costs": np.array(self.costs),
                **({} if self.rebuilds is None else {"rebuilds": int(self.rebuilds)}),
                "wall_total": float(self.wall_total)}

    def load_state(self, d):
        self.mass_start, self.steps = float(d["mass_start"]), int(d["steps"])
        self.wall = [float(v) for v in np.atleast_1d(d["wall"])]
        self.count = [int(v) for v in np.atleast_1d(d["count"])]
        self.dts = [float(v) for v in np.atleast_1d(d["dts"])]
        self.loads = [float(v) for v in np.atleast_1d(d["loads"])]
        self.imbalance = [float(v) for v in np.atleast_1d(d["imbalance"])]
        self.limits = {str(k): int(v) for k, v in d["limits"].items()}
        self.snapshot_times = [float(v) for v in np.atleast_1d(d["snapshot_times"])]
        self.snapshot_files = list(d["snapshot_files"])
        self.k_next, self.t_load, self.n_load = int(d["k_next"]), float(d["t_load"]), int(d["n_load"])
        self.round_times = np.asarray(d.get("round_times", []), dtype=np.float64).tolist()
        self.round_counts = np.asarray(d.get("round_counts", []), dtype=np.int64).tolist()
        win = np.asarray(d.get("win", np.zeros((0, 6))), dtype=np.float64).reshape(-1, 6)
        self.win = [tuple(r) for r in win]
        nr = len(self.round_times)
        feats = np.asarray(d.get("round_feats", np.zeros((0, 3))), dtype=np.float64)
        self.round_feats = feats.reshape(nr, -1, 3).tolist() if nr else []
        self.round_cpu = np.asarray(d.get("round_cpu", []), dtype=np.float64).tolist()
        self.costs = np.asarray(d.get("costs", []), dtype=np.float64).tolist()
        self.rebuilds = None if d.get("rebuilds") is None else int(d["rebuilds"])
        self.wall_before = self.wall_total = float(d.get("wall_total", 0.0))


FILL_CAP = 1.5          # rho_i / rho0 above this (a compressed impact) costs no more


@njit(cache=True)
def _fluid_work(kind, density, n, inv_rho0):
    """(count, sum of rho_i / rho0) over the fluid particles in [0, n). The step's gather
    loops visit every candidate in a particle's kernel support, so its cost follows how full
    that support is, which the kernel-sum density measures (walls included): ~1 inside and
    along walls, ~1/2 at a free surface (a thin film's particles cost about half)."""
    c = 0
    w = 0.0
    for i in range(n):
        if kind[i] == 0:
            c += 1
            w += min(density[i] * inv_rho0, FILL_CAP)
    return c, w


def fit_step_costs(features, times):
    """Per-particle step costs c >= 0 (s per particle and step) from measured kernel times.

    ``features`` (rounds, ranks, k): per round and rank the mean counts the step's work is
    proportional to (owned fluid, owned wall, ghost particles); ``times`` (rounds, ranks)
    the measured times. The machine's speed may drift between rounds (a shared machine, a
    clock change), so only each round's *ratios* are fitted: with the round means
    T_m = mean_r T_r and f_m = mean_r f_r, the model T_r = s f_r . c gives, for every rank,

        sum_j c_j (T_m f_rj - T_r f_mj) = 0,

    solved with c_0 (fluid) = 1 by non-negative least squares (``scipy.optimize.nnls``, rows
    scaled by T_m f_m0, so every round weighs alike); the scale s = sum T / sum f . c
    then gives seconds. Returns c (k,)."""
    from scipy.optimize import nnls
    f = np.asarray(features, dtype=np.float64)
    t = np.asarray(times, dtype=np.float64)
    if f.ndim != 3 or t.shape != f.shape[:2]:
        raise ValueError(f"features, times: need shapes (rounds, ranks, k) and (rounds, ranks), "
                         f"got {f.shape} and {t.shape}")
    tm = t.mean(axis=1, keepdims=True)
    fm = f.mean(axis=1, keepdims=True)
    ok = (tm[:, 0] > 0) & (fm[:, 0, 0] > 0)
    if not ok.any():
        return np.r_[1.0, np.zeros(f.shape[2] - 1)] * (t.sum() / max(f[..., 0].sum(), 1.0))
    A = (tm[ok, :, None] * f[ok] - t[ok, :, None] * fm[ok]) / (tm[ok, :, None] * fm[ok, :, :1])
    A = A.reshape(-1, f.shape[2])
    rest, _ = nnls(A[:, 1:], -A[:, 0]) if f.shape[2] > 1 else (np.zeros(0), 0.0)
    c = np.r_[1.0, rest]
    return c * (t[ok].sum() / (f[ok] @ c).sum())


def _cost_map_round(grid, P, costs, balancer, window_s, comm):
    """The model clock's round: bounds from the cost map of the owned particles (fluid at
    the fitted fluid cost times its support's fill rho_i / rho0, other kinds at the wall
    cost; ghosts, a per-boundary overhead alike on both sides of a cut, left out), at the
    positions predicted ``balancer.map_lead`` of the next window ahead, x + u tau (the
    window's mean load, for a front that moves across pieces within a window).

    Measured per-piece corrections (each piece's costs times its median measured/modelled
    ratio of the last rounds) were tried and dropped: on this project's shared 2-core
    machine one rank's CPU clock runs up to 40 % slow for several windows at a time, and
    the correction moved the bounds of a still, balanced layer by 8 %."""
    from .balance import cost_map_bounds
    no = P.n_owned
    c_fluid, c_wall = float(costs[0]), float(costs[1])
    # as the fit counts them: fluid by its support's fill (rho / rho0), every other kind
    # (walls, inflow buffer) at the wall cost
    fill = np.minimum(P.density[:no] / P.rho0, FILL_CAP)
    w = np.where(P.kind[:no] == FLUID, c_fluid * fill, c_wall)
    tau = balancer.map_lead * float(window_s)
    pos, vel = P.position[:no], P.velocity[:no]
    x = pos[:, 0] + tau * vel[:, 0]
    y = pos[:, 1] + tau * vel[:, 1] if P.dim == 3 else np.zeros(no)
    return cost_map_bounds(grid, x, y, w, lambda a: _mpi.allreduce_sum(a, comm), balancer.min_width)


def run_distributed(comm, particles, params, duration, *, out_dir=None, snapshot_every=None,
                    probes=(), fields=None, progress=True, on_step=(), start_time=0.0,
                    solver=None, probe_every=1, max_steps=None, dtype="float32",
                    decomposition=None, balance="time", balance_every=50, skin=None,
                    rebuild_every=None, domain=None, checkpoint_every=None, restart=None,
                    balance_clock="model", balancer_options=None, stateful=None, rng=None,
                    checkpoint_interval=None, keep_every=10):
    """``run_nearshore`` on ``comm.size`` > 1 ranks; returns the same NearshoreResult on every
    rank (global counts, mass and series), plus ``ranks`` and ``imbalance``.

    ``particles``: the full set on rank 0 (others None), on every rank, or each rank's
    piece (``nearshore.setup.build_particles_on_ranks``; see :func:`distribute`). ``decomposition = (nx, ny)`` (default (size, 1)); ``balance``:
    ``"time"`` (TimeBalancer on the measured time per step), ``"count"`` (CountBalancer on
    the owned count) or ``"off"`` (bounds stay; the imbalance is still measured), every
    ``balance_every`` steps. The measured time of a rank is the time of its step kernels:
    from the start of the step (sleeve rebuild check) to the end of ``solver.step``, less the
    time inside the halo's collectives and rebuilds (mostly waiting for slower ranks, which
    would otherwise make every rank look equally loaded) and without the ``on_step``
    callbacks (their reductions wait too). ``balance_clock="cpu"`` takes it as process CPU
    time, which a rank that shares its core with other processes does not inflate by the
    time it waits descheduled (wall time does); ``"wall"`` as wall time. Per window the balancer gets the *median* step of the
    ``balance_every`` steps, so a step that compiles, a rebuild spike or an OS hiccup does
    not move the boundaries. The result carries ``round_times`` (what the balancer got,
    rounds x ranks), ``round_cpu``, ``round_wall`` (both clocks) and ``round_counts``
    (owned particles). ``balance_clock="model"`` (default) balances T_r = f_r . c, the
    counts f_r (owned fluid weighted by its support's fill rho_i / rho0, the other owned
    particles, ghosts) times per-particle costs c fitted to the
    last ``MODEL_ROUNDS`` rounds' measured CPU times (:func:`fit_step_costs`; ``step_costs``
    in the result). Why: the CPU time of a rank on a shared core is inflated too (SMT and
    cache contention), by 20-30 % in single windows on this project's 2-core machine, and
    a balancer fed those times moves bounds on a load that is balanced (a still layer:
    work imbalance 8 % mean, 20 % max, against 0 with the model; benchmarks/bench_scaling.py
    --front --still). The fitted costs follow a change of the machine's speed, but one
    rank's noise no longer moves a boundary. The recorded ``imbalance`` is always the
    measured one (CPU clock, or wall for ``"wall"``). With the model clock the time
    balancer places the bounds directly on the cost map of the particles (predicted half a
    window ahead; ``placement="map"``, :func:`nearshore.balance.cost_map_bounds`; the
    costs of the last ``MODEL_ROUNDS`` rounds, the prior ``PRIOR_STEP_COSTS`` before
    ``MAP_MIN_ROUNDS``); its first grid weighs walls
    ``WALL_COST_WEIGHT`` of a fluid particle. ``balancer_options`` go to the
    balancer (``damping``, ``lead``, ``min_width``, ``placement``, ``map_lead``). ``skin`` defaults to one spacing.

    Checkpoints: every ``checkpoint_every`` steps (with ``out_dir``) each rank writes
    ``out_dir/checkpoint_rRRRR.h5`` (its owned particles, solver, grid and balancer, the
    loop's books, probes and snapshot index) right after a sleeve rebuild; ``restart =
    out_dir/checkpoint.h5`` (each rank reads its own file) resumes on the same number of
    ranks. A rebuild of the same owned particles is deterministic, so with
    ``balance="count"`` or ``"off"`` the resumed run is bit-identical to the straight one;
    with ``"time"`` the bounds depend on measured times, as in any run. ``stateful`` (name ->
    object with ``state``/``load_state``, e.g. the inflow buffer or expanding walls) go into
    each rank's checkpoint as that rank's state and come back from it on restart; so does
    ``rng`` (the rank's own numpy Generator used by its callbacks).

    An instability (the solver's InstabilityError on any rank, or a stable dt that is not a
    positive number) is made known to every rank in the step it happens (one allreduce a
    step); each rank then writes the last good state it kept (every ``keep_every`` steps,
    as on one rank) to ``out_dir/checkpoint_last_good_rRRRR.h5``, and the lowest failing
    rank raises the error with where and when and those files named, while the others
    sleep until the job's abort (nearshore.mpi.abort_on_error) ends them: one rank writes
    the run's summary."""
    import pathlib

    from . import checkpoint as ckpt
    from .balance import CountBalancer, TimeBalancer, imbalance
    from .eisph import EISPH
    from .model import (CheckpointClock, NearshoreResult, _check, _escape_of, _instability_error,
                        _make_instability, _mass_error, _next_dt, _smoothing_length)
    from .output import DEFAULT_FIELDS, SnapshotWriter
    from .probes import Probes

    fields = DEFAULT_FIELDS if fields is None else fields
    stateful = dict(stateful or {})
    for name in stateful:
        _check("stateful", name, name not in ("run", "mpi", "balancer", "probes", "snapshots",
                                              "escape"),
               "a name the run loop keeps for its own state")
    _check("balance", balance, balance in BALANCE_MODES, f"allowed are {BALANCE_MODES}")
    _check("balance_clock", balance_clock, balance_clock in BALANCE_CLOCKS,
           f"allowed are {BALANCE_CLOCKS}")
    _check("balance_every", balance_every,
           isinstance(balance_every, (int, np.integer)) and balance_every > 0, "must be an integer > 0 (steps)")
    _check("duration", duration, np.isfinite(duration) and duration > 0, "must be a finite number > 0")
    for name, v in (("max_steps", max_steps), ("checkpoint_every", checkpoint_every)):
        _check(name, v, v is None or (isinstance(v, (int, np.integer)) and v > 0),
               "must be None or an integer > 0 (steps)")
    _check("keep_every", keep_every, isinstance(keep_every, (int, np.integer)) and keep_every > 0,
           "must be an integer > 0 (steps)")
    decomposition = (comm.size, 1) if decomposition is None else tuple(decomposition)
    _check("decomposition", decomposition, len(decomposition) == 2, "must be (nx, ny)")
    on_step = tuple(on_step) if not callable(on_step) else (on_step,)
    if solver is not None:
        raise ValueError("solver: give params on several ranks; each rank builds its own solver")
    out = pathlib.Path(out_dir) if out_dir is not None else None

    with _mpi.abort_on_error(comm):
        skin = float(params.spacing) if skin is None else float(skin)
        support = 2.0 * params.h
        snap = None
        if restart is not None:
            snap = ckpt.load_checkpoint(rank_path(restart, comm.rank))
            meta = snap["extra"]["mpi"]
            if int(meta["ranks"]) != comm.size:
                raise ValueError(f"restart={restart}: written on {meta['ranks']} ranks, this run has {comm.size}")
            grid = SliceGrid.from_state(meta["grid"])
            P = snap["particles"]
        else:
            grid = make_grid(comm, particles, decomposition, support + skin, domain,
                             weigh_walls=balance == "time")
            P = distribute(comm, particles, grid)
        # fluid that left the box (nearshore.escape): removed from the owned rows, booked
        # per rank, summed at the end. One already outside goes now (no ghosts yet), before
        # the solver sizes its runaway speed on it; the start mass holds it, its book too
        escape = _escape_of(P, params)
        mass_start = global_counts(comm, P)["fluid_mass"]
        if escape is not None and snap is None:
            escape(P)
        solver = EISPH(P, params)
        if snap is not None:
            ckpt.restore(snap, solver)
            if escape is not None:
                if "escape" in snap["extra"]:
                    escape.load_state(snap["extra"]["escape"])
                escape(P)           # a checkpoint written before the escape existed
        halo = Halo(comm, grid, P, solver, skin, rebuild_every)
        opts = dict(balancer_options or {})
        if balance == "time":
            balancer = TimeBalancer(grid, balance_every=balance_every, **opts)
        elif balance == "count":
            balancer = CountBalancer(grid, balance_every=balance_every, **opts)
        else:
            balancer = None
        dim = P.dim
        end_time = float(start_time) + float(duration)
        writer = SnapshotWriter(out, dim, fields, dtype, comm=comm) if out is not None else None
        probe_set = None
        if isinstance(probes, Probes):
            probe_set = probes
        elif probes:
            with owned_only(P):
                probe_set = Probes(list(probes), P, params.spacing, _smoothing_length(solver, params))
        books = _Books(mass_start)
        t = float(start_time)
        if snap is not None:
            missing = [k for k in stateful if k not in snap["extra"]]
            _check("restart", restart, not missing, f"the checkpoint lacks the state of {missing}")
            parts = {"run": books, **stateful}
            if balancer is not None and "balancer" in snap["extra"]:
                parts["balancer"] = balancer
            if writer is not None and "snapshots" in snap["extra"]:
                parts["snapshots"] = writer
            if probe_set is not None and "probes" in snap["extra"]:
                parts["probes"] = probe_set
            t, _ = ckpt.restore(snap, None, parts, rng)
            if books.rebuilds is not None:
                # the count goes on from the checkpoint's (its sleeve is the one rebuilt here)
                halo.rebuilds = books.rebuilds

        def snapshot(tt):
            if writer is not None:
                with owned_only(P):
                    books.snapshot_files.append(str(writer.write(P, tt)))
            books.snapshot_times.append(tt)

        def sample(tt):
            if probe_set is not None:
                rows = P.n          # with the ghosts: the fluid-side face force reads them
                with owned_only(P):
                    probe_set.sample(P, tt, comm=comm, solver=solver, rows=rows)

        def capture(tt):
            """This rank's state: its owned particles, solver, grid, balancer and books."""
            books.rebuilds = halo.rebuilds
            books.wall_total = books.wall_before + (_time.perf_counter() - wall0)
            extra = {"run": books, "mpi": {"ranks": comm.size, "rank": comm.rank, "grid": grid.state()},
                     **stateful}
            if escape is not None:
                extra["escape"] = escape
            if balancer is not None:
                extra["balancer"] = balancer
            if writer is not None:
                extra["snapshots"] = writer
            if probe_set is not None:
                extra["probes"] = probe_set
            with owned_only(P):
                return ckpt.capture(P, solver, extra, time=tt, step=books.steps, rng=rng)

        def write_checkpoint(tt):
            halo.rebuild()        # the restart rebuilds the same sleeve from the same owned rows
            ckpt.write_snapshot(rank_path(out / "checkpoint.h5", comm.rank), capture(tt))

        instability = _instability_error()

        def stop_unstable(err, tt):
            """Every rank: keep the last good state; the lowest failing rank raises."""
            me = comm.rank if err is not None else comm.size
            failing = int(_mpi.allreduce_min(float(me), comm))
            where = ""
            if out is not None:
                mine = ckpt.write_snapshot(rank_path(out / "checkpoint_last_good.h5", comm.rank),
                                           last_good)
                where = (f"; last good state (t = {last_good['time']:.6g} s, step "
                         f"{last_good['step']}) written to {mine} and each other rank's "
                         f"checkpoint_last_good_rRRRR.h5 beside it")
            comm.Barrier()          # every rank's state is on disk before the abort lands
            if comm.rank != failing:
                _mpi.idle_barrier(comm)     # the failing rank never joins: the abort ends it
                raise RuntimeError("the run stopped on another rank's instability")
            again = type(err)(f"{err} [run stopped at step {books.steps + 1}, t = {tt:.6g} s, "
                              f"on rank {comm.rank} of {comm.size}{where}]")
            again.__dict__.update(err.__dict__)     # step, time, particle id, position, quantity
            again.last_good = where and rank_path(out / "checkpoint_last_good.h5", comm.rank)
            raise again from err

        if snap is None:
            snapshot(t)
            sample(t)
        clock = CheckpointClock(checkpoint_every, checkpoint_interval, start_time, t)
        every = snapshot_every
        bar = None
        if progress and comm.rank == 0:
            from tqdm import tqdm
            bar = tqdm(total=float(duration), initial=float(t - start_time), unit="s",
                       desc=f"nearshore x{comm.size}")
        tol = 1e-12 * max(1.0, abs(end_time))
        steps_here = 0
        wall0 = _time.perf_counter()
        last_good = capture(t)
        while end_time - t > tol and (max_steps is None or steps_here < max_steps):
            tic = _time.perf_counter()
            c0, s0, sc0 = _time.process_time(), halo.sync_s, halo.sync_cpu
            halo.before_step()
            dt_stable, which = solver.stable_dt()
            if not (np.isfinite(dt_stable) and dt_stable > 0):
                # the same on every rank (a global minimum): rank 0 reports it
                stop_unstable(_make_instability(instability, f"stable dt = {dt_stable} ({which}) "
                                                f"at t = {t}") if comm.rank == 0 else None, t)
            target = min(start_time + books.k_next * every, end_time) if every is not None else end_time
            dt, lands = _next_dt(t, dt_stable, target)
            no = P.n_owned
            failed = None
            try:
                solver.step(dt)
            except instability as err:      # raised after the step's last exchange
                failed = err
            if _mpi.allreduce_max(0.0 if failed is None else 1.0, comm) > 0.0:
                stop_unstable(failed, t)
            # the load is the step kernels' own time: the rebuild and the halo's collectives
            # (waiting for slower ranks) and the callbacks after the step are left out
            load_wall = (_time.perf_counter() - tic) - (halo.sync_s - s0)
            load_cpu = (_time.process_time() - c0) - (halo.sync_cpu - sc0)
            load = load_wall if balance_clock == "wall" else load_cpu   # "model" fits to CPU
            nf, wf = _fluid_work(P.kind, P.density, no, 1.0 / P.rho0)
            books.win.append((load, load_wall, load_cpu, wf, no - nf, P.n - no))
            t = target if lands else t + dt
            id0 = P.next_id
            for cb in on_step:
                cb(t, P, solver)
            # particles the callbacks made (inflow rows, expanding walls) took ids from this
            # rank's counter: one Allgather makes them unique over the ranks
            renumber_new(comm, P, id0)
            if escape is not None:
                # after the callbacks, as on one process; a rank that removed dropped its
                # ghosts, so the sleeve is rebuilt on every rank where any did (one
                # allreduce_max when none did)
                halo.settle(escape(P) > 0, ())
            books.steps += 1
            steps_here += 1
            toc = _time.perf_counter()
            books.t_load += load
            books.n_load += 1
            books.wall.append(toc - tic)
            books.loads.append(load)
            books.count.append(no)
            books.dts.append(dt)
            key = str(which) if dt == dt_stable else "clip"
            books.limits[key] = books.limits.get(key, 0) + 1
            if books.steps % probe_every == 0:
                sample(t)
            if lands and (every is not None or end_time - t <= tol):
                snapshot(t)
                books.k_next += 1
            if books.steps % balance_every == 0:
                grow_outer_bounds(grid, P, support + skin, comm)
                # the median step of the window: one step's compile, rebuild spike or a
                # descheduled slice of a shared core would shift the mean, not the median;
                # the counts are means over the window (the times were measured on them)
                win = np.asarray(books.win).reshape(-1, 6) if books.win else np.zeros((1, 6))
                mine = np.r_[np.median(win[:, :3], axis=0), win[:, 3:].mean(axis=0), P.n_owned]
                got = np.empty(7 * comm.size)
                comm.Allgather(np.ascontiguousarray(mine), got)       # one collective per round
                got = got.reshape(comm.size, 7)
                times = np.ascontiguousarray(got[:, 0])
                books.round_times.append(times.tolist())
                books.round_wall.append(got[:, 1].tolist())
                books.round_cpu.append(got[:, 2].tolist())
                books.round_feats.append(got[:, 3:6].tolist())
                books.round_counts.append(got[:, 6].round().astype(np.int64).tolist())
                if balance_clock == "model":
                    # the balancer gets T_r = f_r . c, with the per-particle costs c fitted to the
                    # measured CPU times of the last rounds (the same data on every rank, so
                    # the same c and the same bounds); a rank's noise (a shared core, a
                    # cache-thrashing neighbour) then moves c for all ranks alike, and not
                    # the boundaries
                    books.costs = fit_step_costs(books.round_feats[-MODEL_ROUNDS:],
                                                 books.round_cpu[-MODEL_ROUNDS:]).tolist()
                    model = got[:, 3:6] @ np.asarray(books.costs)
                    books.round_model.append(model.tolist())
                if balancer is not None:
                    if balance == "count":
                        balancer.update(got[:, 6].copy())
                    elif balance_clock == "model" and balancer.placement == "map":
                        # two ranks give one ratio per round: three costs need a few rounds
                        use = books.costs if len(books.round_feats) >= MAP_MIN_ROUNDS \
                            else PRIOR_STEP_COSTS
                        xb, yb = _cost_map_round(grid, P, use, balancer, balance_every * dt, comm)
                        balancer.place(xb, yb, model)
                    else:
                        balancer.update(model if balance_clock == "model" else times)
                    halo.rebuild()
                # the measured time imbalance is the measure that matters, whatever is balanced
                books.imbalance.append(imbalance(times))
                books.t_load, books.n_load, books.win = 0.0, 0, []
            if out is not None and clock.due(books.steps, t):
                write_checkpoint(t)
            if books.steps % keep_every == 0:
                last_good = capture(t)
            if bar is not None:
                bar.update(dt)
        # the run's wall time over its parts (a restart's books hold the time before it)
        total_wall = books.wall_before + (_time.perf_counter() - wall0)
        if bar is not None:
            bar.close()
        if probe_set is not None and out is not None and comm.rank == 0:
            probe_set.write(out / "probes.nc")
        end = global_counts(comm, P)
        k = books.steps
        count_g = np.asarray(_mpi.allreduce_sum(np.asarray(books.count, dtype=np.float64), comm)
                             ).round().astype(np.int64) if k else np.zeros(0, np.int64)
        wall_g = np.asarray(_mpi.allreduce_max(np.asarray(books.wall, dtype=np.float64), comm)) if k else np.zeros(0)
        m0 = books.mass_start
        escaped = None if escape is None else escape.books(comm)
        res = NearshoreResult(
            particles=P, solver=solver, time=t, start_time=float(start_time), steps=k,
            particle_steps=int(count_g.sum()), particles_max=int(max(count_g.max(initial=0), end["n"])),
            dt_min=min(books.dts) if k else math.nan, dt_max=max(books.dts) if k else math.nan,
            wall_s=_mpi.allreduce_max(total_wall, comm), mass_start=m0, mass_end=end["fluid_mass"],
            mass_error=_mass_error(end["fluid_mass"], 0.0 if escaped is None else escaped["mass"], m0),
            escaped=escaped,
            time_per_step=wall_g, particles_per_step=count_g, dt_per_step=np.asarray(books.dts),
            dt_limit_counts=dict(books.limits), snapshot_times=list(books.snapshot_times),
            snapshot_files=list(books.snapshot_files), probes=probe_set, out_dir=out,
            checkpoint=None if out is None or not clock.on else out / "checkpoint.h5",
            ranks=comm.size, imbalance=list(books.imbalance))
        res.halo, res.grid, res.balancer = halo, grid, balancer
        res.load_per_step = np.asarray(books.loads)
        res.round_times = np.asarray(books.round_times)     # (rounds, ranks): the balancer's input
        res.round_counts = np.asarray(books.round_counts)   # (rounds, ranks): owned particles
        res.round_wall = np.asarray(books.round_wall)       # (rounds, ranks): wall-clock kernel time
        res.round_cpu = np.asarray(books.round_cpu)         # (rounds, ranks): CPU kernel time
        res.round_feats = np.asarray(books.round_feats)     # (rounds, ranks, 3): fluid, wall, ghosts
        res.round_model = np.asarray(books.round_model)     # (rounds, ranks): modelled time (clock "model")
        res.step_costs = list(books.costs)                  # last fitted s/particle: fluid, wall, ghost
        return res


# ---------------------------------------------------------------------- validation
def dam_break_on_ranks(dim=2, steps=200, spacing=0.01, decomposition=None, balance="time", comm=None):
    """The dam break of the parallel check on the ranks of ``comm`` (column a x 2a [x 2a] at the
    west wall of a 4a x 3a [x 2a] tank, a = 0.1 m). Returns (on every rank) the global count
    and fluid mass, whether the ids at the end are the ids at the start, and the front
    (max x of the fluid) after every 10 steps."""
    from .eisph import EISPHParams
    from .exchange import allgather_rows
    from .model import run_nearshore
    from .setup import build_particles
    c = _mpi.comm() if comm is None else comm
    a = 0.1
    if dim == 2:
        P = build_particles(2, spacing, [0.0, 0.0], [4 * a, 3 * a], fluid=[{"min": [0.0, 0.0], "max": [a, 2 * a]}])
    else:
        P = build_particles(3, spacing, [0.0, 0.0, 0.0], [4 * a, 2 * a, 3 * a],
                            fluid=[{"min": [0.0, 0.0, 0.0], "max": [a, 2 * a, 2 * a]}])
    ids0 = np.sort(P.id[:P.n])
    fronts = []

    def watch(t, parts, solver):
        if solver.step_count % 10 == 0:
            fronts.append(front_position(c, parts))

    res = run_nearshore(P, EISPHParams(dim=dim, spacing=spacing), 1e3, max_steps=steps, progress=False,
                        comm=c, decomposition=decomposition or (c.size, 1), balance=balance,
                        on_step=watch)
    Q = res.particles
    g = global_counts(c, Q)
    ids = np.sort(allgather_rows(c, np.ascontiguousarray(Q.id[:Q.n_owned])) if c.size > 1 else Q.id[:Q.n])
    return {"ranks": c.size, "n": g["n"], "mass": g["fluid_mass"], "time": res.time,
            "ids_conserved": bool(ids.shape == ids0.shape and np.array_equal(ids, ids0)),
            "fronts": fronts, "imbalance": list(res.imbalance)}


def validate_ranks(ranks=(1, 2, 4), dim=2, steps=200, spacing=0.01, timeout=600):
    """For ``sojo validate``: the dam break on each rank count under mpiexec (from the venv's
    bin folder); passes when counts and ids are conserved, the mass equal to 1e-14 relative
    and the front equal to 1e-13 m at every 10th step to the 1-rank run."""
    import json
    import os
    import pathlib
    import subprocess
    import sys
    mpiexec = str(pathlib.Path(sys.executable).parent / "mpiexec")
    env = dict(os.environ, NUMBA_NUM_THREADS="1", OMP_NUM_THREADS="1")
    runs = {}
    for r in ranks:
        cmd = [mpiexec, "-n", str(r), sys.executable, "-m", "nearshore.distributed", str(dim), str(steps),
               str(spacing)]
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env)
        line = [ln for ln in p.stdout.splitlines() if ln.startswith("RESULT ")]
        if p.returncode != 0 or not line:
            return {"passed": False, "error": f"{r} ranks: {p.stderr[-2000:]}"}
        runs[r] = json.loads(line[0][7:])
    ref = runs[ranks[0]]
    out = {"ranks": list(ranks), "steps": steps, "passed": True}
    for r in ranks[1:]:
        x = runs[r]
        df = float(np.max(np.abs(np.array(x["fronts"]) - np.array(ref["fronts"]))))
        dm = abs(x["mass"] - ref["mass"]) / ref["mass"]
        out[f"front_max_diff_{r}"] = df
        out[f"mass_rel_diff_{r}"] = dm
        ok = x["n"] == ref["n"] and x["ids_conserved"] and dm <= 1e-14 and df <= 1e-13
        out["passed"] &= bool(ok)
    return out


if __name__ == "__main__":   # python -m nearshore.distributed DIM STEPS SPACING (under mpiexec)
    import json
    import sys
    _a = sys.argv[1:]
    _c = _mpi.comm()
    with _mpi.abort_on_error(_c):
        _r = dam_break_on_ranks(int(_a[0]), int(_a[1]), float(_a[2]), comm=_c)
    if _c.rank == 0:
        print("RESULT " + json.dumps(_r), flush=True)
