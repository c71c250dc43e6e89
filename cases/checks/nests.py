r"""Checks of the nested grids (``offshore.nesting``) against conservation laws, the exact rest
state and uniform-grid runs.

- ``run_nested_lake``: still water over a rough bed with dry islands, base + nest + nest in it:
  every level stays at rest (eta = max(0, -z) + z outside nests, speeds 0) to round-off, and a
  parent cell under a nest holds the nest's mean surface.
- ``run_nested_basin``: a closed basin (walls), a hump of water whose waves run up a beach that
  the nests' edges cross, wet/dry fronts crossing the interfaces: the hierarchy's water, the base
  grid's, is conserved to round-off at every step and no depth is negative.
- ``run_interface_wave``: a long-wave pulse in a 1D channel crossing a nest (ratio 3) and leaving
  it: the reflected amplitude upstream against the incident one, and the pulse inside the nest
  against a uniform run at the nest's cell (amplitude, and phase as the lag of the
  cross-correlation over the pulse's duration 2 sigma / c).
- ``run_nested_runup``: Synolakis' (1987) solitary wave H/d = 0.0185 on a 1:19.85 beach, the
  beach inside a nest (ratio 3): the run-up against the uniform run at the nest's cell, and the
  cost of both (wall time and cell updates).

The ``nest_*`` functions run them at full resolution and return ``sojo validate`` rows.
"""
from __future__ import annotations

import math
import time

import numpy as np

from offshore import analytic
from offshore.bathymetry import make_grid
from offshore.nest_build import build_nested
from offshore.nest_layout import base_geometry, nest_layout
from offshore.shallow_water import ShallowWater

G = 9.81

__all__ = ["basin_bed", "run_nested_lake", "run_nested_basin", "run_interface_wave",
           "run_nested_runup", "nest_lake_at_rest", "nest_mass", "nest_interface_wave",
           "nest_runup"]


def basin_bed(X, Y):
    """A rough bed around -0.5 m over [0, 2] x [0, 1.5] m with two dry islands (tops +0.3 and
    +0.4 m): one at (1, 0.7), inside the nests of ``run_nested_lake``, one at (0.3, 0.3) on the
    base grid; analytic, so every level holds it at its own resolution."""
    X, Y = np.asarray(X, float), np.asarray(Y, float)
    return (-0.5 + 0.1 * np.sin(13.0 * X) * np.cos(17.0 * Y)
            + 0.8 * np.exp(-((X - 1.0) ** 2 + (Y - 0.7) ** 2) / 0.05)
            + 0.9 * np.exp(-((X - 0.3) ** 2 + (Y - 0.3) ** 2) / 0.01))


def _level_rest_error(hier) -> float:
    """Largest departure from rest over the levels: |eta - (max(0, -z) + z)| and |u|, |v| where
    no nest lies, |eta - the nest's mean surface| under a nest."""
    worst = 0.0
    for lev in hier.levels:
        g = lev.geometry
        f = lev.sw.grid.at_node
        z = f["topographic__elevation"].reshape(g.ny, g.nx)
        eta = f["water_surface__elevation"].reshape(g.ny, g.nx)
        free = np.ones((g.ny, g.nx), bool)
        for c in lev.children:
            cg = c.geometry
            r = cg.ratio
            ec = c.sw.grid.at_node["water_surface__elevation"].reshape(cg.ny, cg.nx)
            mean = ec.reshape(cg.j1 - cg.j0 + 1, r, cg.i1 - cg.i0 + 1, r).mean(axis=(1, 3))
            under = eta[cg.j0:cg.j1 + 1, cg.i0:cg.i1 + 1]
            worst = max(worst, float(np.abs(under - mean).max()))
            free[cg.j0:cg.j1 + 1, cg.i0:cg.i1 + 1] = False
        rest = np.maximum(-z, 0.0) + z
        worst = max(worst, float(np.abs(eta - rest)[free].max()),
                    float(np.abs(f["surface_water__x_velocity"]).max()),
                    float(np.abs(f["surface_water__y_velocity"]).max()))
    return worst


def run_nested_lake(dx: float = 0.05, steps: int = 100, ratio: int = 3) -> dict:
    """Lake at rest over ``basin_bed``: base dx, nest 'a' (ratio) over [0.6, 1.6] x [0.3, 1.2],
    nest 'b' in it over [0.8, 1.2] x [0.5, 0.9] (island (1, 0.7) inside b); ``steps`` base
    steps.  Returns the rest error (``_level_rest_error``), the mass error and the dry cells."""
    ext = (0.0, 2.0, 0.0, 1.5)
    grid = make_grid(ext, dx, {"profile": "flat", "depth": 1.0})
    grid.at_node["topographic__elevation"][:] = basin_bed(grid.x_of_node, grid.y_of_node)
    geoms = nest_layout(base_geometry(ext, dx), [
        {"name": "a", "extent": [0.6, 1.6, 0.3, 1.2], "ratio": ratio},
        {"name": "b", "parent": "a", "extent": [0.8, 1.2, 0.5, 0.9], "ratio": ratio}])
    hier = build_nested(grid, geoms, bed_fns={1: basin_bed, 2: basin_bed}, scheme="fv2")
    v0 = hier.volume()
    t0 = time.perf_counter()
    for _ in range(steps):
        hier.run_one_step(hier.calc_time_step())
    wall = time.perf_counter() - t0
    dry = sum(int((lv.sw.grid.at_node["surface_water__depth"] <= 0).sum()) for lv in hier.levels)
    return {"error": _level_rest_error(hier), "mass_error": abs(hier.volume() / v0 - 1.0),
            "dry_cells": dry, "steps": [lv.steps for lv in hier.levels], "wall_s": wall,
            "levels": len(hier.levels)}


def beach_bed(X, Y):
    """The basin of ``run_nested_basin``: a rough bed at -0.4 m rising 1:2 east of x = 1 to dry
    land (shoreline near x = 1.8), with a dry island at (0.5, 0.75)."""
    X, Y = np.asarray(X, float), np.asarray(Y, float)
    return (-0.4 + 0.5 * np.clip(X - 1.0, 0.0, None) + 0.05 * np.sin(13.0 * X) * np.cos(17.0 * Y)
            + 0.6 * np.exp(-((X - 0.5) ** 2 + (Y - 0.75) ** 2) / 0.01))


def run_nested_basin(dx: float = 0.05, t_end: float = 3.0, ratio: int = 3) -> dict:
    """Closed basin over ``beach_bed`` (walls), a 0.15 m hump at (0.6, 0.5): nest 'a' over the
    beach [1.2, 1.8] x [0.3, 1.2] (its south and north edges cross the shoreline, its east edge
    lies on land), nest 'b' in it, nest 'c' around the island.  Returns the largest relative
    change of the hierarchy's water over the steps, the least depth on any level, the
    refluxing's borrowings, and how many interface cells of the nests changed wet/dry state."""
    ext = (0.0, 2.0, 0.0, 1.5)
    grid = make_grid(ext, dx, {"profile": "flat", "depth": 1.0})
    x, y = grid.x_of_node, grid.y_of_node
    z = beach_bed(x, y)
    grid.at_node["topographic__elevation"][:] = z
    eta = 0.15 * np.exp(-((x - 0.6) ** 2 + (y - 0.5) ** 2) / 0.02)
    grid.add_field("surface_water__depth", np.maximum(eta - z, 0.0), at="node", clobber=True)
    geoms = nest_layout(base_geometry(ext, dx), [
        {"name": "a", "extent": [1.2, 1.8, 0.3, 1.2], "ratio": ratio},
        {"name": "b", "parent": "a", "extent": [1.4, 1.7, 0.5, 0.9], "ratio": ratio},
        {"name": "c", "extent": [0.2, 0.8, 0.3, 1.0], "ratio": ratio}])
    hier = build_nested(grid, geoms, bed_fns={1: beach_bed, 2: beach_bed, 3: beach_bed},
                        scheme="fv2")
    v0 = hier.volume()
    edge_state = {lv.index: _edge_wet(lv) for lv in hier.levels[1:]}
    flips = 0
    worst, hmin = 0.0, 0.0
    t0 = time.perf_counter()
    while hier.time < t_end * (1 - 1e-14):
        hier.run_one_step(min(hier.calc_time_step(), t_end - hier.time))
        worst = max(worst, abs(hier.volume() / v0 - 1.0))
        hmin = min(hmin, min(float(lv.sw.grid.at_node["surface_water__depth"].min())
                             for lv in hier.levels))
        for lv in hier.levels[1:]:
            now = _edge_wet(lv)
            flips += int((now != edge_state[lv.index]).sum())
            edge_state[lv.index] = now
    wall = time.perf_counter() - t0
    books = hier.level_summary()
    return {"error": worst, "min_depth": hmin, "front_flips": flips,
            "reflux_borrows": sum(b["reflux_borrows"] for b in books),
            "reflux_short_m3": sum(max(b["reflux_short_m3"], 0.0) for b in books),
            "steps": [b["steps"] for b in books], "wall_s": wall}


def _edge_wet(lev) -> np.ndarray:
    """Wet (h > 1e-6) state of a nest's cells along its edges."""
    g = lev.geometry
    h = lev.sw.grid.at_node["surface_water__depth"].reshape(g.ny, g.nx)
    return np.concatenate([h[:, 0], h[:, -1], h[0, :], h[-1, :]]) > 1e-6


def _channel(dx, L, d, state, nest=None, ratio=3, boundaries=None):
    """A 1D channel [0, L] of depth d (two rows, walls south and north), the initial state
    ``state(x) -> (h, u)``; with ``nest = (x0, x1)`` a nest of ``ratio`` over it."""
    ext = (0.0, L, 0.0, dx)
    grid = make_grid(ext, dx, {"profile": "flat", "depth": d})
    h, u = state(grid.x_of_node)
    grid.add_field("surface_water__depth", h, at="node", clobber=True)
    grid.add_field("surface_water__x_velocity", u, at="node", clobber=True)
    bnd = boundaries or {"west": "open", "east": "open"}
    if nest is None:
        return ShallowWater(grid, scheme="fv2", boundaries=bnd), None
    geoms = nest_layout(base_geometry(ext, dx, bnd),
                        [{"name": "n", "extent": [nest[0], nest[1], 0.0, dx], "ratio": ratio}])

    def on_nest(xs, ys, z):
        hh, uu = state(xs)
        return np.broadcast_to(hh, z.shape), np.broadcast_to(uu, z.shape), 0.0

    hier = build_nested(grid, geoms, boundaries=bnd, state_fns={1: on_nest}, scheme="fv2")
    return hier, hier.levels[1].sw


def _eta_at(sw, nest, x):
    """eta at x on the nest if its nodes hold x, else on the base grid (row 0)."""
    if nest is not None:
        nx = nest.grid.shape[1]
        xs = nest.grid.x_of_node[:nx]
        if xs[0] <= x <= xs[-1]:
            return float(np.interp(x, xs, nest.grid.at_node["water_surface__elevation"][:nx]))
    nx = sw.grid.shape[1]
    return float(np.interp(x, sw.grid.x_of_node[:nx],
                           sw.grid.at_node["water_surface__elevation"][:nx]))


def run_interface_wave(dx: float = 0.5, sigma: float = 10.0, amplitude: float = 0.01,
                       L: float = 100.0, d: float = 1.0, nest=(40.0, 70.0), x_up: float = 30.0,
                       x_in: float = 55.0, x0: float = 20.0, t_end: float = 22.0) -> dict:
    """A right-going simple wave eta = a exp(-((x - x0)/sigma)^2), u = 2 (sqrt(g h) - sqrt(g d))
    (the Riemann invariant of a simple wave), in a 1D channel of depth d, open both ends, crossing
    a nest (ratio 3) over ``nest``.  Three runs at their CFL steps: uniform at dx, nested, uniform
    at dx / 3.

    reflection: max |eta_nested - eta_uniform(dx)| at x_up once the incident pulse has passed
    (t > (x_up - x0 + 3 sigma)/c), over the incident amplitude (the same grid upstream, so what
    differs is what came back from the nest).  Inside (x_in): the peak against the uniform dx/3
    run's (amplitude error), and the lag of the cross-correlation of the two series over the
    pulse's duration 2 sigma / c (phase error); the uniform dx run's amplitude error beside it
    (what the parent's cells cost the pulse before it reaches the nest)."""
    c = math.sqrt(G * d)

    def state(x):
        h = d + amplitude * np.exp(-((x - x0) / sigma) ** 2)
        return h, 2.0 * (np.sqrt(G * h) - c)

    out = {}
    for key, (cell, ns) in {"coarse": (dx, None), "nested": (dx, nest),
                            "fine": (dx / 3.0, None)}.items():
        sw, lev = _channel(cell, L, d, state, ns)
        ts, up, inside = [0.0], [_eta_at(sw, lev, x_up)], [_eta_at(sw, lev, x_in)]
        t0 = time.perf_counter()
        while sw.time < t_end * (1 - 1e-14):
            sw.run_one_step(min(sw.calc_time_step(), t_end - sw.time))
            ts.append(sw.time)
            up.append(_eta_at(sw, lev, x_up))
            inside.append(_eta_at(sw, lev, x_in))
        out[key] = (np.array(ts), np.array(up), np.array(inside), time.perf_counter() - t0)
    tc, uc, ic, _ = out["coarse"]
    tn, un, inn, wall_n = out["nested"]
    tf, uf, inf_, wall_f = out["fine"]
    incident = float(np.abs(uc).max())
    after = tn > (x_up - x0 + 3.0 * sigma) / c
    reflected = float(np.abs(un[after] - np.interp(tn[after], tc, uc)).max())
    tt = np.linspace(0.0, t_end, 20001)
    a, b = np.interp(tt, tn, inn), np.interp(tt, tf, inf_)
    step = tt[1] - tt[0]
    m = int(round(0.1 * 2 * sigma / c / step))
    lags = np.arange(-m, m + 1)
    cc = [float(np.dot(a[m:-m], b[m + k:len(b) - m + k])) for k in lags]
    lag = float(lags[int(np.argmax(cc))] * step)
    amp_n, amp_f, amp_c = float(inn.max()), float(inf_.max()), float(ic.max())
    return {"reflection": reflected / incident, "amplitude_error": abs(amp_n / amp_f - 1.0),
            "phase_error": abs(lag) / (2 * sigma / c), "lag_s": lag,
            "coarse_amplitude_error": abs(amp_c / amp_f - 1.0), "incident_m": incident,
            "wall_nested_s": wall_n, "wall_fine_s": wall_f}


def run_nested_runup(dx: float = 0.025, ratio: int = 3, H: float = 0.0185,
                     cot_beta: float = 19.85, d: float = 1.0, t_end: float = 25.0,
                     nest_x1: float = 5.0, wet: float = 1e-3) -> dict:
    """Synolakis' solitary wave on a 1:cot_beta beach (as ``cases.checks.offshore.run_runup``: 1D
    channel [-5, 70] m, east open, crest half a wavelength seaward of the toe) three times:
    uniform at the nest's cell dx, on a base grid of ratio * dx with a nest (ratio) over the beach
    from the channel's west wall to x = nest_x1 (still depth nest_x1 / cot_beta), and uniform
    at ratio * dx (``coarse_error``: what the nest is there to remove).  The run-up is the
    highest eta = h + z of a cell deeper than wet * d, on any level.  Returns both run-ups, their
    relative difference (the error), each against the law, and the cost of each run (wall
    time, cell updates)."""
    k = math.sqrt(3.0 * H / (4.0 * d ** 3))
    x0 = d * cot_beta + math.acosh(math.sqrt(20.0)) / k
    bathy = {"profile": "plane_beach", "depth": d, "slope": 1.0 / cot_beta}
    law = analytic.synolakis_runup(H / d, cot_beta) * d

    def state(x, z):
        eta, u = analytic.solitary_wave(x, H, d, x0, "west")
        h = np.maximum(eta - z, 0.0)
        return h, np.where(h > 0, u, 0.0)

    results = {}
    for key in ("fine", "nested", "coarse"):
        cell = dx if key == "fine" else ratio * dx
        ext = (-5.0, 70.0, 0.0, cell)
        grid = make_grid(ext, cell, bathy)
        z = grid.at_node["topographic__elevation"]
        h, u = state(grid.x_of_node, z)
        grid.add_field("surface_water__depth", h, at="node", clobber=True)
        grid.add_field("surface_water__x_velocity", u, at="node", clobber=True)
        bnd = {"east": "open"}
        if key != "nested":
            sw = ShallowWater(grid, scheme="fv2", boundaries=bnd)
            levels = [sw]
        else:
            from offshore.bathymetry import bed_at
            geoms = nest_layout(base_geometry(ext, cell, bnd),
                                [{"name": "beach", "extent": [-5.0, nest_x1, 0.0, cell],
                                  "ratio": ratio}])

            def on_nest(xs, ys, zz):
                hh, uu = state(np.broadcast_to(xs, zz.shape), zz)
                return hh, uu, 0.0

            sw = build_nested(grid, geoms, boundaries=bnd, scheme="fv2",
                              bed_fns={1: lambda X, Y: bed_at(bathy, X, Y)},
                              state_fns={1: on_nest})
            levels = [lv.sw for lv in sw.levels]
        runup = [-math.inf]

        def track(lsw):
            f = lsw.grid.at_node
            hh = f["surface_water__depth"]
            w = hh > wet * d
            if w.any():
                runup[0] = max(runup[0], float(f["water_surface__elevation"][w].max()))

        if key == "nested":
            for i in range(len(levels)):
                sw.add_hook(i, lambda t, lv: track(lv.sw))
        t0 = time.perf_counter()
        while sw.time < t_end * (1 - 1e-14):
            sw.run_one_step(min(sw.calc_time_step(), t_end - sw.time))
            if key != "nested":
                track(sw)
        wall = time.perf_counter() - t0
        if key != "nested":
            updates = sw.grid.number_of_nodes * sw.steps
        else:
            updates = sum(lv.geometry.cells * lv.steps for lv in sw.levels)
        results[key] = {"runup": runup[0], "wall_s": wall, "cell_updates": int(updates)}
    rf, rn = results["fine"]["runup"], results["nested"]["runup"]
    rc = results["coarse"]["runup"]
    return {"error": abs(rn / rf - 1.0), "runup_nested": rn, "runup_fine": rf, "runup_law": law,
            "runup_coarse": rc, "coarse_error": abs(rc / rf - 1.0),
            "law_error_nested": abs(rn / law - 1.0), "law_error_fine": abs(rf / law - 1.0),
            "wall_nested_s": results["nested"]["wall_s"], "wall_fine_s": results["fine"]["wall_s"],
            "updates_nested": results["nested"]["cell_updates"],
            "updates_fine": results["fine"]["cell_updates"],
            "cost_fraction_updates": results["nested"]["cell_updates"]
            / results["fine"]["cell_updates"],
            "cost_fraction_wall": results["nested"]["wall_s"] / results["fine"]["wall_s"]}


# ---------------------------------------------------------------- full-resolution rows
def nest_lake_at_rest() -> dict:
    """Lake at rest across three levels (base 0.02 m, ratio 3): error <= 1e-12 m, m/s."""
    r = run_nested_lake(dx=0.02, steps=300)
    return {"name": "nest_lake_at_rest", "error": r["error"], "tolerance": 1e-12,
            "passed": r["error"] <= 1e-12 and r["mass_error"] <= 1e-13, "wall_s": r["wall_s"],
            "note": f"3 levels, {r['dry_cells']} dry cells, mass error {r['mass_error']:.2g}"}


def nest_mass() -> dict:
    """Closed basin, wet/dry fronts crossing the interfaces: |dV/V| <= 1e-13 at every step."""
    r = run_nested_basin(dx=0.05, t_end=4.0)
    ok = r["error"] <= 1e-13 and r["min_depth"] >= 0.0 and r["front_flips"] > 0
    return {"name": "nest_mass", "error": r["error"], "tolerance": 1e-13, "passed": ok,
            "wall_s": r["wall_s"],
            "note": f"4 levels, {r['front_flips']} wet/dry changes on nest edges, "
                    f"{r['reflux_borrows']} refluxing borrowings, min depth {r['min_depth']:.3g}"}


def nest_interface_wave() -> dict:
    """A pulse through a nest (ratio 3): reflection, amplitude and phase inside <= 1 %."""
    r = run_interface_wave(dx=0.25, sigma=10.0)
    err = max(r["reflection"], r["amplitude_error"], r["phase_error"])
    return {"name": "nest_interface_wave", "error": err, "tolerance": 0.01, "passed": err <= 0.01,
            "wall_s": r["wall_nested_s"] + r["wall_fine_s"],
            "note": f"reflected {100 * r['reflection']:.3g}% of the incident amplitude; inside "
                    f"the nest against the uniform dx/3 run: amplitude "
                    f"{100 * r['amplitude_error']:.3g}%, phase {100 * r['phase_error']:.3g}% "
                    f"of 2 sigma / c (the parent alone: amplitude "
                    f"{100 * r['coarse_amplitude_error']:.3g}%)"}


def nest_runup() -> dict:
    """Synolakis' run-up with the beach in a nest: within 1 % of the uniform fine run."""
    r = run_nested_runup(dx=0.025)
    return {"name": "nest_runup", "error": r["error"], "tolerance": 0.01,
            "passed": r["error"] <= 0.01 and r["error"] < r["coarse_error"] / 5,
            "wall_s": r["wall_nested_s"] + r["wall_fine_s"],
            "note": f"run-up {r['runup_nested']:.5g} m nested, {r['runup_fine']:.5g} m uniform "
                    f"at the nest's cell, {r['runup_coarse']:.5g} m uniform at the parent's "
                    f"({100 * r['coarse_error']:.2g}% off; law {r['runup_law']:.5g} m); cost "
                    f"nested/uniform: "
                    f"{r['cost_fraction_updates']:.2f} of the cell updates, "
                    f"{r['cost_fraction_wall']:.2f} of the wall time "
                    f"({r['wall_nested_s']:.1f} s against {r['wall_fine_s']:.1f} s)"}
