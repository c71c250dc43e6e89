"""`sojo plan SCENE --ranks N`: the slice-grid balance predicted without running the solver.

The scene's particles are built (at the scene's spacing, or at a coarser one whose counts
are scaled back when the set would be too large to build here), classified as interior
fluid, free surface, near-wall fluid, wetted wall and dry wall, and handed to
nearshore.balance_sim, which predicts per-piece times with per-class costs and runs the
count and time balancers on them. The per-class costs are nearshore.balance_sim.CostModel's
(placeholders of the right order; see its docstring).

The particles are counted as the planner counts them (cases.counts: the run's own builder,
at a coarser spacing only when the scene's lattice would be too large to build in a plan).
"""
from __future__ import annotations

import numpy as np

from .counts import MAX_BUILD, build_at, count_scales


def _classes(particles, spacing: float) -> np.ndarray:
    from scipy.spatial import cKDTree
    n = particles.n
    pos = particles.position[:n]
    fluid = particles.kind[:n] != 1
    k = np.zeros(n, dtype=int)
    tree_f = cKDTree(pos[fluid]) if fluid.any() else None
    tree_w = cKDTree(pos[~fluid]) if (~fluid).any() else None
    r = 2.8 * spacing
    if tree_w is not None and fluid.any():
        near = tree_w.query(pos[fluid], k=1, distance_upper_bound=r)[0] < r
        counts = np.array([len(c) for c in tree_f.query_ball_point(pos[fluid], r)])
        full = np.median(counts)
        cls = np.where(counts < 0.8 * full, 1, np.where(near, 2, 0))
        k[fluid] = cls
    if tree_f is not None and (~fluid).any():
        wet = tree_f.query(pos[~fluid], k=1, distance_upper_bound=r)[0] < r
        k[~fluid] = np.where(wet, 3, 4)
    elif (~fluid).any():
        k[~fluid] = 4
    return k


def rank_plan(scene, ranks: int) -> dict:
    """Each rank's piece at the start of a run on ``ranks`` ranks, as the run decomposes it
    (``default_layout``; the run's first slice grid, count quantiles with walls weighed
    ``WALL_COST_WEIGHT`` under the time balancer, on the builder's particles, built coarser
    and scaled back for a large site): particles owned, ghosts received (the halo, 4 dp),
    and the planned peak RSS,

        M_r = costs.RUN_BASELINE_MB + (owned_r + ghosts_r) B / 1e6  [+ the start solve]
              [+ costs.NETCDF_MB on rank 0 where it writes probes.nc or loads.nc,
                 on every rank where they read boundary.nc],

    B = costs.RUN_BYTES_PER_PARTICLE, and on one rank with a converged start the
    linear solve's unknowns x costs.START_SOLVE_BYTES_PER_UNKNOWN (several ranks sweep
    instead). Also the pieces' grid, simulated costs and the balance simulation's inputs
    for :func:`predict_ranks`."""
    from nearshore.balance_sim import CostModel, Scene, piece_times
    from nearshore.distributed import WALL_COST_WEIGHT
    from nearshore.slicegrid import SliceGrid

    from . import costs
    from .plan_time import converged_start_estimate
    from .planner import nearshore_estimate
    from .stage_nearshore import default_layout
    from .validation import SceneError

    if scene.nearshore is None:
        raise SceneError("--ranks: the scene has no [nearshore] section to decompose")
    if ranks < 1:
        raise SceneError(f"--ranks {ranks}: must be >= 1")
    near = scene.nearshore
    est = nearshore_estimate(scene).particles
    factor = max(1.0, (est / MAX_BUILD) ** (1.0 / near.dimension))
    dp = near.spacing * factor
    particles = build_at(scene, dp)
    k = _classes(particles, dp)
    pos = particles.position[:particles.n]
    plan = pos[:, :-1] if near.dimension == 3 else pos[:, :1]
    sim = Scene.from_particles(plan, k)
    s_fluid, s_wall = count_scales(near.dimension, factor)
    sim.counts[:, :3] *= s_fluid            # classes 0-2 fluid, 3-4 walls (_classes)
    sim.counts[:, 3:] *= s_wall
    nx, ny = default_layout(near, ranks)    # what the run takes (cases.stage_nearshore)
    halo = 4.0 * near.spacing
    points = np.column_stack([plan[:, 0], plan[:, 1] if plan.shape[1] > 1 else np.zeros(len(plan)),
                              np.zeros(len(plan))])
    # the run's first grid: count quantiles with walls weighed as the time balancer's prior
    # (nearshore.distributed.make_grid, setup.build_particles_on_ranks' wall_weight)
    wall_w = WALL_COST_WEIGHT if near.decomposition.balance == "time" else 1.0
    weights = sim.counts[:, :3].sum(axis=1) + wall_w * sim.counts[:, 3:].sum(axis=1)
    base = SliceGrid.initial(nx, ny, points, halo, weights=weights)
    cost = CostModel()
    start = piece_times(base, sim, cost)
    owned = np.asarray(start["count"], float)
    ghosts = np.asarray(start["ghosts"], float)
    memory = costs.RUN_BASELINE_MB + (owned + ghosts) * costs.RUN_BYTES_PER_PARTICLE / 1e6
    netcdf = None
    if scene.coupling is not None:
        memory += costs.NETCDF_MB             # every rank reads boundary.nc
        netcdf = "every rank: boundary.nc"
    elif ("probes" in scene.outputs and near.probes) or \
            (scene.loads is not None and "loads" in scene.outputs):
        memory[0] += costs.NETCDF_MB          # rank 0 writes probes.nc / loads.nc
        netcdf = "rank 0: its netCDF writers"
    solve = converged_start_estimate(scene, ranks)      # fluid blocks start converged
    if solve["method"] == "linear solve":       # rank 0 holds the whole system
        memory[0] += solve["unknowns"] * costs.START_SOLVE_BYTES_PER_UNKNOWN[near.dimension] / 1e6
    return {"layout": (nx, ny), "owned": owned, "ghosts": ghosts, "memory_mb": memory,
            "netcdf": netcdf,
            "start_solve": solve["method"], "built_at": dp, "factor": factor,
            "scales": (s_fluid, s_wall), "grid": base, "sim": sim, "cost": cost,
            "start": start}


def predict_ranks(scene, ranks: int) -> list[str]:
    from nearshore.balance_sim import piece_times, run_balancer
    from nearshore.slicegrid import SliceGrid

    from . import costs

    r = rank_plan(scene, ranks)
    nx, ny = r["layout"]
    dp, factor = r["built_at"], r["factor"]
    s_fluid, s_wall = r["scales"]
    sim, cost, base, start = r["sim"], r["cost"], r["grid"], r["start"]
    lines = [f"slice grid on {ranks} ranks ({nx} x {ny}), {sim.particles:.3g} particles "
             f"(built at {dp:.4g} m{'' if factor == 1 else f', fluid x {s_fluid:.3g}, walls x {s_wall:.3g}'}); "
             "per-class costs: nearshore.balance_sim.CostModel"]
    equal = piece_times(SliceGrid.initial(nx, ny, sim.positions, base.halo,
                                          weights=sim.counts.sum(axis=1)), sim, cost)
    lines.append(f"  equal particle counts: imbalance {100 * equal['imbalance']:.1f} %, "
                 f"time per step {equal['time_per_step']:.3g} s")
    lines.append(f"  the run's first grid (walls weighed as the time balancer's prior): "
                 f"imbalance {100 * start['imbalance']:.1f} %, "
                 f"time per step {start['time_per_step']:.3g} s")
    for name, label in (("count", "count balancer"), ("time", "time balancer (secant)"),
                        ("map", "time balancer (cost map, the default)")):
        b = run_balancer(base.copy(), sim, cost, name, 20)
        lines.append(f"  {label}, 20 rounds: imbalance {100 * b['imbalance'][-1]:.1f} %, "
                     f"time per step {b['time_per_step'][-1]:.3g} s")
    owned, ghosts, mem = r["owned"], r["ghosts"], r["memory_mb"]
    lines.append(f"  per rank at the start: {owned.max():,.0f} particles owned at most "
                 f"(mean {owned.mean():,.0f}), {ghosts.max():,.0f} ghosts at most; peak RSS "
                 f"{mem.max():,.0f} MB at most, rank 0 {mem[0]:,.0f} MB (imports and kernels "
                 f"{costs.RUN_BASELINE_MB:.0f} MB + {costs.RUN_BYTES_PER_PARTICLE} bytes a "
                 "particle" + (f", + {costs.NETCDF_MB:.0f} MB on {r['netcdf']}"
                               if r["netcdf"] else "")
                 + (", + the start's linear solve" if r["start_solve"] == "linear solve"
                    else "") + ")")
    return lines
