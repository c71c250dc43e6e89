"""sojo's nearshore stage: 3D (and 2D) explicit incompressible SPH (``EISPH``) on a
``Particles`` set, its walls, probes, outputs and the run loop (one rank or many on the slice
grid). Its public names load on first use, so importing the package stays light."""
import os

# OpenMP threads that wait by sleeping, not spinning: with another process on one of the
# cores, spinning threads took the cycles the descheduled thread needed and a 2-thread run
# fell to a third of its 1-thread speed (benchmarks/bench_pipeline.py --busy); idle, it costs
# 0-8 %. Read when numba starts its threads; a user's own setting is kept.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

_API = {
    "EISPH": "eisph",
    "EISPHParams": "eisph",
    "ExpandingWalls": "expanding",
    "FLUID": "particles",
    "InstabilityError": "eisph",
    "NearshoreResult": "model",
    "Particles": "particles",
    "Probes": "probes",
    "SliceGrid": "slicegrid",
    "SnapshotWriter": "output",
    "WALL": "particles",
    "build_particles": "setup",
    "run_nearshore": "model",
}
__all__ = sorted(_API)


def __getattr__(name):
    """The public names, imported from their modules when first asked for (PEP 562)."""
    if name in _API:
        import importlib
        return getattr(importlib.import_module(f"{__name__}.{_API[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_API))
