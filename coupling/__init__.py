"""sojo's coupling: the offshore series sampled on the hand-over line, the SPH inflow buffer
they drive, the hand-over checks on typed inputs (``coupling.site``), and the building loads by finite elements. Its public names
load on first use."""

import lazy_loader as _lazy

# the public names and the modules they live in, imported when first asked for (SPEC 1)
__getattr__, __dir__, __all__ = _lazy.attach(__name__, submod_attrs={
    "boundary": ["BoundarySampler", "BoundarySeries"],
    "handover": ["check_handover", "make_inflow"],
    "inflow": ["InflowBuffer"],
    "site": ["Frame", "HandoverLine", "HandoverSite", "NearshoreFace"],
    "loads": ["quasi_static_load"],
    "structure": ["building_response", "solve_static"],
    "structure_mesh": ["box_mesh"],
})
