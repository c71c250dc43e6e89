"""Gauges on nested grids: each point reads the finest level whose nodes surround it.

``LevelGauges`` has the interface of ``offshore.gauges.Gauges`` (``names``, ``xs``, ``ys``,
``record``, ``times``, ``eta``, ``u``, ``v``); each point is bilinear in its level's nodes
(``offshore.gauges``), the level being ``offshore.nesting.finest_level``'s.  All points are
sampled at the same times (the base grid's steps, when every level is at the same time), so
the series share one time axis.
"""
from __future__ import annotations

import numpy as np

from .gauges import Gauges
from .nesting import finest_level

__all__ = ["LevelGauges"]


class LevelGauges:
    """Gauges ``names`` at (xs, ys) over a ``NestedShallowWater``'s levels."""

    def __init__(self, names, xs, ys, hierarchy, capacity: int = 256):
        self.names = [str(n) for n in names]
        self.xs = np.atleast_1d(np.asarray(xs, float))
        self.ys = np.atleast_1d(np.asarray(ys, float))
        if not (len(self.names) == self.xs.size == self.ys.size):
            raise ValueError(f"names, xs, ys have lengths {len(self.names)}, {self.xs.size}, "
                             f"{self.ys.size}; must be equal")
        self.hierarchy = hierarchy
        self.level = finest_level(hierarchy.levels, self.xs, self.ys)
        self._groups = []
        for k in np.unique(self.level):
            idx = np.flatnonzero(self.level == k)
            g = hierarchy.levels[int(k)].geometry
            self._groups.append((int(k), idx, Gauges([self.names[i] for i in idx],
                                                     self.xs[idx], self.ys[idx], g.x, g.y)))
        self._n = 0
        cap = max(int(capacity), 1)
        self._t = np.empty(cap)
        self._data = np.empty((3, cap, len(self.names)))

    def __len__(self) -> int:
        return len(self.names)

    @property
    def level_names(self) -> list[str]:
        """The level each gauge reads."""
        return [self.hierarchy.levels[int(k)].name for k in self.level]

    def sample(self) -> np.ndarray:
        """(3, ngauges): eta, u, v of each gauge from its level."""
        out = np.empty((3, len(self.names)))
        for k, idx, gauges in self._groups:
            f = self.hierarchy.levels[k].sw.grid.at_node
            out[:, idx] = gauges.sample(f["water_surface__elevation"],
                                        f["surface_water__x_velocity"],
                                        f["surface_water__y_velocity"])
        return out

    def record(self, t: float, *_base_fields) -> None:
        """Append a sample at time t (s); the base fields the driver passes are not needed (each
        gauge reads its own level)."""
        if self._n == self._t.size:
            cap = 2 * self._t.size
            self._t = np.concatenate([self._t, np.empty(cap - self._t.size)])
            grown = np.empty((3, cap, len(self.names)))
            grown[:, : self._n] = self._data[:, : self._n]
            self._data = grown
        self._t[self._n] = t
        self._data[:, self._n] = self.sample()
        self._n += 1

    @property
    def times(self) -> np.ndarray:
        return self._t[: self._n]

    @property
    def eta(self) -> np.ndarray:
        return self._data[0, : self._n]

    @property
    def u(self) -> np.ndarray:
        return self._data[1, : self._n]

    @property
    def v(self) -> np.ndarray:
        return self._data[2, : self._n]
