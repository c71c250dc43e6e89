"""Per-rank checkpoints: a 2D dam break run 2K steps straight and run K steps, checkpointed
(one file per rank), then resumed from those files for K more steps, on the ranks mpiexec
starts (count balancing, so the bounds do not depend on measured times). Rank 0 prints
whether every fluid particle's position, velocity and pressure are bit-identical.

With ``rng``, each rank's callback nudges its owned fluid's velocities by a draw of its own
numpy Generator every step: the split run matches only if the checkpoint carried the
generator's state.

usage: restart_ranks.py K OUT_DIR [rng]"""
import json
import sys
from pathlib import Path

import numpy as np

from nearshore import mpi
from nearshore.eisph import EISPHParams
from nearshore.exchange import allgather_rows
from nearshore.model import run_nearshore
from nearshore.setup import build_particles


def build():
    return build_particles(2, 0.01, [0.0, 0.0], [0.4, 0.3], fluid=[{"min": [0.0, 0.0], "max": [0.1, 0.2]}])


def gathered(c, res):
    Q = res.particles
    no = Q.n_owned
    f = Q.kind[:no] == 0
    g = {k: allgather_rows(c, np.ascontiguousarray(getattr(Q, k)[:no][f])) for k in ("id", "position", "velocity", "pressure")}
    o = np.argsort(g["id"])
    return {k: v[o] for k, v in g.items()}


def nudge(rng):
    """on_step callback: the owned fluid's x velocity + 1e-6 m/s times a draw of rng."""
    def cb(t, P, solver):
        no = P.n_owned if P.n_owned is not None else P.n
        f = P.kind[:no] == 0
        P.velocity[:no][f, 0] += 1e-6 * rng.standard_normal()
    return cb


def main(k, out, use_rng=False):
    c = mpi.comm()
    prm = EISPHParams(dim=2, spacing=0.01)
    kw = dict(duration=1e3, progress=False, comm=c, decomposition=(c.size, 1), balance="count", balance_every=20)
    gens = []
    if use_rng:
        def extra():
            g = np.random.default_rng(100 + c.rank)
            gens.append(g)
            return {"rng": g, "on_step": nudge(g)}
    else:
        def extra():
            return {}
    with mpi.abort_on_error(c):
        a = run_nearshore(build(), prm, max_steps=2 * k, out_dir=Path(out) / "straight", checkpoint_every=k,
                          **kw, **extra())
        run_nearshore(build(), prm, max_steps=k, out_dir=Path(out) / "split", checkpoint_every=k, **kw, **extra())
        # a fresh generator, as a resumed job would make: its state comes from the checkpoint
        b = run_nearshore(None, prm, max_steps=k, out_dir=Path(out) / "split",
                          restart=Path(out) / "split" / "checkpoint.h5", **kw, **extra())
        ga, gb = gathered(c, a), gathered(c, b)
        if c.rank == 0:
            same = {k2: bool(np.array_equal(ga[k2], gb[k2])) for k2 in ga}
            diff = {k2: float(np.abs(ga[k2] - gb[k2]).max()) for k2 in ga if k2 != "id"}
            print("RESULT " + json.dumps({"ranks": c.size, "same": same, "diff": diff, "time_a": a.time,
                                          "time_b": b.time, "steps_b": b.steps, "imbalance_b": b.imbalance}),
                  flush=True)


if __name__ == "__main__":
    main(int(sys.argv[1]), sys.argv[2], len(sys.argv) > 3 and sys.argv[3] == "rng")
