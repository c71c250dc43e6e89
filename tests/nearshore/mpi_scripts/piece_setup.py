"""Under mpiexec: nearshore.setup.build_particles_on_ranks gives every rank its piece of the
whole set build_particles makes -- the same particles and ids, bit for bit, each where the
slice grid puts it -- and arrays sized to the piece. Prints RESULT {json} on rank 0.

argv: GEOMETRY (tank | site) [NX NY]. "tank": 3D still water in a box; "site": 3D still
water over a following 1:5 slope with an obstacle and a building with a door (terrain,
building faces and their normals, the DEM normals)."""
import json
import sys

import numpy as np

from nearshore import mpi as _mpi
from nearshore.distributed import WALL_COST_WEIGHT, distribute
from nearshore.exchange import allgather_rows
from nearshore.setup import build_particles, build_particles_on_ranks

GEOMETRIES = {
    "tank": dict(dim=3, spacing=0.05, domain_min=[0.0, 0.0, -0.4], domain_max=[3.0, 0.6, 0.2],
                 still_water_level=0.0),
    "site": dict(dim=3, spacing=0.05, domain_min=[0.0, 0.0, -0.5], domain_max=[1.5, 0.8, 0.4],
                 still_water_level=0.0, terrain={"slope": 0.2, "shore_x": 1.0},
                 terrain_walls="following",
                 obstacles=[{"min": [0.2, 0.1, -0.5], "max": [0.35, 0.3, -0.1]}],
                 buildings=[{"name": "B1", "min": [1.0, 0.3, -0.2], "max": [1.3, 0.6, 0.2],
                             "wall": 0.1, "openings": [{"face": "west", "min": [1.0, 0.4, -0.1],
                                                        "max": [1.1, 0.5, 0.1]}]}]),
}
FIELDS = ("position", "velocity", "pressure", "density", "mass", "kind", "face", "normal",
          "load_pressure")

name = sys.argv[1]
c = _mpi.comm()
decomposition = (int(sys.argv[2]), int(sys.argv[3])) if len(sys.argv) > 3 else (c.size, 1)
geo = GEOMETRIES[name]
halo = 2 * 1.4 * geo["spacing"] + geo["spacing"]
with _mpi.abort_on_error(c):
    P, grid = build_particles_on_ranks(c, decomposition, halo, wall_weight=WALL_COST_WEIGHT, **geo)
    no = P.n
    owned = grid.owner(P.position[:no]) == c.rank
    ids = allgather_rows(c, np.ascontiguousarray(P.id[:no]))
    rows = {f: allgather_rows(c, np.ascontiguousarray(getattr(P, f)[:no])) for f in FIELDS}
    # the old route, on the same grid: every rank builds the whole set and distribute keeps
    # its share (then compacts it): the same rows in the same order
    R = distribute(c, build_particles(**geo), grid)
    same = R.n == P.n and all(np.array_equal(getattr(R, f)[:R.n], getattr(P, f)[:P.n])
                              for f in FIELDS + ("id",))
    caps = allgather_rows(c, np.array([[P.n, P.capacity, P.next_id, int(owned.all()),
                                        len(P.faces), int(same), R.capacity]], dtype=np.int64))
    out = {}
    if c.rank == 0:
        Q = build_particles(**geo)
        ref = {f: getattr(Q, f)[:Q.n] for f in FIELDS}
        order = np.argsort(ids, kind="stable")
        out = {"n": int(ids.size), "n_serial": int(Q.n), "unique": int(np.unique(ids).size),
               "ids_equal": bool(np.array_equal(ids[order], Q.id[:Q.n])),
               "next_id": [int(v) for v in caps[:, 2]], "next_id_serial": int(Q.next_id),
               "all_owned": bool(caps[:, 3].all()), "faces": [int(v) for v in caps[:, 4]],
               "faces_serial": len(Q.faces),
               "counts": [int(v) for v in caps[:, 0]], "capacity": [int(v) for v in caps[:, 1]],
               "distribute_same": bool(caps[:, 5].all()),
               "distribute_capacity": [int(v) for v in caps[:, 6]]}
        if out["ids_equal"]:
            out["fields_equal"] = {f: bool(np.array_equal(rows[f][order], ref[f])) for f in FIELDS}
            out["max_diff"] = {f: float(np.max(np.abs(rows[f][order].astype(float) - ref[f]),
                                                 initial=0.0)) for f in FIELDS}
if c.rank == 0:
    print("RESULT " + json.dumps(out), flush=True)
