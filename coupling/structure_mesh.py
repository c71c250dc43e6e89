"""The building's FEM mesh (``coupling.structure`` solves on it): structured hexahedral meshes
of a solid box (``box_mesh``, a wall strip, a plate) and of a hollow box building with its
openings, roof slab and inner walls (``building_mesh``), their named boundaries, and the
refusal of a mesh with a piece that does not reach the base."""
from __future__ import annotations

import numpy as np
from skfem import MeshHex

FACES = ("west", "east", "south", "north")
_FACE_AXIS = {"west": (0, 0), "east": (0, 1), "south": (1, 0), "north": (1, 1)}  # axis, side
MAX_ASPECT = 20.0  # in-plane element size / through-thickness element size

__all__ = ["box_mesh", "building_mesh", "FACES"]


def _vec3(v, name):
    a = np.asarray(v, dtype=float).ravel()
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} = {v!r}: expected three finite numbers [x, y, z]")
    return a


def _lines(breaks, lo, hi, size, through):
    """Grid coordinates through every break point, spacing <= size, every interval split
    into at least ``through`` elements (so thin walls get ``through`` layers)."""
    tol = 1e-9 * (hi - lo)
    b = np.unique(np.clip(np.asarray(sorted(breaks), float), lo, hi))
    keep = np.concatenate([[True], np.diff(b) > tol])
    b = b[keep]
    b[-1] = hi
    out = [b[:1]]
    for a, c in zip(b[:-1], b[1:]):
        n = max(int(np.ceil((c - a) / size - 1e-9)), through)
        out.append(np.linspace(a, c, n + 1)[1:])
    return np.concatenate(out)


def _through_default(order, through):
    if order not in (1, 2):
        raise ValueError(f"order = {order!r}: allowed 1 or 2")
    need = 1 if order == 2 else 2
    if through is None:
        return need
    if int(through) < need:
        raise ValueError(f"through = {through!r}: order {order} needs >= {need} elements through "
                         "the wall thickness to resolve bending")
    return int(through)


def box_mesh(min, max, size=None, through=None, order=2, breaks=None):
    """A structured MeshHex of the solid box [min, max] (a wall strip, a plate).

    Named boundaries base, roof, west, east, south, north.
    size: largest element edge (default max extent / 8); every axis gets at least
    ``through`` elements (default 1 for order 2, 2 for order 1). breaks: optional
    {axis: [coordinates]} that must be grid lines (e.g. a water level)."""
    lo, hi = _vec3(min, "min"), _vec3(max, "max")
    if np.any(hi <= lo):
        raise ValueError(f"max = {list(hi)} must exceed min = {list(lo)} on every axis")
    through = _through_default(order, through)
    size = float(np.max(hi - lo) / 8.0 if size is None else size)
    if not size > 0:
        raise ValueError(f"size = {size!r}: must be > 0")
    extra = breaks or {}
    axes = [_lines([lo[k], hi[k], *extra.get(k, [])], lo[k], hi[k], size, through) for k in range(3)]
    return MeshHex.init_tensor(*axes).with_boundaries(_outer_names(lo, hi))


def _outer_names(lo, hi):
    tol = 1e-9 * np.max(hi - lo)
    return {
        "base": lambda p: np.abs(p[2] - lo[2]) < tol,
        "roof": lambda p: np.abs(p[2] - hi[2]) < tol,
        "west": lambda p: np.abs(p[0] - lo[0]) < tol, "east": lambda p: np.abs(p[0] - hi[0]) < tol,
        "south": lambda p: np.abs(p[1] - lo[1]) < tol, "north": lambda p: np.abs(p[1] - hi[1]) < tol,
    }


def building_mesh(min, max, wall, openings=(), inner_walls=(), slab=True, size=None, order=2,
                  through=None):
    """Hexahedral mesh of a hollow box building.

    Solid = outer walls (thickness ``wall`` inside [min, max] on the four lateral faces),
    minus ``openings`` ({face: west|east|south|north, min: [x,y,z], max: [x,y,z]}: a
    rectangular hole through that face's wall over the in-plane range of min..max), plus the
    roof slab (z > max_z - wall, if ``slab``), plus ``inner_walls`` ({min, max} solid boxes).
    No floor slab: the walls stand on the base z = min_z, which ``solve_static`` fixes.

    Built as a structured grid whose lines include every wall, opening and inner-wall
    boundary, keeping the elements whose centroid is solid (orphan nodes removed). Spacing
    <= ``size`` (default: max extent / 8, capped at MAX_ASPECT / 2 x the through-thickness
    element size); every interval, so every wall, gets at least
    ``through`` elements (default 1 for order 2, 2 for order 1). Refused: a wall that the
    mesh cannot resolve (in-plane size > MAX_ASPECT x through-thickness element size),
    openings off their face, inner walls outside the building.

    Named boundaries: base, roof, west|east|south|north (outer faces),
    west_inner|... (the room-side faces of the outer walls), roof_inner (the ceiling, with a
    slab) and inner{i}_west|... (the inner walls' faces)."""
    lo, hi = _vec3(min, "min"), _vec3(max, "max")
    ext = hi - lo
    if np.any(ext <= 0):
        raise ValueError(f"max = {list(hi)} must exceed min = {list(lo)} on every axis")
    wall = float(wall)
    if not (wall > 0 and 2 * wall < np.min(ext[:2]) and (not slab or wall < ext[2])):
        raise ValueError(f"wall = {wall!r}: must be > 0 and leave a room inside the box "
                         f"{list(ext)} (2 wall < width, depth; wall < height)")
    through = _through_default(order, through)
    if size is None:  # 8 cells along the longest side, in-plane aspect ratio <= MAX_ASPECT / 2
        size = np.minimum(np.max(ext) / 8.0, 0.5 * MAX_ASPECT * wall / through)  # (min, max are the box here)
    size = float(size)
    if not size > 0:
        raise ValueError(f"size = {size!r}: must be > 0")
    if size > MAX_ASPECT * wall / through:
        raise ValueError(f"size = {size!r} cannot resolve the wall thickness {wall}: elements "
                         f"{wall / through:g} thick may be at most {MAX_ASPECT:g}x longer "
                         f"(size <= {MAX_ASPECT * wall / through:g})")
    breaks = [[lo[k], lo[k] + wall, hi[k] - wall, hi[k]] for k in range(3)]
    breaks[2] = [lo[2], hi[2] - wall if slab else hi[2], hi[2]]
    ops = []
    for i, op in enumerate(openings):
        face = op.get("face") if isinstance(op, dict) else None
        if face not in _FACE_AXIS:
            raise ValueError(f"openings[{i}].face = {face!r}: allowed {', '.join(FACES)}")
        omin, omax = _vec3(op.get("min"), f"openings[{i}].min"), _vec3(op.get("max"), f"openings[{i}].max")
        axis, _ = _FACE_AXIS[face]
        for k in {0, 1, 2} - {axis}:
            if not (lo[k] <= omin[k] < omax[k] <= hi[k]):
                raise ValueError(f"openings[{i}] on face {face}: [{omin[k]}, {omax[k]}] along axis "
                                 f"{'xyz'[k]} lies outside the face [{lo[k]}, {hi[k]}] or is empty")
            breaks[k] += [omin[k], omax[k]]
        ops.append((face, omin, omax))
    inner = []
    for i, iw in enumerate(inner_walls):
        imin, imax = _vec3(iw.get("min"), f"inner_walls[{i}].min"), _vec3(iw.get("max"), f"inner_walls[{i}].max")
        if not np.all((lo <= imin) & (imin < imax) & (imax <= hi)):
            raise ValueError(f"inner_walls[{i}] = {{min: {list(imin)}, max: {list(imax)}}}: must be a "
                             f"non-empty box inside the building {list(lo)}..{list(hi)}")
        for k in range(3):
            breaks[k] += [imin[k], imax[k]]
        inner.append((imin, imax))
    axes = [_lines(breaks[k], lo[k], hi[k], size, through) for k in range(3)]
    mesh = MeshHex.init_tensor(*axes)
    c = mesh.p[:, mesh.t].mean(axis=1)  # element centroids (3, nelems)
    x, y, z = c
    walls = {"west": x < lo[0] + wall, "east": x > hi[0] - wall,
             "south": y < lo[1] + wall, "north": y > hi[1] - wall}
    solid = walls["west"] | walls["east"] | walls["south"] | walls["north"]
    for face, omin, omax in ops:
        axis, _ = _FACE_AXIS[face]
        inside = walls[face].copy()
        for k in {0, 1, 2} - {axis}:
            inside &= (c[k] > omin[k]) & (c[k] < omax[k])
        solid &= ~inside
    if slab:
        solid |= z > hi[2] - wall
    for imin, imax in inner:
        solid |= np.all((c > imin[:, None]) & (c < imax[:, None]), axis=0)
    mesh = mesh.remove_elements(np.nonzero(~solid)[0])
    tol = 1e-9 * np.max(ext)
    _require_supported(mesh, lo[2] + tol)
    named = {
        **_outer_names(lo, hi),
        "west_inner": lambda p: np.abs(p[0] - lo[0] - wall) < tol,
        "east_inner": lambda p: np.abs(p[0] - hi[0] + wall) < tol,
        "south_inner": lambda p: np.abs(p[1] - lo[1] - wall) < tol,
        "north_inner": lambda p: np.abs(p[1] - hi[1] + wall) < tol,
    }
    if slab:
        # the ceiling: the slab's underside over the room (water that fills a room to the top
        # pushes it up; nearshore tags it "roof.inner")
        named["roof_inner"] = lambda p: ((np.abs(p[2] - hi[2] + wall) < tol)
                                         & (p[0] > lo[0] + wall - tol) & (p[0] < hi[0] - wall + tol)
                                         & (p[1] > lo[1] + wall - tol) & (p[1] < hi[1] - wall + tol))
    for i, (imin, imax) in enumerate(inner):
        for face, (axis, side) in _FACE_AXIS.items():
            coord = imax[axis] if side else imin[axis]
            other = [k for k in range(3) if k != axis]
            named[f"inner{i}_{face}"] = (
                lambda p, a=axis, c=coord, o=other, lo_=imin, hi_=imax:
                (np.abs(p[a] - c) < tol) & np.all([(p[k] > lo_[k]) & (p[k] < hi_[k]) for k in o], axis=0))
    return mesh.with_boundaries(named)


def _require_supported(mesh, zbase):
    """Every piece of the solid must reach the base, or the stiffness matrix is singular
    (an inner wall floating in the room, a wall cut loose by openings)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    ne, nv = mesh.t.shape[1], mesh.p.shape[1]
    rows = np.repeat(np.arange(ne), mesh.t.shape[0])
    inc = coo_matrix((np.ones(rows.size), (rows, mesh.t.T.ravel())), shape=(ne, nv)).tocsr()
    n, lab = connected_components(inc @ inc.T, directed=False)
    grounded = np.unique(lab[np.any(mesh.p[2, mesh.t] < zbase, axis=0)])
    if len(grounded) < n:
        free = np.setdiff1d(np.arange(n), grounded)
        c = mesh.p[:, mesh.t[:, lab == free[0]].ravel()]
        raise ValueError("openings/inner_walls: part of the building does not reach the base "
                         f"(a piece spanning {c.min(axis=1).round(6).tolist()}..{c.max(axis=1).round(6).tolist()}); "
                         "it would float free")
