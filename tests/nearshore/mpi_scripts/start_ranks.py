"""The converged start of a released column on however many ranks mpiexec starts; rank 0
prints one JSON line.

usage: start_ranks.py DIM SPACING NX NY [iterative]

The column of dam_break_ranks.build takes one step with start_pressure = "converged" on the
ranks and, on rank 0, on one process; printed: the largest difference of any fluid or wall
particle's pressure after that step, matched by id, in units of rho0 g H (H = 2a = 0.2 m,
the column's height), the solve's method and the sweeps that settled it. ``iterative``
solves by GMRES + AMG at every size (nearshore.ppe.SMALL_SYSTEM = 0)."""
import json
import sys

import numpy as np

from nearshore import mpi, ppe
from nearshore.eisph import EISPHParams
from nearshore.exchange import allgather_rows
from nearshore.model import run_nearshore

from dam_break_ranks import A, build


def main(dim, dx, nx, ny, iterative=False):
    if iterative:
        ppe.SMALL_SYSTEM = {2: 0, 3: 0}
    c = mpi.comm()
    prm = EISPHParams(dim=dim, spacing=dx, start_pressure="converged")
    with mpi.abort_on_error(c):
        res = run_nearshore(build(dim, dx), prm, duration=1e3, max_steps=1, progress=False,
                            comm=c, decomposition=(nx, ny), balance="off")
        Q = res.particles
        keep = Q.kind[:Q.n_owned] <= 1                # fluid and walls
        got = {f: allgather_rows(c, np.ascontiguousarray(getattr(Q, f)[:Q.n_owned][keep]))
               for f in ("id", "pressure")}
        solve = res.solver.start_solve or {}
        if c.rank == 0:
            ref = run_nearshore(build(dim, dx), prm, duration=1e3, max_steps=1, progress=False)
            R = ref.particles
            k = R.kind[:R.n] <= 1
            o1, o2 = np.argsort(R.id[:R.n][k]), np.argsort(got["id"])
            scale = prm.rho0 * 9.81 * 2 * A
            out = {"ranks": c.size, "same_ids": bool(np.array_equal(R.id[:R.n][k][o1], got["id"][o2])),
                   "max_dp": float(np.abs(R.pressure[:R.n][k][o1] - got["pressure"][o2]).max() / scale),
                   "p_max": float(R.pressure[:R.n][k].max() / scale),
                   "method": solve.get("method"), "serial_method": ref.solver.start_solve["method"],
                   "sweeps": int(res.solver.start_sweeps), "serial_sweeps": int(ref.solver.start_sweeps)}
            print("RESULT " + json.dumps(out), flush=True)


if __name__ == "__main__":
    a = sys.argv[1:]
    main(int(a[0]), float(a[1]), int(a[2]), int(a[3]), len(a) > 4 and a[4] == "iterative")
