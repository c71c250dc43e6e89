"""What the run loop's per-step watch costs the linear scheme's step (offshore.watch), inside
one process, the settings alternated in rounds of 4 steps so that the machine's drift is out
of the comparison:

    python benchmarks/watch_cost.py [--threads 2 1] [--spread 400]

The issue's hump (bench_offshore's 1000 x 1000 grid, linear, no dispersion) is first run
``--spread`` steps, so that the wave has reached most nodes (their arrival booked, their
maxima moving).  Then the full step (``ShallowWater.run_one_step``) is timed with

- ``off``: nothing watched (the bare kernel, what bench_pipeline's "kernel" times);
- ``watched``: eta_max, arrival, max_speed, finiteness, as ``sojo run`` with
  outputs = ["maxima"] watches them (fused into the continuity sweep);
- ``no maxima``: the same without max_speed (outputs without "maxima");
- ``float64 speed``: max_speed2 compared as float32 element against a float64 value, as
  the watch did before 2026-12-24 (numba's mixed-type max; the values are the same).

Prints each setting's median ms per step and its ratio to ``off``: the run loop's
"kernel / loop" ratio of bench_pipeline comes mostly from this.
"""
from __future__ import annotations

import argparse
import inspect
import os
import sys
import time

import numba
import numpy as np
from numba import njit

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path[:0] = [os.path.join(HERE, os.pardir), HERE]

import bench_offshore  # noqa: E402
from offshore import leapfrog, watch  # noqa: E402


def _float64_speed_continuity():
    """linear_continuity with the watch's max_speed2 compared against a float64 value."""
    src = inspect.getsource(watch.watch_cell.py_func).split("\n", 1)[1]
    now = "max_speed2[k] = max(max_speed2[k], np.float32(uu * uu + vv * vv))"
    if now not in src:
        raise RuntimeError("offshore.watch.watch_cell changed: update this benchmark")
    g = dict(watch.__dict__)
    exec(src.replace(now, "max_speed2[k] = max(max_speed2[k], uu * uu + vv * vv)"), g)
    g2 = dict(leapfrog.__dict__)
    g2["watch_cell"] = njit(inline="always")(g["watch_cell"])
    exec(inspect.getsource(leapfrog.linear_continuity.py_func).split("\n", 1)[1], g2)
    return njit(parallel=True)(g2["linear_continuity"])


def measure(threads, spread, rounds=16):
    numba.set_num_threads(threads)
    sw = bench_offshore._model(1000, "linear")
    dt = 0.9 * sw.calc_time_step()
    st = sw._stepper
    n = 1000 * 1000
    full = watch.Watch(1000, 1000, True, None, 1e-6, z=np.zeros(n))
    bare = watch.Watch(1000, 1000, False, None, 1e-6, z=np.zeros(n))
    for _ in range(spread):
        sw.run_one_step(dt)
    fused = leapfrog.linear_continuity
    settings = {"off": (fused, watch.OFF), "watched": (fused, full.mon),
                "no maxima": (fused, bare.mon),
                "float64 speed": (_float64_speed_continuity(), full.mon)}
    times = {k: [] for k in settings}
    try:
        for _ in range(rounds):
            for k, (f, mon) in settings.items():
                leapfrog.linear_continuity, st.mon = f, mon
                sw.run_one_step(dt)
                t0 = time.perf_counter()
                for _ in range(4):
                    sw.run_one_step(dt)
                times[k].append((time.perf_counter() - t0) / 4)
    finally:
        leapfrog.linear_continuity, st.mon = fused, watch.OFF
    arrived = float(np.isfinite(full.arrival).mean())
    return {k: float(np.median(v)) for k, v in times.items()}, arrived


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--threads", nargs="+", type=int, default=[2, 1])
    ap.add_argument("--spread", type=int, default=400)
    a = ap.parse_args()
    for th in a.threads:
        med, arrived = measure(th, a.spread)
        for k, v in med.items():
            print(f"{th} thr {k:14s} {v * 1e3:7.3f} ms/step  / off {v / med['off']:.3f}")
        print(f"{th} thr (arrival booked at {100 * arrived:.0f} % of the nodes)")


if __name__ == "__main__":
    main()
