"""Particle storage: a structure of arrays with capacity growth by doubling.

Every per-particle quantity is its own contiguous array of length ``capacity``; only the
first ``n`` entries are in use.  Adding particles (inflow) doubles the capacity when it
runs out, so the amortised cost is O(1) per particle and nothing is copied per step.

Fields (``Particles.FIELDS``):
    position (cap, dim) float64   m
    velocity (cap, dim) float64   m/s
    pressure (cap,)     float64   Pa
    density  (cap,)     float64   kg/m^3
    mass     (cap,)     float64   kg
    kind     (cap,)     int8      0 fluid, 1 wall, 2 inflow buffer, 3 outflow buffer
    id       (cap,)     int64     unique, never reused (``next_id`` counts up)
    face     (cap,)     int32     index into ``faces`` for wall particles, -1 otherwise
    normal   (cap, dim) float64   unit wall normal pointing into the water (walls), 0 otherwise
    load_pressure (cap,) float64  Pa, walls: the fluid's pressure at the wall surface in front
                                  of the particle, what loads the structure (set by the EISPH
                                  step; pressure.wall_extrapolate); 0 otherwise

Ghosts (distributed runs): the particles a rank owns are [0, n_owned); copies of other
ranks' particles (halo ghosts) are ordinary particles appended after them, [n_owned, n).
``n_owned`` equals ``n`` unless it has been set (then it is min(set value, n)); setting it
to None makes it follow ``n`` again.

``domain``: the box the set was built in, {"min": [...], "max": [...], "open": [...]}
(``nearshore.setup.build_particles`` records it; None for a set built by hand): the run
loop removes the fluid that leaves it (``nearshore.escape``).
"""
from __future__ import annotations

import numpy as np

FLUID, WALL, INFLOW, OUTFLOW = 0, 1, 2, 3

_SPEC = {
    "position": (np.float64, True),
    "velocity": (np.float64, True),
    "pressure": (np.float64, False),
    "density": (np.float64, False),
    "mass": (np.float64, False),
    "kind": (np.int8, False),
    "id": (np.int64, False),
    "face": (np.int32, False),
    "normal": (np.float64, True),
    "load_pressure": (np.float64, False),
}


class Particles:
    """Structure-of-arrays particle set in ``dim`` = 2 (x, z) or 3 (x, y, z) dimensions."""

    FIELDS = tuple(_SPEC)

    def __init__(self, dim: int, capacity: int = 1024, rho0: float = 1000.0):
        if dim not in (2, 3):
            raise ValueError(f"dim={dim!r} is not allowed: use 2 (x-z plane) or 3")
        if capacity < 1:
            raise ValueError(f"capacity={capacity!r} must be >= 1")
        self.dim = int(dim)
        self.rho0 = float(rho0)
        self.n = 0
        self.next_id = 0
        self.capacity = 0
        self.faces: list[dict] = []
        self.domain: dict | None = None
        self._n_owned = None
        for name in self.FIELDS:
            setattr(self, name, self._empty(name, int(capacity)))
        self.capacity = int(capacity)

    @property
    def n_owned(self) -> int:
        """Number of owned particles, indices [0, n_owned); ghosts are [n_owned, n)."""
        return self.n if self._n_owned is None else min(self._n_owned, self.n)

    @n_owned.setter
    def n_owned(self, value) -> None:
        if value is None:
            self._n_owned = None
            return
        v = int(value)
        if not 0 <= v <= self.n:
            raise ValueError(f"n_owned={value!r} is not allowed: 0 <= n_owned <= n = {self.n}")
        self._n_owned = v

    def _empty(self, name, cap):
        dtype, vec = _SPEC[name]
        shape = (cap, self.dim) if vec else (cap,)
        a = np.zeros(shape, dtype=dtype)
        if name == "face":
            a[:] = -1
        return a

    def view(self, name: str) -> np.ndarray:
        """The in-use part ``array[:n]`` of field ``name`` (a view, not a copy)."""
        if name not in _SPEC:
            raise ValueError(f"name={name!r} is not a particle field; allowed: {self.FIELDS}")
        return getattr(self, name)[: self.n]

    def reserve(self, capacity: int) -> None:
        """Grow every array to at least ``capacity`` entries (doubling)."""
        if capacity <= self.capacity:
            return
        new = max(capacity, 2 * self.capacity)
        for name in self.FIELDS:
            a = self._empty(name, new)
            a[: self.n] = getattr(self, name)[: self.n]
            setattr(self, name, a)
        self.capacity = new

    def add(self, position, velocity=0.0, kind=0, mass=None, density=None, pressure=0.0,
            face=-1, normal=0.0) -> slice:
        """Append particles; returns the slice of their indices.  ``mass`` defaults to
        rho0 * spacing^dim only when given by the caller (there is no spacing here), so it
        must be passed for new particles unless all already have one: default is rho0."""
        pos = np.asarray(position, dtype=np.float64)
        if pos.ndim == 1:
            pos = pos.reshape(1, -1)
        if pos.ndim != 2 or pos.shape[1] != self.dim:
            raise ValueError(f"position has shape {pos.shape}; expected (k, {self.dim})")
        if not np.all(np.isfinite(pos)):
            raise ValueError("position contains non-finite values")
        k = pos.shape[0]
        # kind: one value or one per particle (``x in (0, 1, ...)`` is ambiguous for an array)
        if not np.isin(np.asarray(kind), (0, 1, 2, 3)).all():
            raise ValueError(f"kind={kind!r} is not allowed: 0 fluid, 1 wall, 2 inflow, 3 outflow")
        if mass is None:
            raise ValueError("mass=None: pass the particle mass (rho0 * spacing**dim)")
        self.reserve(self.n + k)
        s = slice(self.n, self.n + k)
        self.position[s] = pos
        self.velocity[s] = velocity
        self.kind[s] = kind
        self.mass[s] = mass
        self.density[s] = self.rho0 if density is None else density
        self.pressure[s] = pressure
        self.face[s] = face
        self.normal[s] = normal
        self.id[s] = np.arange(self.next_id, self.next_id + k, dtype=np.int64)
        self.next_id += k
        self.n += k
        return s

    def drop_ghosts(self) -> int:
        """Forget the ghost rows [n_owned, n) (copies of other ranks' particles): what a
        callback does before it adds, removes or re-kinds owned particles, so the change
        lands in the owned range; the halo sees the count change and rebuilds its sleeve
        before the next step. Returns how many rows were dropped (0 on one rank)."""
        dropped = self.n - self.n_owned
        self.n = self.n_owned
        self.n_owned = None
        return dropped

    def compact(self, capacity: int | None = None) -> None:
        """Shrink every array to ``capacity`` entries (default n; never below n, at least 1),
        e.g. after a distributed set-up removed the particles other ranks own: ``remove``
        keeps the capacity, so every rank would keep arrays the size of the whole set."""
        cap = max(self.n, 1, int(self.n if capacity is None else capacity))
        if cap >= self.capacity:
            return
        for name in self.FIELDS:
            setattr(self, name, getattr(self, name)[:cap].copy())
        self.capacity = cap

    def remove(self, mask) -> int:
        """Remove particles where ``mask`` (length n) is True; keeps the order of the rest."""
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != (self.n,):
            raise ValueError(f"mask has shape {mask.shape}; expected ({self.n},)")
        keep = np.flatnonzero(~mask)
        m = keep.size
        for name in self.FIELDS:
            a = getattr(self, name)
            a[:m] = a[keep]
        self.n = m
        return int(mask.sum())

    def reorder(self, perm) -> None:
        """Permute the first len(perm) particles: new[i] = old[perm[i]].  perm has length n,
        or n_owned (a permutation of the owned range only; the ghosts keep their rows)."""
        perm = np.asarray(perm)
        m = perm.shape[0] if perm.ndim == 1 else -1
        if m not in (self.n, self.n_owned):
            raise ValueError(f"perm has shape {perm.shape}; expected ({self.n},) or "
                             f"({self.n_owned},) (owned particles only)")
        for name in self.FIELDS:
            a = getattr(self, name)
            a[:m] = a[perm]

    def count(self, kind: int) -> int:
        return int(np.count_nonzero(self.kind[: self.n] == kind))

    def nbytes_per_particle(self) -> float:
        return sum(getattr(self, f).nbytes for f in self.FIELDS) / max(self.capacity, 1)

    def state(self) -> dict:
        """Copies of the in-use arrays plus ``next_id``, ``dim``, ``rho0``, ``faces`` and
        ``domain``."""
        d = {name: self.view(name).copy() for name in self.FIELDS}
        d["next_id"] = self.next_id
        d["dim"] = self.dim
        d["rho0"] = self.rho0
        d["faces"] = [dict(f) for f in self.faces]
        d["domain"] = copy_domain(self.domain)
        return d

    @classmethod
    def from_state(cls, d: dict) -> "Particles":
        pos = np.asarray(d["position"])
        dim = int(d.get("dim", pos.shape[1]))
        p = cls(dim, capacity=max(1, pos.shape[0]), rho0=float(d.get("rho0", 1000.0)))
        p.n = pos.shape[0]
        for name in cls.FIELDS:
            if name in d:
                getattr(p, name)[: p.n] = d[name]
        p.next_id = int(d["next_id"])
        p.faces = [dict(f) for f in d.get("faces", [])]
        p.domain = copy_domain(d.get("domain"))     # a state saved before it existed: None
        return p


def copy_domain(box):
    """A copy of a ``Particles.domain`` box (plain lists), or None."""
    if not box:
        return None
    return {"min": [float(v) for v in box["min"]], "max": [float(v) for v in box["max"]],
            "open": [str(f) for f in box.get("open", ("top",))]}
