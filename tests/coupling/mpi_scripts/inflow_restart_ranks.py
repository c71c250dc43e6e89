"""Restart covers the inflow buffer on several ranks: subcritical inflow into a closed 2D
channel (cases.checks.coupling.restart_check's case) run 2K steps straight, and K steps,
checkpointed (one file per rank, each with its rank's buffer state), then resumed from
those files with fresh particles and a fresh buffer for K more, on the ranks mpiexec
starts (count balancing: the bounds do not depend on measured times). Rank 0 prints
whether every fluid and buffer particle's position, velocity and pressure are
bit-identical, and both runs' buffer books (summed over the ranks).

usage: inflow_restart_ranks.py K OUT_DIR"""
import json
import sys
from pathlib import Path

import numpy as np

from cases.checks.coupling import _params
from coupling.inflow import InflowBuffer
from nearshore import mpi
from nearshore.exchange import allgather_rows
from nearshore.model import run_nearshore
from nearshore.setup import build_particles

DX, L, H0 = 0.01, 0.5, 0.08


def build():
    P = build_particles(2, DX, [0.0, 0.0], [L, 0.25], fluid=[{"min": [0, 0], "max": [L, H0]}],
                        open=("top", "east"))
    buf = InflowBuffer(P, L, 1.0, DX, lambda t, y: (H0 + 0.02 * min(t / 0.3, 1.0), -0.3, 0.0),
                       1000.0, bed=0.0, z_min=0.0)
    return P, buf


def gathered(c, res):
    Q = res.particles
    no = Q.n_owned
    f = Q.kind[:no] != 1
    g = {k: allgather_rows(c, np.ascontiguousarray(getattr(Q, k)[:no][f]))
         for k in ("id", "kind", "position", "velocity", "pressure")}
    o = np.argsort(g["id"])
    return {k: v[o] for k, v in g.items()}


def main(k, out):
    c = mpi.comm()
    kw = dict(duration=1e3, progress=False, comm=c, decomposition=(c.size, 1), balance="count",
              balance_every=20)
    prm = _params(DX)
    with mpi.abort_on_error(c):
        P, buf = build()
        a = run_nearshore(P, prm, max_steps=2 * k, on_step=[buf], stateful={"inflow": buf}, **kw)
        P1, b1 = build()
        run_nearshore(P1, prm, max_steps=k, out_dir=Path(out), checkpoint_every=k, on_step=[b1],
                      stateful={"inflow": b1}, **kw)
        P2, b2 = build()                          # fresh objects, as after a crash
        b = run_nearshore(P2, prm, max_steps=k, out_dir=Path(out), on_step=[b2],
                          restart=Path(out) / "checkpoint.h5", stateful={"inflow": b2}, **kw)
        ga, gb = gathered(c, a), gathered(c, b)
        books_a, books_b = buf.books(), b2.books()
        if c.rank == 0:
            same_n = ga["id"].shape == gb["id"].shape
            same = {n: bool(same_n and np.array_equal(ga[n], gb[n])) for n in ga}
            print("RESULT " + json.dumps({"ranks": c.size, "same": same, "n": int(ga["id"].size),
                                          "books_a": books_a, "books_b": books_b,
                                          "time_a": a.time, "time_b": b.time}), flush=True)


if __name__ == "__main__":
    main(int(sys.argv[1]), sys.argv[2])
