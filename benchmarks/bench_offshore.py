"""Throughput of the offshore shallow-water schemes, and wall time against dam-break error.

    python benchmarks/bench_offshore.py [--n 1000] [--steps 10] [--repeat 3] [--threads 1 2]
                                        [--no-ritter] [--nested] [--only-nested]

Cell-updates per second = cells x time steps / wall time of ``run_one_step`` (one update of
every cell by a full time step: two RK stages for fv2), on an n x n grid of 1 m cells, 50 m deep,
with a Gaussian hump (every cell wet and moving), walls around; numba compiled and warmed up
first, threads set with ``numba.set_num_threads``; the best of ``--repeat`` runs of ``--steps``
steps (the least disturbed by other work on the machine).  The Ritter table gives each scheme's L1
relative depth error and the wall time of the run (1 thread) along dx.

Nested grids (``--nested``): the same hump on an n/2 x n/2 base grid of 2 m cells with a nest
(ratio 3) over its middle half and a nest (ratio 3) over that one's middle half
(``offshore.nesting``); per level its cells, steps, cell-updates per second inside its own steps
(ghost filling included) and the nesting's own work (window copies, refluxing, restriction), and
the hierarchy's cell updates per second of wall time against one uniform grid of the base's
size; ``extra ms/step``: a level's time per step beyond its cells at the uniform grid's rate (the
Python work of a step and its ghost filling: ``cases.plan_nests.STEP_OVERHEAD_S``).

Variants: ``nonlinear h_nl=0`` is the nonlinear scheme with every face in its linear region (the
cost of a masked face, ``cases.costs.OFFSHORE_MASKED_LINEAR_CELL_UPDATES_PER_S``); ``+coriolis``
rows run with f = 1e-4 s^-1 (``cases.costs.OFFSHORE_CORIOLIS_OVERHEAD``), ``+manning`` rows with
n = 0.025 s m^-1/3 on every face (``cases.costs.OFFSHORE_FRICTION_OVERHEAD``).
"""

from __future__ import annotations

import argparse
import math
import time

import numba
import numpy as np

from offshore.bathymetry import make_grid
from cases.checks.offshore import run_dam_break
from offshore.shallow_water import SCHEMES, ShallowWater


VARIANTS = ([(s, s, {}) for s in SCHEMES]
            + [("nonlinear h_nl=0", "nonlinear", {"nonlinear_depth": 0.0})]
            + [(f"{s} +coriolis", s, {"coriolis_f": 1e-4}) for s in SCHEMES]
            + [(f"{s} +manning", s, {"manning_n": 0.025}) for s in SCHEMES])


def _model(n, scheme, **kw):
    grid = make_grid((0.0, n - 1.0, 0.0, n - 1.0), 1.0, {"profile": "flat", "depth": 50.0})
    x, y = grid.x_of_node, grid.y_of_node
    c = 0.5 * (n - 1)
    grid.add_field("surface_water__depth",
                   50.0 + np.exp(-((x - c) ** 2 + (y - c) ** 2) / (0.05 * n) ** 2), at="node")
    return ShallowWater(grid, scheme=scheme, **kw)


def throughput(scheme, n, steps, threads, repeat=1, **kw):
    numba.set_num_threads(threads)
    warm = _model(16, scheme, **kw)
    for _ in range(3):
        warm.run_one_step(warm.calc_time_step())
    sw = _model(n, scheme, **kw)
    dt = 0.9 * sw.calc_time_step()  # fixed dt, safely below the limit as the hump spreads
    sw.run_one_step(dt)
    wall = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(steps):
            sw.run_one_step(dt)
        wall = min(wall, time.perf_counter() - t0)
    return n * n * steps / wall


def _nested_model(n):
    """The hump on an m x m base grid of 2 m cells (m = n // 2), nests of ratio 3 over its middle
    half and over that nest's middle half."""
    from offshore.nest_layout import base_geometry, nest_layout
    from offshore.nest_build import build_nested
    m = max(n // 2, 32)
    L = 2.0 * (m - 1)
    ext = (0.0, L, 0.0, L)
    grid = make_grid(ext, 2.0, {"profile": "flat", "depth": 50.0})
    x, y = grid.x_of_node, grid.y_of_node
    c = 0.5 * L
    grid.add_field("surface_water__depth",
                   50.0 + np.exp(-((x - c) ** 2 + (y - c) ** 2) / (0.05 * L) ** 2), at="node")
    geoms = nest_layout(base_geometry(ext, 2.0), [
        {"name": "half", "extent": [0.25 * L, 0.75 * L, 0.25 * L, 0.75 * L]},
        {"name": "quarter", "parent": "half", "extent": [0.375 * L, 0.625 * L, 0.375 * L,
                                                         0.625 * L]}])
    return build_nested(grid, geoms, scheme="fv2")


def nested_throughput(n, steps, threads, repeat=1):
    """Per level: cells, steps, cell-updates/s in its own steps, nesting seconds; and the
    hierarchy's cell updates per wall second (all levels), best of ``repeat``."""
    numba.set_num_threads(threads)
    warm = _nested_model(64)
    for _ in range(2):
        warm.run_one_step(warm.calc_time_step())
    best = None
    for _ in range(repeat):
        hier = _nested_model(n)
        hier.run_one_step(hier.calc_time_step())
        for lv in hier.levels:
            lv.steps, lv.wall_s, lv.nesting_s = 0, 0.0, 0.0
        t0 = time.perf_counter()
        for _ in range(steps):
            hier.run_one_step(hier.calc_time_step())
        wall = time.perf_counter() - t0
        if best is None or wall < best[0]:
            best = (wall, hier.level_summary())
    wall, levels = best
    updates = sum(lv["cells"] * lv["steps"] for lv in levels)
    return wall, levels, updates / wall


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n", type=int, default=1000)
    p.add_argument("--steps", type=int, default=10)
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    p.add_argument("--no-ritter", action="store_true")
    p.add_argument("--nested", action="store_true", help="add the nested-grid case")
    p.add_argument("--only-nested", action="store_true", help="the nested-grid case alone")
    a = p.parse_args(argv)
    threads = [t for t in a.threads if t <= numba.config.NUMBA_NUM_THREADS]
    if a.nested or a.only_nested:
        print(f"nested grids: base {max(a.n // 2, 32)}^2 cells of 2 m, nests of ratio 3 over its "
              f"middle half and that one's, best of {a.repeat} x {a.steps} base steps")
        for t in threads:
            wall, levels, rate = nested_throughput(a.n, a.steps, t, a.repeat)
            uniform = throughput("fv2", max(a.n // 2, 32), a.steps, t, a.repeat)
            print(f"  {t} thread(s): hierarchy {rate / 1e6:.2f} M cell-updates/s of wall time "
                  f"(one uniform fv2 grid of the base's size: {uniform / 1e6:.2f} M)")
            print(f"    {'level':<9}{'dx (m)':>8}{'cells':>10}{'steps':>7}{'M upd/s':>9}"
                  f"{'nesting s':>11}{'share':>7}{'extra ms/step':>15}")
            for lv in levels:
                share = lv["nesting_s"] / wall
                extra = (lv["wall_s"] + lv["nesting_s"]) / lv["steps"] - lv["cells"] / uniform
                print(f"    {lv['name']:<9}{lv['dx']:>8.3g}{lv['cells']:>10}{lv['steps']:>7}"
                      f"{(lv['cell_updates_per_s'] or 0) / 1e6:>9.2f}{lv['nesting_s']:>11.3f}"
                      f"{100 * share:>6.1f}%{1e3 * extra:>15.3f}")
        if a.only_nested:
            return
    print(f"cell-updates per second, {a.n} x {a.n} grid, best of {a.repeat} x {a.steps} steps "
          f"(numba max threads {numba.config.NUMBA_NUM_THREADS})")
    print(f"{'scheme':<20}" + "".join(f"{f'{t} thread(s)':>16}" for t in threads))
    for label, scheme, kw in VARIANTS:
        rates = [throughput(scheme, a.n, a.steps, t, a.repeat, **kw) for t in threads]
        print(f"{label:<20}" + "".join(f"{r / 1e6:>14.1f} M" for r in rates))
    if a.no_ritter:
        return
    numba.set_num_threads(1)
    print("\nRitter dam break ([-50, 50] m, t = 5 s), 1 thread: L1 relative depth error, wall")
    print(f"{'scheme':<10}{'dx (m)':>8}{'cells':>8}{'steps':>7}{'L1 rel':>10}{'wall (s)':>10}")
    for scheme in ("fv2", "nonlinear"):
        run_dam_break("ritter", 2.0, scheme)  # compile
        for dx in (0.5, 0.25, 0.16, 0.125, 0.0625):
            r = run_dam_break("ritter", dx, scheme)
            print(f"{scheme:<10}{dx:>8}{r['cells']:>8}{r['steps']:>7}{r['error'] * 100:>9.3f}%"
                  f"{r['wall_s']:>10.3f}")


if __name__ == "__main__":
    main()
