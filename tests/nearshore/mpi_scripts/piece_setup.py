"""Under mpiexec: nearshore.setup.build_particles_on_ranks gives every rank its piece of the
whole set build_particles makes -- the same particles and ids, bit for bit, each where the
slice grid puts it -- and arrays sized to the piece. Prints RESULT {json} on rank 0.

argv: GEOMETRY (tank | site | expanding) [NX NY]. "tank": 3D still water in a box; "site": 3D still
water over a following 1:5 slope with an obstacle and a building with a door (terrain,
building faces and their normals, the DEM normals); "expanding": the site with expanding
walls and an inflow buffer, on pieces against the whole set scattered."""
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

def expanding_and_inflow(c, decomposition):
    """The "site" with expanding walls (the buildings made up front, then the walls the
    water comes near) and an inflow buffer at its +x face: on pieces (the candidates from
    the pieces' walls, the buffer's set-up sums over the pieces in id order) and on the
    whole set, scattered by distribute on the same grid. Returns the RESULT dict (rank 0)."""
    from coupling.inflow import InflowBuffer
    from nearshore.expanding import ExpandingWalls
    from nearshore.particles import WALL
    from nearshore.walls import terrain_height
    geo = GEOMETRIES["site"]
    dx = geo["spacing"]
    halo = 2 * 1.4 * dx + dx
    support = 2 * 1.4 * dx
    bed = terrain_height(geo["terrain"], 3)

    def series(t, y):
        return np.full(y.size, 0.12), np.full(y.size, -0.05), np.zeros(y.size)

    def stir(Q):        # a velocity field, so the buffer's discharge sum is not all zeros
        x = Q.position[:Q.n]
        Q.velocity[:Q.n, 0] = np.sin(7.0 * x[:, 0] + 3.0 * x[:, 1]) * (Q.kind[:Q.n] == 0)

    def buffer(Q, comm):
        return InflowBuffer(Q, geo["domain_max"][0], (geo["domain_min"][1], geo["domain_max"][1]),
                            dx, series, layers=4, bed=bed, z_min=geo["domain_min"][-1],
                            setup_comm=comm)

    P, grid = build_particles_on_ranks(c, decomposition, halo, wall_weight=WALL_COST_WEIGHT, **geo)
    walls = ExpandingWalls.from_pieces(P, c, dx, support)
    P.remove(P.kind[:P.n] == WALL)
    walls.start_on_pieces(P, ["B1"], c, grid)
    stir(P)
    buf = buffer(P, c)
    # the whole-set route
    Q = build_particles(**geo)
    Q.remove(Q.kind[:Q.n] == WALL)
    wgeo = {k: v for k, v in geo.items() if k != "still_water_level"}
    W = ExpandingWalls.from_geometry(**wgeo, h_factor=1.4)
    W.make_buildings(Q, ["B1"])
    W.activate(Q)
    stir(Q)
    B = buffer(Q, None)
    R = distribute(c, Q, grid)
    rows_same = R.n == P.n and R.next_id == P.next_id and all(
        np.array_equal(getattr(R, f)[:R.n], getattr(P, f)[:P.n]) for f in FIELDS + ("id",))
    # the candidates each rank owns, united over the ranks in key order, are the whole
    # list's in its keys' order (the lattice's order of its wall points), made flags too
    o = np.flatnonzero(walls.own)
    keys = allgather_rows(c, walls.key[o])
    by_key = np.argsort(keys)
    whole = np.argsort(W.key)
    walls_same = (keys.size == W.candidates and np.unique(keys).size == keys.size
                  and walls.created == W.created and walls.history == W.history
                  and walls.count_candidates(c) == W.candidates
                  and walls.by_building(c) == W.by_building()
                  and all(np.array_equal(allgather_rows(c, getattr(walls, f)[o])[by_key],
                                         getattr(W, f)[whole])
                          for f in ("pos", "face", "normal", "done")))
    keys = ("x_last", "ub", "vb", "hb", "h_near", "u_near")
    buf_same = (buf.buffer_mass_start == B.buffer_mass_start and buf.converted == B.converted
                and all(np.array_equal(getattr(buf, k), getattr(B, k), equal_nan=True)
                        for k in keys))
    flags = allgather_rows(c, np.array([[int(rows_same), int(walls_same), int(buf_same),
                                         int(buf.converted), P.n, walls.candidates]],
                                       dtype=np.int64))
    n_all = int(flags[:, 4].sum())
    return {"rows_same": bool(flags[:, 0].all()), "walls_same": bool(flags[:, 1].all()),
            "buffer_same": bool(flags[:, 2].all()), "n": n_all, "made": int(walls.created),
            "candidates": W.candidates, "held": [int(v) for v in flags[:, 5]],
            "converted": int(buf.converted),
            "buffer_mass_start": buf.buffer_mass_start,
            "usum_nonzero": bool(np.any(buf.u_near != 0.0))}


name = sys.argv[1]
c = _mpi.comm()
decomposition = (int(sys.argv[2]), int(sys.argv[3])) if len(sys.argv) > 3 else (c.size, 1)
if name == "expanding":
    with _mpi.abort_on_error(c):
        out = expanding_and_inflow(c, decomposition)
    if c.rank == 0:
        print("RESULT " + json.dumps(out), flush=True)
    sys.exit(0)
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
