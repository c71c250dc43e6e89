"""Throughput of the offshore shallow-water schemes, and wall time against dam-break error.

    python benchmarks/bench_offshore.py [--n 1000] [--steps 10] [--repeat 3] [--threads 1 2]
                                        [--no-ritter]

Cell-updates per second = cells x time steps / wall time of ``run_one_step`` (one update of
every cell by a full time step: two RK stages for fv2), on an n x n grid of 1 m cells, 50 m deep,
with a Gaussian hump (every cell wet and moving), walls around; numba compiled and warmed up
first, threads set with ``numba.set_num_threads``; the best of ``--repeat`` runs of ``--steps``
steps (the least disturbed by other work on the machine).  The Ritter table gives each scheme's L1
relative depth error and the wall time of the run (1 thread) along dx.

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
from offshore.checks import run_dam_break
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


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n", type=int, default=1000)
    p.add_argument("--steps", type=int, default=10)
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    p.add_argument("--no-ritter", action="store_true")
    a = p.parse_args(argv)
    threads = [t for t in a.threads if t <= numba.config.NUMBA_NUM_THREADS]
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
