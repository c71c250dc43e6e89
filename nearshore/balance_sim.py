"""Balancer simulator: per-piece times, imbalance and time per step without running the solver.

The scene is a set of plan-view points (particles, or raster cells standing for many
particles) with ``counts[i, k]``, the number of particles of class k the point stands for.
Classes (:data:`CLASSES`): 0 interior fluid, 1 free-surface fluid, 2 near-wall fluid,
3 wet wall (within a kernel support of water), 4 dry wall. With per-particle costs c_k
(seconds per particle per step, measured on the solver, here parameters of
:class:`CostModel`) the predicted time of rank r is

    T_r = sum_{i owned by r} sum_k counts[i,k] c_k                         (compute)
        + c_ghost (S_r + R_r) + c_msg * n_exchanges * P_r                   (communication)

where S_r and R_r are the particles rank r sends and receives as sleeve ghosts (from
``SliceGrid.halo_targets``), P_r its number of exchange partners and ``n_exchanges`` the
exchanges per step (3, see ``nearshore.exchange``). The time per step is max_r T_r (every
rank waits for the slowest at the dt reduction) and the imbalance max(T)/mean(T) - 1.

:func:`run_balancer` runs a :class:`~nearshore.balance.TimeBalancer` (fed T_r), a
:class:`~nearshore.balance.CountBalancer` (fed particle counts) or the cost-map placement
of the model clock (``"map"``, the run loop's default) for some rounds on a static scene; :func:`seed_case` models the seed's site (326 m x 537 m, 0.30 m particles, ~53 M
particles, 100 pieces) with a synthetic water/terrain layout.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from nearshore.balance import CountBalancer, TimeBalancer, imbalance
from nearshore.slicegrid import SliceGrid

CLASSES = ("fluid", "surface", "near_wall", "wall_wet", "wall_dry")


@dataclass
class CostModel:
    """Seconds per particle per step of each class, and the communication costs.

    The defaults are placeholders of the right order for a numba EISPH step on one core;
    replace them by the solver's measured figures."""

    fluid: float = 1.0e-6
    surface: float = 1.6e-6
    near_wall: float = 1.4e-6
    wall_wet: float = 0.6e-6
    wall_dry: float = 0.05e-6
    ghost: float = 0.1e-6  # per ghost particle sent or received, all exchanges of a step
    message: float = 2.0e-5  # per partner and exchange (latency)
    exchanges_per_step: int = 3

    def per_class(self) -> np.ndarray:
        c = np.array([self.fluid, self.surface, self.near_wall, self.wall_wet, self.wall_dry])
        if np.any(c < 0) or self.ghost < 0 or self.message < 0:
            raise ValueError(f"CostModel: costs must be >= 0, got {asdict(self)}")
        return c


def _plan3(points):
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] not in (1, 2):
        raise ValueError(f"points: expected plan coordinates of shape (m, 1) or (m, 2), got {p.shape}")
    y = p[:, 1] if p.shape[1] == 2 else np.zeros(p.shape[0])
    return np.ascontiguousarray(np.column_stack([p[:, 0], y, np.zeros(p.shape[0])]))


class Scene:
    """Plan points with per-class particle counts: ``points (m, 2)``, ``counts (m, 5)``."""

    def __init__(self, points, counts):
        self.positions = _plan3(points)
        c = np.asarray(counts, dtype=np.float64)
        if c.shape != (self.positions.shape[0], len(CLASSES)):
            raise ValueError(f"counts: expected shape ({self.positions.shape[0]}, {len(CLASSES)}), got {c.shape}")
        if np.any(c < 0):
            raise ValueError("counts: must be >= 0")
        self.counts = c

    @classmethod
    def from_particles(cls, points, classes):
        """One point per particle; ``classes[i]`` in 0..4 (see :data:`CLASSES`)."""
        k = np.asarray(classes)
        if k.size and (k.min() < 0 or k.max() >= len(CLASSES)):
            raise ValueError(f"classes: must be in 0..{len(CLASSES) - 1}")
        counts = np.zeros((k.shape[0], len(CLASSES)))
        counts[np.arange(k.shape[0]), k] = 1.0
        return cls(points, counts)

    @property
    def particles(self) -> float:
        return float(self.counts.sum())


class RasterScene:
    """A density model of the scene: per-class particle counts on plan cells.

    ``x_edges (a+1,)``, ``y_edges (b+1,)``, ``counts (a, b, 5)``. The particles of a cell are
    taken as spread evenly over it, so the particles (or cost) inside any box is the exact
    integral of a piecewise-constant density, read from the summed-area table
    S(x, y) = integral over [x_0, x] x [y_0, y], which is bilinear inside each cell. Piece
    loads then vary continuously with the boundaries, as they do (to one particle layer)
    in the real particle lattice."""

    def __init__(self, x_edges, y_edges, counts):
        self.x_edges = np.asarray(x_edges, dtype=np.float64)
        self.y_edges = np.asarray(y_edges, dtype=np.float64)
        c = np.asarray(counts, dtype=np.float64)
        a, b = self.x_edges.shape[0] - 1, self.y_edges.shape[0] - 1
        if c.shape != (a, b, len(CLASSES)):
            raise ValueError(f"counts: expected shape ({a}, {b}, {len(CLASSES)}), got {c.shape}")
        if np.any(c < 0) or np.any(np.diff(self.x_edges) <= 0) or np.any(np.diff(self.y_edges) <= 0):
            raise ValueError("counts must be >= 0 and x_edges, y_edges increasing")
        self.counts = c
        xc = 0.5 * (self.x_edges[1:] + self.x_edges[:-1])
        yc = 0.5 * (self.y_edges[1:] + self.y_edges[:-1])
        X, Y = np.meshgrid(xc, yc, indexing="ij")
        self.positions = np.ascontiguousarray(np.column_stack([X.ravel(), Y.ravel(), np.zeros(X.size)]))
        self._sat_n = self._sat(c.sum(axis=-1))

    @property
    def particles(self) -> float:
        return float(self.counts.sum())

    @staticmethod
    def _sat(density):
        s = np.zeros((density.shape[0] + 1, density.shape[1] + 1))
        s[1:, 1:] = density.cumsum(axis=0).cumsum(axis=1)
        return s

    def _S(self, sat, x, y):
        x = np.clip(x, self.x_edges[0], self.x_edges[-1])
        y = np.clip(y, self.y_edges[0], self.y_edges[-1])
        i = np.clip(np.searchsorted(self.x_edges, x, side="right") - 1, 0, self.x_edges.shape[0] - 2)
        j = np.clip(np.searchsorted(self.y_edges, y, side="right") - 1, 0, self.y_edges.shape[0] - 2)
        fx = (x - self.x_edges[i]) / (self.x_edges[i + 1] - self.x_edges[i])
        fy = (y - self.y_edges[j]) / (self.y_edges[j + 1] - self.y_edges[j])
        return ((1 - fx) * (1 - fy) * sat[i, j] + fx * (1 - fy) * sat[i + 1, j]
                + (1 - fx) * fy * sat[i, j + 1] + fx * fy * sat[i + 1, j + 1])

    def integral(self, sat, x0, x1, y0, y1):
        """Integral of the density behind ``sat`` over the boxes [x0, x1] x [y0, y1] (arrays)."""
        return (self._S(sat, x1, y1) - self._S(sat, x0, y1) - self._S(sat, x1, y0) + self._S(sat, x0, y0))


def _boxes(grid: SliceGrid):
    c = np.repeat(np.arange(grid.nx), grid.ny)
    p = np.tile(np.arange(grid.ny), grid.nx)
    return (grid.x_bounds[c], grid.x_bounds[c + 1], grid.y_bounds[c, p], grid.y_bounds[c, p + 1], c, p)


def _raster_piece_times(grid: SliceGrid, points: RasterScene, cost: CostModel) -> dict:
    h = grid.halo
    x0, x1, y0, y1, c, p = _boxes(grid)
    sat_w = points._sat(points.counts @ cost.per_class())
    compute = points.integral(sat_w, x0, x1, y0, y1)
    count = points.integral(points._sat_n, x0, x1, y0, y1)
    # a side has a neighbour unless it is the grid's outer edge
    west, east = c > 0, c < grid.nx - 1
    south, north = p > 0, p < grid.ny - 1
    gx0, gx1 = np.where(west, x0 - h, x0), np.where(east, x1 + h, x1)
    gy0, gy1 = np.where(south, y0 - h, y0), np.where(north, y1 + h, y1)
    recv = points.integral(points._sat_n, gx0, gx1, gy0, gy1) - count
    sx0, sx1 = np.where(west, x0 + h, x0), np.where(east, x1 - h, x1)
    sy0, sy1 = np.where(south, y0 + h, y0), np.where(north, y1 - h, y1)
    sent = count - points.integral(points._sat_n, sx0, np.maximum(sx1, sx0), sy0, np.maximum(sy1, sy0))
    # partners: pieces whose box meets the grown box
    meet = ((x0[None, :] < gx1[:, None]) & (x1[None, :] > gx0[:, None])
            & (y0[None, :] < gy1[:, None]) & (y1[None, :] > gy0[:, None]))
    partners = meet.sum(axis=1) - 1
    comm = cost.ghost * (sent + recv) + cost.message * cost.exchanges_per_step * partners
    total = compute + comm
    return {"compute": compute, "comm": comm, "total": total, "count": count, "ghosts": recv,
            "imbalance": imbalance(total), "time_per_step": float(total.max())}


def piece_times(grid: SliceGrid, points: Scene, cost: CostModel) -> dict:
    """Predicted compute, communication and total time per rank, and particles (``count``)
    and ghosts received (``ghosts``) per rank."""
    if isinstance(points, RasterScene):
        return _raster_piece_times(grid, points, cost)
    size = grid.size
    owner = grid.owner(points.positions)
    n_i = points.counts.sum(axis=1)
    work = points.counts @ cost.per_class()
    compute = np.bincount(owner, weights=work, minlength=size)
    count = np.bincount(owner, weights=n_i, minlength=size)
    offsets, ranks = grid.halo_targets(points.positions)
    src = np.repeat(np.arange(owner.shape[0]), np.diff(offsets))
    sent = np.bincount(owner[src], weights=n_i[src], minlength=size)
    recv = np.bincount(ranks, weights=n_i[src], minlength=size)
    pairs = np.unique(owner[src].astype(np.int64) * size + ranks)
    partners = np.bincount(pairs // size, minlength=size) + np.bincount(pairs % size, minlength=size)
    comm = cost.ghost * (sent + recv) + cost.message * cost.exchanges_per_step * 0.5 * partners
    total = compute + comm
    return {"compute": compute, "comm": comm, "total": total, "count": count, "ghosts": recv,
            "imbalance": imbalance(total), "time_per_step": float(total.max())}


def run_balancer(grid: SliceGrid, points: Scene, cost: CostModel, balancer: str = "time",
                 rounds: int = 20, damping: float | None = None) -> dict:
    """Run ``rounds`` balancing rounds on static points (the grid is changed in place).

    ``balancer``: ``"time"`` (the secant fed T_r), ``"count"`` (fed particle counts) or
    ``"map"``, the run loop's default with the model clock: bounds on the cost map of the
    points (:func:`nearshore.balance.cost_map_bounds`, the per-class compute costs as the
    fitted model; the ghost and message costs, which the map leaves out, stay in the piece
    times). Returns the time imbalance and time per step before each round and after the
    last (``rounds + 1`` values each), and the final per-rank times."""
    if balancer not in ("time", "count", "map"):
        raise ValueError(f"balancer={balancer!r}: allowed are 'time', 'count' and 'map'")
    if int(rounds) != rounds or rounds < 0:
        raise ValueError(f"rounds={rounds!r}: must be an integer >= 0")
    if balancer == "map":
        from nearshore.balance import cost_map_bounds
        if not isinstance(points, Scene):
            raise ValueError("balancer='map' needs a Scene of points (a raster points has no positions)")
        b = TimeBalancer(grid)
        w = points.counts @ cost.per_class()
        x, y = points.positions[:, 0], points.positions[:, 1]

        def act(t):
            b.place(*cost_map_bounds(grid, x, y, w, lambda a: a, b.min_width), t["total"])
    else:
        cls = TimeBalancer if balancer == "time" else CountBalancer
        b = cls(grid) if damping is None else cls(grid, damping=damping)

        def act(t):
            b.update(t["total"] if balancer == "time" else t["count"])
    imb, tps = [], []
    for _ in range(rounds + 1):
        t = piece_times(grid, points, cost)
        imb.append(t["imbalance"])
        tps.append(t["time_per_step"])
        if len(imb) <= rounds:
            act(t)
    return {"balancer": balancer, "imbalance": imb, "time_per_step": tps, "final": t,
            "state": b.state()}


def choose_layout(ranks: int, lx: float, ly: float):
    """(nx, ny) with nx * ny = ranks and pieces as close to square as possible."""
    if int(ranks) != ranks or ranks < 1:
        raise ValueError(f"ranks={ranks!r}: must be an integer >= 1")
    best = None
    for nx in range(1, int(ranks) + 1):
        if ranks % nx:
            continue
        ny = ranks // nx
        score = abs(np.log((lx / nx) / (ly / ny)))
        if best is None or score < best[0]:
            best = (score, nx, ny)
    return best[1], best[2]


def seed_scene(spacing: float = 0.30, cell: float = 1.0, water_particles: float = 28.5e6,
               wall_particles: float = 23.7e6) -> tuple["RasterScene", dict]:
    """A synthetic layout of the seed's site, on plan cells of ``cell`` metres.

    326 m (x, cross-shore) by 537 m (y). The sea lies at x > 200 m, its depth growing
    linearly from the shoreline; the land (x < 200 m) rises gently and carries a block of
    buildings (hollow boxes 3 particles thick, 15-40 m high) and a seawall along the shore.
    Terrain is 3 particle layers under the whole site. The sea depth and the building
    heights are scaled so that the totals match the study's 28.5 M water and 23.7 M wall
    particles at the start. Per cell: surface fluid = the top 2 layers, near-wall fluid =
    the bottom 3 layers (on the terrain) and the fluid within 1 m of the seawall, wall
    wet = terrain and walls under or next to water, the rest dry wall."""
    lx, ly = 326.0, 537.0
    s = float(spacing)
    if not (0 < s < 5):
        raise ValueError(f"spacing={spacing!r}: must be in (0, 5) m")
    xc = np.arange(0.5 * cell, lx, cell)
    yc = np.arange(0.5 * cell, ly, cell)
    X, Y = np.meshgrid(xc, yc, indexing="ij")
    per_layer = cell * cell / (s * s)  # particles per layer in one cell
    shore = 200.0
    depth = np.where(X > shore, (X - shore) / (lx - shore), 0.0)  # shape, scaled below
    vol_shape = depth.sum() * cell * cell
    depth *= water_particles * s ** 3 / vol_shape
    layers = depth / s
    fluid = layers * per_layer
    surface = np.minimum(layers, 2.0) * per_layer
    near = np.clip(layers - 2.0, 0.0, 3.0) * per_layer
    seawall = (X > shore - cell) & (X < shore)  # one cell wide strip on the shoreline
    near_sw = (X > shore) & (X < shore + 1.0)
    near_shift = np.where(near_sw, fluid - surface - near, 0.0)
    near = near + near_shift
    interior = np.maximum(fluid - surface - near, 0.0)
    # buildings: a block of hollow boxes on land
    bld = np.zeros_like(X)
    rng = np.random.default_rng(2011)
    for bx in range(4):
        for by in range(6):
            x0 = 30.0 + 40.0 * bx + rng.uniform(0, 8)
            y0 = 40.0 + 80.0 * by + rng.uniform(0, 15)
            a, b, h = rng.uniform(18, 32), rng.uniform(25, 50), rng.uniform(15, 40)
            inside = (X >= x0) & (X < x0 + a) & (Y >= y0) & (Y < y0 + b)
            # walls (perimeter x height) and roof + floor, 3 layers thick, spread on the footprint
            n_b = 3 * (2 * (a + b) * h + 2 * a * b) / s ** 2
            bld[inside] += n_b / max(inside.sum(), 1)
    terrain = np.full_like(X, 3.0 * per_layer)
    sw = np.where(seawall, 3.0 * 12.0 / s * cell / s, 0.0)  # a 12 m high seawall, 3 thick
    fixed = terrain.sum() + sw.sum()
    bld *= max(wall_particles - fixed, 0.0) / max(bld.sum(), 1.0)
    wet = depth > 0
    wall_wet = np.where(wet, terrain, 0.0) + np.where(seawall, sw, 0.0)
    wall_dry = np.where(wet, 0.0, terrain) + np.where(seawall, 0.0, sw) + bld
    counts = np.stack([interior, surface, near, wall_wet, wall_dry], axis=-1)
    info = {"site": [lx, ly], "spacing": s, "cell": cell,
            "water_particles": float(fluid.sum()), "wall_particles": float(terrain.sum() + sw.sum() + bld.sum()),
            "max_depth": float(depth.max())}
    edges_x = np.arange(0.0, lx + 0.5 * cell, cell)
    edges_y = np.arange(0.0, ly + 0.5 * cell, cell)
    return RasterScene(edges_x[: xc.size + 1], edges_y[: yc.size + 1], counts), info


def seed_case(ranks: int = 100, spacing: float = 0.30, rounds: int = 20, cost: CostModel | None = None,
              halo: float | None = None, verbose: bool = True) -> dict:
    """Predicted imbalance and time per step of the seed's site on ``ranks`` pieces.

    Compares a uniform grid, the initial particle-count grid, the count balancer and the
    time balancer (``rounds`` rounds each, from the count grid). ``halo`` defaults to the
    kernel support 3 x spacing plus a skin of one spacing."""
    cost = CostModel() if cost is None else cost
    scene, info = seed_scene(spacing)
    halo = 4.0 * spacing if halo is None else float(halo)
    nx, ny = choose_layout(ranks, *info["site"])
    lo, hi = (0.0, 0.0), tuple(info["site"])
    domain = (np.array(lo), np.array(hi))
    out = {"ranks": ranks, "layout": [nx, ny], "particles": scene.particles, **info}
    uni = SliceGrid.initial(nx, ny, scene.positions, halo, domain=domain, mode="uniform")
    out["uniform"] = _summary(piece_times(uni, scene, cost))
    n_i = scene.counts.reshape(-1, len(CLASSES)).sum(axis=1)
    base = SliceGrid.initial(nx, ny, scene.positions, halo, domain=domain, weights=n_i)
    out["count_initial"] = _summary(piece_times(base, scene, cost))
    for name in ("count", "time"):
        r = run_balancer(base.copy(), scene, cost, name, rounds)
        out[f"{name}_balancer"] = {"imbalance": r["imbalance"][-1], "time_per_step": r["time_per_step"][-1],
                                   "history": r["imbalance"]}
    if verbose:
        print(f"seed case: {info['site'][0]:.0f} m x {info['site'][1]:.0f} m, spacing {spacing} m, "
              f"{scene.particles / 1e6:.1f} M particles ({info['water_particles'] / 1e6:.1f} M water, "
              f"{info['wall_particles'] / 1e6:.1f} M wall), {ranks} pieces as {nx} x {ny}")
        for key in ("uniform", "count_initial", "count_balancer", "time_balancer"):
            v = out[key]
            print(f"  {key:15s} imbalance {100 * v['imbalance']:7.1f} %   time per step {v['time_per_step']:.3f} s")
    return out


def dam_break_scene(t: float, spacing: float = 0.02, length: float = 4.0, width: float = 1.0,
                    h0: float = 0.4, x_dam: float = 1.0, cell: float = 0.02, g: float = 9.81) -> "RasterScene":
    """A 3D dam break at time ``t`` as a density model: Ritter's dry-bed depth over a floor.

    h(x, t) = h0 for x - x_dam < -c0 t, (2 c0 - (x - x_dam)/t)^2 / (9 g) up to the front at
    x - x_dam = 2 c0 t (c0 = sqrt(g h0)), 0 beyond; the tank is [0, length] x [0, width]
    with a floor of 3 wall layers (wet under water) and side walls along y = 0 and width
    that make the fluid next to them near-wall fluid."""
    s = float(spacing)
    xe = np.arange(0.0, length + 0.5 * cell, cell)
    ye = np.arange(0.0, width + 0.5 * cell, cell)
    xc, yc = 0.5 * (xe[1:] + xe[:-1]), 0.5 * (ye[1:] + ye[:-1])
    X, Y = np.meshgrid(xc, yc, indexing="ij")
    c0 = np.sqrt(g * h0)
    xi = X - x_dam
    if t <= 0:
        h = np.where(xi < 0, h0, 0.0)
    else:
        h = np.where(xi < -c0 * t, h0, np.where(xi < 2 * c0 * t, (2 * c0 - xi / t) ** 2 / (9 * g), 0.0))
    h = np.minimum(h, h0)
    per_layer = cell * cell / (s * s)
    layers = h / s
    surface = np.minimum(layers, 2.0) * per_layer
    near = np.clip(layers - 2.0, 0.0, 3.0) * per_layer
    side = (Y < 3 * s) | (Y > width - 3 * s)
    near = np.where(side, layers * per_layer - surface, near)
    interior = np.maximum(layers * per_layer - surface - near, 0.0)
    floor = np.full_like(X, 3.0 * per_layer)
    wet = h > 0
    counts = np.stack([interior, surface, near, np.where(wet, floor, 0.0), np.where(wet, 0.0, floor)], -1)
    return RasterScene(xe, ye, counts)


def moving_front_study(nx: int = 4, ny: int = 1, rounds: int = 40, t_end: float = 1.0,
                       cost: CostModel | None = None, halo: float = 0.08, verbose: bool = True) -> dict:
    """Imbalance while a dam-break front runs along the tank (one balancing round per step).

    At each of ``rounds`` times t_k = k t_end / rounds the per-rank times are measured on
    the current scene with the current grid, the imbalance is recorded, and the balancer
    moves the boundaries for the next time. Both balancers start from equal counts at t=0."""
    cost = CostModel() if cost is None else cost
    out = {}
    for name in ("time", "count"):
        scene = dam_break_scene(0.0)
        n_i = scene.counts.reshape(-1, len(CLASSES)).sum(axis=1)
        grid = SliceGrid.initial(nx, ny, scene.positions, halo, domain=((0.0, 0.0), (4.0, 1.0)), weights=n_i)
        b = (TimeBalancer if name == "time" else CountBalancer)(grid)
        hist, tps = [], []
        for k in range(1, rounds + 1):
            scene = dam_break_scene(k * t_end / rounds)
            r = piece_times(grid, scene, cost)
            hist.append(r["imbalance"])
            tps.append(r["time_per_step"])
            b.update(r["total"] if name == "time" else r["count"])
        out[name] = {"imbalance": hist, "time_per_step": tps,
                     "max_after_warmup": float(max(hist[rounds // 4:])),
                     "mean": float(np.mean(hist[rounds // 4:]))}
    if verbose:
        for name in ("time", "count"):
            v = out[name]
            print(f"moving front {nx}x{ny}, {name} balancer: imbalance mean {100 * v['mean']:.1f} %, "
                  f"max {100 * v['max_after_warmup']:.1f} % (after the first quarter)")
    return out


def uneven_static_scene(n: int = 24000, seed: int = 1) -> Scene:
    """Uniform particles on 40 m x 20 m whose cost varies 16x by kind (with the default
    costs): dry wall on the west (x < 15), fluid in the middle, free surface to the
    north-east (x > 25, y > 12), near-wall fluid along the south-east edge (x > 25, y < 3)."""
    rng = np.random.default_rng(seed)
    x, y = 40 * rng.random(n), 20 * rng.random(n)
    k = np.where(x < 15, 4, 0)
    k = np.where((x > 25) & (y > 12), 1, k)
    k = np.where((x > 25) & (y < 3), 2, k)
    return Scene.from_particles(np.column_stack([x, y]), k)


VALIDATE_COST = CostModel(fluid=1.0e-6, surface=1.6e-6, near_wall=1.4e-6, wall_wet=0.6e-6,
                          wall_dry=0.1e-6, ghost=0.05e-6, message=2e-6)


def _summary(t: dict) -> dict:
    return {"imbalance": t["imbalance"], "time_per_step": t["time_per_step"]}
