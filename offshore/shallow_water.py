r"""The shallow-water solver as a landlab Component.

Every node of the ``RasterModelGrid`` is the centre of a dx x dy cell of a (ny, nx) array; the
solver updates the at-node fields ``surface_water__depth`` h, ``surface_water__x_velocity`` u,
``surface_water__y_velocity`` v and ``water_surface__elevation`` eta = h + z over the fixed bed
``topographic__elevation`` z.

Schemes, one object each (``offshore.schemes``, built once; ``stepper`` is it), the equations in
``offshore.fv`` and ``offshore.leapfrog``:

- ``"linear"`` (``LinearScheme``): linear long-wave equations, staggered leapfrog (C-grid), no
  wet/dry (faces next to land are closed); the cheapest, for deep water.
- ``"nonlinear"`` (``NonlinearScheme``): nonlinear leapfrog with first-order upwind advection of
  the fluxes and the TUNAMI wet/dry rule, positivity-limited continuity.
- ``"fv2"`` (``FV2Scheme``): second-order well-balanced positivity-preserving finite volume (HLL,
  MUSCL, hydrostatic reconstruction, SSP-RK2), unsplit 2D.

Coriolis (``coriolis_f`` = f = 2 Omega sin(latitude), s^-1; 0 = off): the f-plane terms
(h u)_t = ... + f h v, (h v)_t = ... - f h u.  Leapfrog schemes: forward-backward on the C-grid
(``offshore.leapfrog``); fv2: Strang-split exact rotations, which keep |h u| and h
(``offshore.scheme_fv2``).

Regions (``nonlinear`` scheme only): ``nonlinear_depth`` h_nl and ``friction_depth`` h_f (m of
still depth, default infinite: the whole scheme everywhere); faces deeper than h_nl take the
linear update, Manning friction acts only shallower than h_f (``offshore.leapfrog``).

Dispersion (``dispersion=True``, leapfrog schemes only): the linear Boussinesq (Peregrine type)
term (d^2/3) grad(div M_t) of ``offshore.dispersion`` (``offshore.scheme_leapfrog``); fv2 has no
dispersive form (refused).

Boundaries per side (``west``, ``east``, ``south``, ``north``): ``"wall"`` (reflective), ``"open"``
(radiating: zero-gradient ghost cells for fv2, Sommerfeld M = +-sqrt(g D) eta for the leapfrog
schemes), ``"series"`` (prescribed h, u, v from ``boundary_series[side](t) -> (h, u, v)``, each an
array along that side or a scalar; ``offshore.boundaries``).

State: after the first ``run_one_step`` the scheme object's arrays are authoritative (the
leapfrog fluxes live on faces and cannot be rebuilt from the node fields without loss); call
``reload()`` after changing the fields by hand.  The leapfrog schemes' velocity fields are those of the
fluxes at t^{n+1/2} (half a step ahead of h).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping

import numpy as np
from landlab import Component

from .boundaries import Boundaries
from .cfl import DEFAULT_CFL, MAX_CFL, uses_y
from .schemes import SCHEME_CLASSES, SchemeSetup

__all__ = ["ShallowWater", "SCHEMES"]

SCHEMES = tuple(SCHEME_CLASSES)  # ("linear", "nonlinear", "fv2")
LIMITERS = {"minmod": 1.0, "mc": 2.0}
OMEGA = 7.2921e-5  # Earth's rotation rate (rad/s, one turn per sidereal day)


def _positive(name, value, allow_zero=False):
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    if not ok or value < 0 or (value == 0 and not allow_zero):
        what = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{name} = {value!r}: must be a finite number {what}")
    return float(value)


def _depth_threshold(name, value, scheme, has_regions):
    ok = isinstance(value, (int, float)) and not isinstance(value, bool)
    if not ok or math.isnan(value) or value < 0:
        raise ValueError(f"{name} = {value!r}: must be a depth >= 0 m (inf: everywhere)")
    if value != math.inf and not has_regions:
        raise ValueError(f"{name} = {value!r}: only the 'nonlinear' scheme has linear regions "
                         f"(scheme {scheme!r} runs its terms everywhere); leave it at inf")
    return float(value)


class ShallowWater(Component):
    """Depth-averaged shallow-water flow over a fixed bed (landlab Component).

    Parameters
    ----------
    grid : RasterModelGrid
        With ``topographic__elevation`` at nodes; missing ``surface_water__depth`` is created as
        still water max(0, -z), missing velocities as zeros.
    scheme : {"linear", "nonlinear", "fv2"}
    manning_n : float
        Manning coefficient n (s m^-1/3), >= 0.
    boundaries : mapping side -> {"wall", "open", "series"}; sides left out are walls.
    cfl : float, optional
        Courant number (default 0.45 for fv2: the positivity limit is 0.5 of
        dt (a_x/dx + a_y/dy); 0.8 linear, 0.5 nonlinear of dt (|u| + c) sqrt(1/dx^2 + 1/dy^2):
        the nonlinear leapfrog oscillates in strongly supercritical flow (Froude > 1, e.g. a
        dry-bed dam break at dx = 0.0625 m) from cfl ~ 0.7).
    g : float
        Gravity (m/s^2).
    h_dry : float
        Depth (m) below which a cell's velocity is taken as zero (fv2: desingularised below it).
    boundary_series : mapping side -> callable(t) -> (h, u, v), for "series" sides.
    limiter : {"mc", "minmod"}
        Slope limiter of the fv2 reconstruction.
    coriolis_f : float
        Coriolis parameter f = 2 Omega sin(latitude) (s^-1, signed: < 0 south); 0 = off.
    nonlinear_depth, friction_depth : float
        h_nl, h_f (m, >= 0, may be inf): the ``nonlinear`` scheme's faces with both cells deeper
        than h_nl are linear, friction acts only on faces with a cell shallower than h_f.
    dispersion : bool
        Linear Boussinesq dispersion (``offshore.dispersion``), leapfrog schemes only.
    """

    _name = "ShallowWater"
    _unit_agnostic = False
    _info = {
        "topographic__elevation": {
            "dtype": float, "intent": "in", "optional": False, "units": "m", "mapping": "node",
            "doc": "Bed elevation z, positive up; still water level at z = 0",
        },
        "surface_water__depth": {
            "dtype": float, "intent": "inout", "optional": False, "units": "m", "mapping": "node",
            "doc": "Water depth h (cell average over the node's cell)",
        },
        "surface_water__x_velocity": {
            "dtype": float, "intent": "inout", "optional": False, "units": "m/s", "mapping": "node",
            "doc": "Depth-averaged velocity u along +x, cell-centred at the node",
        },
        "surface_water__y_velocity": {
            "dtype": float, "intent": "inout", "optional": False, "units": "m/s", "mapping": "node",
            "doc": "Depth-averaged velocity v along +y, cell-centred at the node",
        },
        "water_surface__elevation": {
            "dtype": float, "intent": "out", "optional": False, "units": "m", "mapping": "node",
            "doc": "Water surface elevation eta = h + z",
        },
    }

    def __init__(self, grid, scheme: str = "fv2", manning_n: float = 0.0,
                 boundaries: Mapping[str, str] | None = None, cfl: float | None = None,
                 g: float = 9.81, h_dry: float = 1e-6,
                 boundary_series: Mapping[str, Callable] | None = None, limiter: str = "mc",
                 coriolis_f: float = 0.0, nonlinear_depth: float = math.inf,
                 friction_depth: float = math.inf, dispersion: bool = False):
        if scheme not in SCHEMES:
            raise ValueError(f"scheme = {scheme!r}: unknown; allowed: {list(SCHEMES)}")
        kind = SCHEME_CLASSES[scheme]
        if limiter not in LIMITERS:
            raise ValueError(f"limiter = {limiter!r}: unknown; allowed: {list(LIMITERS)}")
        if not hasattr(grid, "shape") or len(grid.shape) != 2:
            raise ValueError(f"grid = {grid!r}: expected a RasterModelGrid")
        if "topographic__elevation" not in grid.at_node:
            raise ValueError("grid: needs the at-node field 'topographic__elevation'")
        z = grid.at_node["topographic__elevation"]
        if not np.all(np.isfinite(z)):
            raise ValueError("topographic__elevation: has NaN or infinite values")
        if "surface_water__depth" not in grid.at_node:
            grid.add_field("surface_water__depth", np.maximum(-z, 0.0), at="node", units="m")
        for name in ("surface_water__x_velocity", "surface_water__y_velocity"):
            if name not in grid.at_node:
                grid.add_zeros(name, at="node", units="m/s")
        if "water_surface__elevation" not in grid.at_node:
            grid.add_zeros("water_surface__elevation", at="node", units="m")
        super().__init__(grid)

        g = _positive("g", g)
        h_dry = _positive("h_dry", h_dry)
        n2 = _positive("manning_n", manning_n, allow_zero=True) ** 2
        ok = isinstance(coriolis_f, (int, float)) and not isinstance(coriolis_f, bool)
        if not ok or not math.isfinite(coriolis_f):
            raise ValueError(f"coriolis_f = {coriolis_f!r}: must be a finite number (s^-1; "
                             f"f = 2 Omega sin(latitude), |f| <= {2 * OMEGA:.4g} on the Earth)")
        self._fcor = float(coriolis_f)
        h_nl = _depth_threshold("nonlinear_depth", nonlinear_depth, scheme, kind.has_regions)
        h_f = _depth_threshold("friction_depth", friction_depth, scheme, kind.has_regions)
        if not isinstance(dispersion, (bool, np.bool_)):
            raise ValueError(f"dispersion = {dispersion!r}: must be true or false")
        if dispersion and not kind.dispersive_form:
            raise ValueError("dispersion = True: only the leapfrog schemes ('linear', "
                             "'nonlinear') carry the dispersive term; scheme 'fv2' has none")
        self._dispersive = bool(dispersion)
        if cfl is None:
            cfl = DEFAULT_CFL[scheme]
        cfl = _positive("cfl", cfl)
        if cfl > MAX_CFL[scheme]:
            raise ValueError(f"cfl = {cfl!r}: scheme {scheme!r} is stable only for cfl <= "
                             f"{MAX_CFL[scheme]}")
        self._cfl = cfl

        ny, nx = (int(n) for n in grid.shape)
        sides = Boundaries(ny, nx, boundaries, boundary_series)
        self._stepper = kind(SchemeSetup(
            z=np.ascontiguousarray(z, dtype=np.float64).reshape(ny, nx).copy(),
            dx=float(grid.dx), dy=float(grid.dy),
            # a two-row channel walled north and south carries no y-flux of mass: 1D time step
            use_y=uses_y(ny, sides.sides), boundaries=sides, g=g, h_dry=h_dry, n2=n2,
            fcor=self._fcor, theta=LIMITERS[limiter], h_nl=h_nl, h_f=h_f,
            dispersive=self._dispersive))
        self._time = 0.0
        self.steps = 0
        self.boundary_outflow = 0.0
        self._loaded = False
        self._field_cache = None
        self._dt_cache = None

    # ------------------------------------------------------------------ state
    def _fields(self):
        # looked up once per reload: a landlab field lookup builds an xarray view (~30 us),
        # eight a step were 4 % of a linear step on 1000 x 1000 cells
        if self._field_cache is None:
            f = self._grid.at_node
            self._field_cache = (
                f["surface_water__depth"], f["surface_water__x_velocity"],
                f["surface_water__y_velocity"], f["water_surface__elevation"])
        return self._field_cache

    def node_fields(self):
        """(h, u, v, eta): the node field arrays the steps write, flat (the run loop reads
        them after each step).  Fields replaced by hand need ``reload()``."""
        return self._fields()

    def reload(self):
        """Take the state from the grid's fields (after changing them by hand)."""
        self._field_cache = None
        fields = self._fields()
        hf, uf, vf, _ = fields
        if not (np.all(np.isfinite(hf)) and np.all(np.isfinite(uf)) and np.all(np.isfinite(vf))):
            raise ValueError("surface_water__depth / velocities: have NaN or infinite values")
        if np.any(hf < 0.0):
            raise ValueError(f"surface_water__depth: negative (min {hf.min()!r}); must be >= 0")
        self._stepper.load(fields)
        self._loaded = True
        self._dt_cache = None
        self._stepper.store()

    def state_changed(self):
        """Forget the time step computed for the state: call it after changing the scheme's
        state in place (``offshore.nesting`` refluxes and restricts into its levels')."""
        self._dt_cache = None

    # ------------------------------------------------------------------ public
    @property
    def stepper(self):
        """The scheme object (``offshore.schemes``: ``LinearScheme``, ``NonlinearScheme``,
        ``FV2Scheme``) that holds the solver's state and steps it."""
        return self._stepper

    def watch(self, mon) -> bool:
        """Have each step watch the fields it writes (``offshore.watch``: the run loop's
        finiteness, eta_max, arrival and maxima) in the sweep that writes them; ``mon`` None
        stops it.  True where the scheme does (linear: its step is memory-bound, and a pass of
        its own cost ~60 % of it); False where the run loop scans after the step instead."""
        return self._stepper.watch(mon)

    @property
    def scheme(self) -> str:
        return self._stepper.name

    @property
    def coriolis_f(self) -> float:
        """Coriolis parameter f (s^-1) the solver applies; 0 when off."""
        return self._fcor

    @property
    def dispersive(self) -> bool:
        """Whether the linear Boussinesq dispersion runs."""
        return self._dispersive

    def nonlinear_face_fraction(self) -> float:
        """Fraction of the interior faces the ``nonlinear`` scheme updates with its nonlinear
        terms, min(d_L, d_R) <= h_nl (1 for that scheme at h_nl = inf, 0 for linear, 1 fv2)."""
        return self._stepper.nonlinear_face_fraction()

    @property
    def time(self) -> float:
        """Simulated time (s) since the component was made (``offshore.nesting`` sets a nest's
        to its parent's at the end of their common step)."""
        return self._time

    @time.setter
    def time(self, t: float):
        self._time = t

    def calc_time_step(self) -> float:
        """Largest stable dt (s) for the current state (CFL, see the class docstring)."""
        if not self._loaded:
            self.reload()
        rate = self._stepper.cfl_rate()
        dt = math.inf if rate <= 0.0 else self._cfl / rate
        self._dt_cache = (self.steps, dt)
        return dt

    def volume(self) -> float:
        """Water volume sum(h) dx dy over the domain's cells (m^3)."""
        if not self._loaded:
            self.reload()
        s = self._stepper
        return float(s.depth.sum()) * s.dx * s.dy

    def run_one_step(self, dt: float):
        """Advance the flow by dt seconds (dt must not exceed ``calc_time_step()``)."""
        if isinstance(dt, bool) or not isinstance(dt, (int, float)) or not (dt > 0.0) \
                or not math.isfinite(dt):
            raise ValueError(f"dt = {dt!r}: must be a finite number > 0")
        if not self._loaded:
            self.reload()
        cached = self._dt_cache
        dt_max = cached[1] if cached and cached[0] == self.steps else self.calc_time_step()
        if dt > dt_max * (1.0 + 1e-9):
            raise ValueError(f"dt = {dt!r}: exceeds the stable time step {dt_max!r} "
                             f"(cfl {self._cfl}) of scheme {self.scheme!r}")
        self.boundary_outflow += self._stepper.step(self._time, float(dt))
        self._time += dt
        self.steps += 1

    def run_for(self, duration: float, max_steps: int = 10**9) -> int:
        """Advance by ``duration`` seconds with adaptive CFL steps; returns the steps taken."""
        t_end = self._time + _positive("duration", duration)
        n = 0
        while self._time < t_end * (1 - 1e-14) and n < max_steps:
            dt = min(self.calc_time_step(), t_end - self._time)
            self.run_one_step(dt)
            n += 1
        return n
