"""How much of the nearshore's coast the offshore grid does not see: the offshore bed as its
grid holds it (nested levels included) against the nearshore terrain and buildings, and the
planner's warning when they differ by more than two particle spacings. It reads both models'
ground from one scene, so it lives here, not in the coupling."""
from __future__ import annotations

import math

import numpy as np

from coupling.site import Frame

from .site import site_bed


def offshore_bed_held(scene, world) -> np.ndarray:
    """The offshore bed at offshore plan points ``world`` (k, 2) as the offshore grid holds it:
    ``offshore.bathymetry.make_grid``'s nodes (``offshore.grid.dx`` apart from the extent's
    corner) over a window around the points, bilinear in between."""
    from offshore.bathymetry import make_grid
    from offshore.nest_build import bilinear

    off = scene.offshore
    world = np.asarray(world, float)
    if off.nests:
        return _nested_bed_held(scene, world)[0]
    x0, x1, y0, y1 = off.extent
    dxo = float(off.dx)
    # a window of the grid's own nodes around the points (at least 2 x 2, none beyond the grid)
    ni, nj = int(round((x1 - x0) / dxo)), int(round((y1 - y0) / dxo))
    i0 = min(max(math.floor((world[:, 0].min() - x0) / dxo) - 1, 0), ni - 1)
    i1 = max(min(math.ceil((world[:, 0].max() - x0) / dxo) + 1, ni), i0 + 1)
    j0 = min(max(math.floor((world[:, 1].min() - y0) / dxo) - 1, 0), nj - 1)
    j1 = max(min(math.ceil((world[:, 1].max() - y0) / dxo) + 1, nj), j0 + 1)
    grid = make_grid([x0 + i0 * dxo, x0 + i1 * dxo, y0 + j0 * dxo, y0 + j1 * dxo], dxo,
                     off.bathymetry.as_dict(), base_dir=str(scene.base_dir))
    ny, nx = grid.shape
    z = grid.at_node["topographic__elevation"].reshape(ny, nx)
    xs = grid.x_of_node.reshape(ny, nx)[0]
    ys = grid.y_of_node.reshape(ny, nx)[:, 0]
    return bilinear(xs, ys, z, world[:, 0], world[:, 1])


def _nested_bed_held(scene, world):
    """Nested offshore grids: the bed at ``world`` of the finest level whose nodes surround each
    point (``offshore.nesting.finest_level``), as that level holds it (its own bed, its
    parent's interpolated or its DEM, averaged under its own nests), bilinear between its nodes;
    and the cell size of the finest level read."""
    from offshore.nest_build import average_beds, bilinear, level_beds
    from offshore.nesting import finest_level

    off = scene.offshore
    levels = list(off.levels)
    _, beds = level_beds(levels, off.bathymetry.as_dict(),
                         {n.name: (n.bathymetry.as_dict() if n.bathymetry is not None else None)
                          for n in off.nests}, base_dir=str(scene.base_dir))
    held = [z for _, z, _ in beds]
    average_beds(levels, held)
    k = finest_level(levels, world[:, 0], world[:, 1])
    z = np.empty(world.shape[0])
    for kk in np.unique(k):
        m = k == kk
        g = levels[int(kk)]
        z[m] = bilinear(g.x, g.y, held[int(kk)], world[m, 0], world[m, 1])
    return z, min(levels[int(kk)].dx for kk in np.unique(k))


def coast_mismatch(scene, points_per_axis=121) -> dict:
    """How much of the nearshore's coast the offshore grid does not see.

    The series on the line is the offshore model's answer for the coast *it* sees: its bed on
    nodes ``offshore.grid.dx`` apart, bilinear between them. Where the nearshore model stands
    on other ground -- a seawall, a platform edge, buildings narrower than an offshore cell --
    it reflects and stores another amount of water, and the characteristic face lets that
    answer out: the books (volume entered against volume through the line) then measure the
    two coasts' difference, not the hand-over. Measured on the plant (1.5 m particles, 50 m
    offshore cells, a +3 m seawall and three buildings the offshore bed has not): entered
    -24.5 %; the same run on the offshore's own coast (its bed interpolated to the site, no
    buildings): -0.8 %.

    Returns {"max_rise_m": the largest height of the nearshore terrain over the offshore bed
    on a ``points_per_axis`` grid over the nearshore domain (plan), "at": its nearshore plan
    coordinates, "buildings": [(name, height of its top over the offshore bed)] for the
    buildings inside the domain, "offshore_dx": the offshore cell (with nested grids: the
    finest level's over the domain, whose bed is the one compared)}."""
    near, off, c = scene.nearshore, scene.offshore, scene.coupling
    frame = Frame(c.origin, c.rotation)
    lo, hi = near.domain_min, near.domain_max
    xs = np.linspace(lo[0], hi[0], points_per_axis)
    ys = np.linspace(lo[1], hi[1], points_per_axis) if near.dimension == 3 else np.zeros(1)
    X, Y = np.meshgrid(xs, ys)
    plan = np.stack([X.ravel(), Y.ravel()], axis=1)
    if off.nests:       # the finest grid over the site is the coast the line answers for
        z_off, dxo = _nested_bed_held(scene, frame.to_offshore(plan))
    else:
        z_off = offshore_bed_held(scene, frame.to_offshore(plan))
        dxo = float(off.dx)
    terr = site_bed(near)
    xy = plan[:, :1] if near.dimension == 2 else plan
    z_near = terr(xy) if terr is not None else np.full(plan.shape[0], lo[-1])
    rise = z_near - z_off
    k = int(np.argmax(rise))
    bld = []
    for b in near.buildings:
        inside = np.all([(plan[:, d] >= b.min[d]) & (plan[:, d] <= b.max[d])
                         for d in range(near.dimension - 1)], axis=0)
        if inside.any():
            bld.append((b.name, float(b.max[-1] - z_off[inside].min())))
    return {"max_rise_m": float(rise[k]), "at": plan[k, : near.dimension - 1].tolist(),
            "buildings": bld, "offshore_dx": dxo}


def coast_warning(scene) -> str | None:
    """The planner's warning when the offshore grid misses more of the nearshore coast than
    two particle spacings (the SPH resolves it, the shallow-water model does not)."""
    m = coast_mismatch(scene)
    dx = float(scene.nearshore.spacing)
    tall = [f"{n} ({h:.3g} m)" for n, h in m["buildings"] if h > 2 * dx]
    if m["max_rise_m"] <= 2 * dx and not tall:
        return None
    where = ", ".join(f"{v:g}" for v in m["at"])
    parts = []
    if m["max_rise_m"] > 2 * dx:
        parts.append(f"the nearshore terrain stands up to {m['max_rise_m']:.3g} m above the "
                     f"offshore bed (at nearshore ({where}))")
    if tall:
        parts.append("buildings the offshore bed does not hold: " + ", ".join(tall))
    return ("the offshore grid (dx = " f"{m['offshore_dx']:g} m) does not see the nearshore's "
            "coast: " + "; ".join(parts) + ". The series on the line answers for the offshore's "
            "coast, so the coupling books (volume entered against volume through the line) "
            "measure the two coasts' difference, not the hand-over (to compare them, give the "
            "offshore DEM the site on cells that resolve it)")
