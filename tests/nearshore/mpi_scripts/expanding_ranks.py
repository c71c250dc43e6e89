"""The run-up case of test_expanding.py with walls made tile by tile on the ranks mpiexec
starts; rank 0 also runs it on one process with all walls up front and prints one JSON line:
the largest difference of the fluid's positions and velocities (matched by id), the walls
made over all ranks and the smallest fluid-to-missing-wall distance seen.

usage: expanding_ranks.py STEPS [crossing]

"crossing": the two pieces cut at x = 0.75 and kept there (no balancing): the water, all on
rank 1 at the start, runs over the dry slope into rank 0's piece, so rank 1's front marks
candidates rank 0 owns (held by rank 1 in its band) before rank 0 has water near them."""
import json
import sys

import numpy as np

from nearshore import mpi
from nearshore.eisph import EISPHParams
from nearshore.exchange import allgather_rows
from nearshore.expanding import ExpandingWalls
from nearshore.model import run_nearshore
from nearshore.particles import FLUID, WALL
from nearshore.setup import build_particles
from nearshore.slicegrid import SliceGrid

DX = 0.01
GEO = dict(dim=2, spacing=DX, domain_min=[0.0, 0.0], domain_max=[1.2, 0.5],
           terrain={"slope": 0.2, "shore_x": 1.2},
           buildings=[{"name": "B1", "min": [0.55, 0.08], "max": [0.70, 0.30], "wall": 0.03}])
FLUID_BLOCK = [{"min": [0.85, 0.0], "max": [1.2, 0.15]}]


def main(steps, crossing=False):
    c = mpi.comm()
    prm = EISPHParams(dim=2, spacing=DX)
    kw = dict(balance="count", balance_every=50)
    with mpi.abort_on_error(c):
        P = build_particles(fluid=FLUID_BLOCK, **GEO)
        P.remove(P.kind[:P.n] == WALL)
        if crossing:
            # each rank keeps its piece of the fixed grid (the run takes it as built)
            grid = SliceGrid(2, 1, [0.0, 0.75, 1.2], [[0.0, 1.0], [0.0, 1.0]],
                             2 * prm.h + DX)
            P.remove(grid.owner(P.position[:P.n]) != c.rank)
            P.piece_grid = grid
            kw = dict(balance="off")
        walls = ExpandingWalls.from_geometry(**GEO, tile=8, h_factor=prm.h_factor)
        walls.activate(P)          # every rank the same: the initial tiles, before the scatter
        gaps = []

        def cb(t, parts, solver):
            walls(t, parts, solver)
            g = walls.missing_distance(parts)
            gaps.append(mpi.allreduce_min(g, c))

        res = run_nearshore(P, prm, 1e3, max_steps=steps, progress=False, comm=c,
                            decomposition=(c.size, 1), on_step=[cb], **kw)
        Q = res.particles
        no = Q.n_owned
        f = Q.kind[:no] == FLUID
        ids = allgather_rows(c, np.ascontiguousarray(Q.id[:no][f]))
        x = allgather_rows(c, np.ascontiguousarray(Q.position[:no][f]))
        v = allgather_rows(c, np.ascontiguousarray(Q.velocity[:no][f]))
        made = int(mpi.allreduce_sum(float(np.count_nonzero(Q.kind[:no] == WALL)), c))
        # each rank holds its piece's candidates and a band: the owned ones over the ranks
        # are the site's list once each, after the balancer moved the bounds
        owned = allgather_rows(c, walls.key[walls.own])
        held = allgather_rows(c, np.array([walls.candidates, walls.cuts], dtype=np.int64))
        if c.rank == 0:
            full = run_nearshore(build_particles(fluid=FLUID_BLOCK, **GEO), prm, 1e3, max_steps=steps,
                                 progress=False)
            A = full.particles
            fa = A.kind[:A.n] == FLUID
            oa = np.argsort(A.id[:A.n][fa])
            ob = np.argsort(ids)
            same_ids = bool(np.array_equal(A.id[:A.n][fa][oa], ids[ob]))
            out = {"ranks": c.size, "same_ids": same_ids,
                   "max_dx": float(np.abs(A.position[:A.n][fa][oa] - x[ob]).max()) if same_ids else None,
                   "max_du": float(np.abs(A.velocity[:A.n][fa][oa] - v[ob]).max()) if same_ids else None,
                   "walls_made": made, "walls_site": int(A.count(WALL)), "min_gap": float(min(gaps)),
                   "support": 2 * prm.h, "time_diff": abs(full.time - res.time),
                   "owned_once": bool(np.array_equal(np.sort(owned), np.arange(owned.size))),
                   "owned": int(owned.size), "held": held[0::2].tolist(),
                   "cuts": held[1::2].tolist(), "walls_built": int(walls.created)}
            print("RESULT " + json.dumps(out), flush=True)


if __name__ == "__main__":
    main(int(sys.argv[1]), crossing=sys.argv[2:] == ["crossing"])
