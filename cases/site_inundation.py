"""The nearshore model's inundation: running maxima of flow depth and speed on a plan raster
of the site, for inundation.nc (DESIGN.md §3: the nearshore model's maxima inside its domain).

The raster has cells of ``CELL_SPACINGS`` particle spacings over the nearshore domain's plan
(3D). Every ``every`` steps, per cell: flow depth d = max over the fluid particles in the
cell of (z_i + dx/2) - z_g, with z_g the ground (terrain, or the domain floor) at the cell
centre, and speed = max |u_i|; the maxima over time are kept. Under MPI each rank bins the
particles it owns and one ``Allreduce`` (max) at the end joins them.

A cell with one splashed particle reads that particle's height: these are maxima of what
the particles did, at the particles' resolution (a depth below one spacing is not resolved).
"""
from __future__ import annotations

import numpy as np

CELL_SPACINGS = 2


class SiteInundation:
    """on_step callback ``f(t, particles, solver)`` for a 3D nearshore stage."""

    def __init__(self, near, every: int = 5, comm=None):
        from nearshore.walls import terrain_height

        from .site import site_terrain
        dx = float(near.spacing)
        self.half = 0.5 * dx
        self.cell = CELL_SPACINGS * dx
        lo, hi = np.asarray(near.domain_min[:2], float), np.asarray(near.domain_max[:2], float)
        self.nx = max(int(np.ceil((hi[0] - lo[0]) / self.cell)), 1)
        self.ny = max(int(np.ceil((hi[1] - lo[1]) / self.cell)), 1)
        self.lo = lo
        self.x = lo[0] + (np.arange(self.nx) + 0.5) * self.cell
        self.y = lo[1] + (np.arange(self.ny) + 0.5) * self.cell
        terrain = site_terrain(near)
        xx, yy = np.meshgrid(self.x, self.y)
        if terrain is not None:
            zt = terrain_height(terrain, 3)
            self.z = np.asarray(zt(np.stack([xx.ravel(), yy.ravel()], axis=1)), float).reshape(self.ny, self.nx)
        else:
            self.z = np.full((self.ny, self.nx), float(near.domain_min[2]))
        self.every = int(every)
        self.comm = comm if comm is not None and comm.size > 1 else None
        self.top = np.full(self.nx * self.ny, -np.inf)
        self.speed = np.zeros(self.nx * self.ny)
        self.calls = 0

    def __call__(self, t, particles, solver):
        self.calls += 1
        if (self.calls - 1) % self.every:
            return
        n = particles.n if self.comm is None else particles.n_owned
        f = particles.kind[:n] == 0
        if not f.any():
            return
        p = particles.position[:n][f]
        i = np.clip(((p[:, 0] - self.lo[0]) / self.cell).astype(np.int64), 0, self.nx - 1)
        j = np.clip(((p[:, 1] - self.lo[1]) / self.cell).astype(np.int64), 0, self.ny - 1)
        k = j * self.nx + i
        np.maximum.at(self.top, k, p[:, 2] + self.half)
        u = np.sqrt((particles.velocity[:n][f] ** 2).sum(axis=1))
        np.maximum.at(self.speed, k, u)

    # checkpointed with the nearshore run (per rank: each holds the maxima of what it owned)
    def state(self) -> dict:
        return {"top": self.top.copy(), "speed": self.speed.copy(), "calls": int(self.calls)}

    def load_state(self, d) -> None:
        top, speed = np.asarray(d["top"], float), np.asarray(d["speed"], float)
        if top.shape != self.top.shape or speed.shape != self.speed.shape:
            raise ValueError(f"site inundation state: a raster of {top.size} cells, this scene's "
                             f"has {self.top.size} (another nearshore domain or spacing)")
        self.top, self.speed, self.calls = top.copy(), speed.copy(), int(d["calls"])

    def result(self):
        """The maxima on the site raster, a ``cases.stage_context.MaximaMap`` (collective under
        MPI: every rank calls it)."""
        top, speed = self.top, self.speed
        if self.comm is not None:
            from nearshore.mpi import allreduce_max
            top = np.asarray(allreduce_max(top, self.comm))
            speed = np.asarray(allreduce_max(speed, self.comm))
        depth = np.maximum(top.reshape(self.ny, self.nx) - self.z, 0.0)
        depth[~np.isfinite(depth)] = 0.0
        from .stage_context import MaximaMap
        return MaximaMap(self.x, self.y, self.z, depth,
                         np.where(depth > 0, speed.reshape(self.ny, self.nx), 0.0), self.cell)


def on_offshore_nodes(site, frame, x_off, y_off):
    """The site maxima carried to the offshore grid: each offshore node inside the nearshore
    domain takes the largest site value among the site cells whose centres fall in its cell
    (nodes at spacing dx_off). Returns (mask, depth, speed) on the offshore grid."""
    ny, nx = len(y_off), len(x_off)
    depth = np.full((ny, nx), -np.inf)
    speed = np.zeros((ny, nx))
    xx, yy = np.meshgrid(site.x, site.y)
    off = frame.to_offshore(np.stack([xx.ravel(), yy.ravel()], axis=1))
    dxo = float(x_off[1] - x_off[0]) if nx > 1 else 1.0
    dyo = float(y_off[1] - y_off[0]) if ny > 1 else 1.0
    i = np.rint((off[:, 0] - x_off[0]) / dxo).astype(np.int64)
    j = np.rint((off[:, 1] - y_off[0]) / dyo).astype(np.int64)
    ok = (i >= 0) & (i < nx) & (j >= 0) & (j < ny)
    k = (j * nx + i)[ok]
    d = depth.ravel()
    s = speed.ravel()
    np.maximum.at(d, k, site.max_depth.ravel()[ok])
    np.maximum.at(s, k, site.max_speed.ravel()[ok])
    mask = np.isfinite(d.reshape(ny, nx))
    return mask, np.where(mask, d.reshape(ny, nx), 0.0), np.where(mask, s.reshape(ny, nx), 0.0)
