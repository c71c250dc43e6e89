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
of it, and skips the tiles whose candidates are all made. (Making whole tiles whose box
comes within m, the first form of this, made 1.7 times the walls within the support of
the water at the end with 8 dx tiles, 1.53 with 1 dx tiles; per candidate it is 1.48 with
the default skin of one spacing: the lattice gives a wetted bed ceil(2h/dx) = 3 wall
layers 1, 2 and 3 dx from the nearest fluid lattice point, and only the first two lie
within 2h = 2.8 dx, so 1.5 is the floor for any margin that reaches the third layer, which
m = 2.8 dx + skin does for skin > 0.2 dx.) Activation runs after every step
(``on_step`` callback), so at the start of the next step every fluid particle is at
least ``m`` from every missing wall particle, and within the step it moves less than
``skin / 2``: no fluid particle ever has a missing wall particle within its support. That
is what makes the run identical to the run with all walls built up front (up to the order
of the sums, since the wall particles sit at other indices): :meth:`ExpandingWalls.missing_distance`
measures the invariant (the nearest missing wall particle to any fluid particle).

With MPI (``comm``, ``grid``) the candidates each rank's owned fluid marks are gathered
(``allgather_rows`` of their indices, the union taken on every rank) and each rank makes
the candidates it owns; the ghosts
are dropped first so the new particles go to the owned range, and the halo rebuilds
before the next step (its owned count changed).

:func:`covered_box` is the plan box of the water plus the margin: the region the slice
grid needs to cover, growing as the water spreads.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from . import mpi as _mpi
from .particles import FLUID, WALL
from .walls import site_lattice


@njit(cache=True)
def _mark_candidates(x, kind, n, dim, origin, inv_t, nt, margin, start, cpos, done, full, marks):
    """marks[j] = 1 for every candidate j not yet made within ``margin`` of a fluid particle;
    returns how many were marked. Tiles with all candidates made (``full``) are skipped."""
    lo = np.zeros(3, np.int64)
    hi = np.zeros(3, np.int64)
    m2 = margin * margin
    count = 0
    for i in range(n):
        if kind[i] != FLUID:
            continue
        for d in range(3):
            if d < dim:
                a = int(math.floor((x[i, d] - margin - origin[d]) * inv_t))
                b = int(math.floor((x[i, d] + margin - origin[d]) * inv_t))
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


class ExpandingWalls:
    """Wall particles made tile by tile when the water comes near (``on_step`` callback).

    Parameters
    ----------
    positions, face, normal : the candidate wall particles of the whole site (k, dim),
        (k,), (k, dim), e.g. from :meth:`from_geometry`.
    spacing : particle spacing dx (m); every wall particle has mass rho0 dx^dim.
    support : kernel support radius 2 h (m).
    skin : extra margin (m) beyond the support, more than one step's travel (the CFL limit bounds it by cfl h = 0.325 dx);
        default one spacing.
    tile : tile edge in spacings (default 8).
    comm, grid : for MPI runs (each rank makes the candidates it owns).
    """

    def __init__(self, positions, face, normal, spacing, support, skin=None, tile=8,
                 faces=(), comm=None, grid=None):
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
        self.origin = np.zeros(3)
        self.nt = np.ones(3, dtype=np.int64)
        k = pos.shape[0]
        if k:
            self.origin[:self.dim] = pos.min(axis=0) - 1e-9 * self.T
            ext = pos.max(axis=0) - self.origin[:self.dim]
            self.nt[:self.dim] = np.floor(ext / self.T).astype(np.int64) + 1
        cell = np.floor((pos - self.origin[:self.dim]) / self.T).astype(np.int64)
        if self.dim == 2:
            cell = np.c_[cell, np.zeros(k, np.int64)]
        tid = cell[:, 0] + self.nt[0] * (cell[:, 1] + self.nt[1] * cell[:, 2])
        order = np.argsort(tid, kind="stable")
        self.pos = pos[order]
        self.face = np.ascontiguousarray(np.asarray(face, dtype=np.int32)[order])
        self.normal = np.ascontiguousarray(np.asarray(normal, dtype=np.float64)[order])
        ntile = int(self.nt.prod())
        self.start = np.zeros(ntile + 1, dtype=np.int64)
        np.cumsum(np.bincount(tid, minlength=ntile), out=self.start[1:])
        self.active = np.diff(self.start) == 0      # tiles whose candidates are all made
        self.done = np.zeros(k, dtype=bool)         # candidates made
        self._marks = np.zeros(k, dtype=np.uint8)
        self.created = 0          # wall particles made (on this rank)
        self.history = []         # (time, particles made so far), one entry per activation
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
    def from_pieces(cls, particles, comm, spacing, support, **kw):
        """Collective: the candidates of a set built piece by piece
        (``nearshore.setup.build_particles_on_ranks``): every rank's wall particles, gathered
        and put in id order, which is the whole lattice's order of its wall points -- the
        list :meth:`from_geometry` makes, bit for bit, with no rank building the whole
        lattice. The candidates stay whole on every rank (a candidate's owner changes as
        the balancer moves the pieces; ``done`` is the same on every rank). The caller
        removes the wall particles from its piece."""
        from .exchange import allgather_rows
        P = particles
        n = P.n
        w = np.flatnonzero(P.kind[:n] == WALL)
        ids = allgather_rows(comm, np.ascontiguousarray(P.id[:n][w]))
        order = np.argsort(ids, kind="stable")
        del ids
        pos = allgather_rows(comm, np.ascontiguousarray(P.position[:n][w]))[order]
        face = allgather_rows(comm, np.ascontiguousarray(P.face[:n][w]))[order]
        normal = allgather_rows(comm, np.ascontiguousarray(P.normal[:n][w]))[order]
        return cls(pos, face, normal, spacing, support, faces=P.faces, **kw)

    def start_on_pieces(self, particles, names, comm, grid) -> int:
        """Collective: :meth:`make_buildings` of ``names`` then :meth:`activate` at set-up,
        on a set built piece by piece: the candidates made are the whole set's (the marks of
        every rank's fluid, united), each rank adds those ``grid`` gives it, with the ids the
        whole set gives them (``P.next_id`` the same on every rank: made in candidate order,
        buildings first); ``created`` and ``history`` count all of them, as on the whole set
        before it is scattered. Returns how many were made (all ranks)."""
        from .exchange import allgather_rows
        P = particles
        base = int(P.next_id)
        groups = []
        want = {i for i, f in enumerate(self.faces) if f.get("building") in set(names)}
        if want:
            idx = np.flatnonzero(np.isin(self.face, list(want)) & ~self.done)
            if idx.size:
                self._mark_done(idx)
                groups.append((idx, False))
        m = self._marks
        m[:] = 0
        _mark_candidates(P.position, P.kind, P.n_owned, self.dim, self.origin, 1.0 / self.T,
                         self.nt, self.margin, self.start, self.pos, self.done, self.active, m)
        idx = np.unique(allgather_rows(comm, np.flatnonzero(m).astype(np.int64)))
        if idx.size:
            self._mark_done(idx)
            groups.append((idx, True))
        made = 0
        for idx, activation in groups:
            mine = np.flatnonzero(grid.owner(self.pos[idx]) == comm.rank)
            if mine.size:
                j = idx[mine]
                s = P.add(self.pos[j], kind=WALL, mass=P.rho0 * self.dx ** self.dim,
                          face=self.face[j], normal=self.normal[j])
                P.id[s] = base + made + mine
            made += int(idx.size)
            self.created += int(idx.size)
            if activation:
                self.history.append((0.0, self.created))
        P.next_id = base + made
        self._tree = None
        return made

    @property
    def candidates(self) -> int:
        return int(self.pos.shape[0])

    @property
    def tiles_active(self) -> int:
        """Tiles whose candidates are all made."""
        return int(self.active.sum())

    # ------------------------------------------------------------------ activation
    def activate(self, particles, time=0.0) -> int:
        """Make every candidate the water has come within the margin of; returns how many
        this rank made."""
        P = particles
        if not P.faces and self.faces:
            P.faces = [dict(f) for f in self.faces]
        m = self._marks
        m[:] = 0
        k = _mark_candidates(P.position, P.kind, P.n_owned, self.dim, self.origin, 1.0 / self.T,
                             self.nt, self.margin, self.start, self.pos, self.done, self.active, m)
        c = self.comm
        if c is not None and c.size > 1:
            from .exchange import allgather_rows
            idx = np.unique(allgather_rows(c, np.flatnonzero(m).astype(np.int64)))
        elif k == 0:
            return 0
        else:
            idx = np.flatnonzero(m)
        if idx.size == 0:
            return 0
        self._mark_done(idx)
        if c is not None and c.size > 1 and self.grid is not None:
            idx = idx[self.grid.owner(self.pos[idx]) == c.rank]
            P.drop_ghosts()        # new particles join the owned range; the halo rebuilds
        self._add(P, idx)
        self.history.append((float(time), self.created))
        return int(idx.size)

    def _mark_done(self, idx) -> None:
        """Candidates idx are made: flag them, and every tile whose candidates are all made."""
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

    def by_building(self) -> dict:
        """{building: (wall particles made, candidates)} for every building of the site."""
        out = {}
        for i, f in enumerate(self.faces):
            b = f.get("building")
            if b is None:
                continue
            sel = self.face == i
            made, cand = out.get(b, (0, 0))
            out[b] = (made + int(self.done[sel].sum()), cand + int(sel.sum()))
        return out

    def state(self) -> dict:
        return {"done": self.done.copy(), "active": self.active.copy(), "created": self.created,
                "history": np.array(self.history, dtype=float).reshape(-1, 2)}

    def load_state(self, d) -> None:
        self.done[:] = np.asarray(d["done"], dtype=bool)
        self.active[:] = np.asarray(d["active"], dtype=bool)
        self.created = int(d["created"])
        self.history = [tuple(r) for r in np.asarray(d["history"]).tolist()]
        self._tree = None

    def __call__(self, t, particles, solver=None):
        """``on_step`` form: activate after each step (in a distributed run the communicator
        and the slice grid are taken from the solver's halo)."""
        halo = getattr(solver, "halo", None)
        if halo is not None:
            self.comm, self.grid = halo.comm, halo.grid
        self.activate(particles, t)

    # ------------------------------------------------------------------ checks
    def missing_distance(self, particles) -> float:
        """Distance from the fluid to the nearest wall candidate not yet made (inf if none).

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


def covered_box(particles, margin, comm=None):
    """(min, max) of the fluid's positions grown by ``margin``, over all ranks: the region
    the slice grid must cover (it grows as the water spreads)."""
    P = particles
    n = P.n_owned
    x = P.position[:n][P.kind[:n] == FLUID]
    v = np.full(2 * P.dim, -math.inf)
    if x.shape[0]:
        v[:P.dim] = -x.min(axis=0)
        v[P.dim:] = x.max(axis=0)
    if comm is not None and comm.size > 1:
        v = np.asarray(_mpi.allreduce_max(v, comm))
    return -v[:P.dim] - margin, v[P.dim:] + margin
