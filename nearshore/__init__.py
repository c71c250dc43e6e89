"""sojo's nearshore stage: 3D (and 2D) explicit incompressible SPH (``EISPH``) on a
``Particles`` set, its walls, probes, outputs and the run loop (one rank or many on the slice
grid). Its public names load on first use, so importing the package stays light."""
import os

import lazy_loader as _lazy

# OpenMP threads that wait by sleeping, not spinning: with another process on one of the
# cores, spinning threads took the cycles the descheduled thread needed and a 2-thread run
# fell to a third of its 1-thread speed (benchmarks/bench_pipeline.py --busy); idle, it costs
# 0-8 %. Read when numba starts its threads; a user's own setting is kept.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

# the public names and the modules they live in, imported when first asked for (SPEC 1)
__getattr__, __dir__, __all__ = _lazy.attach(__name__, submod_attrs={
    "eisph": ["EISPH", "EISPHParams", "InstabilityError"],
    "expanding": ["ExpandingWalls"],
    "model": ["NearshoreResult", "run_nearshore"],
    "output": ["SnapshotWriter"],
    "particles": ["FLUID", "Particles", "WALL"],
    "probes": ["Probes"],
    "setup": ["build_particles"],
    "slicegrid": ["SliceGrid"],
})
