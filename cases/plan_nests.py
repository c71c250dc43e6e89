"""`sojo plan` for nested offshore grids: each level's size and cost, and where a nest's edge
lies badly.

Per level (base first): cells, its CFL step and how many it takes per parent step
(n = ceil(dt_parent / dt_level), the sub-cycling of ``offshore.nesting``), steps over the run,
memory and wall time.  A level's CFL step is the base grid's scaled by its cell and its
deepest water: dt_level = dt_base (dx_level / dx_base) (c_base / c_level),
c = sqrt(g (h_max + a0)) over the level's own bed, so it follows whatever the planner takes
for the base grid.  Wall time: cells x steps at the fv2 rate of ``cases.costs`` plus
STEP_OVERHEAD_S per step (the Python work of a nest's step and its ghost filling, refluxing and
restriction).  Measured on an 18 x 18-cell nest (its cells cost next to nothing): 2.7 ms per
step inside its step and 0.5 ms of refluxing and restriction per step, at a load of ~9 on this
2-core machine, while a plain numba loop beside it ran 13-16x slower than its ~1 ns per element;
scaled, ~0.25 ms on a quiet core, taken as 3e-4 s (the fv2 cell rate of ``cases.costs`` is a
quiet machine's too).

Warnings, per nest side that is not a wall, from its parent's bed in the parent cells just
outside the nest and just inside it:

* shallow water or the coast: still depth below 10 a0 (a/h > 0.1: the wave is nonlinear
  there, and where it runs up the coarse and fine coasts differ), a0 the source amplitude;
* steep bathymetry: the still depth changes by more than STEEP (25 %) across one parent cell
  (the coarse and the fine grid see different beds there: a wave-speed jump at the interface
  reflects).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import costs

G = 9.81
STEP_OVERHEAD_S = 3e-4      # s per nest step beyond its cells (module docstring)
STEEP = 0.25
SHALLOW_AMPLITUDES = 10.0


@dataclass(frozen=True)
class LevelEstimate:
    """One level's size and cost (base first): its cells, CFL step ``dt`` and the steps it
    takes per parent step (the sub-cycling), steps over the run, memory and wall time."""
    name: str
    parent: str | None
    ratio: int
    dx: float
    cells: int
    shape: tuple[int, int]
    extent: tuple[float, ...]
    max_depth_m: float
    dt: float
    steps_per_parent_step: int
    steps: int
    memory_mb: float
    estimated_wall_s: float


def nest_estimates(scene, dt_base: float, steps_base: int, amplitude: float,
                   seconds_per_update: float | None = None) -> tuple[tuple[LevelEstimate, ...], list[str]]:
    """Each level's estimate, and the warnings on where a nest's edge lies badly (module
    docstring). ``dt_base``, ``steps_base``: the planner's single-grid step and steps;
    ``seconds_per_update``: its wall seconds per cell update (default: the fv2 rate of
    ``cases.costs``)."""

    off = scene.offshore
    _, beds = level_beds(scene)
    a0 = amplitude if math.isfinite(amplitude) else 0.0
    hmax = [max(float(np.max(-z)), 0.0) for _, z, _ in beds]
    c = [math.sqrt(G * (h + a0)) for h in hmax]
    dt_cfl = [dt_base * (g.dx / off.dx) * (c[0] / max(ck, 1e-9))
              for (g, _, _), ck in zip(beds, c)]
    dt = [dt_base]
    steps = [steps_base]
    per = [1]
    spu = seconds_per_update or 1.0 / costs.OFFSHORE_CELL_UPDATES_PER_S["fv2"]
    bytes_per = costs.OFFSHORE_BYTES_PER_CELL + 16        # + the two face-flux records
    for k, (g, _, _) in enumerate(beds):
        if k == 0:
            continue
        n = max(1, math.ceil(dt[g.parent] / dt_cfl[k] * (1 - 1e-9)))
        per.append(n)
        dt.append(dt[g.parent] / n)
        steps.append(steps[g.parent] * n)
    levels = []
    for k, (g, _, _) in enumerate(beds):
        wall = g.cells * steps[k] * spu + (STEP_OVERHEAD_S * steps[k] if len(beds) > 1 else 0)
        levels.append(LevelEstimate(
            name=g.name, parent=None if g.parent is None else beds[g.parent][0].name,
            ratio=g.ratio, dx=g.dx, cells=g.cells, shape=(g.ny, g.nx),
            extent=tuple(g.cell_extent), max_depth_m=hmax[k], dt=dt[k],
            steps_per_parent_step=per[k], steps=steps[k], memory_mb=g.cells * bytes_per / 1e6,
            estimated_wall_s=wall))
    return tuple(levels), edge_warnings(beds, a0)


def edge_warnings(beds, a0: float) -> list[str]:
    """The nests whose edges cut shallow water, the coast or steep bathymetry (module docstring)."""
    out = []
    for k, (g, _, _) in enumerate(beds):
        if k == 0:
            continue
        pg, zp, _ = beds[g.parent]
        hp = -zp                           # still depth (negative: land)
        rows, cols = np.arange(g.j0, g.j1 + 1), np.arange(g.i0, g.i1 + 1)
        sides = {"west": (hp[rows, g.i0 - 1] if g.i0 > 0 else None, hp[rows, g.i0], rows, None),
                 "east": (hp[rows, g.i1 + 1] if g.i1 + 1 < pg.nx else None, hp[rows, g.i1], rows, None),
                 "south": (hp[g.j0 - 1, cols] if g.j0 > 0 else None, hp[g.j0, cols], None, cols),
                 "north": (hp[g.j1 + 1, cols] if g.j1 + 1 < pg.ny else None, hp[g.j1, cols], None, cols)}
        for s, (outside, inside, rr, cc) in zip(("west", "east", "south", "north"), sides.values()):
            if g.sides[("west", "east", "south", "north").index(s)] != "nest" or outside is None:
                continue
            shallow = np.minimum(outside, inside)
            kmin = int(np.argmin(shallow))
            bad = np.flatnonzero(shallow < SHALLOW_AMPLITUDES * a0)
            if bad.size:
                where = _where(pg, g, s, int(bad[0]))
                if bad.size > 1:
                    where += " to " + _where(pg, g, s, int(bad[-1]))
                what = ("crosses the coast" if shallow[kmin] <= 0 else
                        f"runs through water down to {shallow[kmin]:.3g} m deep")
                out.append(f"nest '{g.name}': its {s} edge {what} ({where}; the wave is "
                           f"nonlinear below {SHALLOW_AMPLITUDES * a0:.3g} m = "
                           f"{SHALLOW_AMPLITUDES:g} a0): the parent and the nest see different "
                           "coasts across the interface; move the edge into deeper water if "
                           "you can")
            wet = (outside > 0) & (inside > 0)
            if wet.any():
                jump = np.where(wet, np.abs(outside - inside) / np.maximum(np.maximum(outside, inside), 1e-12), 0.0)
                kj = int(np.argmax(jump))
                if jump[kj] > STEEP:
                    out.append(f"nest '{g.name}': its {s} edge cuts steep bathymetry (the depth "
                               f"changes by {100 * jump[kj]:.3g}% across one parent cell at "
                               f"{_where(pg, g, s, kj)}): a wave-speed jump at the interface "
                               "reflects; move the edge onto a gentler slope")
    return out


def _where(pg, g, side, k):
    if side in ("west", "east"):
        i = g.i0 - 1 if side == "west" else g.i1 + 1
        j = g.j0 + k
    else:
        j = g.j0 - 1 if side == "south" else g.j1 + 1
        i = g.i0 + k
    return f"x = {pg.x0 + i * pg.dx:.6g}, y = {pg.y0 + j * pg.dx:.6g} m"


def level_beds(scene):
    """The base grid and each level's own bed (offshore.nest_build.level_beds) of the scene."""
    from offshore.nest_layout import base_geometry
    from offshore.nest_build import level_beds as beds_of

    off = scene.offshore
    levels = off.levels or (base_geometry(off.extent, off.dx, off.boundaries),)
    return beds_of(levels, off.bathymetry.as_dict(),
                   {n.name: (n.bathymetry.as_dict() if n.bathymetry is not None else None)
                    for n in off.nests}, base_dir=str(scene.base_dir))
