"""The scene's particle counts without the solver: the run's own builder (at the scene's
spacing, or a coarser one scaled back when its lattice would be too large to build in a plan).
The planner's particle count (cases.planner.nearshore_estimate) and `sojo plan --ranks`
(cases.scaling) both stand on it."""
from __future__ import annotations

import math

import numpy as np

MAX_BUILD = 400_000          # particles we build here to stand for the scene
# lattice points (fluid, walls, air and solid: nearshore.walls.Lattice) `sojo plan` builds
# to count a scene's particles, about 0.1 s: flood_building's 111 k points at its spacing took
# 0.08 s, plant's 76 k 0.07 s, coupled_beach's 65 k 0.035 s on the quiet 2-core machine (1.5-2x
# that with the machine shared). Every bundled scene is counted at its own spacing; a coarser
# one loses features thinner than it (plant's still water over the DEM: fluid x 1.7 at 1.2x
# its spacing; coupled_beach within 1 % at 4x)
MAX_PLAN_LATTICE = 120_000


def build_at(scene, spacing: float | None = None):
    """The particles the run builds for the scene's [nearshore] section (the geometry of
    cases.stage_nearshore, its fluid blocks or, with none, still water up to z = 0 over the
    terrain, as particle_setup asks nearshore.setup.build_particles), at ``spacing``
    (default the scene's). numpy and scipy only (nearshore.setup, nearshore.walls): no numba
    kernel, so `sojo plan` may call it. The scene is not parsed again at a coarser spacing, so
    a building wall thinner than it is built as the lattice resolves it, not refused."""
    from nearshore.setup import build_particles

    from .site import site_geometry
    near = scene.nearshore
    geometry = site_geometry(near)
    if spacing is not None:
        geometry["spacing"] = float(spacing)
    return build_particles(**geometry,
                           fluid=[{"min": list(lo), "max": list(hi)} for lo, hi in near.fluid],
                           still_water_level=None if near.fluid else 0.0)


def count_scales(dim: int, factor: float) -> tuple[float, float]:
    """What one particle built at ``factor`` times the scene's spacing stands for at the
    scene's spacing: factor^dim fluid particles (a volume), factor^(dim - 1) wall particles
    (a surface, the same number of layers deep at any spacing)."""
    return factor ** dim, factor ** (dim - 1)


def count_spacing(near, max_points: int | None = None) -> float:
    """The scene's spacing, or a coarser one whose lattice (the domain and its wall layers on
    every side) has at most ``max_points`` (default MAX_PLAN_LATTICE) points when the scene's
    would have more."""
    from nearshore.walls import layers_for

    from .costs import SMOOTHING_FACTOR
    pad = 2 * layers_for(SMOOTHING_FACTOR)
    # a lattice is at least (1 + pad) points a side, however coarse
    max_points = max(MAX_PLAN_LATTICE if max_points is None else max_points,
                     (pad + 4) ** near.dimension)
    ext = [b - a for a, b in zip(near.domain_min, near.domain_max)]

    def points(dp):
        return math.prod(math.ceil(e / dp) + pad for e in ext)

    dp = near.spacing
    if points(dp) > max_points:
        dp *= (points(dp) / max_points) ** (1.0 / near.dimension)
        while points(dp) > max_points:          # the wall layers do not shrink with dp
            dp *= 1.05
    return dp


def built_counts(scene, max_points: int | None = None) -> dict:
    """Fluid and wall particles of the scene at its spacing, counted on the particles
    build_at makes at count_spacing and scaled by count_scales."""
    from nearshore.particles import WALL
    near = scene.nearshore
    dp = count_spacing(near, max_points)
    p = build_at(scene, dp)
    wall = int(np.count_nonzero(p.kind[:p.n] == WALL))
    s_fluid, s_wall = count_scales(near.dimension, dp / near.spacing)
    return {"fluid": (p.n - wall) * s_fluid, "wall": wall * s_wall, "spacing": dp}
