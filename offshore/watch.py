"""What the run loop watches after every step, as numba code over the node fields:

    finite(h, u, v, eta)                               (else: the first bad node and quantity)
    eta_max(x)      = max_t eta   at wet nodes (h > h_dry), NaN where never wet,
    arrival_time(x) = first t with |eta| > threshold at a wet node, NaN if never,
    max_depth(x)    = max_t h = eta_max - z,   max_speed(x) = max_t |(u, v)|  (when asked),
    runup           = max_t max {eta : h > runup_depth}                      (when asked).

``watch_cell`` is the update of one node; ``scan`` runs it over fields already written (one
parallel pass by rows, the generic route of ``offshore.driver``), and a scheme whose last sweep
writes the fields can call it in that sweep (``leapfrog.linear_continuity``), where the values
are in registers: the linear step is memory-bound, and a pass of its own cost ~70 % of it.

The update is written for speed: maxima as max() (eta_max starts at -inf and reads NaN where
never wet), max_depth not kept but read off eta_max (the bed is fixed during a run: a source's
dz is applied before it; a node never wetter than h_dry reads 0), the speed kept squared
(max_speed2, float32, the type inundation.nc holds; its root is taken when read), finiteness as one
test of the row's running sum h + u + v + eta (a NaN or an inf anywhere makes it non-finite;
only then is the row searched for the first bad node), the arrival array read only where
|eta| exceeds the threshold.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

QUANTITIES = 4      # h, u, v, eta: a bad node is reported as 4 * node + quantity

#: the ``mon`` arrays (eta_max, arrival, max_speed2, bad_rows, runup_rows, par) of a step that
#: watches nothing (a solver stepped outside the run loop)
OFF = (np.zeros(0), np.zeros(0), np.zeros(0, np.float32), np.zeros(0, np.int64), np.zeros(0),
       np.zeros(4))


@njit(inline="always", cache=True)
def watch_cell(eta_max, arrival, max_speed2, par, k, hh, e, uu, vv, acc, ru):
    """Watch node k (h = hh, eta = e, u = uu, v = vv) at the time ``par[0]``; returns the row's
    running (acc, ru): acc the sum of its values (finite while they are), ru its highest eta
    where h > runup_depth.  par = (t, threshold, h_dry, runup_depth).  (The arrays come one
    by one: taken out of a tuple inside a parfor, numba 0.68 lost the stores into one of them;
    tests/offshore/test_output.py catches it.)"""
    wet = hh > par[2]
    eta_max[k] = max(eta_max[k], e if wet else -np.inf)
    if wet and abs(e) > par[1] and math.isnan(arrival[k]):
        arrival[k] = par[0]
    ru = max(ru, e if hh > par[3] else -np.inf)
    if max_speed2.size > 0:
        # compared in float32: against a float64 value (numba's mixed-type max) the
        # linear hump's watched step took 1.31-1.36x its bare step, now 1.28-1.30x
        # (benchmarks/watch_cost.py); rounding is monotone, so the float32 max of the
        # rounded speeds is the rounded max: the same values
        max_speed2[k] = max(max_speed2[k], np.float32(uu * uu + vv * vv))
    return acc + (hh + uu + vv + e), ru


@njit(cache=True)
def first_bad(h, u, v, eta, k0, k1):
    """4 * node + quantity of the first non-finite value among nodes k0 .. k1 - 1, or -1."""
    for k in range(k0, k1):
        for q, a in enumerate((h[k], u[k], v[k], eta[k])):
            if not math.isfinite(a):
                return QUANTITIES * k + q
    return -1


@njit(parallel=True, cache=True)
def scan(eta_max, arrival, max_speed2, bad_rows, runup_rows, par, h, u, v, eta, nx):
    """``watch_cell`` over every node of fields already written (flat, row-major, rows of nx),
    one row per task; each row's first bad node (or -1) and run-up into ``bad_rows``,
    ``runup_rows``."""
    ny = h.size // nx
    for j in prange(ny):
        acc = 0.0
        ru = -np.inf
        for k in range(j * nx, (j + 1) * nx):
            acc, ru = watch_cell(eta_max, arrival, max_speed2, par, k, h[k], eta[k], u[k], v[k],
                                 acc, ru)
        bad_rows[j] = -1 if math.isfinite(acc) else first_bad(h, u, v, eta, j * nx, (j + 1) * nx)
        runup_rows[j] = ru


class Watch:
    """The arrays a run keeps for one grid of ny x nx nodes (see the module docstring); ``mon``
    is them in the order the kernels take them."""

    def __init__(self, ny, nx, maxima=False, runup_depth=None, h_dry=1e-6, z=None):
        n = ny * nx
        if maxima and z is None:
            raise ValueError("Watch(maxima=True) needs the bed z: max_depth is eta_max - z")
        self.nx = nx
        self.z = None if z is None else np.asarray(z, float).ravel()
        self._eta_max = np.full(n, -np.inf)
        self.arrival = np.full(n, np.nan)
        self.max_speed2 = np.zeros(n if maxima else 0, np.float32)
        self.runup_depth = math.inf if runup_depth is None else float(runup_depth)
        self.runup = -math.inf
        self._par = np.array([0.0, 1e-3, h_dry, self.runup_depth])
        self.mon = (self._eta_max, self.arrival, self.max_speed2,
                    np.full(ny, -1, np.int64), np.full(ny, -np.inf), self._par)

    @property
    def eta_max(self) -> np.ndarray:
        """max_t eta at wet nodes, NaN where never wet (a copy)."""
        return np.where(np.isneginf(self._eta_max), np.nan, self._eta_max)

    @property
    def max_depth(self) -> np.ndarray:
        """max_t h = eta_max - z where ever wet, 0 elsewhere, float32."""
        e = self._eta_max
        return np.where(np.isneginf(e), 0.0, np.maximum(e - self.z, 0.0)).astype(np.float32)

    @property
    def max_speed(self) -> np.ndarray:
        """max_t sqrt(u^2 + v^2), float32."""
        return np.sqrt(self.max_speed2)

    def at(self, t, threshold):
        """The time and arrival threshold the next watch books."""
        self._par[0], self._par[1] = t, threshold

    def scan(self, fields, t, threshold):
        """Watch fields (h, u, v, eta) already written, at time t; see ``booked``."""
        self.at(t, threshold)
        h, u, v, eta = fields
        scan(*self.mon, h, u, v, eta, self.nx)
        return self.booked(fields)

    def booked(self, fields):
        """After a watch: None, or (node, quantity index, value) of the first non-finite value
        in row-major order; the run-up is taken up only from a good state."""
        bad, ru = self.mon[3], self.mon[4]
        if bad.max() >= 0:
            node, qi = divmod(int(bad[bad >= 0].min()), QUANTITIES)
            return node, qi, fields[qi][node]
        if self.runup_depth < math.inf:
            self.runup = max(self.runup, float(ru.max()))
        return None
