"""Inflow buffer: the offshore boundary series fed into the nearshore EISPH as particles.

The buffer is a strip ``layers`` spacings thick at the nearshore model's seaward face
(the +x face of the nearshore frame; shoreward is -x), x in [x_in, x_face] with
x_in = x_face - layers dx. Its particles (kind 2) are kinematic: EISPH counts them as
fluid in the density and the pressure sweep, but its predictor and corrector move them
with the velocity set here (``nearshore/momentum.py``: ``predict`` takes u* = u and
r* = r + dt u for kind != 0, 1; ``correct`` sets r = r* and leaves u alone). After each
solver step, ``InflowBuffer.__call__(t, particles, solver)``:

1. tracks, per column (one in 2D; one per spacing-wide bin in y in 3D), the position
   x_last of its outermost row: x_last += dt u_b (under seaward flow not beyond
   x_face - dx/2, the face's lattice row, or where a row just went in);
2. reclassifies: a buffer particle with x < x_in becomes fluid (kind 0), a fluid
   particle with x > x_in becomes buffer (so under seaward flow the water entering the
   strip is carried out), a buffer particle with x >= x_face leaves (removed, its mass
   booked in ``mass_removed``);
3. evaluates the boundary state (h_b, u_b, v_b) at t and imposes on every buffer particle
       u = u_b f(zeta),  v = v_b f(zeta),  w = u_b dz_b/dx (1 - zeta),  zeta = (z - z_b)/h_b,
   f = 1 (``profile="uniform"``, depth-uniform) or the log law
   f = ln(zeta/zeta0) / (ln(1/zeta0) - 1), zeta0 = 0.01 (depth mean 1), clipped at
   zeta >= 2 zeta0; w lets the lower rows follow a sloping bed z_b(x);
3b. under seaward flow (u_b > 0) removes the buffer particles at z >= z_b + h_b: the
   column leaving through the face carries the boundary depth h_b, not whatever the
   nearshore side piled into the strip (booked in ``mass_removed``);
4. creates rows at the outer face when room opens: while x_last <= x_face - dx a row
   goes in at x_last + dx (rows stay exactly dx apart; a row goes in once half its room
   has opened, so the volume made neither leads nor lags the series' on average -- the
   floor rule, x_last <= x_face - 3 dx/2, lags by half a row and loses up to a row at
   each reversal of the flow), on the model's lattice in z: z_k = z_min + (k + 1/2) dx
   with z_b <= z_k < z_b + h_b (as ``nearshore.setup.build_particles`` fills still
   water), mass rho0 dx^dim each, booked in ``mass_created``, at hydrostatic pressure.

5. removes any fluid or buffer particle below the domain's floor z_min by more than the
   floor's wall layers and a spacing, z < z_min - 4 dx (``mass_lost``, ``lost``): it has
   leaked through the bed and falls freely under the wall, where it can never come back;
   left in, it would set the CFL step. A leak is a solver defect, not an outflow, so it is
   booked apart from ``mass_removed``: the stage's mass error (created - removed books)
   shows it (where it came from, as measured: docs/inflow_findings.md).

MPI (a distributed run: ``nearshore.domain.run_domain(solver)``, the interface the
buffer uses of the run: ``comm``, ``owns``, ``settle``).  Every rank runs
the buffer over the particles it owns (rows [0, n_owned); buffer particles are selected by
position, so the strip may lie across several pieces): steps 2, 3, 3b and 5 act on owned
particles only; the characteristic measure of step 3 (depth and discharge per column, sums)
is gathered from every rank (one ``Allgather`` per step) and summed in rank order, so
every rank holds the same boundary state, the same x_last and makes the same rows in step
4, of which each rank adds the particles it owns (``RunDomain.owns``); the run loop then
renumbers them so ids stay unique over the ranks (``nearshore.distributed.renumber_new``).
A rank whose particles change (removed, made, or a kind changed) drops its ghost rows
first; at the end of the call ``RunDomain.settle`` rebuilds the sleeve on every rank if any rank
changed, and otherwise copies the velocities step 3 imposed to the ghosts (the next
predictor's viscous term reads the neighbours' u there): two collectives per step. ``mass_created`` and ``created`` are global on every rank (every
rank books the rows made); ``mass_removed``, ``removed``, ``mass_lost``, ``lost`` and
``converted`` are this rank's, and :meth:`InflowBuffer.books` sums them over the ranks
(collective: every rank calls it). The physics is the serial buffer's: the same rows at
the same times, sums in another order (round-off).

Books: ``mass_created``, ``mass_removed`` and ``mass_lost`` are sums of the particle masses
made and destroyed; nothing else changes the fluid + buffer mass, so
M(t) - M(t0) = mass_created - mass_removed - mass_lost exactly (checked in the tests), M the
mass of the fluid (kind 0) and buffer (kind 2) particles together. They do not balance the
fluid's mass alone: the rows are made as buffer and turn fluid later (``converted``), fluid
turns back into buffer under seaward flow (not booked), and the strip's own content changes
with the boundary depth (in the plant's run by a sizeable share of the fluid's start mass:
docs/inflow_findings.md). ``buffer_mass_start`` is the strip's mass the buffer made buffer
when it was built (M(t0) = fluid + it), :meth:`InflowBuffer.buffer_mass` the strip's mass
now (collective), which the nearshore stage's ``mass_error`` adds to the fluid's
(``cases.stage_nearshore.coupled_mass_error``).

The reflected wave (the one-way hand-over).  For subcritical flow only the incoming
characteristic may be prescribed at an inflow face; imposing both h and u from the
offshore series makes the face reflect any wave the nearshore model sends back (from the
beach, or from a nearshore answer that differs from the offshore one), and water piles
up. With ``reflection="characteristic"`` (default) the boundary state is the Riemann
solution of shallow water at the face:
    R- = u_off - 2 sqrt(g h_off)                  (travels shoreward: from the series)
    R+ = u_near + 2 sqrt(g h_near)                (travels seaward: from the SPH side)
    u_b = (R+ + R-)/2,   sqrt(g h_b) = (R+ - R-)/4,
(where the series' flow is supercritical shoreward, u_off < -sqrt(g h_off), both
invariants come from the sea and the series' state is imposed as it is), with h_near,
u_near the fluid's state next to the buffer, carried to the face:
    h_strip = sum_i V_i B((x_i - x_c)/dx) / dx,  q = sum_i V_i B(...) u_i / dx  (per column),
    h_near = h_strip + z_b(x_c) - z_b(x_face - dx/2),   u_near = q / h_near,
V_i = m_i/rho0, B the quadratic B-spline (sum_k B(s - k) = 1: a lattice's volume exactly,
and no jump as particles cross the window), x_c = x_in - 3 dx/2 (the window is the strip
[x_in - 3 dx, x_in)); the surface level and the discharge are carried to the face, not the
depth: on a sloping bed R+ changes by -g dz_b/dx along its characteristic, and a depth read
(layers + 1) dx inland makes R+ too small, a shoreward u_b at rest (the figures, with and
without the carry: docs/inflow_findings.md). Both relaxed in time over tau = layers dx /
sqrt(g h) (a buffer's transit time of a long wave) against particle noise. Where the
nearshore side agrees with the series (no reflection) this is the series' own state; a wave
coming back from the nearshore side passes out through the face instead of being reflected.
Its effect (``cases.checks.coupling.reflection_check``, test
``test_characteristic_face_lets_a_reflected_wave_out``): a closed channel starting 0.02 m
above the sea's 0.1 m holds -5 % of that excess after 1.1 x 2L/c with this face (linear
theory: 0; dx = 0.01 m), and all of it (100%) with ``reflection="none"``, which imposes
(h_off, u_off) as they are (a reflecting face); the figure the face gave before the volume
depth: docs/inflow_findings.md.
"""
from __future__ import annotations

import math

import numpy as np
from nearshore.domain import run_domain
from nearshore.particles import INFLOW

from .inflow_kernels import _classify, _sink, _trim, _impose, _measure, _measure_terms, _add_terms

PROFILES = ("uniform", "log")
REFLECTIONS = ("characteristic", "none")


class InflowBuffer:
    """Inflow/outflow buffer at the +x face ``face_x`` of a nearshore particle set.

    ``series_fn(t, y) -> (h, u, v)``: depth and velocity (nearshore frame, u along +x,
    so shoreward is u < 0) at time t for the columns' lateral coordinates ``y`` (the
    array ``self.y``; ``[0.0]`` in 2D). ``width``: in 2D the width (m) the x-z slice
    stands for (books in m^3 = area x width); in 3D the lateral extent, a float (from
    ``y_min``) or a pair (y_min, y_max). ``bed``: bed elevation, a number or a function
    of plan coordinates (k, dim-1) -> z (``nearshore.walls.terrain_height``); ``z_min``
    the domain's lowest z (the fluid lattice origin). ``rows_follow_bed``: new rows at
    z_k = z_b + (k + 1/2) dx, as terrain-following walls fill still water
    (``nearshore.walls.Lattice.follow_terrain``), instead of on the lattice from z_min.
    """

    def __init__(self, particles, face_x, width, spacing, series_fn, rho0=1000.0, layers=4,
                 profile="uniform", *, bed=0.0, z_min=None, y_min=0.0, start_time=0.0,
                 reflection="characteristic", g=9.81, rows_follow_bed=False, setup_comm=None):
        dim = particles.dim
        if not (np.isfinite(spacing) and spacing > 0):
            raise ValueError(f"spacing={spacing!r} is not allowed: a number > 0 (m)")
        if not (isinstance(layers, (int, np.integer)) and layers >= 3):
            raise ValueError(f"layers={layers!r} is not allowed: an integer >= 3 (the kernel "
                             "support is 2.6 spacings: a thinner buffer leaves the inner "
                             "fluid with a truncated support)")
        if profile not in PROFILES:
            raise ValueError(f"profile={profile!r} is not allowed: one of {PROFILES}")
        if reflection not in REFLECTIONS:
            raise ValueError(f"reflection={reflection!r} is not allowed: one of {REFLECTIONS}")
        if not rho0 > 0:
            raise ValueError(f"rho0={rho0!r} is not allowed: > 0 (kg/m^3)")
        if not callable(series_fn):
            raise ValueError(f"series_fn={series_fn!r} is not allowed: a function (t, y) -> (h, u, v)")
        dx = float(spacing)
        self.dim, self.dx, self.rho0, self.g = dim, dx, float(rho0), float(g)
        self.layers, self.profile, self.reflection = int(layers), profile, reflection
        self.series_fn = series_fn
        # a distributed run's communicator and domain (nearshore.domain.RunDomain)
        self.comm = self.domain = None
        self.face_x = float(face_x)
        self.x_in = self.face_x - self.layers * dx
        if dim == 2:
            self.width = float(width)
            if not self.width > 0:
                raise ValueError(f"width={width!r} is not allowed: > 0 (m, the slice's width)")
            self.y0 = 0.0
            self.y = np.zeros(1)
        else:
            lo, hi = ((float(y_min), float(y_min) + float(width)) if np.ndim(width) == 0
                      else (float(width[0]), float(width[1])))
            if not hi - lo >= dx:
                raise ValueError(f"width={width!r} is not allowed: at least one spacing ({dx:g} m)")
            self.width = hi - lo
            self.y0 = lo
            ncol = int(round((hi - lo) / dx))
            self.y = lo + (np.arange(ncol) + 0.5) * dx
        ncol = self.y.size
        self.ncol = ncol
        if z_min is None:
            z_min = float(particles.position[: particles.n, -1].min()) - 0.5 * dx \
                if particles.n else 0.0
        self.z_min = float(z_min)
        self.rows_follow_bed = bool(rows_follow_bed)
        self._bed_fn = bed if callable(bed) else (lambda xy, b=float(bed): np.full(xy.shape[0], b))
        self.mass_particle = self.rho0 * dx ** dim
        # the bed at the face and its slope along x, per column (fixed geometry)
        self.zb = self._bed(self.face_x - 0.5 * dx)
        self.dzdx = (self._bed(self.face_x) - self._bed(self.face_x - dx)) / dx
        # the bed's rise from the face's row to the measuring strip's middle (the carry of
        # step 3's characteristic measure)
        self.dz_strip = self._bed(self.x_in - 1.5 * dx) - self.zb
        # state -----------------------------------------------------------------------
        self.t_prev = float(start_time)
        self.x_last = np.full(ncol, self.face_x - 0.5 * dx)
        self.ub = np.zeros(ncol)
        self.vb = np.zeros(ncol)
        self.hb = np.zeros(ncol)
        self.h_near = np.full(ncol, np.nan)       # relaxed interior state (characteristic)
        self.u_near = np.zeros(ncol)
        self.mass_created = 0.0
        self.mass_removed = 0.0
        self.mass_lost = 0.0
        self.created = 0
        self.removed = 0
        self.lost = 0
        self.converted = 0
        self.steps = 0
        # work arrays
        self._remove = np.zeros(max(particles.capacity, 1), dtype=np.bool_)
        self._depth = np.zeros(ncol)
        self._usum = np.zeros(ncol)
        # the still water already in the strip is buffer from the start
        self._classify(particles)
        # ``setup_comm``: ``particles`` is this rank's piece of a set built piece by piece
        # (nearshore.setup.build_particles_on_ranks); the set-up's sums are then taken over
        # every rank's rows in id order -- the whole set's order -- so they are the whole
        # set's bit for bit (collective)
        self._setup_comm = setup_comm if setup_comm is not None and setup_comm.size > 1 else None
        # the books' M(t0) is the fluid's mass plus this (built on the full set: global)
        if self._setup_comm is None:
            self.buffer_mass_start = self.buffer_mass(particles, comm=None)
        else:
            self.buffer_mass_start = self._buffer_mass_in_id_order(particles)
        self._boundary_state(self.t_prev, particles, dt=None)
        self._setup_comm = None
        self._impose(particles)

    # geometry --------------------------------------------------------------------------
    def _bed(self, x):
        if self.dim == 2:
            xy = np.array([[x]])
        else:
            xy = np.stack([np.full(self.ncol, x), self.y], axis=1)
        return np.asarray(self._bed_fn(xy), dtype=float).reshape(-1) * np.ones(self.ncol)

    # one step --------------------------------------------------------------------------
    def _drop_ghosts(self, P):
        """Distributed run: forget the ghost rows before the owned ones change (the sleeve
        is rebuilt at the end of the call, ``Halo.settle``)."""
        self._changed = True
        P.drop_ghosts()

    def _classify(self, P):
        if self._remove.shape[0] < P.n:
            self._remove = np.zeros(P.capacity, dtype=np.bool_)
        nrem, mrem, nconv, nback = _classify(P.position, P.velocity, P.kind, P.mass, P.n_owned,
                                             P.dim, self.x_in, self.face_x, self._remove)
        self.converted += nconv
        if nconv or nback:
            self._drop_ghosts(P)
        if nrem:
            self._drop_ghosts(P)
            P.remove(self._remove[: P.n])
            self.mass_removed += mrem
            self.removed += nrem

    def _boundary_state(self, t, P, dt):
        h, u, v = (np.asarray(a, dtype=float) * np.ones(self.ncol) for a in self.series_fn(t, self.y))
        h = np.maximum(h, 0.0)
        if self.reflection == "characteristic":
            if getattr(self, "_setup_comm", None) is not None:
                self._measure_in_id_order(P)
            else:
                _measure(P.position, P.velocity, P.kind, P.mass, P.n_owned, P.dim, self.y0,
                         self.dx, self.ncol, self.x_in - 1.5 * self.dx, self.rho0, self._depth,
                         self._usum)
            if self.comm is not None:
                self._gather_measure()
            wet = self._depth > 0
            # carried to the face: the surface level and the discharge are continuous over
            # the (layers + 1) dx between the strip's middle and the face's row (long waves),
            # the depth is not: on a bed sloping by dz_b/dx, R+ = u + 2 sqrt(g h) changes
            # along its characteristic by -g dz_b/dx per unit time, and at rest R+ measured at
            # the strip is 2 sqrt(g) (sqrt(h_strip) - sqrt(h_face)) under the face's (1:20,
            # dx = 0.01 m: 2.5 mm shallower, 0.025 in R+, a shoreward u_b of 0.012 m/s at rest)
            hn = np.where(wet, np.maximum(self._depth + self.dz_strip, 0.0), 0.0)
            un = np.where(wet & (hn > 0), self._usum / np.maximum(hn, 1e-300), 0.0)
            first = np.isnan(self.h_near)
            c = np.sqrt(self.g * np.maximum(np.maximum(h, hn), self.dx))
            tau = self.layers * self.dx / c
            w = np.ones(self.ncol) if dt is None else dt / (tau + dt)
            w = np.where(first, 1.0, w)
            self.h_near = np.where(first, hn, self.h_near + w * (hn - self.h_near))
            self.u_near = self.u_near + w * (un - self.u_near)
            r_out = self.u_near + 2 * np.sqrt(self.g * self.h_near)
            r_in = u - 2 * np.sqrt(self.g * h)
            u_b = 0.5 * (r_out + r_in)
            c_b = np.maximum(0.25 * (r_out - r_in), 0.0)
            # supercritical inflow (u_off < -c_off): both characteristics come from the sea
            sup = u < -np.sqrt(self.g * h)
            u_b = np.where(sup, u, u_b)
            c_b = np.where(sup, np.sqrt(self.g * h), c_b)
            # a dry side (no water on either side) carries nothing
            dry = (h <= 0) & (self.h_near <= 0)
            self.ub = np.where(dry, 0.0, u_b)
            self.hb = np.where(dry, 0.0, c_b * c_b / self.g)
        else:
            self.ub, self.hb = u, h
        self.vb = v

    def _gather_measure(self):
        """The strip's (depth, depth-summed u) per column over all ranks: one ``Allgather``,
        summed in rank order, so every rank gets the same numbers."""
        c = self.comm
        mine = np.ascontiguousarray(np.concatenate([self._depth, self._usum]))
        got = np.empty(c.size * mine.size)
        c.Allgather(mine, got)
        got = got.reshape(c.size, 2, self.ncol)
        depth, usum = got[0, 0].copy(), got[0, 1].copy()
        for r in range(1, c.size):
            depth += got[r, 0]
            usum += got[r, 1]
        self._depth[:] = depth
        self._usum[:] = usum

    def _measure_in_id_order(self, P):
        """``_measure`` over every rank's rows (set-up on pieces): each rank's terms, gathered
        and added in id order, the whole set's order of its rows (collective)."""
        from nearshore.exchange import allgather_rows
        c = self._setup_comm
        n = P.n_owned
        rows, col, v, vu = _measure_terms(P.position, P.velocity, P.kind, P.mass, n, P.dim,
                                          self.y0, self.dx, self.ncol,
                                          self.x_in - 1.5 * self.dx, self.rho0)
        ids = allgather_rows(c, np.ascontiguousarray(P.id[rows]))
        col = allgather_rows(c, col)
        terms = allgather_rows(c, np.ascontiguousarray(np.stack([v, vu], axis=1)))
        order = np.argsort(ids, kind="stable")
        _add_terms(col[order], np.ascontiguousarray(terms[order]), self._depth, self._usum)

    def _buffer_mass_in_id_order(self, P) -> float:
        """``buffer_mass`` of the whole set from its pieces: the buffer rows' masses of every
        rank, in id order, summed as the whole set's array is (collective)."""
        from nearshore.exchange import allgather_rows
        c = self._setup_comm
        no = P.n_owned
        sel = P.kind[:no] == INFLOW
        ids = allgather_rows(c, np.ascontiguousarray(P.id[:no][sel]))
        m = allgather_rows(c, np.ascontiguousarray(P.mass[:no][sel]))
        return float(np.sum(m[np.argsort(ids, kind="stable")]))

    def _impose(self, P):
        _impose(P.position, P.velocity, P.kind, P.n_owned, P.dim, self.y0, self.dx, self.ncol,
                self.zb, np.maximum(self.hb, 1e-12), self.ub, self.vb, self.dzdx,
                PROFILES.index(self.profile))

    def _create(self, P):
        dx = self.dx
        lim = self.face_x - dx + 1e-9 * dx
        rows = []
        for j in range(self.ncol):
            while self.x_last[j] <= lim:
                xr = self.x_last[j] + dx
                self.x_last[j] = xr
                zb = float(self._bed_at(xr, j))
                top = zb + self.hb[j]
                base = zb if self.rows_follow_bed else self.z_min
                k0 = 0 if self.rows_follow_bed else \
                    int(math.ceil((zb - self.z_min) / dx - 0.5 - 1e-9))
                k1 = int(math.ceil((top - base) / dx - 0.5 - 1e-9))   # z_k < top
                if k1 <= k0:
                    continue
                z = base + (np.arange(k0, k1) + 0.5) * dx
                pts = np.empty((z.size, self.dim))
                pts[:, 0] = xr
                if self.dim == 3:
                    pts[:, 1] = self.y[j]
                pts[:, -1] = z
                rows.append((pts, self.rho0 * self.g * (top - z)))
        if rows:
            pts = np.concatenate([r[0] for r in rows])
            p0 = np.concatenate([r[1] for r in rows])
            # books: every row made, on every rank (all ranks make the same rows)
            self.mass_created += pts.shape[0] * self.mass_particle
            self.created += pts.shape[0]
            if self.domain is not None:
                mine = self.domain.owns(pts)
                pts, p0 = pts[mine], p0[mine]
            if pts.shape[0]:
                self._drop_ghosts(P)
                s = P.add(pts, kind=INFLOW, mass=self.mass_particle, density=self.rho0)
                P.pressure[s] = p0

    def _bed_at(self, x, j):
        xy = np.array([[x]]) if self.dim == 2 else np.array([[x, self.y[j]]])
        return np.asarray(self._bed_fn(xy), dtype=float).reshape(-1)[0]

    def __call__(self, t, particles, solver=None):
        P = particles
        domain = run_domain(solver)
        if domain is not None:
            self.comm, self.domain = domain.comm, domain
        self._changed = False
        dt = float(t) - self.t_prev
        # 1. the outermost row moved with the velocity imposed last time
        # under seaward flow the virtual row stops at the face's lattice row (x_face - dx/2),
        # or where it stands if a row just went in beyond it
        moved = self.x_last + dt * self.ub
        cap = np.maximum(self.x_last, self.face_x - 0.5 * self.dx)
        self.x_last = np.where(self.ub > 0, np.minimum(moved, cap), moved)
        self.t_prev = float(t)
        self._classify(P)
        self._boundary_state(float(t), P, dt)
        nrem, mrem = _trim(P.position, P.kind, P.mass, P.n_owned, P.dim, self.y0, self.dx,
                           self.ncol, self.zb, self.hb, self.ub, self._remove)
        if nrem:
            self._drop_ghosts(P)
            P.remove(self._remove[: P.n])
            self.mass_removed += mrem
            self.removed += nrem
        self._create(P)
        self._impose(P)
        if self._remove.shape[0] < P.n:
            self._remove = np.zeros(P.capacity, dtype=np.bool_)
        # below the floor's wall layers (3 at h = 1.4 dx) and one more spacing: no wall
        # particle is left there to push it back, it only falls
        nlost, mlost = _sink(P.position, P.kind, P.mass, P.n_owned, P.dim,
                             self.z_min - 4.0 * self.dx, self._remove)
        if nlost:
            self._drop_ghosts(P)
            P.remove(self._remove[: P.n])
            self.mass_lost += mlost
            self.lost += nlost
        if self.domain is not None:
            # a changed rank rebuilds the sleeve with every rank; else the imposed velocities
            # go to the ghosts (the next predictor's viscous term reads them there)
            self.domain.settle(self._changed, ("velocity",))
        self.steps += 1

    # books and state -------------------------------------------------------------------
    def volume_scale(self) -> float:
        """Factor from particle mass / rho0 to m^3: the slice's width in 2D, 1 in 3D."""
        return self.width if self.dim == 2 else 1.0

    def buffer_mass(self, particles, comm=None) -> float:
        """The mass of the buffer particles (kind 2) now: the owned rows' sum, over the ranks
        where ``comm`` (default: the run's, once a distributed step ran) has several
        (collective)."""
        P = particles
        no = P.n_owned
        m = float(np.sum(P.mass[:no][P.kind[:no] == INFLOW]))
        comm = self.comm if comm is None else comm
        if comm is not None and comm.size > 1:
            from nearshore.mpi import allreduce_sum
            m = float(allreduce_sum(m, comm))
        return m

    def books(self) -> dict:
        """The buffer's books; in a distributed run the sums over the ranks (collective)."""
        s = self.volume_scale() / self.rho0
        m_rem, m_lost = self.mass_removed, self.mass_lost
        removed, lost, converted = self.removed, self.lost, self.converted
        if self.comm is not None:
            from nearshore.mpi import allreduce_sum
            v = allreduce_sum(np.array([m_rem, m_lost, removed, lost, converted], float), self.comm)
            m_rem, m_lost = float(v[0]), float(v[1])
            removed, lost, converted = (int(round(x)) for x in v[2:])
        return {"mass_created": self.mass_created, "mass_removed": m_rem,
                "particles_created": self.created, "particles_removed": removed,
                "particles_turned_fluid": converted, "mass_lost": m_lost,
                "particles_lost": lost, "buffer_mass_start": self.buffer_mass_start,
                "volume_entered": self.mass_created * s, "volume_left": m_rem * s,
                "volume_lost": m_lost * s}

    _SCALARS = ("t_prev", "mass_created", "mass_removed", "mass_lost", "created", "removed",
                "lost", "converted", "steps", "buffer_mass_start")
    _ARRAYS = ("x_last", "ub", "vb", "hb", "h_near", "u_near")

    def state(self) -> dict:
        d = {k: getattr(self, k) for k in self._SCALARS}
        d.update({k: getattr(self, k).copy() for k in self._ARRAYS})
        d["face_x"], d["layers"], d["spacing"] = self.face_x, self.layers, self.dx
        return d

    def load_state(self, d: dict) -> None:
        for k, want in (("face_x", self.face_x), ("layers", self.layers), ("spacing", self.dx)):
            if float(d[k]) != float(want):
                raise ValueError(f"inflow state: {k}={d[k]!r} differs from this buffer's {want!r}")
        for k in self._SCALARS:
            # a state saved before the leak books existed has none lost; one saved before
            # buffer_mass_start keeps this buffer's (the same build of the same scene)
            if k == "buffer_mass_start" and k not in d:
                continue
            setattr(self, k, type(getattr(self, k))(d.get(k, 0) if k in ("mass_lost", "lost") else d[k]))
        for k in self._ARRAYS:
            setattr(self, k, np.array(d[k], dtype=float))
