"""sojo's offshore stage: depth-averaged shallow water on landlab grids (``ShallowWater``, a
landlab Component), nested grids, earthquake sources (Okada 1985, Kajiura's filter) and the
run driver. Its public names load on first use, so importing the package stays light."""
import os

# OpenMP threads that wait by sleeping, not spinning: with another process on one of the
# cores, spinning threads took the cycles the descheduled thread needed and a 2-thread run
# fell to a third of its 1-thread speed (benchmarks/bench_pipeline.py --busy); idle, it costs
# 0-8 %. Read when numba starts its threads; a user's own setting is kept.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

_API = {
    "InstabilityError": "driver",
    "OffshoreResult": "driver",
    "SCHEMES": "shallow_water",
    "ShallowWater": "shallow_water",
    "bed_at": "bathymetry",
    "fault_displacement": "okada",
    "initial_condition": "sources",
    "kajiura_filter": "kajiura",
    "make_grid": "bathymetry",
    "okada85": "okada",
    "run_offshore": "driver",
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
