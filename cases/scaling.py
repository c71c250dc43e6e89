"""`sojo plan SCENE --ranks N`: the slice-grid balance predicted without running the solver.

The scene's particles are built (at the scene's spacing, or at a coarser one whose counts
are scaled back when the set would be too large to build here), classified as interior
fluid, free surface, near-wall fluid, wetted wall and dry wall, and handed to
nearshore.balance_sim, which predicts per-piece times with per-class costs and runs the
count and time balancers on them. The per-class costs are nearshore.balance_sim.CostModel's
(placeholders of the right order; see its docstring).
"""
from __future__ import annotations

import numpy as np

MAX_BUILD = 400_000          # particles we build here to stand for the scene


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


def predict_ranks(scene, ranks: int) -> list[str]:
    from nearshore.balance_sim import CostModel, Scene, piece_times, run_balancer
    from nearshore.slicegrid import SliceGrid

    from .planner import nearshore_estimate
    from .stage_nearshore import default_layout, particle_setup
    from .validation import SceneError

    if scene.nearshore is None:
        raise SceneError("--ranks: the scene has no [nearshore] section to decompose")
    if ranks < 1:
        raise SceneError(f"--ranks {ranks}: must be >= 1")
    near = scene.nearshore
    est = nearshore_estimate(scene)["particles"]
    built = scene
    scale = 1.0
    if est > MAX_BUILD:
        factor = (est / MAX_BUILD) ** (1.0 / near.dimension)
        built = scene.with_values(**{"nearshore.spacing": near.spacing * factor})
        scale = factor ** near.dimension
    particles, _ = particle_setup(built)
    dp = built.nearshore.spacing
    k = _classes(particles, dp)
    pos = particles.position[:particles.n]
    plan = pos[:, :-1] if near.dimension == 3 else pos[:, :1]
    sim = Scene.from_particles(plan, k)
    sim.counts *= scale
    nx, ny = default_layout(near, ranks)    # what the run takes (cases.stage_nearshore)
    halo = 4.0 * near.spacing
    points = np.column_stack([plan[:, 0], plan[:, 1] if plan.shape[1] > 1 else np.zeros(len(plan)),
                              np.zeros(len(plan))])
    base = SliceGrid.initial(nx, ny, points, halo, weights=sim.counts.sum(axis=1))
    cost = CostModel()
    start = piece_times(base, sim, cost)
    lines = [f"slice grid on {ranks} ranks ({nx} x {ny}), {sim.particles:.3g} particles "
             f"(built at {dp:g} m{'' if scale == 1 else f', counts x {scale:.3g}'}); "
             "per-class costs: nearshore.balance_sim.CostModel"]
    lines.append(f"  equal particle counts: imbalance {100 * start['imbalance']:.1f} %, "
                 f"time per step {start['time_per_step']:.3g} s")
    for name, label in (("count", "count balancer"), ("time", "time balancer (secant)"),
                        ("map", "time balancer (cost map, the default)")):
        r = run_balancer(base.copy(), sim, cost, name, 20)
        lines.append(f"  {label}, 20 rounds: imbalance {100 * r['imbalance'][-1]:.1f} %, "
                     f"time per step {r['time_per_step'][-1]:.3g} s")
    mem = est * 300 / 1e9
    lines.append(f"  memory: {mem:.3g} GB in all, {mem / ranks:.3g} GB per rank (300 bytes/particle)")
    return lines
