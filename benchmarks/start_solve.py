"""The converged start as a linear solve (nearshore/ppe.py): its cost, and its share of a run.

    python benchmarks/start_solve.py column
        DualSPHysics' 2D column (1 x 2 m, dp 0.02) released in a 4 m tank, run 0.3 s: the
        first step (the solve and its confirming sweeps) against the rest of the run
        (issue 15: it was 85 % of the run as 20,000 Jacobi sweeps; target under 20 %)
    python benchmarks/start_solve.py tank --dim 3 --dx 0.025
        a 0.4 m cube of water released in a 1 x 0.4 x 0.5 m tank: unknowns, method, active-set
        rounds and the solve's seconds (cases/costs.py START_SOLVE_S_PER_UNKNOWN)

The kernels are compiled on a small copy first, so compile time is not in the figures.
Thread count: NUMBA_NUM_THREADS (printed).
"""
from __future__ import annotations

import argparse
import time

import numba

from nearshore.eisph import EISPH, EISPHParams
from nearshore.setup import build_particles


def _warm(dim, dx):
    lo, hi = [0.0] * dim, [0.4] + [0.2] * (dim - 2) + [0.3]
    Q = build_particles(dim, dx, lo, hi, fluid=[{"min": lo, "max": [0.1] + hi[1:-1] + [0.2]}],
                        hydrostatic=False)
    w = EISPH(Q, EISPHParams(dim, dx, start_pressure="converged"))
    for _ in range(2):
        w.step()


def column(dx=0.02, t_end=0.3):
    _warm(2, dx)
    P = build_particles(2, dx, [0, 0], [4.0, 2.5], fluid=[{"min": [0, 0], "max": [1.0, 2.0]}],
                        hydrostatic=False)
    s = EISPH(P, EISPHParams(2, dx, start_pressure="converged"))
    t0 = time.perf_counter()
    s.step()
    t1 = time.perf_counter()
    while s.time < t_end:
        s.step()
    t2 = time.perf_counter()
    ss = s.start_solve
    print(f"threads {numba.get_num_threads()}, {P.n} particles: first step {t1 - t0:.2f} s "
          f"(solve {ss['wall_s']:.2f} s, {ss['method']}, {ss['unknowns']} unknowns, "
          f"{s.start_sweeps} sweeps), the other {s.step_count - 1} steps {t2 - t1:.2f} s; "
          f"the start is {(t1 - t0) / (t2 - t0):.1%} of the run; solves {s.pressure_solves}")


def tank(dim=3, dx=0.025):
    _warm(dim, dx)
    if dim == 2:
        P = build_particles(2, dx, [0, 0], [1.0, 0.5], fluid=[{"min": [0, 0], "max": [0.4, 0.4]}],
                            hydrostatic=False)
    else:
        P = build_particles(3, dx, [0, 0, 0], [1.0, 0.4, 0.5],
                            fluid=[{"min": [0, 0, 0], "max": [0.4, 0.4, 0.4]}], hydrostatic=False)
    s = EISPH(P, EISPHParams(dim, dx, start_pressure="converged"))
    t0 = time.perf_counter()
    s.step()
    ss = s.start_solve
    print(f"threads {numba.get_num_threads()}, dim {dim}, dx {dx}: {ss['unknowns']} unknowns, "
          f"{ss['method']}, {ss['active_set_rounds']} active-set rounds, "
          f"{ss['iterations']} GMRES steps, residual "
          f"{ss['residual']:.1e}: solve {ss['wall_s']:.2f} s "
          f"({ss['wall_s'] / ss['unknowns']:.2e} s an unknown), first step "
          f"{time.perf_counter() - t0:.2f} s")


def main(argv=None):
    a = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    a.add_argument("case", choices=("column", "tank"))
    a.add_argument("--dim", type=int, default=3)
    a.add_argument("--dx", type=float, default=None)
    args = a.parse_args(argv)
    if args.case == "column":
        column(args.dx or 0.02)
    else:
        tank(args.dim, args.dx or 0.025)


if __name__ == "__main__":
    main()
