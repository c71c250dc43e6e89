"""What the run loop does at a balancing round on N ranks, beside the balancers themselves
(``nearshore.balance``): the round itself (``balancing_round``), the slice grid's outer edges grown to the water (the expanding
grid), each rank's fluid work measured on the step's density, the per-particle step costs
fitted to the rounds' measured times, and the model clock's cost-map bounds."""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from . import mpi as _mpi
from .balance import imbalance
from .distributed import MAP_MIN_ROUNDS, MODEL_ROUNDS, PRIOR_STEP_COSTS
from .particles import FLUID
from .slicegrid import SliceGrid


def covered_box(particles, margin, comm=None):
    """(min, max) of the fluid's positions grown by ``margin``, over all ranks: the region
    the slice grid must cover (it grows as the water spreads)."""
    P = particles
    n = P.n_owned
    x = P.position[:n][P.kind[:n] == FLUID]
    v = np.full(2 * P.dim, -math.inf)
    if x.shape[0]:
        v[:P.dim] = -x.min(axis=0)
        v[P.dim:] = x.max(axis=0)
    if comm is not None and comm.size > 1:
        v = np.asarray(_mpi.allreduce_max(v, comm))
    return -v[:P.dim] - margin, v[P.dim:] + margin


def grow_outer_bounds(grid: SliceGrid, particles, margin, comm) -> bool:
    """Expanding slice grid: move the grid's outer edges out to the water's plan box grown by
    ``margin`` (:func:`covered_box`), never in. Ownership does not change
    (the edge pieces reach to infinity), but the balancer can then place boundaries over
    the whole flooded region. Returns True when an edge moved."""
    lo, hi = covered_box(particles, margin, comm)
    xb, yb = grid.x_bounds.copy(), grid.y_bounds.copy()
    if np.isfinite(lo[0]):
        xb[0], xb[-1] = min(xb[0], lo[0]), max(xb[-1], hi[0])
        if particles.dim == 3 and np.isfinite(lo[1]):
            yb[:, 0] = np.minimum(yb[:, 0], lo[1])
            yb[:, -1] = np.maximum(yb[:, -1], hi[1])
    moved = not (np.array_equal(xb, grid.x_bounds) and np.array_equal(yb, grid.y_bounds))
    if moved:
        grid.set_bounds(xb, yb)
    return moved


FILL_CAP = 1.5          # rho_i / rho0 above this (a compressed impact) costs no more


@njit(cache=True)
def fluid_work(kind, density, n, inv_rho0):
    """(count, sum of rho_i / rho0) over the fluid particles in [0, n). The step's gather
    loops visit every candidate in a particle's kernel support, so its cost follows how full
    that support is, which the kernel-sum density measures (walls included): ~1 inside and
    along walls, ~1/2 at a free surface (a thin film's particles cost about half)."""
    c = 0
    w = 0.0
    for i in range(n):
        if kind[i] == 0:
            c += 1
            w += min(density[i] * inv_rho0, FILL_CAP)
    return c, w


def fit_step_costs(features, times):
    """Per-particle step costs c >= 0 (s per particle and step) from measured kernel times.

    ``features`` (rounds, ranks, k): per round and rank the mean counts the step's work is
    proportional to (owned fluid, owned wall, ghost particles); ``times`` (rounds, ranks)
    the measured times. The machine's speed may drift between rounds (a shared machine, a
    clock change), so only each round's *ratios* are fitted: with the round means
    T_m = mean_r T_r and f_m = mean_r f_r, the model T_r = s f_r . c gives, for every rank,

        sum_j c_j (T_m f_rj - T_r f_mj) = 0,

    solved with c_0 (fluid) = 1 by non-negative least squares (``scipy.optimize.nnls``, rows
    scaled by T_m f_m0, so every round weighs alike); the scale s = sum T / sum f . c
    then gives seconds. Returns c (k,)."""
    from scipy.optimize import nnls
    f = np.asarray(features, dtype=np.float64)
    t = np.asarray(times, dtype=np.float64)
    if f.ndim != 3 or t.shape != f.shape[:2]:
        raise ValueError(f"features, times: need shapes (rounds, ranks, k) and (rounds, ranks), "
                         f"got {f.shape} and {t.shape}")
    tm = t.mean(axis=1, keepdims=True)
    fm = f.mean(axis=1, keepdims=True)
    ok = (tm[:, 0] > 0) & (fm[:, 0, 0] > 0)
    if not ok.any():
        return np.r_[1.0, np.zeros(f.shape[2] - 1)] * (t.sum() / max(f[..., 0].sum(), 1.0))
    A = (tm[ok, :, None] * f[ok] - t[ok, :, None] * fm[ok]) / (tm[ok, :, None] * fm[ok, :, :1])
    A = A.reshape(-1, f.shape[2])
    rest, _ = nnls(A[:, 1:], -A[:, 0]) if f.shape[2] > 1 else (np.zeros(0), 0.0)
    c = np.r_[1.0, rest]
    return c * (t[ok].sum() / (f[ok] @ c).sum())


def cost_map_round(grid, P, costs, balancer, window_s, comm):
    """The model clock's round: bounds from the cost map of the owned particles (fluid at
    the fitted fluid cost times its support's fill rho_i / rho0, other kinds at the wall
    cost, and every particle at the fitted ghost cost on the piece it is a ghost on, within
    the halo beyond a cut: :func:`nearshore.balance.cost_map_bounds` with ``ghost``), at the
    positions predicted ``balancer.map_lead`` of the next window ahead, x + u tau (the
    window's mean load, for a front that moves across pieces within a window).

    Why the ghosts are in the map: an end piece has one cut and an inner piece two, so the
    ghosts a piece receives are not an overhead alike on every piece. Why no per-piece
    correction by the measured/modelled time ratio: a rank's CPU clock on a shared machine
    can run slow for several windows, and the correction then moves balanced bounds. The
    measurements behind both: docs/balance_findings.md."""
    from .balance import cost_map_bounds
    no = P.n_owned
    c_fluid, c_wall = float(costs[0]), float(costs[1])
    # as the fit counts them: fluid by its support's fill (rho / rho0), every other kind
    # (walls, inflow buffer) at the wall cost
    fill = np.minimum(P.density[:no] / P.rho0, FILL_CAP)
    w = np.where(P.kind[:no] == FLUID, c_fluid * fill, c_wall)
    tau = balancer.map_lead * float(window_s)
    pos, vel = P.position[:no], P.velocity[:no]
    x = pos[:, 0] + tau * vel[:, 0]
    y = pos[:, 1] + tau * vel[:, 1] if P.dim == 3 else np.zeros(no)
    return cost_map_bounds(grid, x, y, w, lambda a: _mpi.allreduce_sum(a, comm), balancer.min_width,
                           ghost=float(costs[2]))


def balancing_round(books, grid, P, halo, balancer, balance, balance_clock, window_s, margin, comm):
    """Every ``balance_every`` steps on N ranks: one Allgather of the window's median times and
    mean counts, the cost fit of the model clock, new bounds and a sleeve rebuild, and the
    measured imbalance booked."""
    grow_outer_bounds(grid, P, margin, comm)
    # the median step of the window: one step's compile, rebuild spike or a descheduled
    # slice of a shared core would shift the mean, not the median; the counts are means
    # over the window (the times were measured on them)
    win = np.asarray(books.win).reshape(-1, 6) if books.win else np.zeros((1, 6))
    mine = np.r_[np.median(win[:, :3], axis=0), win[:, 3:].mean(axis=0), P.n_owned]
    got = np.empty(7 * comm.size)
    comm.Allgather(np.ascontiguousarray(mine), got)       # one collective per round
    got = got.reshape(comm.size, 7)
    times = np.ascontiguousarray(got[:, 0])
    books.round_times.append(times.tolist())
    books.round_wall.append(got[:, 1].tolist())
    books.round_cpu.append(got[:, 2].tolist())
    books.round_feats.append(got[:, 3:6].tolist())
    books.round_counts.append(got[:, 6].round().astype(np.int64).tolist())
    model = None
    if balance_clock == "model":
        # the balancer gets T_r = f_r . c, with the per-particle costs c fitted to the
        # measured CPU times of the last rounds (the same data on every rank, so the same c
        # and the same bounds); a rank's noise (a shared core, a cache-thrashing neighbour)
        # then moves c for all ranks alike, and not the boundaries
        books.costs = fit_step_costs(books.round_feats[-MODEL_ROUNDS:],
                                     books.round_cpu[-MODEL_ROUNDS:]).tolist()
        model = got[:, 3:6] @ np.asarray(books.costs)
        books.round_model.append(model.tolist())
    if balancer is not None:
        if balance == "count":
            balancer.update(got[:, 6].copy())
        elif balance_clock == "model" and balancer.placement == "map":
            # two ranks give one ratio per round: three costs need a few rounds
            use = books.costs if len(books.round_feats) >= MAP_MIN_ROUNDS else PRIOR_STEP_COSTS
            xb, yb = cost_map_round(grid, P, use, balancer, window_s, comm)
            balancer.place(xb, yb, model)
        else:
            balancer.update(model if balance_clock == "model" else times)
        halo.rebuild()
    # the measured time imbalance is the measure that matters, whatever is balanced
    books.imbalance.append(imbalance(times))
    books.t_load, books.n_load, books.win = 0.0, 0, []
