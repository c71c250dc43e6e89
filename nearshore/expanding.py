"""The expanding slice grid (DESIGN.md §1.4): wall particles created tile by tile as the water
reaches them, so memory and work follow the flooded area, not the site.

The wall lattice of the whole site (terrain, buildings, obstacles, domain faces) is made
once by :class:`nearshore.walls.Lattice`, but only as candidate positions, face tags and
normals. A candidate is *made* -- it becomes a wall particle in :class:`Particles` -- when a
fluid particle comes within the margin

    m = support + skin,      support = 2 h,  skin > one step's travel (max |u| dt)

of the candidate itself; it is never made before. Space is cut into tiles of ``tile``
spacings along every axis, T = tile dx (in z as well, so a tall building's roof is not
searched when water runs along its foot), only to find the candidates near a fluid
particle quickly: a fluid particle tests the candidates not yet made of the tiles within m
of it, and skips the tiles whose candidates are all made (per candidate, not per tile: why,
and the walls made per wall needed, in docs/expanding_findings.md). Activation runs after every step
(``on_step`` callback), so at the start of the next step every fluid particle is at
least ``m`` from every missing wall particle, and within the step it moves less than
``skin / 2``: no fluid particle ever has a missing wall particle within its support. That
is what makes the run identical to the run with all walls built up front (up to the order
of the sums, since the wall particles sit at other indices): :meth:`ExpandingWalls.missing_distance`
measures the invariant (the nearest missing wall particle to any fluid particle).

With MPI (``comm``, ``grid``) no rank holds the site's list: each holds the candidates its
piece of the slice grid owns and copies of those within a band of it (:meth:`ExpandingWalls.band`,
the margin plus the skins, so the fluid it owns can mark no candidate it lacks). The keys
of the candidates its fluid marks are gathered (``allgather_rows``, the union taken on every
rank), every holder flags them made, and each rank makes the ones it owns; the ghosts are
dropped first so the new particles go to the owned range, and the halo rebuilds before the
next step (its owned count changed). When the balancer moves the bounds, the owned
candidates go to their new owners (``migrate``) and the band's copies are made again
(``halo_exchange``), the particles' own two steps.

``nearshore.balance_round.covered_box`` is the plan box of the water plus the margin: the
region the slice grid needs to cover, growing as the water spreads.

Why one module of ~500 lines: ``ExpandingWalls`` is one object whose marking, making, MPI
hand-over and checkpoint all read and write the same held list (positions, keys, made flags,
tiles), kept sorted by tile and key; split, each part would reach into the others' arrays.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from . import mpi as _mpi
from .particles import FLUID, WALL
from .walls import site_lattice


@njit(cache=True)
def _mark_candidates(x, kind, n, dim, origin, inv_t, off, nt, margin, start, cpos, done, full,
                     marks):
    """marks[j] = 1 for every candidate j not yet made within ``margin`` of a fluid particle;
    returns how many were marked. Tiles with all candidates made (``full``) are skipped.
    Tile (a, b, c) of the list is the site's tile (a, b, c) + ``off``, counted from ``origin``."""
    lo = np.zeros(3, np.int64)
    hi = np.zeros(3, np.int64)
    m2 = margin * margin
    count = 0
    for i in range(n):
        if kind[i] != FLUID:
            continue
        for d in range(3):
            if d < dim:
                a = int(math.floor((x[i, d] - margin - origin[d]) * inv_t)) - off[d]
                b = int(math.floor((x[i, d] + margin - origin[d]) * inv_t)) - off[d]
                lo[d] = max(a, 0)
                hi[d] = min(b, nt[d] - 1)
            else:
                lo[d] = 0
                hi[d] = 0
        for c in range(lo[2], hi[2] + 1):
            for bb in range(lo[1], hi[1] + 1):
                for a in range(lo[0], hi[0] + 1):
                    t = a + nt[0] * (bb + nt[1] * c)
                    if full[t]:
                        continue
                    for j in range(start[t], start[t + 1]):
                        if done[j] or marks[j]:
                            continue
                        s = 0.0
                        for d in range(dim):
                            e = x[i, d] - cpos[j, d]
                            s += e * e
                        if s < m2:
                            marks[j] = 1
                            count += 1
    return count


def _bounds_key(grid):
    """What the held list was cut for: the grid's interior bounds and halo (copies; the
    outer bounds, which ``grow_outer_bounds`` moves, own nothing: the edge pieces reach to
    infinity)."""
    return (grid.x_bounds[1:-1].copy(), grid.y_bounds[:, 1:-1].copy(), float(grid.halo))


def _cut_for(grid, held) -> bool:
    """Whether ``held`` (a :func:`_bounds_key`, or None) is ``grid``'s now (no copy: this runs
    every step)."""
    return (held is not None and held[2] == float(grid.halo)
            and np.array_equal(grid.x_bounds[1:-1], held[0])
            and np.array_equal(grid.y_bounds[:, 1:-1], held[1]))


class ExpandingWalls:
    """Wall particles made tile by tile when the water comes near (``on_step`` callback).

    Parameters
    ----------
    positions, face, normal : the candidate wall particles (k, dim), (k,), (k, dim): the
        whole site's (e.g. from :meth:`from_geometry`), or a rank's held list
        (:meth:`from_pieces`).
    spacing : particle spacing dx (m); every wall particle has mass rho0 dx^dim.
    support : kernel support radius 2 h (m).
    skin : extra margin (m) beyond the support, more than one step's travel (the CFL limit bounds it by cfl h = 0.325 dx);
        default one spacing.
    tile : tile edge in spacings (default 8).
    comm, grid : for MPI runs (each rank makes the candidates it owns).
    keys : each candidate's number over the whole site (default 0 .. k-1, the list's order);
        a held list's order and the ranks' messages go by it.
    low : the whole site's smallest candidate coordinates (default the list's own), so that
        every rank's tiles are the site's.
    own : which candidates this rank owns (default all).
    """

    def __init__(self, positions, face, normal, spacing, support, skin=None, tile=8,
                 faces=(), comm=None, grid=None, keys=None, low=None, own=None):
        pos = np.ascontiguousarray(positions, dtype=np.float64)
        if pos.ndim != 2 or pos.shape[1] not in (2, 3):
            raise ValueError(f"positions: expected (k, 2) or (k, 3), got shape {pos.shape}")
        if not spacing > 0:
            raise ValueError(f"spacing={spacing!r}: must be > 0 (m)")
        if not support > 0:
            raise ValueError(f"support={support!r}: must be > 0 (m)")
        skin = 1.0 * spacing if skin is None else float(skin)
        if not skin > 0:
            raise ValueError(f"skin={skin!r}: must be > 0 (m)")
        if int(tile) != tile or tile < 1:
            raise ValueError(f"tile={tile!r}: must be an integer >= 1 (spacings)")
        self.dim = pos.shape[1]
        self.dx, self.support, self.skin = float(spacing), float(support), skin
        self.margin = self.support + self.skin
        self.T = int(tile) * self.dx
        self.comm, self.grid = comm, grid
        self.faces = [dict(f) for f in faces]
        k = pos.shape[0]
        self.origin = np.zeros(3)
        if low is None and k:
            low = pos.min(axis=0)
        if low is not None and np.all(np.isfinite(low)):
            self.origin[:self.dim] = np.asarray(low, dtype=np.float64) - 1e-9 * self.T
        keys = np.arange(k, dtype=np.int64) if keys is None else np.asarray(keys, dtype=np.int64)
        own = np.ones(k, dtype=bool) if own is None else np.asarray(own, dtype=bool)
        self._index(pos, np.asarray(face, dtype=np.int32), np.asarray(normal, dtype=np.float64),
                    keys, np.zeros(k, dtype=bool), own)
        # the grid the list was cut for (None: the whole site's list, the same on every rank)
        self._held_for = None
        self.cuts = 0             # times the held list was cut to a grid (on this rank)
        self.created = 0          # wall particles made (on this rank)
        self.history = []         # (time, particles made so far), one entry per activation

    def _cells(self, pos) -> np.ndarray:
        """The site's tile (a, b, c) of each position (k, 3), counted from ``origin``."""
        cell = np.floor((pos - self.origin[:self.dim]) / self.T).astype(np.int64)
        return cell if self.dim == 3 else np.c_[cell, np.zeros(pos.shape[0], np.int64)]

    def _index(self, pos, face, normal, keys, done, own) -> None:
        """Hold these candidates, sorted by tile (c, b, a) and within a tile by key -- the
        whole site's order restricted to them, so every rank makes its walls in the order
        one rank would -- with the tiles' start offsets and the all-made flags."""
        k = pos.shape[0]
        cell = self._cells(pos)
        self.off = cell.min(axis=0) if k else np.zeros(3, np.int64)
        cell -= self.off
        self.nt = cell.max(axis=0) + 1 if k else np.ones(3, dtype=np.int64)
        tid = cell[:, 0] + self.nt[0] * (cell[:, 1] + self.nt[1] * cell[:, 2])
        order = np.lexsort((keys, tid))
        self.pos = np.ascontiguousarray(pos[order])
        self.face = np.ascontiguousarray(face[order])
        self.normal = np.ascontiguousarray(normal[order])
        self.key = np.ascontiguousarray(keys[order])
        self.done = np.ascontiguousarray(done[order])        # candidates made
        self.own = np.ascontiguousarray(own[order])          # this rank's (made here)
        self._by_key = np.argsort(self.key, kind="stable")
        self._sorted_keys = self.key[self._by_key]
        ntile = int(self.nt.prod())
        self.start = np.zeros(ntile + 1, dtype=np.int64)
        np.cumsum(np.bincount(tid, minlength=ntile), out=self.start[1:])
        # tiles whose candidates are all made
        self.active = np.bincount(tid[~done], minlength=ntile) == 0
        self._marks = np.zeros(k, dtype=np.uint8)
        self._tree = None

    @classmethod
    def from_geometry(cls, dim, spacing, domain_min, domain_max, obstacles=(), buildings=(),
                      terrain=None, open=("top",), h_factor=1.3, terrain_walls="lattice", **kw):
        """Candidates from :class:`nearshore.walls.Lattice`, the same walls
        :func:`nearshore.setup.build_particles` makes (same lattice, masks and normals)."""
        lat = site_lattice(dim, spacing, domain_min, domain_max, obstacles, buildings, terrain,
                           open, h_factor, terrain_walls)
        wall = lat.wall_mask()
        return cls(lat.points[wall], lat.face[wall], lat.normals()[wall], spacing,
                   2.0 * h_factor * spacing, faces=lat.faces, **kw)

    @classmethod
    def from_pieces(cls, particles, comm, spacing, support, grid=None, **kw):
        """Collective: the candidates of a set built piece by piece
        (``nearshore.setup.build_particles_on_ranks``): each rank holds its piece's wall
        particles (it owns them) and copies of those within the band of ``grid`` (default
        ``particles.piece_grid``; :meth:`band`) that its neighbours own. A candidate's key
        is its wall particle's id, so the keys' order is the whole lattice's order of its
        wall points: the list :meth:`from_geometry` makes, cut to the pieces, with no rank
        holding the whole list. The caller removes the wall particles from its piece."""
        from .exchange import halo_exchange
        P = particles
        grid = getattr(P, "piece_grid", None) if grid is None else grid
        n = P.n
        w = np.flatnonzero(P.kind[:n] == WALL)
        rows = {"key": np.ascontiguousarray(P.id[:n][w], dtype=np.int64),
                "pos": np.ascontiguousarray(P.position[:n][w]),
                "face": np.ascontiguousarray(P.face[:n][w], dtype=np.int32),
                "normal": np.ascontiguousarray(P.normal[:n][w])}
        low = rows["pos"].min(axis=0) if w.size else np.full(P.dim, math.inf)
        low = -np.asarray(_mpi.allreduce_max(-low, comm), dtype=np.float64)
        skin = kw.get("skin")
        wide = grid.copy()
        wide.halo = cls.band_width(grid, support, float(spacing) if skin is None else skin)
        ghosts = halo_exchange(comm, rows, wide.halo_targets(rows["pos"]))
        held = {f: np.concatenate([rows[f], ghosts[f]]) for f in rows}
        del rows, ghosts
        own = np.arange(held["key"].shape[0]) < w.size
        walls = cls(held["pos"], held["face"], held["normal"], spacing, support, faces=P.faces,
                    low=low, keys=held["key"], own=own, **kw)
        walls._held_for = _bounds_key(grid)
        return walls

    # ------------------------------------------------------------------ held list
    @staticmethod
    def band_width(grid, support, skin) -> float:
        """Width of the band beyond a rank's piece whose candidates it holds:
        W = margin + max(halo - support, skin), margin = support + skin. A fluid particle a
        rank owns lies within half the sleeve's skin (halo - support) of its piece at the
        start of a step (the sleeve rebuilds, migrating it, when it has moved that far),
        and moves less than half the walls' skin in the step; every candidate within the
        margin of it is then within W of the piece, so marking against the held list misses
        none."""
        return support + skin + max(float(grid.halo) - support, skin)

    def band(self, grid) -> float:
        """:meth:`band_width` of these walls on ``grid``."""
        return self.band_width(grid, self.support, self.skin)

    def _wide(self, grid):
        wide = grid.copy()
        wide.halo = self.band(grid)
        return wide

    def _hold_for(self, grid, comm) -> None:
        """Collective: cut the held list to what ``grid`` gives this rank -- the candidates
        it owns and those within :meth:`band` of its piece -- handing the owned ones to
        their new owners (``migrate``) and the band's copies to their holders
        (``halo_exchange``); a no-op while the grid's bounds are those it was cut for."""
        if _cut_for(grid, self._held_for):
            return
        from .exchange import halo_exchange, migrate
        wide = self._wide(grid)
        if self._held_for is None:
            # the whole site's list, the same on every rank: keep this rank's share
            own = grid.owner(self.pos) == comm.rank
            offsets, ranks = wide.halo_targets(self.pos)
            near = np.zeros_like(own)
            near[np.repeat(np.arange(self.pos.shape[0]), np.diff(offsets))[ranks == comm.rank]] = True
            keep = own | near
            self._index(self.pos[keep], self.face[keep], self.normal[keep], self.key[keep],
                        self.done[keep], own[keep])
        else:
            o = np.flatnonzero(self.own)
            rows = {"key": self.key[o], "pos": self.pos[o], "face": self.face[o],
                    "normal": self.normal[o], "done": self.done[o].view(np.uint8)}
            rows = migrate(comm, rows, grid.owner(rows["pos"]))
            ghosts = halo_exchange(comm, rows, wide.halo_targets(rows["pos"]))
            m = rows["key"].shape[0]
            self._index(*(np.concatenate([rows[f], ghosts[f]]) for f in ("pos", "face", "normal", "key")),
                        np.concatenate([rows["done"], ghosts["done"]]).view(bool),
                        np.arange(m + ghosts["key"].shape[0]) < m)
        self._held_for = _bounds_key(grid)
        self.cuts += 1

    def _held_with(self, keys) -> np.ndarray:
        """Indices (ascending) of the held candidates whose keys are among ``keys``."""
        sk = self._sorted_keys
        at = np.searchsorted(sk, keys)
        hit = at < sk.size
        hit[hit] = sk[at[hit]] == keys[hit]
        return np.sort(self._by_key[at[hit]])

    @property
    def candidates(self) -> int:
        """Candidates held here (the whole site's on one rank): see :meth:`count_candidates`."""
        return int(self.pos.shape[0])

    def count_candidates(self, comm=None) -> int:
        """The site's candidates (collective with ``comm`` of several ranks)."""
        if self._held_for is None or comm is None or comm.size == 1:
            return self.candidates
        return int(round(_mpi.allreduce_sum(float(np.count_nonzero(self.own)), comm)))

    @property
    def tiles_active(self) -> int:
        """Tiles whose candidates are all made."""
        return int(self.active.sum())

    # ------------------------------------------------------------------ activation
    def _mark(self, P) -> int:
        m = self._marks
        m[:] = 0
        return _mark_candidates(P.position, P.kind, P.n_owned, self.dim, self.origin,
                                1.0 / self.T, self.off, self.nt, self.margin, self.start,
                                self.pos, self.done, self.active, m)

    def _marked_everywhere(self, comm) -> np.ndarray:
        """Collective: the held candidates any rank's fluid marked (one Allgatherv of keys)."""
        from .exchange import allgather_rows
        keys = np.unique(allgather_rows(comm, self.key[np.flatnonzero(self._marks)]))
        return self._held_with(keys)

    def activate(self, particles, time=0.0) -> int:
        """Make every candidate the water has come within the margin of; returns how many
        this rank made."""
        P = particles
        if not P.faces and self.faces:
            P.faces = [dict(f) for f in self.faces]
        c = self.comm
        many = c is not None and c.size > 1
        if many and self.grid is not None:
            self._hold_for(self.grid, c)
        k = self._mark(P)
        if many:
            idx = self._marked_everywhere(c)
        elif k == 0:
            return 0
        else:
            idx = np.flatnonzero(self._marks)
        if idx.size == 0:
            return 0
        self._mark_done(idx)
        if many and self.grid is not None:
            idx = idx[self.own[idx]]
            P.drop_ghosts()        # new particles join the owned range; the halo rebuilds
        self._add(P, idx)
        self.history.append((float(time), self.created))
        return int(idx.size)

    def start_on_pieces(self, particles, names, comm, grid) -> int:
        """Collective: :meth:`make_buildings` of ``names`` then :meth:`activate` at set-up,
        on a set built piece by piece: the candidates made are the whole set's (the marks of
        every rank's fluid, united), each rank adds those it owns, with the ids the whole
        set gives them (``P.next_id`` the same on every rank: made in the site's tile
        order, buildings first); ``created`` and ``history`` count all of them, as on the
        whole set before it is scattered. Returns how many were made (all ranks)."""
        from .exchange import allgather_rows
        P = particles
        self._hold_for(grid, comm)
        base = int(P.next_id)
        want = {i for i, f in enumerate(self.faces) if f.get("building") in set(names)}
        building = np.flatnonzero(np.isin(self.face, list(want)) & ~self.done) if want else \
            np.zeros(0, np.int64)
        self._mark_done(building)
        self._mark(P)
        marked = self._marked_everywhere(comm)
        self._mark_done(marked)
        made = 0
        for idx, activation in ((building, False), (marked, True)):
            mine = idx[self.own[idx]]
            cell = self._cells(self.pos[mine])
            # every rank's (tile c, b, a, key) of the group: the whole site's order of it
            rows = allgather_rows(comm, np.c_[cell[:, ::-1], self.key[mine]])
            if rows.shape[0] == 0:
                continue
            order = np.lexsort(rows.T[::-1])
            place = np.empty(rows.shape[0], dtype=np.int64)
            place[order] = np.arange(rows.shape[0])
            by_key = np.argsort(rows[:, 3])
            at = by_key[np.searchsorted(rows[by_key, 3], self.key[mine])]
            if mine.size:
                s = P.add(self.pos[mine], kind=WALL, mass=P.rho0 * self.dx ** self.dim,
                          face=self.face[mine], normal=self.normal[mine])
                P.id[s] = base + made + place[at]
            made += int(rows.shape[0])
            self.created += int(rows.shape[0])
            if activation:
                self.history.append((0.0, self.created))
        P.next_id = base + made
        self._tree = None
        return made

    def _mark_done(self, idx) -> None:
        """Candidates idx are made: flag them, and every tile whose candidates are all made."""
        if idx.size == 0:
            return
        self.done[idx] = True
        for t in np.unique(np.searchsorted(self.start, idx, side="right") - 1):
            self.active[t] = bool(self.done[self.start[t]:self.start[t + 1]].all())

    def _add(self, P, idx) -> None:
        """Candidates idx become wall particles of P (mass rho0 dx^dim, face tag, normal)."""
        if idx.size:
            P.add(self.pos[idx], kind=WALL, mass=P.rho0 * self.dx ** self.dim,
                  face=self.face[idx], normal=self.normal[idx])
        self.created += int(idx.size)
        self._tree = None

    def make_buildings(self, particles, names) -> int:
        """Make every candidate of the named buildings now (walls whose pressures a loads
        stage records from the first step); returns how many were made."""
        want = {i for i, f in enumerate(self.faces) if f.get("building") in set(names)}
        idx = np.flatnonzero(np.isin(self.face, list(want)) & ~self.done) if want else \
            np.zeros(0, np.int64)
        if idx.size == 0:
            return 0
        P = particles
        if not P.faces and self.faces:
            P.faces = [dict(f) for f in self.faces]
        self._mark_done(idx)
        self._add(P, idx)
        return int(idx.size)

    def by_building(self, comm=None) -> dict:
        """{building: (wall particles made, candidates)} for every building of the site
        (collective with ``comm`` of several ranks: each rank counts the candidates it owns)."""
        whole = self._held_for is None or comm is None or comm.size == 1
        names, counts = [], []
        for i, f in enumerate(self.faces):
            b = f.get("building")
            if b is None:
                continue
            sel = (self.face == i) & (self.own | whole)
            names.append(b)
            counts += [int(self.done[sel].sum()), int(sel.sum())]
        if not whole and counts:
            counts = np.asarray(_mpi.allreduce_sum(np.asarray(counts, dtype=np.float64), comm))
            counts = np.round(counts).astype(np.int64).tolist()
        out = {}
        for j, b in enumerate(names):
            made, cand = out.get(b, (0, 0))
            out[b] = (made + int(counts[2 * j]), cand + int(counts[2 * j + 1]))
        return out

    def state(self) -> dict:
        """The held list with its made flags (a rank's own, on N ranks) and the books."""
        held = self._held_for
        return {"key": self.key.copy(), "pos": self.pos.copy(), "face": self.face.copy(),
                "normal": self.normal.copy(), "done": self.done.copy(), "own": self.own.copy(),
                "origin": self.origin.copy(), "created": self.created,
                "history": np.array(self.history, dtype=float).reshape(-1, 2),
                "held_x": None if held is None else held[0],
                "held_y": None if held is None else held[1],
                "held_halo": None if held is None else held[2]}

    def load_state(self, d) -> None:
        if "key" not in d:
            raise ValueError("walls: a checkpoint of the expanding walls before each rank held "
                             "its own candidates; run again from the start")
        self.origin = np.asarray(d["origin"], dtype=np.float64).copy()
        self._index(np.asarray(d["pos"], dtype=np.float64), np.asarray(d["face"], dtype=np.int32),
                    np.asarray(d["normal"], dtype=np.float64), np.asarray(d["key"], dtype=np.int64),
                    np.asarray(d["done"], dtype=bool), np.asarray(d["own"], dtype=bool))
        self.created = int(d["created"])
        self.history = [tuple(r) for r in np.asarray(d["history"]).tolist()]
        self._held_for = None if d.get("held_x") is None else (
            np.asarray(d["held_x"], dtype=np.float64), np.asarray(d["held_y"], dtype=np.float64),
            float(d["held_halo"]))

    def __call__(self, t, particles, solver=None):
        """``on_step`` form: activate after each step (in a distributed run the communicator
        and the slice grid are taken from the solver's halo)."""
        halo = getattr(solver, "halo", None)
        if halo is not None:
            self.comm, self.grid = halo.comm, halo.grid
        self.activate(particles, t)

    # ------------------------------------------------------------------ checks
    def missing_distance(self, particles) -> float:
        """Distance from this rank's fluid to the nearest wall candidate not yet made that it
        holds (inf if none); the minimum over the ranks is the site's within the band.

        The invariant of the method: >= support at every step (in fact >= support + skin/2
        at the start of a step), so no fluid particle sees a missing wall particle."""
        from scipy.spatial import cKDTree
        inactive = ~self.done
        if not inactive.any():
            return math.inf
        if self._tree is None:
            self._tree = cKDTree(self.pos[inactive])
        P = particles
        no = P.n_owned
        f = P.kind[:no] == FLUID
        if not f.any():
            return math.inf
        d, _ = self._tree.query(P.position[:no][f], k=1)
        return float(d.min())


def walls_near_water(particles, radius) -> int:
    """Number of wall particles within ``radius`` of some fluid particle (e.g. the support)."""
    from scipy.spatial import cKDTree
    P = particles
    n = P.n_owned
    k = P.kind[:n]
    w = P.position[:n][k == WALL]
    f = P.position[:n][k == FLUID]
    if w.shape[0] == 0 or f.shape[0] == 0:
        return 0
    d, _ = cKDTree(f).query(w, k=1, distance_upper_bound=radius)
    return int(np.count_nonzero(d < radius))
