"""Each scheme's stable time step, as a formula of the fastest wave speed (no grid, no numba):
what ``ShallowWater.calc_time_step`` applies cell by cell, and what ``sojo plan`` counts steps
with.

With c = |u| + sqrt(g h) the fastest signal speed in a cell (m/s):

- ``fv2`` (finite volumes, SSP-RK2): dt = cfl / (c/dx + c/dy);
- ``linear``, ``nonlinear`` (staggered leapfrog): dt = cfl / sqrt((c/dx)^2 + (c/dy)^2);

the y terms drop where the grid is a 1D channel (``uses_y``).
"""
from __future__ import annotations

import math
from collections.abc import Mapping

DEFAULT_CFL = {"linear": 0.8, "nonlinear": 0.5, "fv2": 0.45}
MAX_CFL = {"linear": 1.0, "nonlinear": 1.0, "fv2": 0.5}


def uses_y(ny: int, boundaries: Mapping[str, str]) -> bool:
    """False for a two-row channel walled north and south: it carries no y-flux of mass, and
    the time step is the 1D one."""
    return not (ny <= 2 and boundaries.get("south", "wall") == "wall"
                and boundaries.get("north", "wall") == "wall")


def stable_dt(scheme: str, speed: float, dx: float, dy: float, use_y: bool = True,
              cfl: float | None = None) -> float:
    """The largest stable dt (s) of ``scheme`` for signal speed ``speed`` = |u| + sqrt(g h)."""
    cfl = DEFAULT_CFL[scheme] if cfl is None else cfl
    rx, ry = speed / dx, (speed / dy if use_y else 0.0)
    rate = rx + ry if scheme == "fv2" else math.hypot(rx, ry)
    return math.inf if rate <= 0.0 else cfl / rate
