"""sojo's coupling: the offshore series sampled on the hand-over line, the SPH inflow buffer
they drive, the hand-over checks, and the building loads by finite elements. Its public names
load on first use."""

_API = {
    "BoundarySampler": "boundary",
    "BoundarySeries": "boundary",
    "InflowBuffer": "inflow",
    "box_mesh": "structure",
    "building_response": "structure",
    "check_handover": "handover",
    "make_inflow": "handover",
    "quasi_static_load": "loads",
    "solve_static": "structure",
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
