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

The meshes are ``coupling.structure_mesh``'s, the response's files (``structure.vtu``, the
deformed PNG) ``coupling.structure_output``'s.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from skfem import (Basis, ElementHex1, ElementHex2, ElementTetP1, ElementTetP2,
                   ElementVector, FacetBasis, LinearForm, MeshHex, MeshTet, asm,
                   condense, solve)
from skfem.helpers import dot, sym_grad
from skfem.models.elasticity import lame_parameters, linear_elasticity, linear_stress

from .structure_mesh import building_mesh
from .structure_output import plot_deformed, write_vtu

__all__ = ["building_mesh_from_scene", "solve_static", "StaticResult", "face_loads",
           "building_response", "von_mises"]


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
