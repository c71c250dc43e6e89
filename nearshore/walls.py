"""Fixed wall particles generated from geometry.

Everything lives on one lattice of spacing dx with points at domain_min + (i + 1/2) dx,
extended ``layers`` points beyond the domain on every side.  A boolean *solid* mask is the
union of
  * the slabs outside the domain behind each closed face (faces named west/east (x),
    south/north (y, 3D only), bottom/top (z); ``open`` faces get no wall; top is open by
    default),
  * solid boxes (``obstacles``),
  * terrain: points below z_t(x, y), from a slope (z_t = slope (shore_x - x), a plane
    through z = 0 at shore_x rising towards -x) or a raster DEM (x, y, z arrays; in 2D x, z),
  * buildings: hollow boxes [min, max] with wall thickness ``wall`` (side walls and roof,
    the ground is the floor), minus ``openings`` [{face, min, max}] (doors, windows: the
    opening's extent in the two directions along the face, the whole wall thickness
    across it), plus ``inner_walls`` [{min, max}].
Wall particles are the solid points within ``layers`` dx of a non-solid point (Euclidean
distance transform), so every fluid particle next to a wall has a full kernel support of
wall particles behind it: layers = ceil(2 h / dx) = 3 for h = 1.3 dx.  Building walls
thinner than the support are kept whole, so fluid on both sides of a thin wall interacts
through it (a known limit; use wall >= 3 dx where it matters).

Each building wall particle is tagged with a face id into a face table of dicts
{"name": "B1.west.outer", "building": "B1", "side": "west", "normal": [...],
 "area_per_particle": dx^(dim-1)}: side is the nearest outer plane (west/east/south/north/
roof), "outer" within the outer half of the wall thickness or within one spacing of the
outer plane (a wall one layer thick is all outer: its one pressure is the outside water's
while the flood is outside; the inner face then has no particles), else "inner"; the normal points
out of the wall into the water that loads that face.  Other wall particles have face -1.
In 2D points are [x, z] and buildings have sides west, east and roof.
"""
from __future__ import annotations

import math

import numpy as np
from scipy import ndimage

AXES = {2: (("west", "east"), ("bottom", "top")),
        3: (("west", "east"), ("south", "north"), ("bottom", "top"))}


def face_names(dim):
    return [n for pair in AXES[dim] for n in pair]


def _check_box(b, dim, what):
    try:
        lo = np.asarray(b["min"], dtype=float)
        hi = np.asarray(b["max"], dtype=float)
    except (KeyError, TypeError) as e:
        raise ValueError(f"{what}={b!r} needs 'min' and 'max' lists of length {dim}") from e
    if lo.shape != (dim,) or hi.shape != (dim,) or np.any(hi <= lo):
        raise ValueError(f"{what}={b!r}: 'min' and 'max' must have length {dim} with max > min")
    return lo, hi


class Lattice:
    """Lattice points and the solid / wall masks for one geometry."""

    def __init__(self, dim, spacing, domain_min, domain_max, layers=3, index_box=None):
        """``index_box``: ((start, stop), ...) per axis, a sub-box of the whole lattice's
        point indices (0 is the first point, ``layers`` outside the domain): only those
        points are made, with the coordinates the whole lattice gives them (each axis is
        computed whole and sliced), so a piece built anywhere is the whole lattice's
        points there, bit for bit. ``full_shape`` is the whole lattice's, ``start`` the
        box's first index."""
        if dim not in (2, 3):
            raise ValueError(f"dim={dim!r} is not allowed: use 2 or 3")
        if not spacing > 0:
            raise ValueError(f"spacing={spacing!r} must be > 0 (m)")
        self.dim, self.dx, self.layers = dim, float(spacing), int(layers)
        self.lo = np.asarray(domain_min, dtype=float)
        self.hi = np.asarray(domain_max, dtype=float)
        if self.lo.shape != (dim,) or self.hi.shape != (dim,) or np.any(self.hi <= self.lo):
            raise ValueError(f"domain_min={domain_min!r}, domain_max={domain_max!r}: need "
                             f"length {dim} with max > min")
        counts = np.ceil((self.hi - self.lo) / self.dx - 1e-9).astype(int)
        axes = [self.lo[d] + (np.arange(-layers, counts[d] + layers) + 0.5) * self.dx
                for d in range(dim)]
        self.full_axes = axes
        self.full_shape = tuple(a.size for a in axes)
        self.start = (0,) * dim
        if index_box is not None:
            box = [(max(0, int(a)), min(int(b), n)) for (a, b), n in zip(index_box, self.full_shape)]
            if len(box) != dim or any(b <= a for a, b in box):
                raise ValueError(f"index_box={index_box!r}: need {dim} (start, stop) pairs with "
                                 f"start < stop inside the lattice {self.full_shape}")
            axes = [a[i:j] for a, (i, j) in zip(axes, box)]
            self.start = tuple(i for i, _ in box)
        self.axes = axes
        self.shape = tuple(a.size for a in axes)
        grids = np.meshgrid(*axes, indexing="ij")
        self.points = np.stack([g.ravel() for g in grids], axis=1)
        self.solid = np.zeros(self.points.shape[0], dtype=bool)
        self.face = np.full(self.points.shape[0], -1, dtype=np.int32)
        self.faces: list[dict] = []
        self.inside = np.all((self.points >= self.lo) & (self.points <= self.hi), axis=1)

    def in_box(self, lo, hi):
        return np.all((self.points >= lo) & (self.points <= hi), axis=1)

    def add_domain_walls(self, open_faces=("top",)):
        names = face_names(self.dim)
        for f in open_faces:
            if f not in names:
                raise ValueError(f"open={list(open_faces)!r}: {f!r} is not a face; allowed: {names}")
        out_closed = np.zeros_like(self.solid)
        out_open = np.zeros_like(self.solid)
        for d, (lo_name, hi_name) in enumerate(AXES[self.dim]):
            below = self.points[:, d] < self.lo[d]
            above = self.points[:, d] > self.hi[d]
            (out_open if lo_name in open_faces else out_closed)[:] |= below
            (out_open if hi_name in open_faces else out_closed)[:] |= above
        self.solid |= out_closed & ~out_open

    def add_obstacle(self, box):
        lo, hi = _check_box(box, self.dim, "obstacle")
        self.solid |= self.in_box(lo, hi)

    def add_terrain(self, terrain):
        z_t = terrain_height(terrain, self.dim)
        zp = z_t(self.points[:, :-1])
        self.z_t = z_t
        self.terrain_solid = self.points[:, -1] < zp
        self.solid |= self.terrain_solid

    def follow_terrain(self):
        """Move every plan column of the domain's footprint up or down by
            s(x, y) = z_t(x, y) - dx/2 - z_top(x, y),   -dx/2 < s <= dx/2,
        z_top the highest lattice point below the terrain z_t, so the top wall layer lies
        dx/2 under the terrain and the water's first layer dx/2 over it, as on a flat floor.
        Why: on the staircase lattice a 1:25 bed at dx = 1.5 m is steps 1.5 m high (a third
        of the depth at the plant's coupling face), and the ground stands up to dx/2 off the
        DEM. Moving whole columns keeps each column's spacing exactly dx (fluid, walls,
        buildings: no gaps, no overlaps within a column; the plan spacing is unchanged);
        the still water's top then lies within dx/2 of the level. Columns outside the
        footprint (the domain's side walls) stay on the lattice. Terrain wall particles get
        the DEM's normal (-grad z_t, 1)/|.| in place of the staircase's."""
        if getattr(self, "z_t", None) is None:
            return np.zeros(self.points.shape[0])
        dx = self.dx
        plan = self.points[:, :-1]
        zt = np.asarray(self.z_t(plan), dtype=float)
        az0 = self.axes[-1][0]
        k = np.ceil((zt - az0) / dx - 1e-9) - 1.0          # index of the top point below z_t
        z_top = az0 + k * dx
        s = np.where(k >= 0, zt - 0.5 * dx - z_top, 0.0)
        footprint = np.all((plan >= self.lo[:-1]) & (plan <= self.hi[:-1]), axis=1)
        s = np.where(footprint, s, 0.0)
        self.points[:, -1] += s
        self.shift = s
        # the DEM's normal for terrain walls (buildings and obstacles keep theirs)
        own = self.terrain_solid & footprint & (self.face < 0)
        self._dem_normal = np.zeros_like(self.points)
        if own.any():
            xy = plan[own]
            grad = np.zeros((xy.shape[0], self.dim - 1))
            for d in range(self.dim - 1):
                e = np.zeros(self.dim - 1)
                e[d] = 0.5 * dx
                grad[:, d] = (np.asarray(self.z_t(xy + e)) - np.asarray(self.z_t(xy - e))) / dx
            nrm = np.concatenate([-grad, np.ones((xy.shape[0], 1))], axis=1)
            self._dem_normal[own] = nrm / np.linalg.norm(nrm, axis=1, keepdims=True)
        self._dem_own = own
        return s

    def add_building(self, b, index=0):
        dim, dx = self.dim, self.dx
        name = str(b.get("name", f"building{index}"))
        lo, hi = _check_box(b, dim, f"buildings[{index}]")
        wall = float(b.get("wall", 2 * dx))
        if not (wall > 0 and np.all(2 * wall < hi - lo)):
            raise ValueError(f"buildings[{index}].wall={wall!r} must be > 0 and thinner than "
                             f"half the building")
        ilo, ihi = lo + wall, hi - wall
        ilo[-1] = lo[-1] - 1.0  # no floor: the hollow reaches down through the ground
        outer = self.in_box(lo, hi)
        shell = outer & ~self.in_box(ilo, ihi)
        sides = self._sides()
        for k, op in enumerate(b.get("openings", [])):
            side = op.get("face")
            if side not in sides:
                raise ValueError(f"buildings[{index}].openings[{k}].face={side!r}: allowed {sides}")
            olo, ohi = _check_box(op, dim, f"buildings[{index}].openings[{k}]")
            d, upper = self._side_axis(side)
            olo, ohi = olo.copy(), ohi.copy()
            if upper:
                olo[d], ohi[d] = hi[d] - wall - 1e-9, hi[d] + 1e-9
            else:
                olo[d], ohi[d] = lo[d] - 1e-9, lo[d] + wall + 1e-9
            shell &= ~self.in_box(olo, ohi)
        # face tags for the shell: nearest outer plane, outer/inner half of the wall
        p = self.points[shell]
        dist = []
        for side in sides:
            d, upper = self._side_axis(side)
            dist.append(hi[d] - p[:, d] if upper else p[:, d] - lo[d])
        dist = np.stack(dist, axis=1)
        which = np.argmin(dist, axis=1)
        # a layer deeper than half the wall and than one spacing is inner: a wall one lattice
        # layer thick (wall < 2 dx) then has its one layer on the outer face, which the
        # flood outside loads first, rather than wherever the lattice happens to fall
        inner = dist[np.arange(p.shape[0]), which] >= max(0.5 * wall, dx)
        base = len(self.faces)
        for s, side in enumerate(sides):
            d, upper = self._side_axis(side)
            nrm = np.zeros(dim)
            nrm[d] = 1.0 if upper else -1.0
            for half, sign in (("outer", 1.0), ("inner", -1.0)):
                self.faces.append({"name": f"{name}.{side}.{half}", "building": name,
                                   "side": side, "half": half, "normal": (sign * nrm).tolist(),
                                   "area_per_particle": dx ** (dim - 1)})
        ids = base + 2 * which + inner.astype(int)
        idx = np.flatnonzero(shell)
        self.face[idx] = ids
        self.solid |= shell
        for k, w in enumerate(b.get("inner_walls", [])):
            wlo, whi = _check_box(w, dim, f"buildings[{index}].inner_walls[{k}]")
            m = self.in_box(wlo, whi) & ~self.solid
            self.faces.append({"name": f"{name}.inner_wall{k}", "building": name,
                               "side": "inner_wall", "half": "inner", "normal": [0.0] * dim,
                               "area_per_particle": dx ** (dim - 1)})
            self.face[m] = len(self.faces) - 1
            self.solid |= m

    def _sides(self):
        return ["west", "east", "roof"] if self.dim == 2 else \
            ["west", "east", "south", "north", "roof"]

    def _side_axis(self, side):
        table = {"west": (0, False), "east": (0, True), "roof": (self.dim - 1, True)}
        if self.dim == 3:
            table.update({"south": (1, False), "north": (1, True)})
        return table[side]

    def wall_mask(self):
        solid = self.solid.reshape(self.shape)
        if solid.all():     # no water at all (a piece deep in rock): the transform has no zero
            return np.zeros(solid.size, dtype=bool)
        dist = ndimage.distance_transform_edt(solid)
        return (solid & (dist <= self.layers + 1e-9)).ravel()

    def normals(self):
        """Unit normals into the water at every lattice point: -grad of the signed distance
        phi = d(to water) inside solids - d(to solid) outside, smoothed over one point;
        terrain walls that follow the DEM take its normal, and a building wall one point
        thick across its face takes the face's (``_one_point_thick``)."""
        solid = self.solid.reshape(self.shape)
        phi = ndimage.distance_transform_edt(solid) - ndimage.distance_transform_edt(~solid)
        phi = box3(phi.astype(float))
        grads = np.gradient(phi)
        nrm = -np.stack([g.ravel() for g in grads], axis=1)
        mag = np.linalg.norm(nrm, axis=1, keepdims=True)
        nrm = np.where(mag > 0, nrm / np.maximum(mag, 1e-30), 0.0)
        own = getattr(self, "_dem_own", None)
        if own is not None:
            nrm[own] = self._dem_normal[own]
        thin, face_normal = self._one_point_thick()
        nrm[thin] = face_normal
        return nrm

    def _one_point_thick(self):
        """The building wall points with no solid point on either side across their face
        (the face normal's axis), and their faces' normals. A wall one lattice point thick
        has the same signed distance on both sides, so its gradient runs along the wall: the
        plant's 1.5 m walls at 1.5 m spacing got normals up the wall (0.03, 0.13, 0.99) and
        along it (0.45, 0.89, 0) on the east face, and their load pressure, carried half a
        spacing along such a normal, lost a hydrostatic layer and read 0 with water 1.5 m
        deep against the face. Across such a wall the face's own normal is the only one."""
        solid = self.solid.reshape(self.shape)
        pts, normals = [], []
        for f, face in enumerate(self.faces):
            nv = np.asarray(face["normal"], dtype=float)
            if not nv.any():                   # inner walls: no face normal to give
                continue
            at = np.flatnonzero(self.face == f)
            if at.size == 0:
                continue
            d = int(np.argmax(np.abs(nv)))
            idx = np.unravel_index(at, self.shape)
            thin = np.ones(at.size, dtype=bool)
            for step in (-1, 1):
                j = list(idx)
                j[d] = np.clip(idx[d] + step, 0, self.shape[d] - 1)
                thin &= ~solid[tuple(j)]
            pts.append(at[thin])
            normals.append(np.broadcast_to(nv, (int(thin.sum()), self.dim)))
        if not pts:
            return np.zeros(0, dtype=np.int64), np.zeros((0, self.dim))
        return np.concatenate(pts), np.concatenate(normals)


def box3(a):
    """The mean over the 3 x 3 (x 3) points around each point, edges repeated (``mode =
    "nearest"``): along each axis in turn (a[i-1] + a[i]) + a[i+1], then / 3. The sum is
    the same at a point whatever the array's extent (``ndimage.uniform_filter`` keeps a
    running sum along each line, whose round-off depends on where the line starts), so a
    lattice piece's normals are the whole lattice's bit for bit (lattice_piece)."""
    out = np.asarray(a, dtype=float)
    for ax in range(out.ndim):
        n = out.shape[ax]
        p = np.concatenate([out.take([0], axis=ax), out, out.take([-1], axis=ax)], axis=ax)
        cut = [slice(None)] * out.ndim

        def at(k):
            cut[ax] = slice(k, k + n)
            return p[tuple(cut)]
        out = at(0) + at(1)
        out += at(2)
        out /= 3.0
        del p
    return out


def terrain_height(terrain, dim):
    """A function z_t(xy) for xy of shape (k, dim-1) from {slope, shore_x} or {x, [y,] z}."""
    if "slope" in terrain:
        slope = float(terrain["slope"])
        shore = float(terrain.get("shore_x", 0.0))
        return lambda xy: slope * (shore - xy[:, 0])
    if "z" in terrain and "x" in terrain:
        x = np.asarray(terrain["x"], dtype=float)
        z = np.asarray(terrain["z"], dtype=float)
        if dim == 2:
            if z.shape != x.shape:
                raise ValueError(f"terrain z has shape {z.shape}; expected {x.shape} like x")
            return lambda xy: np.interp(xy[:, 0], x, z)
        from scipy.interpolate import RegularGridInterpolator
        y = np.asarray(terrain["y"], dtype=float)
        if z.shape != (y.size, x.size):
            raise ValueError(f"terrain z has shape {z.shape}; expected (len(y), len(x)) = "
                             f"{(y.size, x.size)}")
        f = RegularGridInterpolator((y, x), z, bounds_error=False, fill_value=None)
        return lambda xy: f(np.stack([xy[:, 1], xy[:, 0]], axis=1))
    raise ValueError(f"terrain={terrain!r}: give {{slope, shore_x}} or {{x, y, z}} arrays")


TERRAIN_WALLS = ("following", "lattice")


def site_lattice(dim, spacing, domain_min, domain_max, obstacles=(), buildings=(), terrain=None,
                 open=("top",), h_factor=1.4, terrain_walls="lattice", index_box=None):
    """The wall lattice of a site: domain faces (less the ``open`` ones), obstacles, terrain
    and buildings, with wall layers for a full kernel support at h = h_factor * spacing.
    ``terrain_walls``: "following" moves the lattice's columns onto the terrain
    (``Lattice.follow_terrain``), "lattice" keeps the staircase. ``index_box``: only that
    sub-box of the lattice's points (``Lattice``); every step above is point by point, so
    its solid mask is the whole lattice's there, and so are the wall mask and normals at
    points far enough inside it (``PIECE_MARGIN``)."""
    if terrain_walls not in TERRAIN_WALLS:
        raise ValueError(f"terrain_walls={terrain_walls!r}: allowed {list(TERRAIN_WALLS)}")
    lat = Lattice(dim, spacing, domain_min, domain_max, layers=layers_for(h_factor),
                  index_box=index_box)
    lat.add_domain_walls(tuple(open))
    for ob in obstacles:
        lat.add_obstacle(ob)
    if terrain is not None:
        lat.add_terrain(terrain)
    for k, b in enumerate(buildings):
        lat.add_building(b, k)
    if terrain is not None and terrain_walls == "following":
        lat.follow_terrain()
    return lat


def layers_for(h_factor=1.3, support=2.0):
    return int(math.ceil(support * h_factor - 1e-9))


def piece_margin(layers, dim, normals=True):
    """Lattice points a sub-box must reach beyond the points it is built for, so that their
    wall mask (and normals) equal the whole lattice's.

    Wall mask: a solid point is a wall where its distance to the nearest non-solid point is
    <= ``layers``; that point then lies within ``layers`` index steps, inside a box grown by
    ``layers + 1`` (the distance transform sees no background beyond the box, so a point
    whose nearest water is outside reads a larger distance, never a smaller one). Normals:
    the gradient of the box-filtered signed distance reads points up to 2 steps away, whose
    distances reach ``layers + 2 sqrt(dim)`` (solid) or ``2 sqrt(dim)`` (water); a margin
    of 2 + ceil(layers + 2 sqrt(dim)) + 1 holds their nearest features too."""
    if not normals:
        return int(layers) + 1
    return 2 + int(math.ceil(layers + 2.0 * math.sqrt(dim))) + 1
