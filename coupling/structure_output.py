"""The building's response (``coupling.structure.StaticResult``) as files: ``structure.vtu``
(ParaView: displacement and von Mises stress at the vertices, von Mises per element) and a
PNG of the deformed building surface coloured by von Mises stress."""
from __future__ import annotations

import os

import numpy as np
from skfem import MeshHex

__all__ = ["write_vtu", "plot_deformed"]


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
