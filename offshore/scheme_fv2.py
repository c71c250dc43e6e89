r"""The ``"fv2"`` scheme of ``ShallowWater``: its state and its step over the kernels of
``offshore.fv`` (the equations and the discretisation are that module's docstring)."""
from __future__ import annotations

import math

import numba
import numpy as np

from . import fv

__all__ = ["FV2Scheme"]


class FV2Scheme:
    r"""Second-order well-balanced positivity-preserving finite volumes (``offshore.fv``): the
    conserved state U = (h, q_x = h u, q_y = h v) at cell centres, HLL fluxes of the MUSCL and
    hydrostatic reconstruction, unsplit 2D, SSP-RK2 (Heun) in time, semi-implicit Manning
    friction q <- q / (1 + dt g n^2 |u| / h^(4/3)) at the end of the step.

    Coriolis, Strang-split: (q_x, q_y) turned by the exact rotation of angle f dt/2 before the
    RK2 step and again in its last stage; a rotation keeps |q| and h, so it adds no energy, a
    lake at rest stays at rest, and the split is second order.  No dispersive form, no regions.

    Built from a ``SchemeSetup`` (``offshore.schemes``).  What ``offshore.nesting`` reads and
    sets, all in place: ``U`` (the state (h, q_x, q_y), padded (ny + 2G, nx + 2G) arrays with
    ``fv.G`` ghost layers); ``zp``, the bed padded alike (a nest's ghost ring holds its own bed);
    ``boundaries.kinds`` (a nest's sides become ``fv.NEST``); ``use_y``; ``rate``, the CFL rate
    (a_x/dx + a_y/dy, 1/s) of the state last stored; ``flux_records``, None or the arrays
    (ny, nx + 1), (ny + 1, nx) each step fills with its face mass fluxes int F dt (as the update
    used them); ``before_stage``, None or a callable (U, t) run before each RK stage on the state
    U it reads at time t (a nest's ghost cells are filled there); and ``z``, ``dx``, ``dy``,
    ``g``, ``h_dry``, ``fields`` (the node fields (h, u, v, eta) of ``load``).
    """

    name = "fv2"
    dispersive_form = False
    has_regions = False

    def __init__(self, setup):
        s = setup
        self.z, self.dx, self.dy, self.use_y = s.z, s.dx, s.dy, s.use_y
        self.boundaries = s.boundaries
        self.g, self.h_dry, self.n2, self.fcor, self.theta = s.g, s.h_dry, s.n2, s.fcor, s.theta
        ny, nx = self.z.shape
        shp = (ny + 2 * fv.G, nx + 2 * fv.G)
        self.zp = fv.pad_bed(self.z, self.boundaries.kinds)
        self.U = [np.zeros(shp) for _ in range(3)]
        self._U1 = [np.zeros(shp) for _ in range(3)]
        self._rows = np.zeros(ny)
        self._outx = np.zeros(ny)
        self._out_s = np.zeros(nx)
        self._out_n = np.zeros(nx)
        self._work = None
        self.flux_records = None
        self._no_rec = np.zeros((1, 1))
        self.before_stage = None
        self.rate = None
        self.fields = None

    def load(self, fields):
        self.fields = fields
        hf, uf, vf, _ = fields
        fv.load(np.ascontiguousarray(hf, float), np.ascontiguousarray(uf, float),
                np.ascontiguousarray(vf, float), *self.U)

    def store(self):
        """Write the fields from the state; keeps the CFL rate of what it wrote (``rate``)."""
        hf, uf, vf, ef = self.fields
        h, qx, qy = self.U
        self.rate = fv.store(h, qx, qy, self.z.ravel(), self.h_dry, self.g, self.dx, self.dy,
                             self.use_y, self._rows, hf, ef, uf, vf)

    def cfl_rate(self) -> float:
        return self.rate  # of the state last stored, which every step ends with

    @property
    def depth(self) -> np.ndarray:
        G = fv.G
        return self.U[0][G:-G, G:-G]

    def nonlinear_face_fraction(self) -> float:
        return 1.0

    def watch(self, mon) -> bool:
        return False  # the run loop scans the fields after the step

    def work_space(self):
        """Work space of fv.stage: one row chunk per thread (each at least 16 rows: a chunk
        recomputes the two face rows next to it); reallocated only when the thread count changes."""
        nch = max(1, min(numba.get_num_threads(), self.z.shape[0] // 16))
        if self._work is None or self._work.shape[0] != nch:
            self._work = fv.work_space(nch, self.z.shape[1])
        return self._work

    def _stage(self, U, t, dt, out, a0, final, rot_c=1.0, rot_s=0.0):
        b = self.boundaries
        b.fill(t)
        if self.before_stage is not None:
            self.before_stage(U, t)
        hf, uf, vf, ef = self.fields
        # Heun: U2 - U0 = dt/2 (L(U0) + L(U1)); the records (if on) hold that step's int F dt
        rec = self.flux_records
        mode, fxr, fyr = (0, self._no_rec, self._no_rec) if rec is None else \
            (1 if a0 == 0.0 else 2, rec[0], rec[1])
        return fv.stage(*self.U, *U, *out, self.zp, b.kinds, b.h, b.u, b.v, a0, 1.0 - a0, dt,
                        self.dx, self.dy, self.g, self.theta, self.h_dry, final, self.n2,
                        self.use_y, hf, ef, uf, vf, self._rows, self._outx, self._out_s,
                        self._out_n, self.work_space(), rot_c, rot_s, mode, 0.5 * dt, fxr, fyr)

    def step(self, t: float, dt: float) -> float:
        # Coriolis, Strang-split: half a rotation before the RK2 step, half in its last stage.
        # The CFL rate kept from the last store is that of the unturned state: a turn by f dt/2
        # changes it by O(f dt), far inside the cfl margin, and the draining factors keep h >= 0.
        rot_c, rot_s = math.cos(0.5 * self.fcor * dt), math.sin(0.5 * self.fcor * dt)
        if self.fcor != 0.0:
            fv.rotate(self.U[1], self.U[2], rot_c, rot_s)
        # stage 2 also applies the Manning friction, writes the fields and the next CFL rate
        out1, _ = self._stage(self.U, t, dt, self._U1, 0.0, False)
        out2, self.rate = self._stage(self._U1, t + dt, dt, self.U, 0.5, True, rot_c, rot_s)
        return 0.5 * dt * (out1 + out2)
