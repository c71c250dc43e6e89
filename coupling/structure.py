"""Linear elastic response of a building to quasi-static wall pressures (scikit-fem).

The building is a 3D linear elastic solid Omega (walls, roof slab, inner walls), fixed at
its base Gamma_D (z = z_min) and loaded on the wet faces Gamma_N by the pressure p:

    find u in V (u = 0 on Gamma_D) such that for all v in V (v = 0 on Gamma_D)
        int_Omega  sigma(u) : eps(v) dx  =  int_Gamma_N  (-p n) . v ds
    eps(u) = (grad u + grad u^T) / 2,   sigma = 2 mu eps + lambda tr(eps) I,
    lambda = E nu / ((1 + nu)(1 - 2 nu)),   mu = E / (2 (1 + nu))

with n the outward unit normal (a positive pressure pushes into the wall). The bilinear
form is scikit-fem's own ``linear_elasticity(*lame_parameters(E, nu))``; the traction is a
LinearForm on a ``FacetBasis`` over the loaded facets; the base is removed by ``condense``.

Elements: second order by default (ElementHex2, the 27-node triquadratic hexahedron, or
ElementTetP2 on a tetrahedral mesh). First-order hexahedra lock in bending (their linear
fields carry parasitic shear when the wall bends): ``cases.checks.fem.fem_study`` shows it.

Outputs: displacement at the mesh vertices, von Mises stress
    sigma_vm = sqrt(1/2 [(s11-s22)^2 + (s22-s33)^2 + (s33-s11)^2] + 3 (s12^2 + s23^2 + s13^2))
per element (mean over its Gauss points), per vertex (each cell's stress evaluated at that
vertex, averaged over the cells that share it) and its maximum over Gauss points and cell
vertices; the support reactions
R = (K u - f) at the constrained DOFs, summed per component (the force the supports put
on the building, so R + F_applied = 0 at equilibrium), and F_applied = sum of f.
"""
from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
from skfem import (Basis, ElementHex1, ElementHex2, ElementTetP1, ElementTetP2,
                   ElementVector, FacetBasis, LinearForm, MeshHex, MeshTet, asm,
                   condense, solve)
from skfem.helpers import dot, sym_grad
from skfem.models.elasticity import lame_parameters, linear_elasticity, linear_stress

FACES = ("west", "east", "south", "north")
_FACE_AXIS = {"west": (0, 0), "east": (0, 1), "south": (1, 0), "north": (1, 1)}  # axis, side
MAX_ASPECT = 20.0  # in-plane element size / through-thickness element size

__all__ = ["box_mesh", "building_mesh", "building_mesh_from_scene", "solve_static", "StaticResult",
           "face_loads", "building_response", "von_mises", "write_vtu", "plot_deformed", "FACES"]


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


def building_mesh_from_scene(building, size=None, order=2):
    """``building_mesh`` from a scene's ``nearshore.buildings`` entry ({name, min, max,
    wall, openings, inner_walls}); a missing wall is an error naming the building."""
    if "wall" not in building:
        raise ValueError(f"building {building.get('name')!r}: needs 'wall' (thickness, m)")
    return building_mesh(building["min"], building["max"], building["wall"],
                         openings=building.get("openings", ()),
                         inner_walls=building.get("inner_walls", ()),
                         slab=building.get("slab", True), size=size, order=order)


def face_loads(mesh, pressure_fn, faces=None, intorder=4):
    """Normal force F = int_face p dA (N, positive into the wall) and mean pressure F / A
    (Pa) on each named boundary of ``mesh`` (default: all but ``base``), integrated on the
    same facets the FEM loads (with ``intorder`` = solve_static's facet order, 2 order + 1,
    on the same quadrature points). ``pressure_fn``: one p(x, y, z) for every face, or a
    mapping {face: p(x, y, z)} (faces not in it carry p = 0).
    Returns {face: {"force", "pressure", "area"}}."""
    from skfem import ElementHex0, ElementTetP0, Functional
    elem = ElementHex0() if isinstance(mesh, MeshHex) else ElementTetP0()
    names = [f for f in (mesh.boundaries or {}) if f != "base"] if faces is None else list(faces)

    @Functional
    def area(w):
        return 1.0 + 0.0 * w.x[0]

    out = {}
    for name in names:
        fn = _face_pressure(pressure_fn, name)
        fac = _facets(mesh, name, "faces")
        if len(fac) == 0:
            out[name] = {"force": 0.0, "pressure": 0.0, "area": 0.0}
            continue

        @Functional
        def pressure(w, fn=fn):
            return np.broadcast_to(fn(*w.x), w.x[0].shape)

        fb = FacetBasis(mesh, elem, facets=fac, intorder=intorder)
        F, A = float(asm(pressure, fb)), float(asm(area, fb))
        out[name] = {"force": F, "pressure": F / A, "area": A}
    return out


def _zero_pressure(x, y, z):
    return np.zeros(np.shape(x))


def _face_pressure(pressure_fn, name):
    """The pressure function of one face: the mapping's entry (0 where it has none) or the
    one function for all."""
    from collections.abc import Mapping
    if isinstance(pressure_fn, Mapping):
        return pressure_fn.get(name, _zero_pressure)
    return pressure_fn


def _element(mesh, order):
    if order not in (1, 2):
        raise ValueError(f"order = {order!r}: allowed 1 or 2")
    if isinstance(mesh, MeshHex):
        return ElementHex2() if order == 2 else ElementHex1()
    if isinstance(mesh, MeshTet):
        return ElementTetP2() if order == 2 else ElementTetP1()
    raise ValueError(f"mesh = {type(mesh).__name__}: expected a MeshHex or MeshTet")


def _facets(mesh, sel, name):
    """Facet indices from a boundary name, a list of names, an index array or a predicate
    f(x, y, z) -> bool evaluated at boundary facet midpoints."""
    if isinstance(sel, str):
        sel = [sel]
    if callable(sel):
        return mesh.facets_satisfying(lambda p: np.asarray(sel(*p), bool), boundaries_only=True)
    sel = list(sel)
    if sel and all(isinstance(s, str) for s in sel):
        bnd = mesh.boundaries or {}
        miss = [s for s in sel if s not in bnd]
        if miss:
            raise ValueError(f"{name} = {miss!r}: unknown boundary; the mesh has {sorted(bnd)}")
        return np.unique(np.concatenate([np.asarray(bnd[s]) for s in sel]))
    return np.asarray(sel, dtype=np.int64)


def von_mises(s):
    """sigma_vm of a stress array s[i, j, ...]."""
    return np.sqrt(0.5 * ((s[0, 0] - s[1, 1]) ** 2 + (s[1, 1] - s[2, 2]) ** 2 + (s[2, 2] - s[0, 0]) ** 2)
                   + 3.0 * (s[0, 1] ** 2 + s[1, 2] ** 2 + s[0, 2] ** 2))


@dataclass
class StaticResult:
    """Solution of ``solve_static``. Arrays at mesh vertices are (3, nverts) / (nverts,)."""
    mesh: object
    basis: object
    u: np.ndarray               # all DOFs
    displacement: np.ndarray    # (3, nverts) m
    von_mises: np.ndarray       # (nverts,) Pa, mean over adjacent cells of their value at the vertex
    von_mises_element: np.ndarray  # (nelems,) Pa, mean over the element's quadrature points
    von_mises_max: float        # Pa, max over Gauss points and cell vertices
    reactions: np.ndarray       # (3,) N, force of the fixed (clamped) supports on the solid
    reactions_total: np.ndarray  # (3,) N, clamped + roller supports
    applied: np.ndarray         # (3,) N, sum of the traction load vector
    dofs: int
    E: float
    nu: float
    order: int

    @property
    def displacement_max(self):
        return float(np.max(np.linalg.norm(self.displacement, axis=0)))

    def summary(self):
        """Plain numbers for summary.json / loads.nc."""
        return {"dofs": self.dofs, "order": self.order, "elements": int(self.mesh.t.shape[1]),
                "displacement_max": self.displacement_max, "von_mises_max": self.von_mises_max,
                "reactions": self.reactions.tolist(), "applied": self.applied.tolist(),
                "equilibrium_error": float(np.linalg.norm(self.reactions_total + self.applied)
                                           / max(np.linalg.norm(self.applied), 1e-300))}


def solve_static(mesh, E, nu, traction_facets, pressure_fn, order=2, fixed="base", roller=(),
                 intorder=None):
    """Static linear elasticity with a pressure traction t = -p n on ``traction_facets``.

    mesh: MeshHex or MeshTet (e.g. from ``building_mesh``/``box_mesh``).
    traction_facets: boundary name(s) of the mesh, facet indices, or a predicate f(x, y, z).
    pressure_fn(x, y, z): vectorised pressure in Pa (positive pushes into the solid); or a
    mapping {boundary name: pressure_fn} (then each named face carries its own pressure
    and ``traction_facets`` is not read).
    fixed: "base" (all components zero on the facets at z = z_min) or a facet selection as
    above. roller: [(axis, coordinate), ...] planes where only the displacement component
    along ``axis`` is zero (symmetry / plane strain). intorder: volume and facet
    quadrature order (default: full integration of the stiffness on affine cells, 2 x order
    on hexahedra (3x3x3 Gauss for Hex2), 2 x order - 2 on tetrahedra; 2 x order + 1 on the
    loaded facets, exact for a pressure linear on each facet).
    Returns a ``StaticResult``.
    """
    E, nu = float(E), float(nu)
    if not (np.isfinite(E) and E > 0):
        raise ValueError(f"E = {E!r}: Young's modulus must be > 0 (Pa)")
    if not (-1.0 < nu < 0.5):
        raise ValueError(f"nu = {nu!r}: Poisson's ratio must satisfy -1 < nu < 0.5")
    evec = ElementVector(_element(mesh, order))
    # scikit-fem's default for Hex2 (5x5x5 Gauss) costs 4.6x more than 3x3x3, which is
    # already exact for the stiffness of an affine (box) Hex2 cell
    vol_order = intorder if intorder is not None else (2 * order if isinstance(mesh, MeshHex) else 2 * order - 2 or 1)
    fac_order = intorder if intorder is not None else 2 * order + 1
    basis = Basis(mesh, evec, intorder=vol_order)
    lam, mu = lame_parameters(E, nu)
    K = asm(linear_elasticity(lam, mu), basis)

    from collections.abc import Mapping
    if isinstance(pressure_fn, Mapping):
        # one pressure per named face, each on its own facets (a facet belongs to one face)
        parts = [(_facets(mesh, name, "traction_facets"), fn) for name, fn in pressure_fn.items()]
    else:
        parts = [(_facets(mesh, traction_facets, "traction_facets"), pressure_fn)]
    f = np.zeros(basis.N)
    for loaded, fn in parts:
        if not len(loaded):
            continue
        fb = FacetBasis(mesh, evec, facets=loaded, intorder=fac_order)

        @LinearForm
        def traction(v, w, fn=fn):
            p = np.broadcast_to(fn(*w.x), w.x[0].shape)
            return -p * dot(w.n, v)

        f = f + asm(traction, fb)

    if isinstance(fixed, str) and fixed == "base":
        zmin = mesh.p[2].min()
        tol = 1e-9 * np.ptp(mesh.p, axis=1).max()
        clamp_f = mesh.facets_satisfying(lambda p: np.abs(p[2] - zmin) < tol, boundaries_only=True)
    else:
        clamp_f = _facets(mesh, fixed, "fixed")
    if len(clamp_f) == 0:
        raise ValueError(f"fixed = {fixed!r}: selects no boundary facets")
    clamp = basis.get_dofs(facets=clamp_f).all()
    cons = [clamp]
    tol = 1e-9 * np.ptp(mesh.p, axis=1).max()
    for axis, coord in roller:
        if axis not in (0, 1, 2):
            raise ValueError(f"roller axis = {axis!r}: allowed 0, 1, 2")
        rf = mesh.facets_satisfying(lambda p, a=axis, c=coord: np.abs(p[a] - c) < tol, boundaries_only=True)
        cons.append(basis.get_dofs(facets=rf).all(f"u^{axis + 1}"))
    D = np.unique(np.concatenate(cons))
    u = solve(*condense(K, f, D=D))

    comp = np.empty(basis.N, dtype=np.int64)
    for k, idx in enumerate(basis.split_indices()):
        comp[idx] = k
    r = K @ u - f
    reactions = np.array([r[clamp][comp[clamp] == k].sum() for k in range(3)])
    reactions_total = np.array([r[D][comp[D] == k].sum() for k in range(3)])
    applied = np.array([f[comp == k].sum() for k in range(3)])

    C = linear_stress(lam, mu)
    vm_q = von_mises(C(sym_grad(basis.interpolate(u))))   # (nelems, nqp) at Gauss points
    w = basis.dx                                           # quadrature weights x |J|
    vm_e = (vm_q * w).sum(axis=1) / w.sum(axis=1)
    # stresses at each cell's own vertices (the reference vertices taken as evaluation
    # points): in bending the peak sits on the wall surface, outside the Gauss points
    corners = (ElementHex1() if isinstance(mesh, MeshHex) else ElementTetP1()).doflocs.T
    cb = Basis(mesh, evec, quadrature=(corners, np.full(corners.shape[1], 1.0 / corners.shape[1])))
    vm_c = von_mises(C(sym_grad(cb.interpolate(u))))       # (nelems, nverts per cell)
    nv = mesh.p.shape[1]
    t = mesh.t
    vm_n = np.bincount(t.T.ravel(), weights=vm_c.ravel(), minlength=nv) / np.maximum(
        np.bincount(t.ravel(), minlength=nv), 1)
    disp = u[basis.nodal_dofs]
    vm_max = float(max(vm_q.max(), vm_c.max()))
    return StaticResult(mesh, basis, u, disp, vm_n, vm_e, vm_max, reactions,
                        reactions_total, applied, int(basis.N), E, nu, int(order))


def building_response(building, material, pressure_fn, loaded=None, size=None, order=2,
                      vtu=None, png=None):
    """Mesh a scene building, load it and solve: the one call of the ``loads`` stage.

    building: a ``nearshore.buildings`` entry; material: {E, nu}; pressure_fn(x, y, z) Pa,
    or {boundary name: pressure_fn} (then those faces are loaded, each with its own);
    loaded: boundary names to load (default: the mapping's faces, else every named face
    except the base, so both sides of every wall, the inner walls and the roof). The face
    forces are integrated on the FEM's own facet quadrature. Writes ``vtu``/``png`` if given.
    Returns (StaticResult, face_loads(...) of the loaded faces)."""
    for key in ("E", "nu"):
        if key not in material:
            raise ValueError(f"material: missing {key!r} (have {sorted(material)})")
    from collections.abc import Mapping
    mesh = building_mesh_from_scene(building, size=size, order=order)
    if loaded is None:
        loaded = list(pressure_fn) if isinstance(pressure_fn, Mapping) else \
            [f for f in mesh.boundaries if f != "base"]
    names = list(loaded)
    res = solve_static(mesh, material["E"], material["nu"], names, pressure_fn, order=order)
    faces = face_loads(mesh, pressure_fn, names, intorder=2 * order + 1)
    if vtu is not None:
        write_vtu(vtu, res)
    if png is not None:
        plot_deformed(png, res)
    return res, faces


def write_vtu(path, result):
    """structure.vtu: hexahedra (or tetrahedra) with point data ``displacement`` (m, 3
    components) and ``von_mises`` (Pa), cell data ``von_mises_element``. Written to
    ``path.part`` then renamed, and read back with meshio to prove it parses."""
    import meshio
    mesh = result.mesh
    ctype = "hexahedron" if isinstance(mesh, MeshHex) else "tetra"
    cells = mesh.t.T
    if ctype == "hexahedron":
        # scikit-fem orders hex vertices differently from VTK: map through vertex coordinates
        cells = _hex_to_vtk(mesh)
    m = meshio.Mesh(mesh.p.T, [(ctype, cells)],
                    point_data={"displacement": result.displacement.T.copy(),
                                "von_mises": result.von_mises},
                    cell_data={"von_mises_element": [result.von_mises_element]})
    path = os.fspath(path)
    part = path + ".part"
    meshio.write(part, m, file_format="vtu")
    back = meshio.read(part, file_format="vtu")
    if back.points.shape != m.points.shape or "displacement" not in back.point_data:
        raise RuntimeError(f"{part}: VTU did not read back intact")
    os.replace(part, path)
    return path


def _hex_to_vtk(mesh):
    """Reorder each hexahedron's vertices to VTK's convention (bottom face counter-
    clockwise, then top face), using local coordinates relative to the element's centroid."""
    p = mesh.p[:, mesh.t]                      # (3, 8, nelems)
    c = p.mean(axis=1, keepdims=True)
    s = np.sign(p - c)                          # (+-1) per axis: the corner each vertex is at
    # VTK order: (-,-,-), (+,-,-), (+,+,-), (-,+,-), then z = +
    want = np.array([[-1, -1, -1], [1, -1, -1], [1, 1, -1], [-1, 1, -1],
                     [-1, -1, 1], [1, -1, 1], [1, 1, 1], [-1, 1, 1]], float)
    out = np.empty((mesh.t.shape[1], 8), dtype=np.int64)
    for j, wv in enumerate(want):
        hit = np.all(s == wv[:, None, None], axis=0)     # (8, nelems)
        if not np.all(hit.sum(axis=0) == 1):
            raise ValueError("write_vtu: hexahedra must be axis-aligned boxes (as building_mesh makes)")
        out[:, j] = mesh.t[np.argmax(hit, axis=0), np.arange(mesh.t.shape[1])]
    return out


def plot_deformed(path_png, result, scale=None):
    """PNG of the deformed building surface coloured by von Mises stress (matplotlib Agg).
    scale: displacement magnification (default: max displacement = 5% of the building)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection
    mesh = result.mesh
    size = np.ptp(mesh.p, axis=1).max()
    dmax = result.displacement_max
    if scale is None:
        scale = 0.05 * size / dmax if dmax > 0 else 1.0
    x = mesh.p + scale * result.displacement
    bf = mesh.boundary_facets()
    quads = mesh.facets[:, bf]                  # (4 or 3, nbf) vertex ids
    # order each quad's vertices around its centroid so the polygon does not self-cross
    pts = mesh.p[:, quads]
    cen = pts.mean(axis=1, keepdims=True)
    nrm = np.cross(pts[:, 1] - pts[:, 0], pts[:, 2] - pts[:, 0], axis=0)
    ax0 = np.argmax(np.abs(nrm), axis=0)
    a1, a2 = (ax0 + 1) % 3, (ax0 + 2) % 3
    idx = np.arange(len(bf))
    ang = np.arctan2(pts[a2, :, idx].T - cen[a2, 0, idx], pts[a1, :, idx].T - cen[a1, 0, idx])
    order = np.argsort(ang, axis=0)
    quads = np.take_along_axis(quads, order, axis=0)
    polys = np.transpose(x[:, quads], (2, 1, 0))  # (nbf, nv, 3)
    vals = result.von_mises[quads].mean(axis=0)
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    norm = matplotlib.colors.Normalize(vmin=float(vals.min()), vmax=float(vals.max()) or 1.0)
    coll = Poly3DCollection(polys, facecolors=plt.cm.viridis(norm(vals)), edgecolor="k", linewidth=0.1)
    ax.add_collection3d(coll)
    lo, hi = x.min(axis=1), x.max(axis=1)
    ax.set_xlim(lo[0], hi[0]); ax.set_ylim(lo[1], hi[1]); ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect(tuple(np.maximum(hi - lo, 1e-12)))
    ax.view_init(elev=25, azim=-125)   # from the south-west: the seaward (west) face shows
    ax.set_xlabel("x (m)"); ax.set_ylabel("y (m)"); ax.set_zlabel("z (m)")
    sm = plt.cm.ScalarMappable(norm=norm, cmap="viridis")
    fig.colorbar(sm, ax=ax, shrink=0.7, label="von Mises stress (Pa)")
    ax.set_title(f"deformed x{scale:.3g}, max |u| = {dmax:.3g} m")
    path_png = os.fspath(path_png)
    part = path_png + ".part"
    fig.savefig(part, dpi=110, format="png")
    plt.close(fig)
    os.replace(part, path_png)
    return path_png
