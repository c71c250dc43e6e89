"""A block of fluid particles on a square/cubic lattice and the arguments the EISPH gather
kernels take (the search grid as EISPH builds it), for direct tests of the kernels."""
from __future__ import annotations

import numpy as np

from nearshore.eisph import GRID_REACH, lattice_moments
from nearshore.kernels import SUPPORT, kernel_id
from nearshore.neighbours import CellList, NeighbourList
from nearshore.particles import FLUID

RHO0 = 1000.0


class Lattice:
    """``side`` particles a side, spacing dx, centred on the origin; h = h_factor dx,
    eta = 0.1 h (EISPHParams' defaults).  ``interior``: the particles whose whole kernel
    support (2h) lies inside the block."""

    def __init__(self, dim, side=15, dx=0.1, h_factor=1.4, kernel="wendland"):
        self.dim, self.dx, self.h = dim, dx, h_factor * dx
        self.kid = kernel_id(kernel)
        self.eta2 = (0.1 * self.h) ** 2
        ax = (np.arange(side) - (side - 1) / 2) * dx
        grids = np.meshgrid(*([ax] * dim), indexing="ij")
        self.x = np.ascontiguousarray(np.stack([g.ravel() for g in grids], axis=1))
        self.n = self.x.shape[0]
        self.kind = np.full(self.n, FLUID, dtype=np.int8)
        self.mass = np.full(self.n, RHO0 * dx ** dim)
        self.rho = np.full(self.n, RHO0)
        self.free = np.zeros(self.n, dtype=np.int8)
        half = (side - 1) / 2 * dx
        self.interior = np.all(np.abs(self.x) <= half - SUPPORT * self.h + 1e-9, axis=1)
        assert self.interior.sum() > 0
        self.S, self.M, self.K, self.A = lattice_moments(dim, dx, self.h, self.kid, self.eta2)
        self.grid = CellList(dim, SUPPORT * self.h / GRID_REACH)
        self.grid.build(self.x, self.n)
        self.nlist = NeighbourList()     # unused (use_list = 0) unless a test plans it

    def cell_args(self):
        g = self.grid
        return g.lo, g.inv_cs, g.nc, GRID_REACH, g.cell_start, g.sorted_idx

    def walls_args(self):
        """density's arguments after r_list: the walls' sums not known (searched in full)."""
        g = self.grid
        return g.lo, g.inv_cs, g.nc, g.cell_start, g.sorted_idx, np.zeros(self.n), 0

    def appended_args(self):
        """predict's arguments after the list's: no appended rows."""
        g = self.grid
        return g.lo, g.inv_cs, g.nc, g.cell_start, g.sorted_idx, 0

    def list_args(self, use_list=0):
        """A reader's list arguments: the whole list (written here with r_list = 2h, so all
        of it lies within 2h: its ``near`` part)."""
        nl = self.nlist
        return nl.start, nl.count, nl.index, use_list

    def writer_args(self, use_list=0):
        """density's list arguments: the counts, the counts within 2h, the list."""
        nl = self.nlist
        return nl.start, nl.count, nl.near, nl.index, use_list
