r"""The shallow-water solver as a landlab Component.

Every node of the ``RasterModelGrid`` is the centre of a dx x dy cell of a (ny, nx) array; the
solver updates the at-node fields ``surface_water__depth`` h, ``surface_water__x_velocity`` u,
``surface_water__y_velocity`` v and ``water_surface__elevation`` eta = h + z over the fixed bed
``topographic__elevation`` z.

Schemes (see ``offshore.fv`` and ``offshore.leapfrog`` for the equations):

- ``"linear"``: linear long-wave equations, staggered leapfrog (C-grid), no wet/dry (faces next to
  land are closed); the cheapest, for deep water.
- ``"nonlinear"``: nonlinear leapfrog with first-order upwind advection of the fluxes and the
  TUNAMI wet/dry rule, positivity-limited continuity.
- ``"fv2"``: second-order well-balanced positivity-preserving finite volume (HLL, MUSCL,
  hydrostatic reconstruction, SSP-RK2), unsplit 2D.

Coriolis (``coriolis_f`` = f = 2 Omega sin(latitude), s^-1; 0 = off): the f-plane terms
(h u)_t = ... + f h v, (h v)_t = ... - f h u.  Leapfrog schemes: forward-backward on the C-grid
(``offshore.leapfrog``).  fv2: Strang splitting, (h u, h v) turned by the exact rotation of angle
f dt/2 before the RK2 step and again after it (in its last stage); a rotation keeps |h u| and h,
so it adds no energy and a lake at rest stays at rest, and the splitting is second order.

Regions (``nonlinear`` scheme only): ``nonlinear_depth`` h_nl and ``friction_depth`` h_f (m of
still depth, default infinite: the whole scheme everywhere); faces deeper than h_nl take the
linear update, Manning friction acts only shallower than h_f (``offshore.leapfrog``).

Dispersion (``dispersion=True``, leapfrog schemes only): the linear Boussinesq (Peregrine type)
term (d^2/3) grad(div M_t) of ``offshore.dispersion``: each step's flux increments are corrected
by one Helmholtz solve on the still depth d (land and the domain's edge faces keep theirs).  The
nonlinear scheme gets the same linear dispersive term (as JAGURS does), on the still-water
coastline: faces over land at rest carry none.  fv2 has no dispersive form (refused).

Boundaries per side (``west``, ``east``, ``south``, ``north``): ``"wall"`` (reflective), ``"open"``
(radiating: zero-gradient ghost cells for fv2, Sommerfeld M = +-sqrt(g D) eta for the leapfrog
schemes), ``"series"`` (prescribed h, u, v from ``boundary_series[side](t) -> (h, u, v)``, each an
array along that side or a scalar).

State: after the first ``run_one_step`` the solver's own arrays are authoritative (the leapfrog
fluxes live on faces and cannot be rebuilt from the node fields without loss); call ``reload()``
after changing the fields by hand.  The leapfrog schemes' velocity fields are those of the
fluxes at t^{n+1/2} (half a step ahead of h).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping

import numba
import numpy as np
from landlab import Component

from . import fv, leapfrog
from . import watch as _watch
from .cfl import DEFAULT_CFL, MAX_CFL, uses_y

__all__ = ["ShallowWater", "SCHEMES", "BOUNDARY_KINDS", "SIDES"]

SCHEMES = ("linear", "nonlinear", "fv2")
BOUNDARY_KINDS = ("wall", "open", "series")
SIDES = ("west", "east", "south", "north")
LIMITERS = {"minmod": 1.0, "mc": 2.0}
OMEGA = 7.2921e-5  # Earth's rotation rate (rad/s, one turn per sidereal day)


def _positive(name, value, allow_zero=False):
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    if not ok or value < 0 or (value == 0 and not allow_zero):
        what = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{name} = {value!r}: must be a finite number {what}")
    return float(value)


def _depth_threshold(name, value, scheme):
    ok = isinstance(value, (int, float)) and not isinstance(value, bool)
    if not ok or math.isnan(value) or value < 0:
        raise ValueError(f"{name} = {value!r}: must be a depth >= 0 m (inf: everywhere)")
    if value != math.inf and scheme != "nonlinear":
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

        self._scheme = scheme
        self._g = _positive("g", g)
        self._h_dry = _positive("h_dry", h_dry)
        self._n2 = _positive("manning_n", manning_n, allow_zero=True) ** 2
        self._theta = LIMITERS[limiter]
        ok = isinstance(coriolis_f, (int, float)) and not isinstance(coriolis_f, bool)
        if not ok or not math.isfinite(coriolis_f):
            raise ValueError(f"coriolis_f = {coriolis_f!r}: must be a finite number (s^-1; "
                             f"f = 2 Omega sin(latitude), |f| <= {2 * OMEGA:.4g} on the Earth)")
        self._fcor = float(coriolis_f)
        self._h_nl = _depth_threshold("nonlinear_depth", nonlinear_depth, scheme)
        self._h_f = _depth_threshold("friction_depth", friction_depth, scheme)
        if not isinstance(dispersion, (bool, np.bool_)):
            raise ValueError(f"dispersion = {dispersion!r}: must be true or false")
        if dispersion and scheme == "fv2":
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

        boundaries = dict(boundaries or {})
        for side, kind in boundaries.items():
            if side not in SIDES:
                raise ValueError(f"boundaries.{side}: unknown side; allowed: {list(SIDES)}")
            if kind not in BOUNDARY_KINDS:
                raise ValueError(f"boundaries.{side} = {kind!r}: unknown boundary kind; "
                                 f"allowed: {list(BOUNDARY_KINDS)}")
        self._boundaries = {s: boundaries.get(s, "wall") for s in SIDES}
        self._kinds = np.array([BOUNDARY_KINDS.index(self._boundaries[s]) for s in SIDES],
                               dtype=np.int64)
        series = dict(boundary_series or {})
        for side in series:
            if side not in SIDES:
                raise ValueError(f"boundary_series.{side}: unknown side; allowed: {list(SIDES)}")
        for side in SIDES:
            if self._boundaries[side] == "series" and not callable(series.get(side)):
                raise ValueError(f"boundaries.{side} = 'series': boundary_series[{side!r}] must "
                                 "be a callable t -> (h, u, v)")
        self._series = series

        self._ny, self._nx = (int(n) for n in grid.shape)
        self._dx, self._dy = float(grid.dx), float(grid.dy)
        ny, nx = self._ny, self._nx
        # a two-row channel walled north and south carries no y-flux of mass: 1D time step
        self._use_y = uses_y(ny, self._boundaries)
        self._z2 = np.ascontiguousarray(z, dtype=np.float64).reshape(ny, nx).copy()
        nmax = max(nx, ny)
        self._bh = np.zeros((4, nmax))
        self._bu = np.zeros((4, nmax))
        self._bv = np.zeros((4, nmax))
        self._time = 0.0
        self.steps = 0
        self.boundary_outflow = 0.0
        self._loaded = False
        self._rate = None
        self._mon = _watch.OFF
        self._allocate()

    # ------------------------------------------------------------------ set-up
    def _allocate(self):
        ny, nx = self._ny, self._nx
        if self._scheme == "fv2":
            shp = (ny + 2 * fv.G, nx + 2 * fv.G)
            self._zp = fv.pad_bed(self._z2, self._kinds)
            self._U0 = [np.zeros(shp) for _ in range(3)]
            self._U1 = [np.zeros(shp) for _ in range(3)]
            self._rows = np.zeros(ny)
            self._outx = np.zeros(ny)
            self._out_s = np.zeros(nx)
            self._out_n = np.zeros(nx)
            self._work = None  # fv.stage's per-chunk ring buffers, sized by _fv_work
            # face mass-flux records of fv.stage (offshore.nesting turns them on; off here)
            self._flux_rec = None
            self._no_rec = np.zeros((1, 1))
        else:
            self._d = np.ascontiguousarray(np.maximum(-self._z2, 0.0))
            self._wet = (self._d > 0.0).astype(np.float64)
            self._h = np.zeros((ny, nx))
            self._eta = np.zeros((ny, nx))
            self._M = np.zeros((ny, nx + 1))
            self._N = np.zeros((ny + 1, nx))
            self._Mn = np.zeros((ny, nx + 1))
            self._Nn = np.zeros((ny + 1, nx))
            self._r = np.zeros((ny, nx))
            self._u2 = np.zeros((ny, nx))
            self._v2 = np.zeros((ny, nx))
            self._disp = None
            if self._dispersive:
                from .dispersion import DispersionOperator
                self._disp = DispersionOperator(self._d, self._dx, self._dy, use_y=self._use_y)
                self._Mo = np.zeros((ny, nx + 1))
                self._No = np.zeros((ny + 1, nx))

    def _fields(self):
        # looked up once per reload: a landlab field lookup builds an xarray view (~30 us),
        # eight a step were 4 % of a linear step on 1000 x 1000 cells
        cached = getattr(self, "_field_cache", None)
        if cached is None:
            f = self._grid.at_node
            cached = self._field_cache = (
                f["surface_water__depth"], f["surface_water__x_velocity"],
                f["surface_water__y_velocity"], f["water_surface__elevation"])
        return cached

    def node_fields(self):
        """(h, u, v, eta): the node field arrays the steps write, flat (the run loop reads
        them after each step).  Fields replaced by hand need ``reload()``."""
        return self._fields()

    def reload(self):
        """Take the state from the grid's fields (after changing them by hand)."""
        self._field_cache = None
        hf, uf, vf, _ = self._fields()
        ny, nx = self._ny, self._nx
        if not (np.all(np.isfinite(hf)) and np.all(np.isfinite(uf)) and np.all(np.isfinite(vf))):
            raise ValueError("surface_water__depth / velocities: have NaN or infinite values")
        if np.any(hf < 0.0):
            raise ValueError(f"surface_water__depth: negative (min {hf.min()!r}); must be >= 0")
        if self._scheme == "fv2":
            fv.load(np.ascontiguousarray(hf, float), np.ascontiguousarray(uf, float),
                    np.ascontiguousarray(vf, float), *self._U0)
        else:
            h = np.asarray(hf, float).reshape(ny, nx)
            u = np.asarray(uf, float).reshape(ny, nx)
            v = np.asarray(vf, float).reshape(ny, nx)
            self._M[:] = 0.0
            self._N[:] = 0.0
            leapfrog.faces_from_cells(np.ascontiguousarray(h), np.ascontiguousarray(u),
                                      np.ascontiguousarray(v), self._M, self._N)
            if self._scheme == "linear":
                wet = self._d > 0.0
                self._eta[:] = np.where(wet, h + self._z2, 0.0)
                self._land_mask_faces()
            else:
                self._h[:] = h
        self._loaded = True
        self._dt_cache = None
        self._dt_prev = None
        self._store()

    def _land_mask_faces(self):
        d = self._d
        self._M[:, 1:-1][(d[:, :-1] <= 0) | (d[:, 1:] <= 0)] = 0.0
        self._N[1:-1, :][(d[:-1, :] <= 0) | (d[1:, :] <= 0)] = 0.0

    def _store(self):
        """Write the fields; fv2 also caches the CFL rate of the stored state."""
        hf, uf, vf, ef = self._fields()
        if self._scheme == "fv2":
            h, qx, qy = self._U0
            self._rate = fv.store(h, qx, qy, self._z2.ravel(), self._h_dry, self._g, self._dx,
                                  self._dy, self._use_y, self._rows, hf, ef, uf, vf)
            return
        if self._scheme == "linear":
            leapfrog.depth_from_eta(self._eta, self._d, self._h)
        leapfrog.store(self._M, self._N, self._h, self._z2, self._h_dry, hf, ef, uf, vf)

    def _fill_series(self, t):
        for k, side in enumerate(SIDES):
            if self._boundaries[side] != "series":
                continue
            n = self._ny if k < 2 else self._nx
            h, u, v = self._series[side](t)
            for arr, val, nm in ((self._bh, h, "h"), (self._bu, u, "u"), (self._bv, v, "v")):
                val = np.broadcast_to(np.asarray(val, dtype=np.float64), (n,))
                if not np.all(np.isfinite(val)):
                    raise ValueError(f"boundary_series[{side!r}]({t}): {nm} has NaN/inf")
                arr[k, :n] = val

    # ------------------------------------------------------------------ public
    def watch(self, mon) -> bool:
        """Have each step watch the fields it writes (``offshore.watch``: the run loop's
        finiteness, eta_max, arrival and maxima) in the sweep that writes them; ``mon`` None
        stops it.  True where the scheme does (linear: its step is memory-bound, and a pass of
        its own cost ~60 % of it); False where the run loop scans after the step instead."""
        if self._scheme != "linear":
            return False
        self._mon = _watch.OFF if mon is None else mon
        return True

    @property
    def scheme(self) -> str:
        return self._scheme

    @property
    def coriolis_f(self) -> float:
        """Coriolis parameter f (s^-1) the solver applies; 0 when off."""
        return self._fcor

    def nonlinear_face_fraction(self) -> float:
        """Fraction of the interior faces the ``nonlinear`` scheme updates with its nonlinear
        terms, min(d_L, d_R) <= h_nl (1 for that scheme at h_nl = inf, 0 for the others)."""
        if self._scheme != "nonlinear":
            return 0.0 if self._scheme == "linear" else 1.0
        d = self._d
        n_x = np.minimum(d[:, :-1], d[:, 1:]) <= self._h_nl
        n_y = np.minimum(d[:-1, :], d[1:, :]) <= self._h_nl
        total = n_x.size + n_y.size
        return float(n_x.sum() + n_y.sum()) / total if total else 1.0

    @property
    def time(self) -> float:
        """Simulated time (s) since the component was made."""
        return self._time

    def calc_time_step(self) -> float:
        """Largest stable dt (s) for the current state (CFL, see the class docstring)."""
        if not self._loaded:
            self.reload()
        g, dx, dy = self._g, self._dx, self._dy
        if self._scheme == "fv2":
            rate = self._rate  # computed by _store from the current state
        elif self._scheme == "linear":
            if self._rate is None:
                # linear waves travel at sqrt(g d) whatever the flow: a constant
                self._u2[:] = 0.0
                self._v2[:] = 0.0
                self._rate = leapfrog.max_speed_rate(self._d, self._u2, self._v2, g, dx, dy,
                                                     self._use_y)
            rate = self._rate
        else:
            rate = leapfrog.max_face_rate(self._M, self._N, self._h, self._z2, g, dx, dy,
                                          self._h_dry, self._use_y)
        dt = math.inf if rate <= 0.0 else self._cfl / rate
        self._dt_cache = (self.steps, dt)
        return dt

    def volume(self) -> float:
        """Water volume sum(h) dx dy over the domain's cells (m^3)."""
        if not self._loaded:
            self.reload()
        if self._scheme == "fv2":
            G = fv.G
            h = self._U0[0][G:-G, G:-G]
        else:
            h = self._h
        return float(h.sum()) * self._dx * self._dy

    def run_one_step(self, dt: float):
        """Advance the flow by dt seconds (dt must not exceed ``calc_time_step()``)."""
        if isinstance(dt, bool) or not isinstance(dt, (int, float)) or not (dt > 0.0) \
                or not math.isfinite(dt):
            raise ValueError(f"dt = {dt!r}: must be a finite number > 0")
        if not self._loaded:
            self.reload()
        cached = getattr(self, "_dt_cache", None)
        dt_max = cached[1] if cached and cached[0] == self.steps else self.calc_time_step()
        if dt > dt_max * (1.0 + 1e-9):
            raise ValueError(f"dt = {dt!r}: exceeds the stable time step {dt_max!r} "
                             f"(cfl {self._cfl}) of scheme {self._scheme!r}")
        if self._scheme == "fv2":
            self._step_fv2(float(dt))
        elif self._scheme == "linear":
            self._step_linear(float(dt))
        else:
            self._step_nonlinear(float(dt))
        self._time += dt
        self.steps += 1
        if self._scheme == "nonlinear":  # linear and fv2 sweeps write the fields themselves
            self._store()

    def run_for(self, duration: float, max_steps: int = 10**9) -> int:
        """Advance by ``duration`` seconds with adaptive CFL steps; returns the steps taken."""
        t_end = self._time + _positive("duration", duration)
        n = 0
        while self._time < t_end * (1 - 1e-14) and n < max_steps:
            dt = min(self.calc_time_step(), t_end - self._time)
            self.run_one_step(dt)
            n += 1
        return n

    # ------------------------------------------------------------------ schemes
    def _fv_work(self):
        """Work space of fv.stage: one row chunk per thread (each at least 16 rows: a chunk
        recomputes the two face rows next to it); reallocated only when the thread count changes."""
        nch = max(1, min(numba.get_num_threads(), self._ny // 16))
        if self._work is None or self._work.shape[0] != nch:
            self._work = fv.work_space(nch, self._nx)
        return self._work

    def _before_stage(self, U, t):
        """Hook run before each fv2 stage on the state U it reads at time t (offshore.nesting
        fills its ghost cells here); nothing for a single grid."""

    def _stage_fv2(self, U, t, dt, out, a0, final, rot_c=1.0, rot_s=0.0):
        self._fill_series(t)
        self._before_stage(U, t)
        hf, uf, vf, ef = self._fields()
        # Heun: U2 - U0 = dt/2 (L(U0) + L(U1)); the records (if on) hold that step's int F dt
        rec = self._flux_rec
        mode, fxr, fyr = (0, self._no_rec, self._no_rec) if rec is None else \
            (1 if a0 == 0.0 else 2, rec[0], rec[1])
        return fv.stage(*self._U0, *U, *out, self._zp, self._kinds, self._bh, self._bu, self._bv,
                        a0, 1.0 - a0, dt, self._dx, self._dy, self._g, self._theta, self._h_dry,
                        final, self._n2, self._use_y, hf, ef, uf, vf, self._rows, self._outx,
                        self._out_s, self._out_n, self._fv_work(), rot_c, rot_s, mode, 0.5 * dt,
                        fxr, fyr)

    def _step_fv2(self, dt):
        # Coriolis, Strang-split: half a rotation before the RK2 step, half in its last stage.
        # The CFL rate cached from the last store is that of the unturned state: a turn by f dt/2
        # changes it by O(f dt), far inside the cfl margin, and the draining factors keep h >= 0.
        rot_c, rot_s = math.cos(0.5 * self._fcor * dt), math.sin(0.5 * self._fcor * dt)
        if self._fcor != 0.0:
            fv.rotate(self._U0[1], self._U0[2], rot_c, rot_s)
        # stage 2 also applies the Manning friction, writes the fields and the next CFL rate
        out1, _ = self._stage_fv2(self._U0, self._time, dt, self._U1, 0.0, False)
        out2, self._rate = self._stage_fv2(self._U1, self._time + dt, dt, self._U0, 0.5, True,
                                           rot_c, rot_s)
        self.boundary_outflow += 0.5 * dt * (out1 + out2)

    def _momentum_dt(self, dt):
        """Leapfrog interval of the fluxes: M lives at t^{n+1/2}; the first step after a reload
        starts from M at t^0, so it advances M by dt/2 (keeps the scheme second order)."""
        dt_m = 0.5 * dt if self._dt_prev is None else 0.5 * (self._dt_prev + dt)
        self._dt_prev = dt
        return dt_m

    @property
    def dispersive(self) -> bool:
        """Whether the linear Boussinesq dispersion runs."""
        return self._dispersive

    def _disperse(self, M, N, dM, dN):
        """M, N hold the new hydrostatic fluxes, dM, dN the old ones: turn dM, dN into the
        increments, correct them (offshore.dispersion) and put M, N = old + corrected."""
        np.subtract(M, dM, out=dM)
        np.subtract(N, dN, out=dN)
        M -= dM
        N -= dN
        self._disp.correct(dM, dN)
        M += dM
        N += dN

    def _step_linear(self, dt):
        self._fill_series(self._time)
        if self._disp is not None:
            np.copyto(self._Mo, self._M)
            np.copyto(self._No, self._N)
        leapfrog.linear_momentum(self._M, self._N, self._eta, self._d, self._momentum_dt(dt),
                                 self._dx, self._dy, self._g, self._n2, self._fcor)
        leapfrog.boundary_fluxes(self._M, self._N, self._eta, self._d, self._g, self._kinds,
                                 self._bh, self._bu, self._bv)
        if self._disp is not None:
            self._disperse(self._M, self._N, self._Mo, self._No)
        hf, uf, vf, ef = self._fields()
        self.boundary_outflow += dt * leapfrog.linear_continuity(
            self._M, self._N, self._eta, self._d, self._z2, dt, self._dx, self._dy, self._h_dry,
            self._h, hf, ef, uf, vf, *self._mon)

    def _step_nonlinear(self, dt):
        self._fill_series(self._time)
        leapfrog.nonlinear_momentum(self._M, self._N, self._Mn, self._Nn, self._h, self._z2,
                                    self._momentum_dt(dt), self._dx, self._dy, self._g, self._n2,
                                    self._h_dry, self._d, self._h_nl, self._h_f, self._fcor)
        self._M, self._Mn = self._Mn, self._M
        self._N, self._Nn = self._Nn, self._N
        eta = np.add(self._h, self._z2, out=self._v2)
        leapfrog.boundary_fluxes(self._M, self._N, eta, self._h, self._g, self._kinds,
                                 self._bh, self._bu, self._bv)
        if self._disp is not None:
            # the old fluxes sit in the swapped-out buffers, which the next step overwrites
            self._disperse(self._M, self._N, self._Mn, self._Nn)
        self.boundary_outflow += dt * leapfrog.nonlinear_continuity(
            self._M, self._N, self._h, self._r, dt, self._dx, self._dy)
