"""EISPH's lagged sweep as a slightly compressible fluid: the water hammer of a stopped
column against Joukowsky's law, for several pressure step factors C_p and sweep
relaxations omega, in 2D and 3D (cases.checks.sweep_acoustics), and the checkerboard mode.

    python benchmarks/sweep_acoustics.py
    python benchmarks/sweep_acoustics.py --dim 3 --dx 0.04 --pressure-cfl 0.1 0.05

Columns: C_p, omega, dt, the sound speed c = 4 H f from the ringing's period (in h/dt and in
sqrt(g H)), the floor's first jump against Joukowsky's rho0 c U, the mean excess over whole
periods against rho0 g H (incompressible theory: 0), the ringing's amplitude over the run
(last period's range over the first's) and the ringing against the hydrostatic floor
pressure.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), os.pardir))

from cases.checks.sweep_acoustics import checkerboard, water_hammer  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dim", type=int, default=2)
    ap.add_argument("--dx", type=float, default=0.02)
    ap.add_argument("--speed", type=float, default=0.05)
    ap.add_argument("--t-end", type=float, default=1.0)
    ap.add_argument("--pressure-cfl", type=float, nargs="+", default=[0.1, 0.05, 0.025])
    ap.add_argument("--omega", type=float, nargs="+", default=[1.0, 0.5])
    a = ap.parse_args(argv)
    print(f"water hammer, dim {a.dim}, dx {a.dx}, H 0.5 m, U {a.speed} m/s, {a.t_end} s after the stop")
    print(f"{'C_p':>6} {'omega':>5} {'dt s':>9} {'c h/dt':>7} {'c/sqrt(gH)':>10} "
          f"{'jump Pa':>8} {'rho c U':>8} {'mean/rho g H':>12} {'kept':>6} {'ring/rho g H':>12} {'wall s':>6}")
    for cp in a.pressure_cfl:
        for om in a.omega:
            t0 = time.perf_counter()
            r = water_hammer(dim=a.dim, dx=a.dx, speed=a.speed, t_end=a.t_end,
                             pressure_cfl=cp, omega=om)
            print(f"{cp:6.3f} {om:5.2f} {r['dt']:9.2e} {r['c_over_h_per_dt']:7.3f} "
                  f"{r['c_over_sqrt_gH']:10.2f} {r['first_peak']:8.1f} {r['joukowsky']:8.1f} "
                  f"{r['mean_excess'] / r['hydrostatic']:12.2e} {r['damping_per_run']:6.2f} "
                  f"{r['first_peak'] / r['hydrostatic']:12.3f} {time.perf_counter() - t0:6.1f}",
                  flush=True)
    c = checkerboard(dim=a.dim, dx=2 * a.dx if a.dim == 3 else a.dx)
    print(f"checkerboard, dim {a.dim}: factor per step {c['factor']:+.3f}, left after "
          f"{c['amplitudes'].size} steps {c['after']:.1e}, speed it adds "
          f"{c['max_speed'] - c['max_speed_without']:.1e} m/s against {c['smooth_kick']:.1e} "
          f"for a smooth difference of the same size")


if __name__ == "__main__":
    main()
