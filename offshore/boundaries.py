"""The four sides of a ``ShallowWater`` grid: what each is (``"wall"``, ``"open"``, ``"series"``)
and, for the ``"series"`` sides, the prescribed (h, u, v) along them at a time t, in the arrays
the schemes' boundary kernels read (``offshore.fv``, ``offshore.leapfrog``)."""
from __future__ import annotations

from collections.abc import Callable, Mapping

import numpy as np

__all__ = ["Boundaries", "BOUNDARY_KINDS", "SIDES"]

BOUNDARY_KINDS = ("wall", "open", "series")
SIDES = ("west", "east", "south", "north")


class Boundaries:
    """The sides of a (ny, nx) grid.

    ``sides``: side -> kind (every side; those left out of ``boundaries`` are walls);
    ``kinds``: the kinds as indices into ``BOUNDARY_KINDS``, int64 in ``SIDES`` order (the
    kernels' codes; ``offshore.nesting`` turns a nest's sides into ``fv.NEST`` in place);
    ``h``, ``u``, ``v``: (4, max(nx, ny)) prescribed values, row k along side ``SIDES[k]``
    (its first ny values west and east, nx south and north), set by ``fill(t)``.
    """

    def __init__(self, ny: int, nx: int, boundaries: Mapping[str, str] | None = None,
                 boundary_series: Mapping[str, Callable] | None = None):
        boundaries = dict(boundaries or {})
        for side, kind in boundaries.items():
            if side not in SIDES:
                raise ValueError(f"boundaries.{side}: unknown side; allowed: {list(SIDES)}")
            if kind not in BOUNDARY_KINDS:
                raise ValueError(f"boundaries.{side} = {kind!r}: unknown boundary kind; "
                                 f"allowed: {list(BOUNDARY_KINDS)}")
        self.sides = {s: boundaries.get(s, "wall") for s in SIDES}
        self.kinds = np.array([BOUNDARY_KINDS.index(self.sides[s]) for s in SIDES],
                              dtype=np.int64)
        series = dict(boundary_series or {})
        for side in series:
            if side not in SIDES:
                raise ValueError(f"boundary_series.{side}: unknown side; allowed: {list(SIDES)}")
        for side in SIDES:
            if self.sides[side] == "series" and not callable(series.get(side)):
                raise ValueError(f"boundaries.{side} = 'series': boundary_series[{side!r}] must "
                                 "be a callable t -> (h, u, v)")
        self._series = series
        self._ny, self._nx = ny, nx
        nmax = max(nx, ny)
        self.h = np.zeros((4, nmax))
        self.u = np.zeros((4, nmax))
        self.v = np.zeros((4, nmax))

    def fill(self, t: float) -> None:
        """Put each ``"series"`` side's (h, u, v) at time t into ``h``, ``u``, ``v``."""
        for k, side in enumerate(SIDES):
            if self.sides[side] != "series":
                continue
            n = self._ny if k < 2 else self._nx
            h, u, v = self._series[side](t)
            for arr, val, nm in ((self.h, h, "h"), (self.u, u, "u"), (self.v, v, "v")):
                val = np.broadcast_to(np.asarray(val, dtype=np.float64), (n,))
                if not np.all(np.isfinite(val)):
                    raise ValueError(f"boundary_series[{side!r}]({t}): {nm} has NaN/inf")
                arr[k, :n] = val
