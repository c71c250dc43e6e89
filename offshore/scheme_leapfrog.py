r"""The staggered leapfrog schemes of ``ShallowWater``, ``"linear"`` and ``"nonlinear"``: their
state and their steps over the kernels of ``offshore.leapfrog`` (the equations are that module's
docstring) and the dispersive correction of ``offshore.dispersion``.

C-grid: the depth h (or eta = h + z) at cell centres (ny, nx), the volume fluxes M = h u at the
x-faces (ny, nx + 1) and N = h v at the y-faces (ny + 1, nx); forward-backward in time, the
fluxes at t^{n+1/2} half a step ahead of h (so the node velocities written are theirs), and they
cannot be rebuilt from the node fields without loss: after a ``load`` the state is the scheme's.

Dispersion (``dispersive``): the linear Boussinesq (Peregrine type) term (d^2/3) grad(div M_t) of
``offshore.dispersion``: each step's flux increments are corrected by one Helmholtz solve on the
still depth d (land and the domain's edge faces keep theirs).  The nonlinear scheme gets the same
linear term (as JAGURS does), on the still-water coastline: faces over land at rest carry none.
"""
from __future__ import annotations

import numpy as np

from . import leapfrog
from . import watch as _watch

__all__ = ["LeapfrogScheme", "LinearScheme", "NonlinearScheme"]


class LeapfrogScheme:
    """What the two leapfrog schemes share: the still depth ``d`` = max(0, -z), the depth ``h``
    and the fluxes ``M``, ``N`` (module docstring), the fluxes' leapfrog interval and the
    dispersive correction.  Built from a ``SchemeSetup`` (``offshore.schemes``)."""

    dispersive_form = True

    def __init__(self, setup):
        s = setup
        self.z, self.dx, self.dy, self.use_y = s.z, s.dx, s.dy, s.use_y
        self.boundaries = s.boundaries
        self.g, self.h_dry, self.n2, self.fcor = s.g, s.h_dry, s.n2, s.fcor
        ny, nx = self.z.shape
        self.d = np.ascontiguousarray(np.maximum(-self.z, 0.0))
        self.h = np.zeros((ny, nx))
        self.M = np.zeros((ny, nx + 1))
        self.N = np.zeros((ny + 1, nx))
        self.fields = None
        self._dt_prev = None
        self._disp = None
        if s.dispersive:
            from .dispersion import DispersionOperator
            self._disp = DispersionOperator(self.d, self.dx, self.dy, use_y=self.use_y)

    def load(self, fields):
        self.fields = fields
        hf, uf, vf, _ = fields
        ny, nx = self.h.shape
        h = np.asarray(hf, float).reshape(ny, nx)
        u = np.asarray(uf, float).reshape(ny, nx)
        v = np.asarray(vf, float).reshape(ny, nx)
        self.M[:] = 0.0
        self.N[:] = 0.0
        leapfrog.faces_from_cells(np.ascontiguousarray(h), np.ascontiguousarray(u),
                                  np.ascontiguousarray(v), self.M, self.N)
        self._load_depth(h)
        self._dt_prev = None

    def store(self):
        hf, uf, vf, ef = self.fields
        leapfrog.store(self.M, self.N, self.h, self.z, self.h_dry, hf, ef, uf, vf)

    @property
    def depth(self) -> np.ndarray:
        return self.h

    def _momentum_dt(self, dt):
        """Leapfrog interval of the fluxes: M lives at t^{n+1/2}; the first step after a load
        starts from M at t^0, so it advances M by dt/2 (keeps the scheme second order)."""
        dt_m = 0.5 * dt if self._dt_prev is None else 0.5 * (self._dt_prev + dt)
        self._dt_prev = dt
        return dt_m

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


class LinearScheme(LeapfrogScheme):
    r"""Linear long-wave equations on the still depth d = max(0, -z), state eta and (M, N):

        M_t = -g d eta_x - tau_x + f N,   N_t = -g d eta_y - tau_y - f M,   eta_t = -(M_x + N_y)

    no wet/dry: faces next to land (d = 0) are closed; the cheapest, for deep water.  Its
    continuity sweep writes the fields and may watch them (``watch``)."""

    name = "linear"
    has_regions = False

    def __init__(self, setup):
        super().__init__(setup)
        ny, nx = self.z.shape
        self.eta = np.zeros((ny, nx))
        self.mon = _watch.OFF
        self._rate = None
        if self._disp is not None:
            self._Mo = np.zeros((ny, nx + 1))
            self._No = np.zeros((ny + 1, nx))

    def _load_depth(self, h):
        wet = self.d > 0.0
        self.eta[:] = np.where(wet, h + self.z, 0.0)
        d = self.d
        self.M[:, 1:-1][(d[:, :-1] <= 0) | (d[:, 1:] <= 0)] = 0.0
        self.N[1:-1, :][(d[:-1, :] <= 0) | (d[1:, :] <= 0)] = 0.0

    def store(self):
        leapfrog.depth_from_eta(self.eta, self.d, self.h)
        super().store()

    def cfl_rate(self) -> float:
        if self._rate is None:
            # linear waves travel at sqrt(g d) whatever the flow: a constant
            still = np.zeros(self.d.shape)
            self._rate = leapfrog.max_speed_rate(self.d, still, still, self.g, self.dx, self.dy,
                                                 self.use_y)
        return self._rate

    def nonlinear_face_fraction(self) -> float:
        return 0.0

    def watch(self, mon) -> bool:
        # its step is memory-bound, and a pass of its own would cost ~60 % of it
        self.mon = _watch.OFF if mon is None else mon
        return True

    def step(self, t: float, dt: float) -> float:
        b = self.boundaries
        b.fill(t)
        if self._disp is not None:
            np.copyto(self._Mo, self.M)
            np.copyto(self._No, self.N)
        leapfrog.linear_momentum(self.M, self.N, self.eta, self.d, self._momentum_dt(dt),
                                 self.dx, self.dy, self.g, self.n2, self.fcor)
        leapfrog.boundary_fluxes(self.M, self.N, self.eta, self.d, self.g, b.kinds, b.h, b.u, b.v)
        if self._disp is not None:
            self._disperse(self.M, self.N, self._Mo, self._No)
        hf, uf, vf, ef = self.fields
        return dt * leapfrog.linear_continuity(
            self.M, self.N, self.eta, self.d, self.z, dt, self.dx, self.dy, self.h_dry,
            self.h, hf, ef, uf, vf, *self.mon)


class NonlinearScheme(LeapfrogScheme):
    r"""Nonlinear shallow water, state h and (M, N): first-order upwind advection of the fluxes,
    total face depth D = max(eta_L, eta_R) - max(z_L, z_R) (the TUNAMI wet/dry rule), semi-
    implicit Manning friction, continuity limited by each donor cell's r = min(1, h / outflow)
    so h >= 0 and the volume is kept.

    Regions (``h_nl``, ``h_f``, m of still depth, infinite: the whole scheme everywhere): a
    face whose two cells lie deeper than h_nl takes the linear update, Manning friction acts
    only on faces with a cell shallower than h_f (``offshore.leapfrog``)."""

    name = "nonlinear"
    has_regions = True

    def __init__(self, setup):
        super().__init__(setup)
        ny, nx = self.z.shape
        self.h_nl, self.h_f = setup.h_nl, setup.h_f
        self._Mn = np.zeros((ny, nx + 1))
        self._Nn = np.zeros((ny + 1, nx))
        self._r = np.zeros((ny, nx))
        self._eta = np.zeros((ny, nx))

    def _load_depth(self, h):
        self.h[:] = h

    def cfl_rate(self) -> float:
        return leapfrog.max_face_rate(self.M, self.N, self.h, self.z, self.g, self.dx, self.dy,
                                      self.h_dry, self.use_y)

    def watch(self, mon) -> bool:
        return False  # the run loop scans the fields after the step

    def nonlinear_face_fraction(self) -> float:
        d = self.d
        n_x = np.minimum(d[:, :-1], d[:, 1:]) <= self.h_nl
        n_y = np.minimum(d[:-1, :], d[1:, :]) <= self.h_nl
        total = n_x.size + n_y.size
        return float(n_x.sum() + n_y.sum()) / total if total else 1.0

    def step(self, t: float, dt: float) -> float:
        b = self.boundaries
        b.fill(t)
        leapfrog.nonlinear_momentum(self.M, self.N, self._Mn, self._Nn, self.h, self.z,
                                    self._momentum_dt(dt), self.dx, self.dy, self.g, self.n2,
                                    self.h_dry, self.d, self.h_nl, self.h_f, self.fcor)
        self.M, self._Mn = self._Mn, self.M
        self.N, self._Nn = self._Nn, self.N
        eta = np.add(self.h, self.z, out=self._eta)
        leapfrog.boundary_fluxes(self.M, self.N, eta, self.h, self.g, b.kinds, b.h, b.u, b.v)
        if self._disp is not None:
            # the old fluxes sit in the swapped-out buffers, which the next step overwrites
            self._disperse(self.M, self.N, self._Mn, self._Nn)
        out = dt * leapfrog.nonlinear_continuity(self.M, self.N, self.h, self._r, dt, self.dx,
                                                 self.dy)
        # its sweeps leave the fields alone (the linear continuity writes them): write them here
        self.store()
        return out
