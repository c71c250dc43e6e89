"""Where a probe may stand, and which way it looks: the site's solids (obstacles, buildings
with their rooms and openings, terrain) as nearshore.probes and the scene check read them.
``check_probe_sites`` refuses a pressure probe outside the domain or inside a solid, with its
name, before a run; ``wall_normal_at`` gives a sensor on a face the face's normal into the
water; ``face_point_near`` snaps a point within a spacing of a face onto it."""
from __future__ import annotations

import numpy as np


_SIDES = {2: (("west", 0, False), ("east", 0, True), ("roof", 1, True)),
          3: (("west", 0, False), ("east", 0, True), ("south", 1, False), ("north", 1, True),
              ("roof", 2, True))}


def _boxes_of_building(b, dim):
    """The solid of a building as nearshore.walls.Lattice.add_building makes it: the shell
    [min, max] minus the hollow [min + wall, max - wall] (open below, through the ground),
    minus its openings (each through the whole wall), plus its inner walls.
    Returns (lo, hi, wall, openings [(side, axis, upper, olo, ohi)], inner walls [(lo, hi)])."""
    lo, hi = np.asarray(b["min"], float), np.asarray(b["max"], float)
    wall = float(b.get("wall", 0.0))
    ops = []
    for op in b.get("openings", ()) or ():
        side = op.get("face")
        axis, upper = {s: (a, u) for s, a, u in _SIDES[dim]}[side]
        olo, ohi = np.asarray(op["min"], float).copy(), np.asarray(op["max"], float).copy()
        if upper:
            olo[axis], ohi[axis] = hi[axis] - wall, hi[axis]
        else:
            olo[axis], ohi[axis] = lo[axis], lo[axis] + wall
        ops.append((side, axis, upper, olo, ohi))
    inner = [(np.asarray(w["min"], float), np.asarray(w["max"], float))
             for w in b.get("inner_walls", ()) or ()]
    return lo, hi, wall, ops, inner


def _strictly_inside(x, lo, hi, tol):
    return bool(np.all(x > lo + tol) and np.all(x < hi - tol))


def solid_at(point, dim, obstacles=(), buildings=(), terrain=None, tol=1e-9):
    """What solid holds ``point`` strictly inside it (more than ``tol`` from its faces):
    "obstacle k", "building NAME (wall)", "building NAME (inner wall k)", "terrain"; None
    when the point is in the open or on a face."""
    x = np.asarray(point, float)
    for k, ob in enumerate(obstacles):
        if _strictly_inside(x, np.asarray(ob["min"], float), np.asarray(ob["max"], float), tol):
            return f"obstacle {k}"
    for b in buildings:
        lo, hi, wall, ops, inner = _boxes_of_building(b, dim)
        name = b.get("name", "?")
        for k, (wlo, whi) in enumerate(inner):
            if _strictly_inside(x, wlo, whi, tol):
                return f"building {name} (inner wall {k})"
        if not _strictly_inside(x, lo, hi, tol):
            continue
        ilo, ihi = lo + wall, hi - wall
        ilo[-1] = -np.inf                      # no floor: the room reaches down through the ground
        if np.all(x >= ilo - tol) and np.all(x <= ihi + tol):
            continue                           # in the room (or on its walls' faces)
        if any(np.all(x >= olo - tol) and np.all(x <= ohi + tol) for _, _, _, olo, ohi in ops):
            continue                           # in a door or window
        return f"building {name} (wall)"
    if terrain is not None:
        z_t = float(terrain(x[None, :-1])[0])
        if x[-1] < z_t - tol:
            return "terrain"
    return None


def _rect_distance(x, axis, plane, lo, hi, holes=()):
    """Distance from x to the rectangle {r[axis] = plane, lo <= r <= hi on the other axes}
    minus ``holes`` (rectangles [olo, ohi] on it): the distance across the plane and, where
    x's foot falls outside the rectangle or into a hole, along it to the nearest solid part
    (a hole that reaches the rectangle's edge cannot be left that way)."""
    other = [c for c in range(x.size) if c != axis]
    along = 0.0
    for c in other:
        d = max(lo[c] - x[c], 0.0, x[c] - hi[c])
        along += d * d
    along = np.sqrt(along)
    if along == 0.0:
        for olo, ohi in holes:
            if all(olo[c] <= x[c] <= ohi[c] for c in other):
                exits = [x[c] - olo[c] for c in other if olo[c] > lo[c] + 1e-12] + \
                        [ohi[c] - x[c] for c in other if ohi[c] < hi[c] - 1e-12]
                along = max(along, min(exits) if exits else np.inf)
    return float(np.hypot(x[axis] - plane, along))


def wall_normal_at(point, dim, domain_min, domain_max, open_faces=("top",), obstacles=(),
                   buildings=(), terrain=None, within=None):
    """The unit normal out of the nearest solid face into the water at ``point``, or None
    when no solid face lies within ``within`` (m).

    Faces: the domain's closed faces (inner side), every obstacle face, a building's outer
    faces and roof (outwards), its room-side faces and ceiling (into the room), its inner
    walls' faces (outwards), openings cut out; terrain (-grad z_t, 1)/|.| with the vertical
    distance times its cosine. Only faces whose water side holds the point count. The
    nearest wins (P1 on Kleefsman's box face 0.021 m above the floor: the face, not the
    floor)."""
    x = np.asarray(point, float)
    lo_d, hi_d = np.asarray(domain_min, float), np.asarray(domain_max, float)
    names = [("west", "east"), ("south", "north"), ("bottom", "top")] if dim == 3 else \
        [("west", "east"), ("bottom", "top")]
    best = (np.inf, None)

    def consider(d, nrm):
        nonlocal best
        if d < best[0]:
            best = (d, np.asarray(nrm, float))

    for a, (lo_name, hi_name) in enumerate(names):
        e = np.eye(dim)[a]
        if lo_name not in open_faces:
            consider(_rect_distance(x, a, lo_d[a], lo_d, hi_d), e)
        if hi_name not in open_faces:
            consider(_rect_distance(x, a, hi_d[a], lo_d, hi_d), -e)

    def box_faces(blo, bhi, holes_by=None, inward=False):
        for a in range(dim):
            e = np.eye(dim)[a]
            for upper in (False, True):
                plane = bhi[a] if upper else blo[a]
                sign = 1.0 if upper else -1.0
                if inward:
                    sign = -sign
                # the water side only
                if sign * (x[a] - plane) < -1e-12:
                    continue
                holes = (holes_by or {}).get((a, upper), ())
                consider(_rect_distance(x, a, plane, blo, bhi, holes), sign * e)

    for ob in obstacles:
        box_faces(np.asarray(ob["min"], float), np.asarray(ob["max"], float))
    for b in buildings:
        lo, hi, wall, ops, inner = _boxes_of_building(b, dim)
        holes = {}
        for _, axis, upper, olo, ohi in ops:
            holes.setdefault((axis, upper), []).append((olo, ohi))
        box_faces(lo, hi, holes)
        ilo, ihi = lo + wall, hi - wall
        ilo[-1] = lo[-1]
        # the room's faces (normals into the room); its floor is the ground's, not a wall's
        for a in range(dim):
            e = np.eye(dim)[a]
            for upper in (False, True):
                if a == dim - 1 and not upper:
                    continue
                plane = ihi[a] if upper else ilo[a]
                sign = -1.0 if upper else 1.0
                if sign * (x[a] - plane) < -1e-12:
                    continue
                # an opening cuts the wall's room side where it cuts its outer side
                consider(_rect_distance(x, a, plane, ilo, ihi, holes.get((a, upper), ())),
                         sign * e)
        for wlo, whi in inner:
            box_faces(wlo, whi)
    if terrain is not None:
        h = 1e-4 * float(np.max(hi_d - lo_d))
        xy = x[None, :-1]
        z_t = float(terrain(xy)[0])
        grad = []
        for c in range(dim - 1):
            e = np.zeros((1, dim - 1))
            e[0, c] = h
            grad.append((float(terrain(xy + e)[0]) - float(terrain(xy - e)[0])) / (2 * h))
        nrm = np.append(-np.asarray(grad), 1.0)
        nrm /= np.linalg.norm(nrm)
        if x[-1] >= z_t - 1e-12:
            consider((x[-1] - z_t) * nrm[-1], nrm)
    if best[1] is None or (within is not None and best[0] > within):
        return None
    return best[1] + 0.0        # no -0.0 components


def face_point_near(point, within, dim, obstacles=(), buildings=(), terrain=None, tol=1e-9):
    """For a point inside a solid: the nearest point of a face along an axis, when one lies
    within ``within`` (m) of it (found by bisection on the axis rays); else None. A point in
    the open is its own answer."""
    x = np.asarray(point, float)
    if solid_at(x, dim, obstacles, buildings, terrain, tol) is None:
        return x
    best = (np.inf, None)
    for c in range(dim):
        for sgn in (-1.0, 1.0):
            e = sgn * np.eye(dim)[c]
            if solid_at(x + within * e, dim, obstacles, buildings, terrain, tol) is not None:
                continue
            a, b = 0.0, within                  # inside at a, outside at b
            for _ in range(60):
                m = 0.5 * (a + b)
                if solid_at(x + m * e, dim, obstacles, buildings, terrain, tol) is None:
                    b = m
                else:
                    a = m
            if b < best[0]:
                # just on the water side (solid_at counts tol inside a face as on it)
                best = (b, x + (b + 2 * tol) * e)
    return best[1]


def check_probe_sites(specs, dim, domain_min, domain_max, obstacles=(), buildings=(),
                      terrain=None, within=0.0):
    """Refuse (ValueError naming the probe) a pressure probe outside the domain or inside a
    solid, and a water-level probe whose plan position lies outside the domain; faces are
    allowed, and so is a point inside a solid within ``within`` (m; the scene passes one
    particle spacing, the resolution a face is known to) of its face along an axis: a sensor
    set in the wall reads that face (DESIGN.md's example puts p1 one spacing inside B1's
    0.02 m wall). ``terrain``: a function z_t(xy) (nearshore.walls.terrain_height) or None."""
    lo, hi = np.asarray(domain_min, float), np.asarray(domain_max, float)
    tol = 1e-9 * max(1.0, float(np.max(np.abs(np.concatenate([lo, hi])))))
    for spec in specs:
        kind = spec.get("kind", "pressure")
        if kind == "force":
            continue
        name = spec.get("name")
        at = np.asarray(spec.get("at", ()), float).ravel()
        m = dim if kind == "pressure" else dim - 1
        if at.size != m:
            raise ValueError(f"probe '{name}': at={at.tolist()} needs {m} coordinates")
        if np.any(at < lo[:m] - tol) or np.any(at > hi[:m] + tol):
            raise ValueError(f"probe '{name}': at={at.tolist()} lies outside the nearshore domain "
                             f"{list(lo)} .. {list(hi)}")
        if kind != "pressure":
            continue
        what = solid_at(at, dim, obstacles, buildings, terrain, tol)
        if what is not None and within > 0.0 and \
                face_point_near(at, within, dim, obstacles, buildings, terrain, tol) is not None:
            what = None                         # within one spacing of a face: on it
        if what is not None:
            raise ValueError(f"probe '{name}': at={at.tolist()} lies inside {what}; a pressure "
                             "probe must be in the water or on a solid's face")
