"""Fluid that leaves the domain box is removed and booked, not left to fall.

The nearshore model is the box [domain_min, domain_max] of the scene; ``open`` faces have no
wall (``nearshore.walls``: each closed face has L = ceil(2h/dx) wall layers behind it, 3 at
h = 1.4 dx; nothing stands beyond an open face, not even the floor's or a side's layers).
A fluid particle (kind 0) that lies beyond a face by more than

    margin = (L + 1) dx          (4 dx = 0.04 m at dx = 0.01 m)

has left the model, and is removed at the end of the step in which it got there:

* beyond a closed face by that much it has gone through the face's L wall layers (a leak:
  a solver defect), and nothing behind them pushes it back; a particle pressed into the
  layers at an impact (a spacing or two) is still pushed back, so it stays;
* beyond an open side or bottom by that much it is farther than the kernel support 2h
  (2.8 dx) from every point of the box, and no floor stands out there: it only falls.
  Taking it out changes no force on the water inside.
* An open top is the exception (with g > 0): water thrown over it is a splash in flight,
  and it falls back -- into the box, or beyond a side, where it is taken out then (booked
  on the top: it went over the wall, not through it; below).  Taken out at the top, a
  dam break's run-up jet over the tank would lose water that was falling back in (the
  measurement: docs/escape_findings.md).  Its height is bounded by its speed, v^2 / 2g, and
  enters H only while it flies.

Left in, such a particle falls for ever: the fluid's height H behind the pressure step
dt = C_p h / sqrt(g H) (``EISPH.dt_pressure_limit``, H = max z - min z of the fluid) then
grows without end, dt shrinks with it, and the search grid (``CellList.build`` spans every
particle) grows (the run this removal fixed: docs/escape_findings.md).  Once it is removed
H is the water's extent again (the box, a margin beyond its sides and bottom, and a
splash's flight over an open top), so the removal is the fix of the dt as well.  The same
margin as the inflow buffer's floor sink (``coupling.inflow``, z < z_min - 4 dx), which runs
first in the step's callbacks and keeps booking the leaks under its floor as its own.

Books, per face (``walls.face_names`` order: west, east, [south, north,] bottom, top): the
number and the mass removed.  A particle beyond an open face is booked there even where it
is farther beyond a closed one: water going out over an open side falls below the floor
level (no floor stands there), a splash over a side wall is beyond that wall and above the
open top, and neither went through a wall; else it is booked on the closed face it lies
farthest beyond.  ``outflow`` sums the open faces, ``leaked`` the closed ones.  The
run's mass balance (``run_nearshore``'s ``mass_error``) counts both:
    M_fluid(end) + mass removed = M_fluid(start) (+ what an inflow made).

MPI: each rank removes among the particles it owns (rows [0, n_owned)), dropping its ghost
rows first when it removes any; the run loop then rebuilds the sleeve on every rank where
any rank removed (``Halo.settle``).  The books are this rank's; :meth:`Escape.books` sums
them over the ranks (collective).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from .particles import FLUID
from .walls import AXES, face_names, layers_for


@njit(cache=True)
def flag_escaped(x, kind, mass, n, dim, lo, hi, is_open, leaves, margin, face_of, count,
                 mass_out):
    """face_of[i] = the face fluid particle i (of the first n) left the box through, -1 if
    it has not: face 2d is the low face of axis d, 2d + 1 the high one.  It has left when
    it lies beyond some face f with leaves[f] (all but an open top) by more than
    ``margin``; it is booked on the open face it lies farthest beyond, if any, else on the
    closed face it lies farthest beyond; count[f] and mass_out[f] add it.  Returns the
    number flagged."""
    k = 0
    for i in range(n):
        face_of[i] = -1
        if kind[i] != FLUID:
            continue
        worst = 0.0
        f_open, e_open = -1, 0.0
        f_closed, e_closed = -1, 0.0
        for d in range(dim):
            for side in range(2):
                f = 2 * d + side
                e = lo[d] - x[i, d] if side == 0 else x[i, d] - hi[d]
                if not e > 0.0:
                    continue
                if leaves[f]:
                    worst = max(worst, e)
                if is_open[f]:
                    if e > e_open:
                        f_open, e_open = f, e
                elif e > e_closed:
                    f_closed, e_closed = f, e
        if worst > margin:
            f = f_open if f_open >= 0 else f_closed
            face_of[i] = f
            count[f] += 1
            mass_out[f] += mass[i]
            k += 1
    return k


def escape_margin(spacing: float, h_factor: float = 1.4) -> float:
    """(L + 1) dx, L = ceil(2 h/dx) the wall layers behind a closed face (module docstring)."""
    return (layers_for(h_factor) + 1) * float(spacing)


class Escape:
    """Removes the fluid that left the box [domain_min, domain_max] and books it per face.

    ``open_faces``: the faces without walls (names of ``walls.face_names(dim)``).
    ``margin``: how far beyond a face a particle has left (default ``escape_margin``).
    ``g``: gravity (m/s^2); with g > 0 nothing leaves through an open top (it falls back).
    Call it with the particle set after a step: returns the number removed (this rank's)."""

    def __init__(self, dim, domain_min, domain_max, open_faces=("top",), margin=None, *,
                 spacing=None, h_factor=1.4, g=9.81):
        lo = np.asarray(domain_min, dtype=np.float64).reshape(-1)
        hi = np.asarray(domain_max, dtype=np.float64).reshape(-1)
        if dim not in AXES or lo.shape != (dim,) or hi.shape != (dim,) or np.any(hi <= lo):
            raise ValueError(f"domain_min={domain_min!r}, domain_max={domain_max!r}: need "
                             f"{dim} coordinates each with max > min")
        names = face_names(dim)
        bad = [f for f in open_faces if f not in names]
        if bad:
            raise ValueError(f"open_faces={list(open_faces)!r}: {bad} are not faces; allowed: {names}")
        if margin is None:
            if spacing is None:
                raise ValueError("margin=None needs the spacing (margin = (L + 1) spacing)")
            margin = escape_margin(spacing, h_factor)
        if not (math.isfinite(margin) and margin > 0):
            raise ValueError(f"margin={margin!r} is not allowed: a length > 0 (m)")
        self.dim, self.lo, self.hi, self.margin = int(dim), lo, hi, float(margin)
        self.names = names
        self.is_open = np.array([f in open_faces for f in names], dtype=np.bool_)
        # a splash over an open top falls back: it is taken out only beyond another face
        self.leaves = np.ones(len(names), dtype=np.bool_)
        self.leaves[names.index("top")] = not (self.is_open[names.index("top")] and g > 0)
        self.count = np.zeros(len(names), dtype=np.int64)
        self.mass = np.zeros(len(names))
        self._face_of = np.zeros(0, dtype=np.int32)

    @classmethod
    def of(cls, particles, spacing, h_factor=1.4, g=9.81):
        """The escape of a particle set whose box build_particles recorded
        (``particles.domain``: {"min", "max", "open"}); None where it has none."""
        box = getattr(particles, "domain", None)
        if not box:
            return None
        return cls(particles.dim, box["min"], box["max"], tuple(box.get("open", ("top",))),
                   spacing=spacing, h_factor=h_factor, g=g)

    def __call__(self, P) -> int:
        """Remove this rank's owned fluid particles that left the box; returns how many."""
        no = P.n_owned
        if self._face_of.shape[0] < no:
            self._face_of = np.zeros(max(no, 2 * self._face_of.shape[0], 16), dtype=np.int32)
        k = flag_escaped(P.position, P.kind, P.mass, no, P.dim, self.lo, self.hi, self.is_open,
                         self.leaves, self.margin, self._face_of, self.count, self.mass)
        if k:
            if P.n_owned != P.n:
                # a distributed run's ghosts sit after the owned rows: drop them (the loop
                # rebuilds the sleeve, Halo.settle) so the removal compacts owned rows only
                P.n = no
                P.n_owned = None
            P.remove(self._face_of[:no] >= 0)
        return int(k)

    # books and state -------------------------------------------------------------------
    def books(self, comm=None) -> dict:
        """The removals by face, and summed over the open (``outflow``) and closed
        (``leaked``) faces; with ``comm`` of several ranks summed over them (collective)."""
        count, mass = self.count.astype(np.float64), self.mass.copy()
        if comm is not None and comm.size > 1:
            from .mpi import allreduce_sum
            v = np.asarray(allreduce_sum(np.concatenate([count, mass]), comm))
            count, mass = v[:count.size], v[count.size:]
        count = np.rint(count).astype(np.int64)

        def part(sel):
            return {"particles": int(count[sel].sum()), "mass": float(mass[sel].sum())}

        return {"particles": int(count.sum()), "mass": float(mass.sum()),
                "margin_m": self.margin,
                "outflow": part(self.is_open), "leaked": part(~self.is_open),
                "faces": {name: {"open": bool(self.is_open[f]), "particles": int(count[f]),
                                 "mass": float(mass[f])} for f, name in enumerate(self.names)}}

    def state(self) -> dict:
        return {"count": self.count.copy(), "mass": self.mass.copy(), "margin": self.margin}

    def load_state(self, d: dict) -> None:
        count = np.asarray(d["count"], dtype=np.int64).reshape(-1)
        if count.shape != self.count.shape:
            raise ValueError(f"escape state: {count.size} faces, this box has {self.count.size}")
        self.count[:] = count
        self.mass[:] = np.asarray(d["mass"], dtype=np.float64).reshape(-1)
