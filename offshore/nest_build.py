r"""Building a nested hierarchy (``offshore.nesting``) from the base grid and the layout: the
centres of a level's cells with its ghost ring, its bed (its own, or its parent's interpolated
bilinearly; the parent's bed under a nest set to the nest's mean), its RasterModelGrid, its
initial state carried over from its parent, and ``build_nested``, which makes the
``NestedShallowWater`` of them."""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from landlab import RasterModelGrid

from . import fv
from .nest_layout import LevelGeometry
from .nesting import SCHEMES, NestedShallowWater, NestLevel
from .raster import raster_grid
from .shallow_water import ShallowWater

__all__ = ["level_grid", "ghost_centres", "average_beds", "prolong_surface", "bilinear",
           "level_beds", "build_nested", "bed_points"]


def bilinear(x, y, f, X, Y) -> np.ndarray:
    """f(y, x) on nodes (x, y) bilinearly at points (X, Y), clamped at the table's edges."""
    from .bathymetry import _bilinear
    return _bilinear(np.asarray(x, float), np.asarray(y, float), np.asarray(f, float),
                     np.asarray(X, float), np.asarray(Y, float))


def ghost_centres(geom: LevelGeometry) -> tuple[np.ndarray, np.ndarray]:
    """Centres (X, Y), shape (ny + 2G, nx + 2G), of a level's cells with its ghost ring."""
    G = fv.G
    xs = geom.x0 + geom.dx * np.arange(-G, geom.nx + G)
    ys = geom.y0 + geom.dx * np.arange(-G, geom.ny + G)
    return np.meshgrid(xs, ys)


def bed_points(bathymetry, X, Y, base_dir: str = ".") -> np.ndarray:
    """A nest's own bathymetry (a profile or ``{file, variable}`` mapping, as
    ``offshore.bathymetry``) at points (X, Y); a DEM bilinear and clamped at its edges (the ghost
    ring may reach a cell past a DEM cut to the nest)."""
    import os

    from .bathymetry import _bilinear, bed_at
    if "file" not in bathymetry:
        return bed_at(bathymetry, X, Y, base_dir=base_dir)
    import xarray as xr
    path = os.path.join(base_dir, str(bathymetry["file"]))
    with xr.open_dataset(path) as ds:
        da = ds[bathymetry["variable"]].transpose("y", "x").sortby("x").sortby("y").load()
    return _bilinear(da["x"].values.astype(float), da["y"].values.astype(float),
                     np.asarray(da.values, float), np.asarray(X, float), np.asarray(Y, float))


def level_beds(levels: Sequence[LevelGeometry], base_bathymetry, nest_bathymetry,
               base_dir: str = "."):
    """The base grid (``offshore.bathymetry.make_grid``) and each level's own bed:
    ``[(geometry, z (ny, nx), z over its cells and ghost ring (ny + 2G, nx + 2G), None for
    the base)]``, base first.  ``nest_bathymetry[name]``: the nest's bathymetry mapping, or None
    for its parent's bed interpolated bilinearly (before ``average_beds``)."""
    from .bathymetry import make_grid

    g0 = levels[0]
    ext = (g0.x0, g0.x0 + (g0.nx - 1) * g0.dx, g0.y0, g0.y0 + (g0.ny - 1) * g0.dx)
    grid = make_grid(ext, g0.dx, base_bathymetry, base_dir=base_dir)
    out = [(g0, grid.at_node["topographic__elevation"].reshape(g0.ny, g0.nx).copy(), None)]
    G = fv.G
    for g in levels[1:]:
        X, Y = ghost_centres(g)
        p, zp, _ = out[g.parent]
        spec = nest_bathymetry.get(g.name)
        zpad = bilinear(p.x, p.y, zp, X, Y) if spec is None else bed_points(spec, X, Y, base_dir)
        out.append((g, np.ascontiguousarray(zpad[G:-G, G:-G]), zpad))
    return grid, out


def level_grid(geom: LevelGeometry, z: np.ndarray) -> RasterModelGrid:
    """The level's RasterModelGrid (nodes at its cell centres) with ``topographic__elevation``."""
    grid = raster_grid((geom.ny, geom.nx), geom.dx, (geom.x0, geom.y0))
    grid.add_field("topographic__elevation",
                   np.ascontiguousarray(np.asarray(z, float).reshape(-1)), at="node", units="m",
                   clobber=True)
    return grid


def average_beds(geoms: Sequence[LevelGeometry], beds: list[np.ndarray]) -> None:
    """Set each parent's bed under a nest to the mean of the nest's bed, finest first (in place;
    ``beds[k]`` is level k's (ny, nx) bed): the parent's surface under a nest is then the
    nest's mean surface."""
    for k in sorted(range(1, len(geoms)), key=lambda k: -geoms[k].depth):
        g = geoms[k]
        r = g.ratio
        zc = beds[k].reshape(g.j1 - g.j0 + 1, r, g.i1 - g.i0 + 1, r)
        beds[g.parent][g.j0:g.j1 + 1, g.i0:g.i1 + 1] = zc.mean(axis=(1, 3))


def prolong_surface(xp, yp, eta_p, h_p, u_p, v_p, X, Y, z, h_dry=1e-6):
    """A parent's state carried onto points (X, Y) over the bed z there: eta, u, v bilinear over
    the parent's wet nodes only (weights renormalised; a point with no wet node around it is
    dry), h = max(0, eta - z).  Interpolating the surface of wet nodes keeps a lake at rest at
    rest and keeps the dry land's bed elevation out of the sea level.  Returns (h, u, v)."""
    xp, yp = np.asarray(xp, float), np.asarray(yp, float)
    X, Y = np.asarray(X, float), np.asarray(Y, float)
    wet = (np.asarray(h_p) > h_dry).astype(float)
    i = np.clip(np.searchsorted(xp, X) - 1, 0, xp.size - 2)
    j = np.clip(np.searchsorted(yp, Y) - 1, 0, yp.size - 2)
    sx = np.clip((X - xp[i]) / (xp[i + 1] - xp[i]), 0.0, 1.0)
    sy = np.clip((Y - yp[j]) / (yp[j + 1] - yp[j]), 0.0, 1.0)
    corners = ((j, i, (1 - sx) * (1 - sy)), (j, i + 1, sx * (1 - sy)),
               (j + 1, i, (1 - sx) * sy), (j + 1, i + 1, sx * sy))
    wsum = sum(wk * wet[jj, ii] for jj, ii, wk in corners)
    out = []
    for f in (eta_p, u_p, v_p):
        f = np.asarray(f, float)
        acc = sum(wk * wet[jj, ii] * f[jj, ii] for jj, ii, wk in corners)
        out.append(np.where(wsum > 0, acc / np.where(wsum > 0, wsum, 1.0), 0.0))
    eta, u, v = out
    h = np.where(wsum > 0, np.maximum(eta - z, 0.0), 0.0)
    return h, np.where(h > 0, u, 0.0), np.where(h > 0, v, 0.0)


def build_nested(base_grid, geometries: Sequence[LevelGeometry], bed_fns=None, state_fns=None,
                 boundaries=None, **sw_kw) -> NestedShallowWater:
    """A ``NestedShallowWater`` from the base grid and the layout.

    ``base_grid``: the base RasterModelGrid with ``topographic__elevation`` and (optionally) its
    initial ``surface_water__depth`` and velocities (still water and rest if absent); its bed is
    changed in place under the nests (``average_beds``).  ``bed_fns[k]``: callable (X, Y) -> z
    for level k >= 1 (None or missing: the parent's bed interpolated bilinearly, before the
    averaging), evaluated at the level's cells and ghost ring.  ``state_fns[k]``: callable
    (x, y, z) -> (h, u, v) on the level's nodes (1D x, y; (ny, nx) z), None or missing: the
    parent's initial state carried over (``prolong_surface``).  ``boundaries``: the base grid's;
    ``sw_kw``: the ShallowWater options of every level (scheme fv2)."""
    geoms = list(geometries)
    if sw_kw.get("scheme", "fv2") not in SCHEMES:
        raise ValueError(f"scheme = {sw_kw.get('scheme')!r}: nested grids run scheme 'fv2' only "
                         "(its fluxes sit on the cell faces a nest shares with its parent); "
                         "the leapfrog schemes ('linear', 'nonlinear') cannot be nested")
    bed_fns = dict(enumerate(bed_fns)) if isinstance(bed_fns, (list, tuple)) else dict(bed_fns or {})
    state_fns = (dict(enumerate(state_fns)) if isinstance(state_fns, (list, tuple))
                 else dict(state_fns or {}))
    g0 = geoms[0]
    at = base_grid.at_node
    z0 = np.asarray(at["topographic__elevation"], float).reshape(g0.ny, g0.nx).copy()
    h0 = (np.asarray(at["surface_water__depth"], float).reshape(g0.ny, g0.nx).copy()
          if "surface_water__depth" in at else np.maximum(-z0, 0.0))
    u0 = (np.asarray(at["surface_water__x_velocity"], float).reshape(g0.ny, g0.nx).copy()
          if "surface_water__x_velocity" in at else np.zeros_like(z0))
    v0 = (np.asarray(at["surface_water__y_velocity"], float).reshape(g0.ny, g0.nx).copy()
          if "surface_water__y_velocity" in at else np.zeros_like(z0))
    G = fv.G
    beds, ghosts, states = [z0], [None], [(h0, u0, v0)]
    for k in range(1, len(geoms)):
        g, p = geoms[k], geoms[geoms[k].parent]
        X, Y = ghost_centres(g)
        fn = bed_fns.get(k)
        zpad = np.asarray(fn(X, Y), float) if fn is not None else \
            bilinear(p.x, p.y, beds[g.parent], X, Y)
        if zpad.shape != X.shape or not np.all(np.isfinite(zpad)):
            raise ValueError(f"nest {g.name!r}: its bed must be finite at every cell "
                             f"(shape {X.shape}), got shape {zpad.shape}")
        z = np.ascontiguousarray(zpad[G:-G, G:-G])
        sfn = state_fns.get(k)
        if sfn is not None:
            h, u, v = (np.broadcast_to(np.asarray(a, float), z.shape).copy()
                       for a in sfn(g.x, g.y, z))
        else:
            hp, up, vp = states[g.parent]
            XX, YY = np.meshgrid(g.x, g.y)
            h, u, v = prolong_surface(p.x, p.y, hp + beds[g.parent], hp, up, vp, XX, YY, z,
                                      sw_kw.get("h_dry", 1e-6))
        beds.append(z)
        ghosts.append(zpad)
        states.append((h, u, v))
    average_beds(geoms, beds)
    solvers = []
    for k, g in enumerate(geoms):
        h, u, v = states[k]
        if k == 0:
            grid = base_grid
            grid.at_node["topographic__elevation"][:] = beds[0].reshape(-1)
        else:
            grid = level_grid(g, beds[k])
        for name, val in (("surface_water__depth", h), ("surface_water__x_velocity", u),
                          ("surface_water__y_velocity", v)):
            grid.add_field(name, np.ascontiguousarray(np.asarray(val, float).reshape(-1)),
                           at="node", clobber=True)
        if k == 0:
            solvers.append(ShallowWater(grid, boundaries=boundaries, **sw_kw))
        else:
            p = solvers[g.parent]
            one_d = (not p.stepper.use_y) and g.sides[2] == "wall" and g.sides[3] == "wall"
            solvers.append(NestLevel(grid, g, ghosts[k], one_d=one_d, **sw_kw))
    return NestedShallowWater(solvers, geoms)
