"""Where an EISPH step's time goes: each pass of ``EISPH.step`` timed in place.

    NUMBA_NUM_THREADS=2 python benchmarks/step_passes.py [2d|3d] [--steps 40]

The scenes are bench_nearshore's (``2d``: the 2D column, dp = 0.02; ``3d``: the 3D dam break
with the neighbour list, dp = 0.04). After 3 steps (compilation and the start's pressure
solve out of the figures), ``--steps`` steps are timed, and each kernel the step calls is
timed by a wrapper put in its place in ``nearshore.eisph``. The wrapper costs a Python call
and a clock read per pass, a few microseconds, which is far below the passes' milliseconds.
Prints ms per step and the share of the step for each pass, largest first, and the rest
(Python, the halo's no-op syncs, the checks).
"""
from __future__ import annotations

import argparse
import collections
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path[:0] = [os.path.join(HERE, os.pardir), HERE]

from bench_nearshore import make_solver  # noqa: E402
from nearshore import eisph  # noqa: E402
from nearshore.neighbours import CellList  # noqa: E402

#: the kernels EISPH.step calls through nearshore.eisph's namespace
PASSES = ("predict", "density", "wall_extrapolate", "pressure_sweep", "correct",
          "shift_compute", "walls_extend", "list_refill", "speed_check", "sps_viscosity")


def timed(name, f, spent):
    def wrapper(*args, **kw):
        t0 = time.perf_counter()
        out = f(*args, **kw)
        spent[name] += time.perf_counter() - t0
        return out
    return wrapper


def measure(case, steps):
    P, s = make_solver("3d+list" if case == "3d" else case)
    spent = collections.defaultdict(float)
    saved = {name: getattr(eisph, name) for name in PASSES if hasattr(eisph, name)}
    build = CellList.build
    try:
        for name, f in saved.items():
            setattr(eisph, name, timed(name, f, spent))
        CellList.build = timed("grid builds", build, spent)
        for _ in range(3):
            s.step()
        spent.clear()
        t0 = time.perf_counter()
        for _ in range(steps):
            s.step()
        wall = time.perf_counter() - t0
    finally:
        for name, f in saved.items():
            setattr(eisph, name, f)
        CellList.build = build
    return P.n, wall, dict(spent)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("case", nargs="?", default="3d", choices=["2d", "3d"])
    ap.add_argument("--steps", type=int, default=40)
    a = ap.parse_args()
    n, wall, spent = measure(a.case, a.steps)
    threads = os.environ.get("NUMBA_NUM_THREADS", "all")
    print(f"{a.case}: {n} particles, {a.steps} steps in {wall:.3f} s on {threads} threads: "
          f"{n * a.steps / wall:.3g} particle-steps/s")
    for name, t in sorted(spent.items(), key=lambda kv: -kv[1]):
        print(f"  {name:18s} {1e3 * t / a.steps:8.2f} ms/step  {100 * t / wall:5.1f} %")
    rest = wall - sum(spent.values())
    print(f"  {'the rest':18s} {1e3 * rest / a.steps:8.2f} ms/step  {100 * rest / wall:5.1f} %")


if __name__ == "__main__":
    main()
