"""Dynamic load balancing of the slice grid by measured time (DESIGN.md §1.3).

Free-surface, near-wall and interior particles cost different amounts, so equal particle
counts do not give equal times. Every ``balance_every`` steps each rank's measured time
per step (compute + communication) is gathered (``Allgather``) and the boundaries move:
first the column boundaries X_k so that each column's summed time is equal, then, inside
each column, the piece boundaries Y_c,k the same way.

One direction at a time, with pieces of loads T_1..T_m between boundaries b_0 < ... < b_m,
let F(b_k) = (T_1 + ... + T_k) / sum(T) be the cumulative time fraction left of b_k. The
balanced boundaries solve F(b_k) = k/m. With the static cost field F(b_k) depends on b_k
alone, so each boundary is a 1D root find:

* first round (no history): a linear model of time density in each piece, i.e. F is
  piecewise linear through the points (b_k, F_k), and b_k* = F^-1(k/m) by interpolation;
* later rounds: the secant (quasi-Newton) slope from the last two rounds,
  s_k = (F_k - F_k') / (b_k - b_k'), b_k* = b_k + (k/m - F_k) / s_k, falling back to the
  linear model where the boundary did not move, or s_k lies outside [1/2, 2] times the
  range of the time densities of the two pieces beside b_k (noisy times, a moving load),
  or the step would leave those two pieces;
* damped: b_k <- b_k + damping (b_k* - b_k) (for y, damping times the overlap of the
  column's old and new x-range, since the times were measured on the old column), then the guard
  (:func:`nearshore.slicegrid.enforce_min_width`): pieces at least ``min_width`` (the halo)
  wide and boundaries in order, so none crosses another.

Optionally (``lead`` > 0) the target is extrapolated ahead along the last change of the
balanced estimate b*, for a load that moves between the window it was measured over and the
window the bounds act on. It is off by default: on the 3D dam break's moving front it
overshoots and oscillates, a larger imbalance than without it (docs/balance_findings.md).

With the model clock (``nearshore.distributed``, ``balance_clock="model"``, the default) the
run loop knows a cost per particle (fluid by its support's fill, wall: fitted to the
measured CPU times of the last rounds), so F(b) is known at every b, not
only at the current boundaries: :func:`cost_map_bounds` solves F(b_k) = k/m directly on the
binned cost map (``placement="map"``, default) at the particles' positions predicted half a
window ahead, x + u tau -- no damping and no round of lag behind a moving front.
``placement="secant"`` keeps the damped secant update on the modelled times (the update the
measured clocks, ``"cpu"`` and ``"wall"``, always use). The map is the default because on
the 3D dam break's front it balanced the modelled work to ~1 % where the secant left several
times that (docs/balance_findings.md).

The measure of balance is ``imbalance(T) = max(T) / mean(T) - 1``; :class:`TimeBalancer`
keeps its history (one value per round, for summary.json). :class:`CountBalancer` runs the
same update on the particle count per piece instead of the time: the option to compare.
"""
from __future__ import annotations

import time

import numpy as np

from nearshore.slicegrid import SliceGrid, enforce_min_width


def imbalance(times) -> float:
    """max(T) / mean(T) - 1 over the ranks' times T (0 for a perfect balance)."""
    t = np.asarray(times, dtype=np.float64)
    if t.size == 0:
        raise ValueError("times: need at least one value")
    m = t.mean()
    return float(t.max() / m - 1.0) if m > 0 else 0.0


def secant_bounds(bounds, loads, prev, damping: float, min_width: float, lead: float = 0.0,
                  prev_star=None, return_star: bool = False):
    """One damped secant update of 1D boundaries so that every piece gets an equal load.

    ``bounds`` (m+1,), ``loads`` (m,) measured with those bounds, ``prev`` = (bounds,
    fractions) of the previous round or None. Returns (new bounds, fractions F_k now), and
    the balanced estimate b* with ``return_star``. With ``lead`` > 0 and the previous
    round's estimate ``prev_star`` the target is extrapolated ``lead`` rounds ahead,
    b* + lead (b* - b*_prev): the loads were measured over the last window, the bounds act
    over the next one, and a moving load (a front) is one window further on by then."""
    b = np.asarray(bounds, dtype=np.float64)
    t = np.maximum(np.asarray(loads, dtype=np.float64), 0.0)
    m = t.shape[0]
    total = t.sum()
    if m == 1 or total <= 0.0:
        same = (b.copy(), np.linspace(0.0, 1.0, m + 1))
        return same + (b.copy(),) if return_star else same
    # a tiny floor keeps F strictly increasing, so F^-1 is defined on empty pieces too
    t = t + 1e-12 * total
    F = np.concatenate([[0.0], np.cumsum(t)]) / t.sum()
    target = np.arange(m + 1) / m
    star = np.interp(target, F, b)  # linear model of time density per piece
    if prev is not None and prev[0].shape == b.shape:
        pb, pF = prev
        span = b[-1] - b[0]
        for k in range(1, m):
            db = b[k] - pb[k]
            dF = F[k] - pF[k]
            if abs(db) > 1e-9 * span and dF / db > 0.0:
                slope = dF / db
                # the time densities of the two pieces beside b_k bound a credible slope;
                # a secant outside them mixes in a load that changed between the rounds
                dens = (F[k] - F[k - 1]) / (b[k] - b[k - 1]), (F[k + 1] - F[k]) / (b[k + 1] - b[k])
                if not (0.5 * min(dens) <= slope <= 2.0 * max(dens)):
                    continue
                cand = b[k] + (target[k] - F[k]) / slope
                # a secant step that leaves the pieces around b_k is not trusted
                if b[k - 1] < cand < b[k + 1]:
                    star[k] = cand
    target_b = star
    if lead > 0.0 and prev_star is not None and np.shape(prev_star) == star.shape:
        target_b = star + lead * (star - np.asarray(prev_star))
    new = b + damping * (target_b - b)
    new[0], new[-1] = b[0], b[-1]
    new = enforce_min_width(new, min_width)
    return (new, F, star) if return_star else (new, F)



def balanced_cuts(cost, ghost, lo, hi, m, halo, iterations=60):
    """Bounds lo = b_0 < b_1 < ... < b_m = hi that give the m pieces the same modelled time

        T_k = W(b_k) - W(b_k-1) + [k > 1] (G(b_k-1) - G(b_k-1 - H)) + [k < m] (G(b_k + H) - G(b_k)),

    W and G the cumulative sums of the binned costs ``cost`` (the owned particles') and
    ``ghost`` (each particle's cost as a ghost), H = ``halo``: a piece also pays for the
    ghosts it receives from the strip of width H beyond each of its interior cuts, so the
    end pieces (one cut) come out wider than the inner ones (two). For a trial T the cuts are
    shot left to right (each b_k the first point where T_k reaches T, linear between bin
    edges); the T at which the last piece also gets T is found by bisection (the last
    piece's time falls as T grows). With ``ghost`` zero this is F(b_k) = k/m."""
    cost = np.asarray(cost, dtype=np.float64)
    ghost = np.asarray(ghost, dtype=np.float64)
    nb = cost.shape[0]
    e = np.linspace(lo, hi, nb + 1)
    W = np.concatenate([[0.0], np.cumsum(cost)])
    G = np.concatenate([[0.0], np.cumsum(ghost)])
    out = np.linspace(lo, hi, m + 1)
    if m == 1 or W[-1] <= 0.0:
        return out
    # a tiny floor keeps W strictly increasing (empty bins)
    W = W + 1e-12 * W[-1] * np.arange(nb + 1)

    def Wf(x):
        return np.interp(x, e, W)

    def Gf(x):
        return np.interp(x, e, G)

    right = Gf(e + halo) - G        # ghosts received over a cut at each edge

    def shoot(T):
        b = out.copy()
        a, left = lo, 0.0
        for k in range(1, m):
            base = left - Wf(a)
            f = W + right + base            # T_k with its cut at each edge
            j0 = int(np.searchsorted(e, a, side="right"))
            hit = np.flatnonzero(f[j0:] >= T)
            if hit.size == 0:               # T too large: the pieces left get nothing
                b[k:m] = hi
                return b, -T
            j = j0 + int(hit[0])
            p = a if j == j0 else e[j - 1]
            fp = Wf(p) + Gf(p + halo) - Gf(p) + base
            a = p if fp >= T else p + (T - fp) / (f[j] - fp) * (e[j] - p)
            b[k] = a
            left = Gf(a) - Gf(a - halo)
        return b, W[-1] - Wf(a) + left - T

    t_lo, t_hi = 0.0, W[-1] + G[-1]
    best = (np.inf, out)
    for _ in range(iterations):
        T = 0.5 * (t_lo + t_hi)
        b, r = shoot(T)
        if abs(r) < best[0]:
            best = (abs(r), b)
        if r > 0.0:
            t_lo = T
        else:
            t_hi = T
    return best[1]


def cost_map_bounds(grid: SliceGrid, x, y, w, reduce_sum, min_width: float, bins: int = 2048,
                    ghost=None):
    """Bounds that give every piece the same modelled time (x first, then y).

    ``x``, ``y``, ``w``: this rank's particles' (predicted) positions and modelled costs;
    ``reduce_sum(a)`` sums an array over the ranks (``Allreduce``). With a cost per particle
    the cumulative cost fraction F(b) is known at every b, not only at the current
    boundaries, so the root of F(b_k) = k/m -- the secant update's fixed point -- is taken
    directly: the cost map is binned (``bins`` bins over the grid's x range, one
    ``Allreduce``), X_k interpolated linearly in the cumulative sum; then each particle's new
    column is found and the same is done for y within every column (one ``Allreduce`` of an
    (nx, bins) map). No damping is needed: nothing measured is noisy here (the costs were
    fitted over several rounds). Guarded like the secant update (pieces >= ``min_width``).

    ``ghost`` (a cost per particle, or one for all; None: left out): what each particle
    costs the piece it is a ghost on (the fitted cost per ghost received). A piece then
    also pays for the particles within the grid's halo H beyond each of its cuts
    (:func:`balanced_cuts`): in x the strips beside the column's cuts, plus its own y cuts
    estimated as (ny - 1) cuts x 2H of the column's particles per unit of its y extent; in
    y the strips beside the piece's y cuts (corners too), plus the neighbouring columns'
    particles within H of the column (binned by their y). Returns (x_bounds, y_bounds)."""
    x = np.asarray(x, dtype=np.float64)
    w = np.asarray(w, dtype=np.float64)
    xb0 = grid.x_bounds
    H = float(grid.halo)
    with_ghosts = ghost is not None
    g = np.broadcast_to(np.asarray(ghost if with_ghosts else 0.0, dtype=np.float64), x.shape)

    def _cut(hist, ghosts, lo, hi, m):
        if with_ghosts:
            return enforce_min_width(balanced_cuts(hist, ghosts, lo, hi, m, H), min_width)
        cw = np.concatenate([[0.0], np.cumsum(hist)])
        edges = np.linspace(lo, hi, hist.shape[0] + 1)
        out = np.linspace(lo, hi, m + 1)
        if m > 1 and cw[-1] > 0.0:
            # a tiny floor keeps the cumulative sum strictly increasing (empty bins)
            cw = cw + 1e-12 * cw[-1] * np.arange(cw.shape[0])
            out[1:-1] = np.interp(np.arange(1, m) / m * cw[-1], cw, edges)
        return enforce_min_width(out, min_width)

    def _bin(v, lo, hi):
        k = np.floor((v - lo) / (hi - lo) * bins).astype(np.int64)
        return np.clip(k, 0, bins - 1)

    yb = grid.y_bounds.copy()
    kx = _bin(x, xb0[0], xb0[-1])
    if with_ghosts:
        # the column's own y cuts: (ny - 1) cuts, 2H of its particles per unit y at each
        span = float(np.mean(yb[:, -1] - yb[:, 0])) if grid.ny > 1 else np.inf
        fy = 2.0 * H * (grid.ny - 1) / span if grid.ny > 1 else 0.0
        hx = np.bincount(kx, weights=w + fy * g, minlength=bins).astype(np.float64)
        gx = np.bincount(kx, weights=g, minlength=bins).astype(np.float64)
        both = np.asarray(reduce_sum(np.concatenate([hx, gx])), dtype=np.float64)
        hx, gx = both[:bins], both[bins:]
    else:
        hx = np.asarray(reduce_sum(np.bincount(kx, weights=w, minlength=bins).astype(np.float64)),
                        dtype=np.float64)
        gx = None
    xb = _cut(hx, gx, xb0[0], xb0[-1], grid.nx)
    if grid.ny > 1:
        y = np.asarray(y, dtype=np.float64)
        nx = grid.nx
        col = np.clip(np.searchsorted(xb, x, side="right") - 1, 0, nx - 1)
        lo, hi = yb[:, 0], yb[:, -1]

        def cell(c, yy):
            """The (column, y bin) index of points at yy binned in columns c."""
            k = np.floor((yy - lo[c]) / (hi[c] - lo[c]) * bins).astype(np.int64)
            return c * bins + np.clip(k, 0, bins - 1)

        own = cell(col, y)
        hy = np.bincount(own, weights=w, minlength=nx * bins).astype(np.float64)
        if with_ghosts:
            gy = np.bincount(own, weights=g, minlength=nx * bins).astype(np.float64)
            # ghosts from the columns beside: a particle within H of a neighbour column's edge
            for side, near in ((1, x >= xb[np.minimum(col + 1, nx)] - H),
                               (-1, x < xb[col] + H)):
                c2 = col + side
                s = near & (c2 >= 0) & (c2 < nx)
                # ... and, beyond the piece's y cuts, the corners of the piece above or below
                side_g = np.bincount(cell(c2[s], y[s]), weights=g[s], minlength=nx * bins)
                hy += side_g
                gy += side_g
            both = np.asarray(reduce_sum(np.concatenate([hy, gy])), dtype=np.float64)
            hy, gy = both[:nx * bins].reshape(nx, bins), both[nx * bins:].reshape(nx, bins)
        else:
            hy = np.asarray(reduce_sum(hy), dtype=np.float64).reshape(nx, bins)
            gy = [None] * nx
        for c in range(nx):
            yb[c] = _cut(hy[c], gy[c], lo[c], hi[c], grid.ny)
    return xb, yb


PLACEMENTS = ("map", "secant")


class TimeBalancer:
    """Moves the slice grid's boundaries to equalise the measured time per rank.

    Parameters
    ----------
    grid : the :class:`SliceGrid` to adjust (changed in place by :meth:`update`).
    damping : fraction of the quasi-Newton step taken per round, in (0, 1].
    min_width : narrowest allowed piece (m), default and minimum the grid's halo.
    balance_every : steps between rounds (see :meth:`due`).
    lead : rounds ahead the balanced boundaries are extrapolated (0: off; 1 for a load that
        moves steadily, e.g. a front), see :func:`secant_bounds`.
    placement : ``"map"`` (default): with a per-particle cost model the run loop places the
        bounds by :func:`cost_map_bounds` and records the round with :meth:`place`;
        ``"secant"``: :meth:`update` on the modelled times. Measured clocks always use
        :meth:`update`.
    map_lead : how far ahead, in windows of ``balance_every`` steps, the map's particle
        positions are predicted (0.5: the middle of the next window).
    """

    measure = "time"

    def __init__(self, grid: SliceGrid, damping: float = 0.5, min_width: float | None = None,
                 balance_every: int = 50, lead: float = 0.0, placement: str = "map",
                 map_lead: float = 0.5):
        if placement not in PLACEMENTS:
            raise ValueError(f"placement={placement!r}: allowed are {PLACEMENTS}")
        if not (np.isfinite(map_lead) and 0.0 <= map_lead <= 2.0):
            raise ValueError(f"map_lead={map_lead!r}: must be in [0, 2] (windows)")
        self.placement, self.map_lead = placement, float(map_lead)
        if not isinstance(grid, SliceGrid):
            raise ValueError(f"grid: expected a SliceGrid, got {type(grid).__name__}")
        if not (0.0 < damping <= 1.0):
            raise ValueError(f"damping={damping!r}: must be in (0, 1]")
        w = grid.halo if min_width is None else float(min_width)
        if not w >= grid.halo * (1 - 1e-12):
            raise ValueError(f"min_width={min_width!r}: must be at least the halo {grid.halo}")
        if int(balance_every) != balance_every or balance_every < 1:
            raise ValueError(f"balance_every={balance_every!r}: must be an integer >= 1")
        if not (np.isfinite(lead) and 0.0 <= lead <= 2.0):
            raise ValueError(f"lead={lead!r}: must be in [0, 2] (rounds)")
        self.grid, self.damping, self.min_width = grid, float(damping), w
        self.balance_every = int(balance_every)
        self.lead = float(lead)
        self._prev_x = None
        self._prev_y = [None] * grid.nx
        self._star_x = None
        self._star_y = [None] * grid.nx
        self.history: list[float] = []

    def due(self, step: int) -> bool:
        """True on the steps where a balancing round runs (every ``balance_every``)."""
        return step > 0 and step % self.balance_every == 0

    def rebalance(self, comm, local_value: float) -> SliceGrid:
        """Gather every rank's measured value (``Allgather``) and run :meth:`update` on all ranks.

        Every rank computes the same new bounds from the same gathered values."""
        send = np.array([float(local_value)])
        values = np.empty(comm.size)
        comm.Allgather(send, values)
        return self.update(values)

    def update(self, values) -> SliceGrid:
        """One round from the per-rank values (time per step, or counts) measured on the current grid."""
        g = self.grid
        v = np.asarray(values, dtype=np.float64)
        if v.shape != (g.size,):
            raise ValueError(f"values: expected one per rank, shape ({g.size},), got {v.shape}")
        if not np.all(np.isfinite(v)) or np.any(v < 0):
            raise ValueError(f"values: must be finite and >= 0, got {v.tolist()}")
        self.history.append(imbalance(v))
        per = v.reshape(g.nx, g.ny)
        xb, Fx, sx = secant_bounds(g.x_bounds, per.sum(axis=1), self._prev_x, self.damping,
                                   self.min_width, self.lead, self._star_x, return_star=True)
        self._star_x = sx
        yb = g.y_bounds.copy()
        if g.ny > 1:
            # the piece times describe the column as it was; where the column moves, what
            # they say about its new y profile is only as good as the overlap of old and new
            lo = np.maximum(xb[:-1], g.x_bounds[:-1])
            hi = np.minimum(xb[1:], g.x_bounds[1:])
            union = np.maximum(xb[1:], g.x_bounds[1:]) - np.minimum(xb[:-1], g.x_bounds[:-1])
            overlap = np.clip(hi - lo, 0.0, None) / union
            for c in range(g.nx):
                fresh = overlap[c] > 0.9       # else a stale secant slope and a stale b*
                prev = self._prev_y[c] if fresh else None
                yb[c], F, sy = secant_bounds(g.y_bounds[c], per[c], prev, self.damping * overlap[c],
                                             self.min_width, self.lead * fresh,
                                             self._star_y[c] if fresh else None, return_star=True)
                self._prev_y[c] = (g.y_bounds[c].copy(), F)
                self._star_y[c] = sy
        self._prev_x = (g.x_bounds.copy(), Fx)
        g.set_bounds(xb, yb, min_width=g.halo)
        return g

    def place(self, x_bounds, y_bounds, values) -> SliceGrid:
        """A round whose bounds were computed elsewhere (:func:`cost_map_bounds`): the
        imbalance of ``values`` (measured on the current grid) is recorded, the bounds set,
        and the secant history dropped (its slopes belong to bounds this round did not make)."""
        g = self.grid
        v = np.asarray(values, dtype=np.float64)
        if v.shape != (g.size,):
            raise ValueError(f"values: expected one per rank, shape ({g.size},), got {v.shape}")
        self.history.append(imbalance(v))
        self._prev_x, self._star_x = None, None
        self._prev_y, self._star_y = [None] * g.nx, [None] * g.nx
        g.set_bounds(x_bounds, y_bounds, min_width=g.halo)
        return g

    # -------------------------------------------------------------- state
    def state(self) -> dict:
        """Grid, secant history and imbalance history: a restarted run continues exactly."""
        def pair(p):
            return None if p is None else [p[0].tolist(), p[1].tolist()]
        def arr(a):
            return None if a is None else np.asarray(a).tolist()
        return {"measure": self.measure, "damping": self.damping, "min_width": self.min_width,
                "balance_every": self.balance_every, "grid": self.grid.state(), "lead": self.lead,
                "placement": self.placement, "map_lead": self.map_lead,
                "star_x": arr(self._star_x), "star_y": [arr(a) for a in self._star_y],
                "prev_x": pair(self._prev_x), "prev_y": [pair(p) for p in self._prev_y],
                "history": list(self.history)}

    def load_state(self, state: dict) -> None:
        if state.get("measure") != self.measure:
            raise ValueError(f"state: written by a {state.get('measure')!r} balancer, this is {self.measure!r}")
        def pair(p):
            return None if p is None else (np.asarray(p[0], float), np.asarray(p[1], float))
        self.grid.load_state(state["grid"])
        self.damping, self.min_width = float(state["damping"]), float(state["min_width"])
        self.balance_every = int(state["balance_every"])
        self._prev_x = pair(state["prev_x"])
        self._prev_y = [pair(p) for p in state["prev_y"]]
        self.history = list(state["history"])
        self.lead = float(state.get("lead", 0.0))
        self.placement = str(state.get("placement", "secant"))
        self.map_lead = float(state.get("map_lead", 0.5))
        sx = state.get("star_x")
        self._star_x = None if sx is None else np.asarray(sx, float)
        sy = state.get("star_y") or [None] * self.grid.nx
        self._star_y = [None if a is None else np.asarray(a, float) for a in sy]


class CountBalancer(TimeBalancer):
    """Equal particle counts per rank: :meth:`update` / :meth:`rebalance` take counts, not times.

    The count is exact, so the full step is taken by default (``damping = 1``)."""

    measure = "count"

    def __init__(self, grid: SliceGrid, damping: float = 1.0, min_width: float | None = None,
                 balance_every: int = 50, lead: float = 0.0):
        super().__init__(grid, damping, min_width, balance_every, lead, placement="secant")


class StepClock:
    """Measures a rank's time per step for the balancer: compute plus communication.

    ``with clock.compute(): ...`` and ``with clock.comm(): ...`` add wall time to the two
    sums; ``clock.end_step()`` counts a step; ``clock.per_step()`` returns
    (compute + comm) / steps since the last :meth:`reset` (what
    :meth:`TimeBalancer.rebalance` takes)."""

    def __init__(self):
        self.reset()

    def reset(self):
        self.compute_s = 0.0
        self.comm_s = 0.0
        self.steps = 0

    class _Span:
        def __init__(self, clock, attr):
            self.clock, self.attr = clock, attr

        def __enter__(self):
            self.t0 = time.perf_counter()
            return self

        def __exit__(self, *exc):
            setattr(self.clock, self.attr, getattr(self.clock, self.attr) + time.perf_counter() - self.t0)
            return False

    def compute(self):
        return StepClock._Span(self, "compute_s")

    def comm(self):
        return StepClock._Span(self, "comm_s")

    def end_step(self):
        self.steps += 1

    def per_step(self) -> float:
        return (self.compute_s + self.comm_s) / max(self.steps, 1)
