"""Peer check of the 2D dam-break front: PySPH's own dam_break_2d example against Martin & Moyce.

    python benchmarks/peer_pysph_dam_break.py --pysph-python /path/to/python-with-pysph [--dx 0.03]
        [--scheme wcsph] [--out DIR]

Why: sojo's EISPH front runs 10-17 % ahead of Martin & Moyce's (1952) a = 2.25 in series at
T = 0.8-2.6 (tests/nearshore/test_dam_break.py keeps the 10 % check as a strict xfail). This
asks whether an independent code with another method does the same on the same column
(width L = 1 m, height 2L, PySPH's geometry: 4 m tank). PySPH is not a dependency of sojo:
install it into its own environment (``python -m venv /tmp/pysphenv && /tmp/pysphenv/bin/pip
install pysph matplotlib``; it compiles its kernels, a few minutes) and name that python.

The front is read as sojo reads it (``cases.checks.nearshore.dam_break_2d``): the largest fluid x
plus half a spacing, from the inner face of the west wall (half a spacing before PySPH's
first fluid column), Z = x_front / L against T = t sqrt(2 g / L). PySPH's block is
L + dx wide (its columns at dx, 2 dx, ..., L + dx): 3 % wider at dx = 0.03, which moves Z
by about that much at early T. Prints Z at the reference times beside sojo's EISPH at
a / 20 and the data.
"""
from __future__ import annotations

import argparse
import json
import math
import pathlib
import subprocess
import sys
import tempfile

HERE = pathlib.Path(__file__).resolve().parent
ROOT = HERE.parent

_READ = r'''
import json, sys
import numpy as np
from pysph.solver.utils import iter_output, get_files
d, dx = sys.argv[1], float(sys.argv[2])
t, xm, x0 = [], [], None
for sd, arr in iter_output(get_files(d, "dam_break_2d"), "fluid"):
    x = arr.get("x")
    x0 = x.min() if x0 is None else x0
    t.append(float(sd["t"])); xm.append(float(x.max()))
print("SERIES " + json.dumps({"t": t, "x_max": xm, "x0": float(x0)}))
'''


def _example(python):
    code = "import pysph.examples.dam_break_2d as m; print(m.__file__)"
    return subprocess.run([python, "-c", code], capture_output=True, text=True, check=True).stdout.strip()


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pysph-python", required=True, help="a python with pysph installed")
    ap.add_argument("--dx", type=float, default=0.03)
    ap.add_argument("--scheme", default="wcsph")
    ap.add_argument("--out", default=None)
    a = ap.parse_args(argv)
    import numpy as np
    sys.path.insert(0, str(ROOT))
    from cases.checks.nearshore import _read_csv, dam_break_2d
    out = pathlib.Path(a.out or tempfile.mkdtemp(prefix="pysph_db_"))
    L, g = 1.0, 9.81
    t_end = 3.35 / math.sqrt(2 * g / L)
    run = subprocess.run([a.pysph_python, _example(a.pysph_python), "--scheme", a.scheme,
                          "--dx", str(a.dx), "--tf", f"{t_end:.4f}", "--pfreq", "50", "-d",
                          str(out / f"{a.scheme}_{a.dx:g}")], capture_output=True, text=True)
    if not list((out / f"{a.scheme}_{a.dx:g}").glob("*.hdf5")) + \
            list((out / f"{a.scheme}_{a.dx:g}").glob("*.npz")):
        sys.exit("PySPH wrote no output:\n" + run.stdout[-2000:] + run.stderr[-2000:])
    got = subprocess.run([a.pysph_python, "-c", _READ, str(out / f"{a.scheme}_{a.dx:g}"), str(a.dx)],
                         capture_output=True, text=True, check=True).stdout
    s = json.loads([ln for ln in got.splitlines() if ln.startswith("SERIES ")][0][7:])
    wall = s["x0"] - a.dx / 2
    T = np.asarray(s["t"]) * math.sqrt(2 * g / L)
    Z = (np.asarray(s["x_max"]) - wall + a.dx / 2) / L
    ref = _read_csv("martin_moyce_1952.csv")
    sel = (ref["a_in"] == 2.25) & (ref["T"] <= 3.3 + 1e-9)       # the check's range (tank 4L: Z <= 4)
    ours = dam_break_2d(a=0.2, spacing=0.01)
    print(f"PySPH {a.scheme} dx = L/{L / a.dx:.0f} against Martin & Moyce (a = 2.25 in) and sojo EISPH (a/20)")
    print("    T    Z_data  Z_pysph   vs data   Z_eisph   vs data")
    for Tr, Zr in zip(ref["T"][sel], ref["Z"][sel]):
        zp = float(np.interp(Tr, T, Z))
        ze = float(np.interp(Tr, ours["T"], ours["Z_model"])) if Tr <= max(ours["T"]) else math.nan
        print(f"  {Tr:5.3f}  {Zr:6.3f}  {zp:7.3f}  {100 * (zp / Zr - 1):+7.1f} %  {ze:7.3f}  "
              f"{100 * (ze / Zr - 1):+7.1f} %")


if __name__ == "__main__":
    main()
