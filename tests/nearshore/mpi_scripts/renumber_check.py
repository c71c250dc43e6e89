"""Under mpiexec: nearshore.distributed.renumber_new makes the ids of particles made on
several ranks in one step unique, in the presence of ghost rows that carry other ranks'
provisional ids (a sleeve rebuilt inside the callback). Prints RESULT {json} on rank 0."""
import json

import numpy as np

from nearshore import mpi as _mpi
from nearshore.distributed import renumber_new
from nearshore.exchange import allgather_rows
from nearshore.particles import Particles

c = _mpi.comm()
with _mpi.abort_on_error(c):
    P = Particles(2, capacity=8)
    P.add(np.c_[np.arange(10.0), np.zeros(10)], mass=1.0)      # the same 10 on every rank
    keep = (np.arange(10) % c.size) == c.rank
    P.remove(~keep)                                               # each keeps its share
    results = []
    for step in range(3):
        first = P.next_id
        k = c.rank + 1 + step                 # rank r makes r + 1 + step particles
        P.drop_ghosts()
        P.add(np.c_[np.full(k, 100.0 + c.rank), np.arange(k, dtype=float)], mass=1.0)
        no = P.n
        # ghost rows: copies of the next rank's provisional new ids (as a rebuild would make)
        other = (c.rank + 1) % c.size
        kg = other + 1 + step
        P.add(np.zeros((kg, 2)), mass=1.0)
        P.id[no:P.n] = first + np.arange(kg)
        P.next_id = first + k                 # the ghosts were copies, not made here
        P.n_owned = no
        total = renumber_new(c, P, first)
        results.append(total)
    ids = allgather_rows(c, np.ascontiguousarray(P.id[:P.n_owned]))
    counters = allgather_rows(c, np.array([P.next_id], dtype=np.int64))
if c.rank == 0:
    print("RESULT " + json.dumps({"n": int(ids.size), "unique": int(np.unique(ids).size),
                                  "max_id": int(ids.max()), "totals": results,
                                  "counters": counters.tolist()}), flush=True)
