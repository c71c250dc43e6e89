r"""Nested grids: a base grid and nests inside it, several levels deep, two-way and conservative.

Each level is a landlab ``RasterModelGrid`` stepped by the same ``ShallowWater`` component
(``offshore.shallow_water``), scheme ``fv2`` only: its fluxes live at the cell faces, so a nest's
faces along its edge are exactly its parent's faces cut in r, and its ghost cells can hold the
parent's state (``offshore.fv``'s NEST kind).  The leapfrog schemes (``linear``, ``nonlinear``)
keep their fluxes staggered half a step from the depths and their dispersive correction is a
global solve; nesting them is refused (``SCHEMES``).

A step of a level by dt (Berger & Oliger 1984 sub-cycling; Berger & Colella 1989 refluxing):

1. each of its nests saves the parent's state over a window around it (time t0);
2. the level takes its step (t0 -> t1 = t0 + dt), recording the mass flux of every face as its
   update used it (``fv.stage``'s records, int F dt);
3. each nest then takes its own CFL steps from t0 to t1 (n = ceil(dt / dt_nest) equal steps,
   checked again each step), its ghost cells filled before every RK stage from the parent's
   window linear in time between t0 and t1 and piecewise linear in space
   (``nest_kernels.fill_ghosts``), recording the fluxes across its own edge; a nest with nests
   of its own does the same for them at each of its steps (recursion);
4. the parent cells along the nest's edge outside it are refluxed (their interface flux replaced
   by the nest's), and the parent cells under the nest take the nest's average
   (``nest_kernels.reflux``, ``restrict``).

So the water of the whole hierarchy is the base grid's water (the parent cells under a nest hold
the nest's, to round-off), and it changes only through the base grid's open boundaries:
``volume()`` and ``boundary_outflow`` are the base grid's.  Beds: each nest's bed is its own (a
DEM at its resolution, a profile, or its parent's interpolated bilinearly), and the parent's bed
under it is set to the mean of the nest's (``nest_build.average_beds``): then the parent's surface
under a nest is the nest's mean surface, and a lake at rest is one in every level.

``NestedShallowWater`` has the interface the offshore driver uses (``calc_time_step``,
``run_one_step``, ``grid``, ``volume``, ``boundary_outflow``, ``time``, ``steps``) with the base
grid's meaning, plus ``levels`` (base first, parents before their nests).

A hierarchy is built by ``offshore.nest_build.build_nested`` (the levels' beds, grids and
initial states); this module steps it.
"""
from __future__ import annotations

import math
import time as _time
from collections.abc import Callable, Sequence

import numpy as np

from . import fv
from . import nest_kernels as nk
from .nest_layout import SIDES, LevelGeometry
from .shallow_water import ShallowWater

__all__ = ["NestLevel", "Level", "NestedShallowWater", "SCHEMES", "finest_level"]

SCHEMES = ("fv2",)
WINDOW = 2          # parent cells around a nest that its ghost interpolation reads


class NestLevel(ShallowWater):
    """``ShallowWater`` on a nest: sides on the parent's walls stay walls, the others are NEST
    sides whose ghost cells the hierarchy fills before each stage (the fv2 scheme's
    ``before_stage``, set by ``Level``).

    ``ghost_bed``: the bed at the centres of the padded cells (``nest_build.ghost_centres``),
    shape (ny + 2G, nx + 2G) (only its ghost ring is used); ``one_d``: the nest spans a 1D channel
    (walls south and north, parent stepped without a y-term), so its rows stay equal and its
    CFL step leaves the y-term out as its parent's does.

    Attributes ``nest_sides`` (bool per side of ``SIDES``: a NEST side) and ``ghost_bed`` (the
    padded bed as built; the scheme's ``zp`` ghosts follow the state), read by ``Level``."""

    def __init__(self, grid, geometry: LevelGeometry, ghost_bed: np.ndarray, one_d: bool = False,
                 **kw):
        if kw.get("scheme", "fv2") not in SCHEMES:
            raise ValueError(f"scheme = {kw.get('scheme')!r}: nested grids run scheme 'fv2' "
                             "only (its fluxes sit on the cell faces a nest shares with its "
                             "parent); the leapfrog schemes cannot be nested here")
        kw.pop("boundaries", None)
        super().__init__(grid, boundaries={s: "wall" for s in SIDES}, **kw)
        self.geometry = geometry
        st = self.stepper
        self.nest_sides = np.array([s == "nest" for s in geometry.sides], dtype=np.bool_)
        kinds = np.where(self.nest_sides, fv.NEST, fv.WALL).astype(np.int64)
        st.boundaries.kinds[:] = kinds
        zp = fv.pad_bed(st.z, st.boundaries.kinds)
        gb = np.asarray(ghost_bed, float)
        G = fv.G
        if gb.shape != zp.shape:
            raise ValueError(f"ghost_bed has shape {gb.shape}; must be {zp.shape}")
        interior = np.zeros(zp.shape, bool)
        interior[G:-G, G:-G] = True
        ring = np.zeros(zp.shape, bool)
        if self.nest_sides[0]:
            ring[:, :G] = True
        if self.nest_sides[1]:
            ring[:, -G:] = True
        if self.nest_sides[2]:
            ring[:G, :] = True
        if self.nest_sides[3]:
            ring[-G:, :] = True
        ring &= ~interior
        zp[ring] = gb[ring]
        st.zp = np.ascontiguousarray(zp)
        self.ghost_bed = st.zp.copy()
        if one_d:
            st.use_y = False


class Level:
    """One level of a ``NestedShallowWater``: its solver, geometry, parent and nests, and the
    books of its nesting (the parent window, its edge fluxes, its timings)."""

    def __init__(self, index: int, sw: ShallowWater, geometry: LevelGeometry,
                 parent: "Level | None"):
        self.index, self.sw, self.geometry, self.parent = index, sw, geometry, parent
        self.children: list[Level] = []
        self.hooks: list[Callable] = []
        self.steps = 0
        self.wall_s = 0.0            # inside its own run_one_step (ghost filling included)
        self.nesting_s = 0.0         # refluxing, restriction, window copies of its nests
        self.dt_min, self.dt_max = math.inf, 0.0
        self.borrows = 0
        self.borrowed = 0.0
        self.short = 0.0
        ny, nx = geometry.ny, geometry.nx
        if sw.scheme != "fv2":
            raise ValueError(f"scheme = {sw.scheme!r}: nested grids run scheme 'fv2' only")
        sw.stepper.flux_records = (np.zeros((ny, nx + 1)), np.zeros((ny + 1, nx)))
        if parent is None:
            return
        g, pg = geometry, parent.geometry
        self.wj0 = max(g.j0 - WINDOW, 0)
        self.wj1 = min(g.j1 + WINDOW, pg.ny - 1)
        self.wi0 = max(g.i0 - WINDOW, 0)
        self.wi1 = min(g.i1 + WINDOW, pg.nx - 1)
        shape = (self.wj1 - self.wj0 + 1, self.wi1 - self.wi0 + 1)
        self.old = [np.zeros(shape) for _ in range(3)]
        self.new = [np.zeros(shape) for _ in range(3)]
        self.wz = np.ascontiguousarray(
            parent.sw.stepper.z[self.wj0:self.wj1 + 1, self.wi0:self.wi1 + 1])
        self.oj, self.oi = g.j0 - self.wj0, g.i0 - self.wi0
        self.prims = [np.zeros(shape) for _ in range(3)] + [np.zeros(shape, dtype=np.bool_)]
        self.t0, self.t1 = 0.0, 1.0
        self.edges = [np.zeros(ny), np.zeros(ny), np.zeros(nx), np.zeros(nx)]
        self.under = np.zeros((ny, nx), dtype=np.bool_)     # its cells under its own nests
        sw.stepper.before_stage = self._fill

    @property
    def name(self) -> str:
        return self.geometry.name

    # -- nesting books --------------------------------------------------------------------
    def _fill(self, U, t):
        w = (t - self.t0) / (self.t1 - self.t0) if self.t1 > self.t0 else 1.0
        w = min(max(w, 0.0), 1.0)
        sw, g = self.sw, self.geometry
        nk.window_prims(w, *self.old, *self.new, self.wz, sw.stepper.h_dry, self.oj, self.oi,
                        g.j1 - g.j0 + 1, g.i1 - g.i0 + 1, 2, *self.prims)
        nk.fill_ghosts(U[0], U[1], U[2], sw.stepper.zp, sw.ghost_bed, sw.nest_sides, g.ratio,
                       self.oj, self.oi, *self.prims, self.wz)

    def take_window(self, which):
        h, qx, qy = self.parent.sw.stepper.U
        nk.copy_window(h, qx, qy, self.wj0, self.wi0, *(self.old if which == "old" else self.new))

    def add_edges(self):
        fx, fy = self.sw.stepper.flux_records
        self.edges[0] += fx[:, 0]
        self.edges[1] += fx[:, -1]
        self.edges[2] += fy[0, :]
        self.edges[3] += fy[-1, :]

    def reflux_and_restrict(self):
        """Steps 4 of the module docstring, into the parent's state."""
        g, p = self.geometry, self.parent
        ps, cs = p.sw.stepper, self.sw.stepper
        hp, qxp, qyp = ps.U
        hc, qxc, qyc = cs.U
        fxp, fyp = ps.flux_records
        nb, borrowed, short = nk.reflux(hp, qxp, qyp, fxp, fyp, hc, qxc, qyc, self.under,
                                        *self.edges,
                                        self.sw.nest_sides, g.ratio, g.i0, g.i1, g.j0, g.j1,
                                        ps.dx, ps.dy)
        if nb:
            self.borrows += int(nb)
            self.borrowed += float(borrowed)
            self.short += float(short)
            cs.store()                 # its cells under the emptied parent cells gave water
        nk.restrict(hc, qxc, qyc, g.ratio, hp, qxp, qyp, g.j0, g.i0, g.j1 - g.j0 + 1,
                    g.i1 - g.i0 + 1)

    def store_over(self, child: "Level") -> float:
        """The grid fields over the parent cells a nest changed (and one cell around); returns
        their CFL rate."""
        st, g = self.sw.stepper, child.geometry
        h, qx, qy = st.U
        hf, uf, vf, ef = st.fields
        return nk.store_window(h, qx, qy, st.z.ravel(), st.h_dry, st.g, st.dx, st.dy,
                               st.use_y, g.j0 - 1, g.j1 + 1, g.i0 - 1, g.i1 + 1, hf, ef, uf, vf)


def finest_level(levels: Sequence[Level | LevelGeometry], x, y) -> np.ndarray:
    """Per point, the index of the finest level whose node box holds it (0: the base grid)."""
    x, y = np.atleast_1d(np.asarray(x, float)), np.atleast_1d(np.asarray(y, float))
    best = np.zeros(x.shape, dtype=int)
    depth = np.zeros(x.shape, dtype=int)
    for k, lev in enumerate(levels):
        g = lev.geometry if isinstance(lev, Level) else lev
        if k == 0:
            continue
        inside = g.covers(x, y) & (g.depth > depth)
        best[inside] = k
        depth[inside] = g.depth
    return best


class NestedShallowWater:
    """A hierarchy of ``ShallowWater`` levels (module docstring): ``solvers[0]`` the base grid,
    ``geometries`` from ``offshore.nest_layout.nest_layout``; each nest's solver a ``NestLevel``
    with the same scheme and terms as the base.  The parent cells under each nest take its
    average at once (the hierarchy's initial state is the nests' where they lie)."""

    def __init__(self, solvers: Sequence[ShallowWater], geometries: Sequence[LevelGeometry]):
        if len(solvers) != len(geometries) or not solvers:
            raise ValueError("solvers and geometries: one solver per level, base first")
        self.levels: list[Level] = []
        for k, (sw, g) in enumerate(zip(solvers, geometries)):
            if (sw.grid.shape[0], sw.grid.shape[1]) != (g.ny, g.nx):
                raise ValueError(f"level {g.name!r}: grid shape {tuple(sw.grid.shape)} is not "
                                 f"the layout's ({g.ny}, {g.nx})")
            if k and not isinstance(sw, NestLevel):
                raise ValueError(f"level {g.name!r}: a nest's solver must be a NestLevel")
            parent = None if g.parent is None else self.levels[g.parent]
            lev = Level(k, sw, g, parent)
            if parent is not None:
                parent.children.append(lev)
                if parent.parent is not None:
                    parent.under[g.j0:g.j1 + 1, g.i0:g.i1 + 1] = True
            self.levels.append(lev)
        for lev in self.levels:
            lev.sw.reload()
        self._restrict_all()

    # -- the driver's interface (the base grid's meaning) ---------------------------------
    @property
    def base(self) -> ShallowWater:
        return self.levels[0].sw

    @property
    def grid(self):
        return self.base.grid

    @property
    def scheme(self) -> str:
        return self.base.scheme

    @property
    def coriolis_f(self) -> float:
        return self.base.coriolis_f

    @property
    def dispersive(self) -> bool:
        return False

    def nonlinear_face_fraction(self) -> float:
        return self.base.nonlinear_face_fraction()

    @property
    def time(self) -> float:
        return self.base.time

    @property
    def steps(self) -> int:
        return self.base.steps

    @property
    def boundary_outflow(self) -> float:
        return self.base.boundary_outflow

    def volume(self) -> float:
        """Water in the hierarchy (m^3): the base grid's, whose cells under a nest hold it."""
        return self.base.volume()

    def calc_time_step(self) -> float:
        """The base grid's CFL step; each nest sub-cycles at its own."""
        return self.base.calc_time_step()

    def reload(self):
        """Take every level's state from its grid fields, then restrict the nests."""
        for lev in self.levels:
            lev.sw.reload()
        self._restrict_all()

    def run_one_step(self, dt: float):
        """Advance the hierarchy by dt (s), dt <= ``calc_time_step()``."""
        self._advance(self.levels[0], float(dt))

    def run_for(self, duration: float) -> int:
        t_end = self.time + float(duration)
        n = 0
        while self.time < t_end * (1 - 1e-14):
            self.run_one_step(min(self.calc_time_step(), t_end - self.time))
            n += 1
        return n

    def add_hook(self, level: int, fn: Callable) -> None:
        """Call ``fn(t, level)`` after each step of level ``level`` (its own sub-steps)."""
        self.levels[level].hooks.append(fn)

    def level_summary(self) -> list[dict]:
        """Per level: name, parent, ratio, dx, cells, steps, dt range, wall time inside its own
        steps, nesting overhead, cell-updates per second, borrowings (see nest_kernels)."""
        out = []
        for lev in self.levels:
            g = lev.geometry
            out.append({
                "name": g.name, "parent": None if lev.parent is None else lev.parent.name,
                "ratio": g.ratio, "dx": g.dx, "cells": g.cells, "shape": [g.ny, g.nx],
                "extent": list(g.cell_extent), "steps": lev.steps,
                "dt_min": lev.dt_min if lev.steps else float("nan"),
                "dt_max": lev.dt_max if lev.steps else float("nan"),
                "wall_s": lev.wall_s, "nesting_s": lev.nesting_s,
                "cell_updates_per_s": g.cells * lev.steps / lev.wall_s if lev.wall_s > 0
                else None, "sides": list(g.sides),
                "reflux_borrows": lev.borrows, "reflux_borrowed_m3": lev.borrowed,
                "reflux_short_m3": lev.short})
        return out

    # -- internals ---------------------------------------------------------------------------
    def _restrict_all(self):
        for lev in sorted(self.levels[1:], key=lambda l: -l.geometry.depth):
            g, p = lev.geometry, lev.parent
            nk.restrict(*lev.sw.stepper.U, g.ratio, *p.sw.stepper.U, g.j0, g.i0,
                        g.j1 - g.j0 + 1, g.i1 - g.i0 + 1)
        for lev in self.levels:
            if lev.children:
                lev.sw.stepper.store()
                lev.sw.state_changed()

    def _advance(self, lev: Level, dt: float):
        sw = lev.sw
        t0 = sw.time
        c0 = _time.perf_counter()
        for c in lev.children:
            c.take_window("old")
        c1 = _time.perf_counter()
        sw.run_one_step(dt)
        c2 = _time.perf_counter()
        lev.wall_s += c2 - c1
        lev.steps += 1
        lev.dt_min, lev.dt_max = min(lev.dt_min, dt), max(lev.dt_max, dt)
        if lev.parent is not None:
            lev.add_edges()
        t1 = sw.time
        over = c1 - c0
        for c in lev.children:
            c0 = _time.perf_counter()
            c.take_window("new")
            c.t0, c.t1 = t0, t1
            for e in c.edges:
                e[:] = 0.0
            over += _time.perf_counter() - c0
            self._subcycle(c, t0, t1)
            c0 = _time.perf_counter()
            c.reflux_and_restrict()
            over += _time.perf_counter() - c0
        if lev.children:
            c0 = _time.perf_counter()
            rate = sw.stepper.rate
            for c in lev.children:
                rate = max(rate, lev.store_over(c))
            sw.stepper.rate = rate
            sw.state_changed()
            over += _time.perf_counter() - c0
        lev.nesting_s += over
        for fn in lev.hooks:
            fn(sw.time, lev)

    def _subcycle(self, c: Level, t0: float, t1: float):
        tc = t0
        span = t1 - t0
        while True:
            rem = t1 - tc
            if rem <= 1e-12 * max(span, 1e-300):
                break
            dts = c.sw.calc_time_step()
            if not (math.isfinite(dts) and dts > 0):
                dts = rem          # a dry nest: nothing moves, one step keeps the books
            n = max(1, math.ceil(rem / dts * (1.0 - 1e-12)))
            dt = rem if n == 1 else rem / n
            self._advance(c, dt)
            tc = t1 if n == 1 else tc + dt
        # the nest's clock to the parent's, to the bit (the sum of its steps differs by round-off)
        c.sw.time = t1
