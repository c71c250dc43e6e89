"""The EISPH step over MPI ranks on the slice grid (DESIGN.md §1.3): sleeve ghosts, migration,
global reductions and the balancer's cost model. The run loop, one for one rank and many, is
:func:`nearshore.model.run_nearshore`; this module does not import it.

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

    def owns(self, positions) -> np.ndarray:
        """Which of ``positions`` (k, dim) this rank owns (the slice grid's rule)."""
        return self.grid.owner(positions) == self.comm.rank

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
    particles must be owned rows (a callback that adds drops the ghosts first:
    ``P.drop_ghosts()``). Ghost copies made before this call (a callback's
    own sleeve rebuild, ``Halo.settle``) keep the provisional ids until the next rebuild;
    nothing reads a ghost's id (the solver, probes and writers use the owned rows)."""
    k = int(P.next_id - first_id)
    if comm.size == 1:
        return k            # one counter, one rank: the ids P.add gave are unique already
    no = P.n_owned
    new = np.flatnonzero(P.id[:no] >= first_id) if k else np.zeros(0, dtype=np.int64)
    if new.size != k:
        raise RuntimeError(f"{k} particles were made on this rank since id {first_id}, but "
                           f"{new.size} owned rows carry such ids; a callback that adds "
                           "particles must drop the ghosts first (P.drop_ghosts())")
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


class owned_only:
    """Context: ``P.n`` reads ``n_owned`` inside (for writers and probes that loop to n)."""

    def __init__(self, P):
        self.P = P

    def __enter__(self):
        P = self.P
        # the setting, not the property: unset (one rank, no ghosts) must stay unset, or
        # particles a callback adds later would fall outside the owned range
        self.n, self.no = P.n, P._n_owned
        P.n = P.n_owned
        P.n_owned = None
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
