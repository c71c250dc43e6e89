"""Fluid leaving the box on however many ranks mpiexec starts; rank 0 prints one JSON line.

usage: escape_ranks.py STEPS

Still water 0.1 m deep in a 0.2 m x 0.2 m tank (open top, dx = 0.01 m) with two strays:
one in the air thrown at (5, 6) m/s over the east wall (across both pieces of 2 ranks; out
over the top after ~62 steps) and one 136 m under the floor (out before the first step). Printed: the global books
(``res.escaped``), particle count and fluid mass at start and end, the mass error, the dt
series, and -- rank 0 runs the same case on one process (comm=None) in the same
interpreter -- the largest differences of every fluid position against it, matched by id,
and whether the dt series are the same."""
import json
import sys

import numpy as np

from nearshore import mpi
from nearshore.distributed import global_counts
from nearshore.eisph import EISPHParams
from nearshore.exchange import allgather_rows
from nearshore.model import run_nearshore
from nearshore.setup import build_particles

DX = 0.01


def build():
    P = build_particles(2, DX, [0.0, 0.0], [0.2, 0.2], fluid=[{"min": [0.0, 0.0], "max": [0.2, 0.1]}])
    P.add(np.array([[0.1, 0.16], [0.05, -136.0]]), velocity=np.array([[5.0, 6.0], [0.0, 0.0]]),
          kind=0, mass=1000.0 * DX ** 2)
    return P


def main(steps):
    c = mpi.comm()
    prm = EISPHParams(dim=2, spacing=DX)
    P = build()
    n0 = int(P.n)
    with mpi.abort_on_error(c):
        res = run_nearshore(P, prm, duration=1e3, max_steps=steps, progress=False, comm=c,
                            decomposition=(c.size, 1), balance="count", balance_every=20)
        Q = res.particles
        g = global_counts(c, Q)
        fl = Q.kind[:Q.n_owned] == 0
        own = {f: np.ascontiguousarray(getattr(Q, f)[:Q.n_owned][fl]) for f in ("id", "position")}
        got = {f: (allgather_rows(c, a) if c.size > 1 else a) for f, a in own.items()}
        out = {"ranks": c.size, "n0": n0, "n": g["n"], "mass0": res.mass_start,
               "mass": g["fluid_mass"], "mass_error": res.mass_error, "escaped": res.escaped,
               "dt": [float(v) for v in res.dt_per_step]}
        if c.rank == 0:
            ref = run_nearshore(build(), prm, duration=1e3, max_steps=steps, progress=False)
            R = ref.particles
            fr = R.kind[:R.n] == 0
            o1, o2 = np.argsort(R.id[:R.n][fr]), np.argsort(got["id"])
            out["same_fluid_ids"] = bool(np.array_equal(R.id[:R.n][fr][o1], got["id"][o2]))
            out["max_dx"] = float(np.abs(R.position[:R.n][fr][o1] - got["position"][o2]).max()) \
                if out["same_fluid_ids"] else None
            out["max_ddt"] = float(np.abs(ref.dt_per_step - res.dt_per_step).max()) \
                if ref.steps == res.steps else None
            out["escaped_ref"] = ref.escaped
            print("RESULT " + json.dumps(out), flush=True)


if __name__ == "__main__":
    main(int(sys.argv[1]))
