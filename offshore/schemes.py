"""The numerical schemes of ``ShallowWater``, one object per scheme, and what they are built from.

``SCHEME_CLASSES`` maps a scheme's name to its class: ``"linear"`` -> ``LinearScheme`` and
``"nonlinear"`` -> ``NonlinearScheme`` (staggered leapfrog, ``offshore.scheme_leapfrog``),
``"fv2"`` -> ``FV2Scheme`` (finite volumes, ``offshore.scheme_fv2``).  ``ShallowWater`` builds
one from a ``SchemeSetup`` and calls it; each scheme holds its own state arrays and has:

- ``name`` (its key here), ``dispersive_form`` (whether it takes ``dispersion=True``),
  ``has_regions`` (whether it has the linear and frictionless regions of ``nonlinear_depth``,
  ``friction_depth``);
- ``load(fields)``: its state from the node fields (h, u, v, eta) (flat arrays, kept: every
  later write goes to them); ``store()``: the fields from its state;
- ``cfl_rate()``: the CFL rate (1/s) of its current state, dt = cfl / rate;
- ``step(t, dt)``: advance from time t by dt, the fields written, returning the volume (m^3)
  that left through the open and series sides over the step;
- ``depth``: the (ny, nx) water depth of its state; ``nonlinear_face_fraction()``;
  ``watch(mon)`` (``ShallowWater.watch``).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .boundaries import Boundaries
from .scheme_fv2 import FV2Scheme
from .scheme_leapfrog import LinearScheme, NonlinearScheme

__all__ = ["SCHEME_CLASSES", "SchemeSetup"]

SCHEME_CLASSES = {"linear": LinearScheme, "nonlinear": NonlinearScheme, "fv2": FV2Scheme}


@dataclass(frozen=True)
class SchemeSetup:
    """What a scheme is built from (each takes the terms it has).

    ``z``: bed elevation (ny, nx), C-contiguous; ``dx``, ``dy``: spacings (m); ``use_y``:
    False for a two-row channel walled south and north (``offshore.cfl.uses_y``);
    ``boundaries``: the sides (``offshore.boundaries.Boundaries``); ``g`` (m/s^2); ``h_dry``
    (m); ``n2``: Manning's n^2 (s^2 m^-2/3); ``fcor``: Coriolis f (s^-1); ``theta``: the fv2
    limiter's parameter (1 minmod, 2 MC); ``h_nl``, ``h_f``: the nonlinear scheme's region
    depths (m); ``dispersive``: linear Boussinesq dispersion on."""

    z: np.ndarray
    dx: float
    dy: float
    use_y: bool
    boundaries: Boundaries
    g: float
    h_dry: float
    n2: float
    fcor: float
    theta: float
    h_nl: float
    h_f: float
    dispersive: bool
