"""Run loop of the offshore stage, independent of the shallow-water solver's internals.

The solver is any object with the interface of ``offshore.shallow_water.ShallowWater``:
``calc_time_step() -> float``, ``run_one_step(dt)``, ``.grid`` (a landlab RasterModelGrid
of shape (ny, nx) whose node fields are flat row-major arrays), the node fields
``topographic__elevation``, ``surface_water__depth``, ``water_surface__elevation``,
``surface_water__x_velocity``, ``surface_water__y_velocity``, ``volume()`` (m^3) and
``boundary_outflow`` (cumulative m^3 that left through open/series boundaries).

Per step: dt = min(dt_stable, time to the next snapshot or the end); when the remaining
time is between one and two stable steps it is split into two equal steps so that no
sliver step is taken.  After each step the fields are watched (``offshore.watch``: one
parallel numba pass, or inside the solver's own sweep where it offers it, ``sw.watch``): depth,
velocities and eta finite, and

    eta_max(x)      = max over t of eta at wet nodes (h > h_dry); NaN where never wet,
    arrival_time(x) = first t with |eta| > threshold at a wet node; NaN if never,

with ``maxima``/``runup_depth`` also max_depth, max_speed and the run-up;
then gauges are sampled and each ``on_step(t, sw)`` is called.
Mass balance: mass_error = (V_end + outflow - V_start) / V_start, outflow counted from
the start of this run.

Nested grids (``offshore.nesting.NestedShallowWater``, which has the same interface with the
base grid's meaning): the loop above runs the base grid; every nest is scanned the same way
after each of its own sub-steps (eta_max, arrival time and finiteness per level), and its eta
is kept at the same snapshot times (all levels are at the same time there).  The result's
``nests`` holds one ``LevelResult`` per nest; the hierarchy's volume is the base grid's.
"""
from __future__ import annotations

import dataclasses
import math
import numbers
import time as _time
from collections.abc import Callable, Iterable

import numpy as np

from .watch import Watch

__all__ = ["run_offshore", "OffshoreResult", "LevelResult", "InstabilityError", "H_DRY"]

H_DRY = 1e-6  # m; below this a node counts as dry for eta_max and arrival

_QUANTITIES = ("surface_water__depth", "surface_water__x_velocity",
               "surface_water__y_velocity", "water_surface__elevation")


class InstabilityError(RuntimeError):
    """The solution became non-finite; ``.result`` holds everything up to the last good step."""

    def __init__(self, step, time, x, y, quantity, value, result=None):
        self.step, self.time, self.x, self.y = step, time, x, y
        self.quantity, self.value, self.result = quantity, value, result
        super().__init__(
            f"offshore solver unstable at step {step}, t = {time:.6g} s: {quantity} = {value} "
            f"at the node (x = {x:.6g} m, y = {y:.6g} m); last good snapshot kept "
            f"(try a smaller CFL number, a finer bathymetry smoothing, or the 'fv2' scheme)")


@dataclasses.dataclass
class LevelResult:
    """One nest's fields over a nested run: node coordinates, bed (as the level holds it),
    eta snapshots at the base run's snapshot times, eta_max, arrival_time (ny, nx)."""

    name: str
    dx: float
    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    eta_snapshots: np.ndarray
    eta_max: np.ndarray
    arrival_time: np.ndarray

    @property
    def cells(self) -> int:
        return int(self.z.size)


@dataclasses.dataclass
class OffshoreResult:
    """What one offshore run produced (fields (ny, nx); snapshots float32 (nt, ny, nx))."""

    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    times: np.ndarray
    eta_snapshots: np.ndarray
    eta_max: np.ndarray
    arrival_time: np.ndarray
    gauges: object
    steps: int
    t_end: float
    dt_min: float
    dt_max: float
    wall_s: float
    v_start: float
    v_end: float
    outflow: float
    mass_error: float
    completed: bool
    nests: tuple = ()
    max_depth: np.ndarray | None = None
    max_speed: np.ndarray | None = None
    runup: float = -math.inf

    @property
    def cells(self) -> int:
        return int(self.z.size)

    def summary(self) -> dict:
        """The offshore block of summary.json (DESIGN.md section 3)."""
        return {"ran": True, "completed": self.completed, "wall_s": self.wall_s,
                "cells": self.cells, "steps": self.steps, "t_end": self.t_end,
                "dt_min": self.dt_min, "dt_max": self.dt_max, "mass_error": self.mass_error,
                "cell_updates_per_s": self.cells * self.steps / self.wall_s if self.wall_s > 0 else None}


def _snapshot_times(duration, every):
    if every is None:
        return np.array([0.0, duration])
    n = int(math.floor(duration / every + 1e-9))
    ts = [k * every for k in range(n + 1)]
    if duration - ts[-1] > 1e-9 * max(duration, 1.0):
        ts.append(duration)
    else:
        ts[-1] = duration
    return np.array(ts, dtype=float)


def run_offshore(sw, duration: float, snapshot_every: float | None = None, gauges=None,
                 on_step: Callable | Iterable[Callable] = (), progress: bool = True,
                 arrival_threshold: float = 1e-3, maxima: bool = False,
                 runup_depth: float | None = None) -> OffshoreResult:
    """Advance ``sw`` to t = duration; see the module docstring.  Raises InstabilityError.

    ``maxima``: also keep max_depth and max_speed per node of the base grid (the result's
    ``max_depth``, ``max_speed``, (ny, nx)); ``runup_depth``: the result's ``runup`` is the
    highest eta reached where h > runup_depth, on every level.  Both are updated in the scan
    that checks the fields after each step, not by a callback."""
    if not (isinstance(duration, numbers.Real) and math.isfinite(duration) and duration > 0):
        raise ValueError(f"duration = {duration!r}; must be a finite number of seconds > 0")
    if snapshot_every is not None and not (math.isfinite(snapshot_every) and snapshot_every > 0):
        raise ValueError(f"snapshot_every = {snapshot_every!r}; must be > 0 s or None")
    if not (math.isfinite(arrival_threshold) and arrival_threshold > 0):
        raise ValueError(f"arrival_threshold = {arrival_threshold!r}; must be > 0 m")
    callbacks = [on_step] if callable(on_step) else list(on_step)

    grid = sw.grid
    ny, nx = grid.shape
    at = grid.at_node
    x = np.asarray(grid.x_of_node[:nx], dtype=float).copy()
    y = np.asarray(grid.y_of_node[::nx], dtype=float).copy()
    z = np.asarray(at["topographic__elevation"], dtype=float).reshape(ny, nx).copy()

    def fields():
        # the solver's own arrays where it keeps them (ShallowWater.node_fields: a landlab
        # lookup builds an xarray view each time); else re-fetched, a solver may rebind them
        own = getattr(sw, "node_fields", None)
        return own() if own is not None else tuple(np.asarray(at[q]) for q in _QUANTITIES)

    snap_t = _snapshot_times(float(duration), snapshot_every)
    snaps = np.empty((snap_t.size, ny, nx), dtype=np.float32)
    scan = Watch(ny, nx, maxima, runup_depth, H_DRY, z=z)
    # a scheme whose last sweep writes the fields may watch them there (offshore.watch)
    fused = bool(getattr(sw, "watch", None) and sw.watch(scan.mon))
    v_start = float(sw.volume())
    out_start = float(sw.boundary_outflow)

    nests = _level_books(sw, snap_t.size, runup_depth)
    t, steps, n_snap = 0.0, 0, 0
    dt_min, dt_max = math.inf, 0.0
    wall0 = _time.perf_counter()

    def result(completed):
        wall = _time.perf_counter() - wall0
        v_end = float(sw.volume())
        outflow = float(sw.boundary_outflow) - out_start
        err = (v_end + outflow - v_start) / v_start if v_start > 0 else float("nan")
        return OffshoreResult(
            x=x, y=y, z=z, times=snap_t[:n_snap].copy(), eta_snapshots=snaps[:n_snap],
            eta_max=scan.eta_max.reshape(ny, nx), arrival_time=scan.arrival.reshape(ny, nx),
            gauges=gauges, steps=steps, t_end=t, dt_min=dt_min if steps else float("nan"),
            dt_max=dt_max if steps else float("nan"), wall_s=wall, v_start=v_start,
            v_end=v_end, outflow=outflow, mass_error=err, completed=completed,
            nests=tuple(b.result(n_snap) for b in nests),
            max_depth=scan.max_depth.reshape(ny, nx) if maxima else None,
            max_speed=scan.max_speed.reshape(ny, nx) if maxima else None,
            runup=max([scan.runup] + [b.watch.runup for b in nests]))

    def on_level(tl, lev):
        book = nests[lev.index - 1]
        bad = book.scan(tl, arrival_threshold)
        if bad is not None:
            x_b, y_b, qi, val = bad
            raise InstabilityError(steps + 1, tl, x_b, y_b, f"{_QUANTITIES[qi]} (nest "
                                   f"'{lev.name}')", val, result(False))

    for k in range(1, len(nests) + 1):
        sw.add_hook(k, on_level)

    def check(step_no, watched=False):
        h, u, v, eta = fs = fields()
        bad = scan.booked(fs) if watched else scan.scan(fs, t, arrival_threshold)
        if bad is not None:
            node, qi, val = bad
            raise InstabilityError(step_no, t, float(grid.x_of_node[node]),
                                   float(grid.y_of_node[node]), _QUANTITIES[qi], val,
                                   result(False))
        if gauges is not None:
            gauges.record(t, eta, u, v)
        return eta

    eta = check(0)
    snaps[0] = eta.reshape(ny, nx)
    for b in nests:
        b.scan(0.0, arrival_threshold)
        b.snap(0)
    n_snap = 1

    bar = None
    if progress:
        from tqdm.auto import tqdm
        bar = tqdm(total=float(duration), unit="s", desc="offshore", dynamic_ncols=True,
                   bar_format="{desc}: {percentage:3.0f}%|{bar}| t={n:.4g}/{total:.4g} s "
                              "[{elapsed}<{remaining}{postfix}]")
    shown, last_draw = 0.0, wall0
    try:
        while n_snap < snap_t.size:
            target = snap_t[n_snap]
            dt_stable = float(sw.calc_time_step())
            if not (math.isfinite(dt_stable) and dt_stable > 0):
                raise InstabilityError(steps + 1, t, float("nan"), float("nan"),
                                       "time step (calc_time_step)", dt_stable, result(False))
            dt_min, dt_max = min(dt_min, dt_stable), max(dt_max, dt_stable)
            remaining = target - t
            if remaining <= dt_stable:
                dt, reach = remaining, True
            elif remaining < 2.0 * dt_stable:
                dt, reach = 0.5 * remaining, False
            else:
                dt, reach = dt_stable, False
            t_new = target if reach else t + dt
            scan.at(t_new, arrival_threshold)
            sw.run_one_step(dt)
            steps += 1
            t = t_new
            eta = check(steps, fused)
            for cb in callbacks:
                cb(t, sw)
            if reach:
                snaps[n_snap] = eta.reshape(ny, nx)
                for b in nests:
                    b.snap(n_snap)
                n_snap += 1
            if bar is not None:
                now = _time.perf_counter()
                if now - last_draw > 0.25 or n_snap == snap_t.size:
                    bar.update(t - shown)
                    shown = t
                    bar.set_postfix_str(f"{steps / max(now - wall0, 1e-9):.0f} steps/s, "
                                        f"dt={dt_stable:.3g} s", refresh=False)
                    last_draw = now
    finally:
        if bar is not None:
            bar.close()
        for k in range(1, len(nests) + 1):
            sw.levels[k].hooks.remove(on_level)
        if fused:
            sw.watch(None)
    return result(True)


class _LevelBook:
    """eta_max, arrival and snapshots of one nest of a nested run (``run_offshore``)."""

    def __init__(self, lev, n_snaps, runup_depth=None):
        self.lev = lev
        g = lev.geometry
        self.shape = (g.ny, g.nx)
        self.watch = Watch(g.ny, g.nx, False, runup_depth, H_DRY)
        self.snaps = np.empty((n_snaps, g.ny, g.nx), dtype=np.float32)
        self.fields = lev.sw.node_fields()
        self.z = np.asarray(lev.sw.grid.at_node["topographic__elevation"], float
                            ).reshape(self.shape).copy()

    def scan(self, t, threshold):
        bad = self.watch.scan(self.fields, t, threshold)
        if bad is None:
            return None
        node, qi, val = bad
        grid = self.lev.sw.grid
        return float(grid.x_of_node[node]), float(grid.y_of_node[node]), qi, val

    def snap(self, k):
        self.snaps[k] = self.fields[3].reshape(self.shape)

    def result(self, n_snap):
        g = self.lev.geometry
        return LevelResult(name=g.name, dx=g.dx, x=g.x, y=g.y, z=self.z,
                           eta_snapshots=self.snaps[:n_snap],
                           eta_max=self.watch.eta_max.reshape(self.shape),
                           arrival_time=self.watch.arrival.copy().reshape(self.shape))


def _level_books(sw, n_snaps, runup_depth=None):
    levels = getattr(sw, "levels", None)
    if not levels or len(levels) < 2:
        return []
    return [_LevelBook(lev, n_snaps, runup_depth) for lev in levels[1:]]
