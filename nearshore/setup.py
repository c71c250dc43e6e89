"""Build a particle set (fluid + walls) from a geometry description (DESIGN.md §3)."""
from __future__ import annotations

import math

import numpy as np

from .particles import FLUID, WALL, Particles, copy_domain
from .walls import _check_box, site_lattice


def build_particles(dim, spacing, domain_min, domain_max, fluid=(), obstacles=(), buildings=(),
                    terrain=None, open=("top",), rho0=1000.0, still_water_level=None,
                    h_factor=1.4, g=9.81, hydrostatic=True, terrain_walls="lattice") -> Particles:
    """Fluid on the wall lattice (points at domain_min + (i + 1/2) spacing) inside the
    ``fluid`` blocks (or, when none are given, below ``still_water_level`` over the terrain),
    minus anything inside solids; walls from walls.Lattice.  All particles have mass
    rho0 spacing^dim.  With ``hydrostatic`` the fluid starts at p = rho0 g (z_s - z), z_s the
    top of the fluid in the particle's column (a spacing-wide bin).  ``terrain_walls``:
    "following" moves each plan column of the lattice onto the terrain
    (walls.Lattice.follow_terrain: the bed's wall layers and the water's first layer follow
    the DEM, the still water's top lies within dx/2 of the level), "lattice" keeps the
    staircase."""
    if not rho0 > 0:
        raise ValueError(f"rho0={rho0!r} must be > 0")
    lat = site_lattice(dim, spacing, domain_min, domain_max, obstacles, buildings, terrain, open,
                       h_factor, terrain_walls)
    wet, wall = _site_masks(lat, dim, fluid, still_water_level)
    # a lattice point inside a building room counts as fluid only if it is not solid: done
    pts_f = lat.points[wet]
    pts_w = lat.points[wall]
    P = Particles(dim, capacity=max(16, pts_f.shape[0] + pts_w.shape[0]), rho0=rho0)
    m = rho0 * spacing ** dim
    P.add(pts_f, kind=FLUID, mass=m)
    P.add(pts_w, kind=WALL, mass=m, face=lat.face[wall], normal=lat.normals()[wall])
    P.faces = lat.faces
    # the box the run loop takes escaped fluid out of (nearshore.escape)
    P.domain = copy_domain({"min": domain_min, "max": domain_max, "open": open})
    if hydrostatic and pts_f.shape[0]:
        P.pressure[: pts_f.shape[0]] = hydrostatic_pressure(pts_f, spacing, rho0, g)
    return P


def _site_masks(lat, dim, fluid, still_water_level):
    """(wet, wall) point masks of a (piece of a) site lattice."""
    wall = lat.wall_mask()
    free = lat.inside & ~lat.solid
    if fluid:
        inblock = np.zeros_like(free)
        for k, blk in enumerate(fluid):
            lo, hi = _check_box(blk, dim, f"fluid[{k}]")
            inblock |= lat.in_box(lo, hi)
        wet = free & inblock
    elif still_water_level is not None:
        wet = free & (lat.points[:, -1] < float(still_water_level))
    else:
        raise ValueError("fluid=[] and still_water_level=None: give fluid blocks or a level")
    return wet, wall


def _split(n, parts, k):
    """The k-th of ``parts`` near-equal consecutive ranges of range(n)."""
    return (n * k) // parts, (n * (k + 1)) // parts


def _column_counts(lat, wet, wall, lo, hi):
    """Per plan column (x index, y index) of the whole lattice, the wet and wall points of
    the sub-lattice ``lat`` whose x index lies in [lo, hi): (2, hi - lo, ny) int64."""
    shape = lat.shape
    a = lo - lat.start[0]
    b = hi - lat.start[0]
    f = wet.reshape(shape)[a:b].sum(axis=-1)
    w = wall.reshape(shape)[a:b].sum(axis=-1)
    if lat.dim == 2:
        f, w = f[:, None], w[:, None]
    return np.stack([f, w]).astype(np.int64)


def build_particles_on_ranks(comm, decomposition, halo, dim, spacing, domain_min, domain_max,
                             fluid=(), obstacles=(), buildings=(), terrain=None, open=("top",),
                             rho0=1000.0, still_water_level=None, h_factor=1.4, g=9.81,
                             hydrostatic=True, terrain_walls="lattice", wall_weight=1.0):
    """Each rank builds only its piece of ``build_particles``'s set: the same particles
    (position, velocity, pressure, density, mass, kind, face, normal, id: bit for bit) as
    the whole set has, where ``distribute`` would keep them, on any number of ranks.
    Collective; returns (this rank's Particles, the SliceGrid), the grid also as
    ``P.piece_grid`` (``run_nearshore`` then takes it for its first grid and keeps every
    particle).

    1. Column counts: each rank builds the lattice over its 1/N of the lattice's x indices,
       grown by ``piece_margin(layers, dim, normals=False)`` points, and counts the wet and
       wall points of each plan column (x index, y index) of its share; one
       ``allreduce_sum`` gives every rank the counts of all columns.
    2. The slice grid: ``SliceGrid.initial`` over the columns (a point per column at its plan
       position, weighed fluid + ``wall_weight`` x walls: ``make_grid``'s count quantiles on
       the lattice's columns), decomposition (nx, ny), pieces at least ``halo`` wide; the same
       on every rank (the same counts, the same arithmetic).
    3. The piece: each rank builds the lattice over its 1/N of the x indices again, in up
       to 4 chunks (each >= 2 margins wide) grown by ``piece_margin(layers, dim)`` points
       in x (the normals' reach; y and z whole),
       makes the particles of its columns, fluid then walls, each in lattice order, with
       their ids, and sends each to the rank that owns its column (one ``migrate``); a
       rank keeps what it gets in id order, the whole set's order (which ``distribute``'s
       removal keeps). Ids: the whole set numbers fluid then walls in lattice order (z
       fastest, then y, then x), so a point's id is the wet (wall: all wet + the wall)
       points of the columns before its own, from the counts of 1, plus its place in its
       column. Hydrostatic pressure reads only its own column. The slab, not the owned
       columns' box: the grid follows the run's cost, which can give one piece most of a
       dry site (the plant at 0.30 m: rank 0's box held 0.8 of the lattice).

    Memory: a rank holds its share of the lattice, never the whole (the lattice box has
    ~100 bytes a point while its normals are made); its arrays are sized to its particles
    and their sleeve (the ghosts within ``halo``), with 5 % to spare."""
    from .distributed import headroom, sleeve_count
    from .slicegrid import SliceGrid
    from .walls import Lattice, layers_for, piece_margin
    if not rho0 > 0:
        raise ValueError(f"rho0={rho0!r} must be > 0")
    nxd, nyd = (int(v) for v in decomposition)
    if nxd * nyd != comm.size:
        raise ValueError(f"decomposition=({nxd}, {nyd}): nx * ny must equal the number of "
                         f"ranks {comm.size}")
    geo = (dim, spacing, domain_min, domain_max, obstacles, buildings, terrain, open, h_factor,
           terrain_walls)
    layers = layers_for(h_factor)
    full = Lattice(dim, spacing, domain_min, domain_max, layers=layers,
                   index_box=[(0, 1)] * dim)          # the axes alone (one point)
    axes, shape = full.full_axes, full.full_shape
    del full
    nxl = shape[0]
    nyl = shape[1] if dim == 3 else 1
    rest = [(0, n) for n in shape[1:]]

    # 1. column counts over this rank's share of the x indices
    counts = np.zeros((2, nxl, nyl), dtype=np.float64)
    a, b = _split(nxl, comm.size, comm.rank)
    if b > a:
        m1 = piece_margin(layers, dim, normals=False)
        lat = site_lattice(*geo, index_box=[(a - m1, b + m1)] + rest)
        wet, wall = _site_masks(lat, dim, fluid, still_water_level)
        counts[:, a:b] = _column_counts(lat, wet, wall, a, b)
        del lat, wet, wall
    if comm.size > 1:
        from .mpi import allreduce_sum
        counts = np.asarray(allreduce_sum(counts, comm))
    counts = np.rint(counts).astype(np.int64).reshape(2, -1)      # (kind, column)

    # 2. the slice grid from the columns' counts
    cx = np.repeat(axes[0], nyl)
    cy = np.tile(axes[1], nxl) if dim == 3 else np.zeros(nxl)
    load = counts[0] + wall_weight * counts[1]
    has = (counts[0] + counts[1]) > 0
    plan = np.stack([cx, cy, np.zeros_like(cx)], axis=1) if dim == 3 else \
        np.stack([cx, np.zeros_like(cx)], axis=1)
    grid = SliceGrid.initial(nxd, nyd, plan[has], halo, weights=load[has])
    owner_col = grid.owner(plan)                                   # (columns,)

    # 3. this rank's slab of the x indices again (grown by the normals' margin), its
    # particles with their ids, then each to the rank that owns its column (one migrate):
    # a rank's lattice is its 1/N of the x indices whatever the grid gives it (the grid
    # follows the run's cost, which may put most of a dry site's walls on one piece)
    from .exchange import migrate
    n_fluid_all = int(counts[0].sum())
    mine = owner_col == comm.rank
    nf_own = int(counts[0][mine].sum())
    nw_own = int(counts[1][mine].sum())
    sleeve = sleeve_count(grid, comm.rank, plan[~mine], weights=(counts[0] + counts[1])[~mine])
    send = {"position": np.zeros((0, dim)), "pressure": np.zeros(0), "kind": np.zeros(0, np.int8),
            "face": np.zeros(0, np.int32), "normal": np.zeros((0, dim)),
            "id": np.zeros(0, np.int64)}
    dest = np.zeros(0, np.int64)
    faces = None
    m2 = max(piece_margin(layers, dim), int(math.ceil(halo / spacing)) + 1)
    # the slab in chunks of >= 2 margins' width (up to 4): the lattice's memory while its
    # normals are made is the chunk's, not the slab's
    width = max(2 * m2, -(-(b - a) // 4)) if b > a else 1
    parts = []
    for ca in range(a, b, width):
        cb = min(b, ca + width)
        lat = site_lattice(*geo, index_box=[(ca - m2, cb + m2)] + rest)
        faces = lat.faces
        wet, wall = _site_masks(lat, dim, fluid, still_water_level)
        # every point's plan column (global index); the slab's own x indices
        gi = [np.arange(s, s + k) for s, k in zip(lat.start, lat.shape)]
        colx = gi[0][:, None] * nyl + (gi[1][None, :] if dim == 3 else 0)     # (lx, ly)
        col = np.broadcast_to(colx.reshape(colx.shape + (1,)) if dim == 3 else colx,
                              lat.shape).ravel()
        inx = np.broadcast_to(((gi[0] >= ca) & (gi[0] < cb)).reshape((-1,) + (1,) * (dim - 1)),
                              lat.shape).ravel()
        fl = wet & inx
        wa = wall & inx
        for mask, kind, before, total in ((fl, FLUID, 0, 0), (wa, WALL, 1, n_fluid_all)):
            c = col[mask]
            got = np.bincount(c, minlength=counts.shape[1])[c] if c.size else c
            if c.size and not np.array_equal(got, counts[before][c]):
                raise RuntimeError("build_particles_on_ranks: a slab's column counts differ "
                                   "from the first pass's (margin too small?)")
            offs = np.concatenate([[0], np.cumsum(counts[before])])[:-1]
            place = np.arange(c.size) - np.searchsorted(c, c, side="left")
            pts = lat.points[mask]
            k = pts.shape[0]
            if kind == FLUID:
                pr = hydrostatic_pressure(pts, spacing, rho0, g) if hydrostatic and k else \
                    np.zeros(k)
                face, nrm = np.full(k, -1, np.int32), np.zeros((k, dim))
            else:
                pr = np.zeros(k)
                face, nrm = lat.face[mask].astype(np.int32), lat.normals()[mask]
            parts.append({"position": pts, "pressure": pr, "kind": np.full(k, kind, np.int8),
                          "face": face, "normal": nrm, "id": total + offs[c] + place,
                          "dest": owner_col[c]})
        del lat, wet, wall, col, inx, fl, wa
    if parts:
        send = {f: np.ascontiguousarray(np.concatenate([q[f] for q in parts]))
                for f in send}
        dest = np.concatenate([q["dest"] for q in parts]).astype(np.int64)
    del parts
    if faces is None:
        # the face table (buildings') is the same on every rank: build it on one point
        faces = site_lattice(*geo, index_box=[(0, 1)] * dim).faces
    got = migrate(comm, send, dest) if comm.size > 1 else send
    del send, dest
    order = np.argsort(got["id"], kind="stable")      # the whole set's order: fluid, walls
    n_own = order.size
    if n_own != nf_own + nw_own:
        raise RuntimeError(f"build_particles_on_ranks: rank {comm.rank} got {n_own} particles, "
                           f"its columns hold {nf_own + nw_own}")
    P = Particles(dim, capacity=headroom(n_own, sleeve), rho0=rho0)
    if n_own:
        s = P.add(got["position"][order], kind=got["kind"][order], mass=rho0 * spacing ** dim,
                  face=got["face"][order], normal=got["normal"][order])
        P.pressure[s] = got["pressure"][order]
        P.id[s] = got["id"][order]
    del got, order
    P.faces = faces
    P.next_id = int(counts.sum())
    P.domain = copy_domain({"min": domain_min, "max": domain_max, "open": open})
    P.piece_grid = grid
    return P, grid


def hydrostatic_pressure(pos, spacing, rho0=1000.0, g=9.81):
    """p = rho0 g (z_s - z + spacing/2), z_s the highest particle of the column."""
    key = np.floor(pos[:, :-1] / spacing).astype(np.int64)
    _, inv = np.unique(key, axis=0, return_inverse=True)
    inv = inv.ravel()
    top = np.full(inv.max() + 1, -np.inf)
    np.maximum.at(top, inv, pos[:, -1])
    return rho0 * g * (top[inv] - pos[:, -1] + 0.5 * spacing)
