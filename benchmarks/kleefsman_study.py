"""Kleefsman et al. (2005) dam break on a box: what P1 and the gauges read against the particle
spacing and the time step (cases.checks.kleefsman), one table.

    python benchmarks/kleefsman_study.py --spacing 0.055 0.04 --pressure-cfl 0.1 0.05 0.025
    python benchmarks/kleefsman_study.py --spacing 0.04 --pressure-cfl 0.1 --shifting off on \
        --pressure-solve sweep every_step

Each run prints one row as it finishes (and appends it to --csv): the spacing, the pressure
step factor C_p (dt = C_p h / sqrt(g H); 0.1 is the stability limit), steps, wall time, P1's
onset, peak, 50 ms impulse, plateau mean (0.5-0.8 s), ringing amplitude over the plateau
mean and its frequency, the part of it above 10 Hz (kleefsman.RING_CUT_HZ), the plateau against the head in front of the box, and the
reservoir gauge's lowest level. ``--shifting`` runs without and/or with particle shifting
(Lind et al. 2012, ``nearshore.shifting``); ``--pressure-solve every_step`` solves the
sweep's fixed point on every step (cases.checks.kleefsman.SolvedEveryStep: no sweep
acoustics; a diagnostic, 20-60x the cost), which tells the sweep's ringing from the rest.
"""
from __future__ import annotations

import argparse
import csv
import itertools
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), os.pardir))

from cases.checks.kleefsman import run  # noqa: E402

COLUMNS = ["spacing", "pressure_cfl", "shifting", "pressure_solve", "n", "steps", "wall_s", "t_onset_P1", "P1_peak",
           "P1_impulse_50ms", "P1_plateau", "P1_ringing_rel", "P1_ringing_hz", "P1_ring_above_10hz_rel",
           "P1_plateau_over_head", "H_2.638_min", "H_1.732_max"]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spacing", type=float, nargs="+", default=[0.055, 0.04])
    ap.add_argument("--pressure-cfl", type=float, nargs="+", default=[0.1, 0.05, 0.025])
    ap.add_argument("--shifting", nargs="+", choices=["off", "on"], default=["off"])
    ap.add_argument("--pressure-solve", nargs="+", choices=["sweep", "every_step"],
                    default=["sweep"])
    ap.add_argument("--t-end", type=float, default=0.85)
    ap.add_argument("--csv", default="kleefsman_study.csv")
    a = ap.parse_args(argv)
    new = not os.path.exists(a.csv)
    with open(a.csv, "a", newline="") as f:
        w = csv.writer(f)
        if new:
            w.writerow(COLUMNS)
        print(" ".join(f"{c:>12s}" for c in COLUMNS), flush=True)
        for sp in a.spacing:
            for cp, sh, ps in itertools.product(a.pressure_cfl, a.shifting, a.pressure_solve):
                r = run(spacing=sp, t_end=a.t_end, pressure_cfl=cp, shifting=sh == "on",
                        pressure_solve=ps)
                row = [r.get(c, float("nan")) for c in COLUMNS]
                w.writerow(row)
                f.flush()
                print(" ".join(f"{v:12.4g}" if isinstance(v, float) else f"{v!s:>12}"
                               for v in row), flush=True)


if __name__ == "__main__":
    main()
