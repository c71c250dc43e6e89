"""Build a particle set (fluid + walls) from a geometry description (DESIGN.md §3)."""
from __future__ import annotations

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


def hydrostatic_pressure(pos, spacing, rho0=1000.0, g=9.81):
    """p = rho0 g (z_s - z + spacing/2), z_s the highest particle of the column."""
    key = np.floor(pos[:, :-1] / spacing).astype(np.int64)
    _, inv = np.unique(key, axis=0, return_inverse=True)
    inv = inv.ravel()
    top = np.full(inv.max() + 1, -np.inf)
    np.maximum.at(top, inv, pos[:, -1])
    return rho0 * g * (top[inv] - pos[:, -1] + 0.5 * spacing)
