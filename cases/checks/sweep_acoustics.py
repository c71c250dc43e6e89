"""What the lagged pressure sweep does to a wall's pressure: EISPH as a slightly compressible
fluid (issue 15, item 4: "the time step rings").

EISPH takes one sweep of eq. (6) per step from p^n, so pressure news travels a fraction of
h per step: over many steps the scheme behaves as a fluid with a finite sound speed c_e ~ h/dt,
not as an incompressible one.  Two consequences a user reads off the walls, each checked
here against a law that does not come from the sweep:

* **Water hammer** (Joukowsky 1898; the quarter-wave column of acoustics).  A column of depth
  H at rest on a closed floor, given a uniform downward speed U, is stopped by the floor.
  Incompressible theory: an impulse rho0 U (H - z) in no time, then hydrostatic pressure.
  A fluid with sound speed c: the floor's pressure jumps by rho0 c U (Joukowsky) and rings
  about the hydrostatic value at the column's quarter-wave frequency f = c / (4 H) (closed
  floor, free surface).  With c taken from the measured period (c = 4 H f), the measured
  jump must equal rho0 c U, and the mean over whole periods must be hydrostatic.  The
  ringing's amplitude grows as dt shrinks (c_e ~ 1/dt): a shorter step makes the water
  stiffer, so the same stop rings harder and faster.  No time-step rule can bring it under a
  share of the plateau; what removes it from a reading is a sensor's bandwidth below
  f = c_e / (4 H) (probes' ``bandwidth_hz``), or a solve of the pressure equation every step.
* **The checkerboard mode** (p_i alternating in sign between neighbouring lattice sites).
  On a lattice with only nearest neighbours the sweep would hand it on with factor -1 forever;
  with the Wendland support of h = 1.4 dx it has the factor sum_j A_ij s_j / sum_j A_ij
  (s_j = +-1 the mode's sign), about -0.3 in 2D and -0.15 in 3D: measured here, it is gone in
  a few steps, and the symmetric gradient (sum_j (p_i + p_j) grad W_ij) does not feel it.

    python benchmarks/sweep_acoustics.py      # the table for several C_p and omega
"""
from __future__ import annotations

import math

import numpy as np

from nearshore.eisph import EISPH, EISPHParams
from nearshore.particles import FLUID, WALL
from nearshore.setup import build_particles


class SolvedEveryStep(EISPH):
    """EISPH with the sweep's fixed point solved on every step (nearshore.ppe, then the
    sweeps that settle its clips), as on a converged start: an incompressible projection
    each step, so no pressure travels at the sweep's finite sound speed. A diagnostic for
    what the sweep's acoustics add to a reading (16x a step's cost on the 2D water hammer,
    20-60x in 3D on Kleefsman's box), not a mode of the method."""

    def _converging(self) -> bool:
        return True


#: ``pressure_solve``'s choices: one sweep a step (the method), or the fixed point every step
PRESSURE_SOLVES = {"sweep": EISPH, "every_step": SolvedEveryStep}


def solver_class(pressure_solve: str):
    if pressure_solve not in PRESSURE_SOLVES:
        raise ValueError(f"pressure_solve={pressure_solve!r} is not allowed: one of "
                         f"{sorted(PRESSURE_SOLVES)}")
    return PRESSURE_SOLVES[pressure_solve]


def _tank(dim, dx, depth, width, pressure_solve="sweep", **prm):
    hi = [width] * (dim - 1) + [1.4 * depth]
    fl = [width] * (dim - 1) + [depth]
    P = build_particles(dim, dx, [0.0] * dim, hi, fluid=[{"min": [0.0] * dim, "max": fl}])
    return P, solver_class(pressure_solve)(P, EISPHParams(dim, dx, **prm))


def period_from_crossings(t, r):
    """Mean period of r(t) from its upward zero crossings (linear interpolation between
    samples), or nan with fewer than two crossings."""
    t, r = np.asarray(t), np.asarray(r)
    k = np.flatnonzero((r[:-1] < 0) & (r[1:] >= 0))
    if k.size < 2:
        return math.nan
    tc = t[k] - r[k] * (t[k + 1] - t[k]) / (r[k + 1] - r[k])
    return float((tc[-1] - tc[0]) / (k.size - 1))


def water_hammer(dim=2, dx=0.02, depth=0.5, width=0.5, speed=0.05, settle=0.3,
                 t_end=1.0, pressure_cfl=None, omega=1.0, pressure_solve="sweep") -> dict:
    """Stop a column of ``depth`` moving down at ``speed`` on its floor (module docstring).

    Returns the floor's excess load pressure series (mean over the floor's first wall layer
    under the water, minus rho0 g depth), the quarter-wave sound speed c = 4 depth f from the
    measured period, Joukowsky's rho0 c U, the first peak of the excess, the mean excess over
    whole periods after the stop, the amplitude of the last period against the first (the
    ringing's damping), and the step's c_e in units of h/dt. ``pressure_solve="every_step"``
    (SolvedEveryStep): the incompressible answer instead, the impulse rho0 U H / dt over the
    stop's one step and then rest (no period: nan)."""
    kw = {"omega": omega}
    if pressure_cfl is not None:
        kw["pressure_cfl"] = pressure_cfl
    P, s = _tank(dim, dx, depth, width, pressure_solve, **kw)
    while s.time < settle:
        s.step()
    n = P.n
    P.velocity[:n][P.kind[:n] == FLUID, -1] -= speed
    x = P.position[:n]
    floor = (P.kind[:n] == WALL) & (np.abs(x[:, -1] + 0.5 * dx) < 1e-9)
    for a in range(dim - 1):
        floor &= (x[:, a] > 0) & (x[:, a] < width)
    ids = np.sort(P.id[:n][floor])
    rho0, g = s.prm.rho0, s.prm.g
    t0, ts, ex = s.time, [], []
    while s.time < t0 + t_end:
        s.step()
        sel = np.isin(P.id[:P.n], ids)
        ts.append(s.time - t0)
        ex.append(float(P.load_pressure[:P.n][sel].mean()) - rho0 * g * depth)
    t, ex = np.array(ts), np.array(ex)
    period = period_from_crossings(t, ex - np.mean(ex))
    out = {"dim": dim, "dx": dx, "depth": depth, "speed": speed, "dt": s.last_dt,
           "pressure_cfl": s.prm.pressure_cfl, "omega": omega, "h": s.h,
           "pressure_solve": pressure_solve, "t": t, "excess": ex,
           "hydrostatic": rho0 * g * depth, "first_peak": float(ex.max())}
    if not math.isfinite(period) or period > t_end:
        return dict(out, period=math.nan)
    c = 4.0 * depth / period
    # whole periods after the first quarter (the jump), for the mean and the damping
    k_first = t <= period
    k_last = t >= t[-1] - period
    whole = (t >= 0.25 * period) & (t < 0.25 * period + period * math.floor((t_end - 0.25 * period) / period))
    return dict(out, period=period, c=c, c_over_h_per_dt=c * s.last_dt / s.h,
                c_over_sqrt_gH=c / math.sqrt(g * depth), joukowsky=rho0 * c * speed,
                first_peak=float(ex[k_first].max()), mean_excess=float(ex[whole].mean()),
                damping_per_run=float(np.ptp(ex[k_last]) / np.ptp(ex[k_first])))


def checkerboard(dim=2, dx=0.02, depth=0.4, width=0.4, amplitude=100.0, settle=0.3, steps=12,
                 omega=1.0) -> dict:
    """Add amplitude * (-1)^(i+j(+k)) to the fluid's pressure of a settled tank and follow the
    mode's amplitude (the fluid's pressure projected on the mode, below the top three layers)
    step by step; returns the amplitudes, the factor of the first step, the largest speed
    with the mode and over the same steps without it, and the speed the same pressure
    difference would give as a smooth gradient (dt amplitude / (rho0 dx))."""
    P, s = _tank(dim, dx, depth, width, omega=omega)
    while s.time < settle:
        s.step()

    def mode(P):
        n = P.n
        f = (P.kind[:n] == FLUID) & (P.position[:n, -1] < depth - 3 * dx)
        sign = (-1.0) ** np.floor(P.position[:n] / dx).astype(np.int64).sum(axis=1)
        return f, sign

    settled = s.state()
    calm = 0.0           # the same steps without the mode: what the tank does by itself
    for _ in range(steps):
        s.step()
        calm = max(calm, s.diagnostics()["max_speed"])
    s.load_state(settled)
    f, sign = mode(P)
    base = float(np.mean(P.pressure[:P.n][f] * sign[f]))
    P.pressure[:P.n][f] += amplitude * sign[f]
    amps, vmax = [], 0.0
    for _ in range(steps):
        s.step()
        f, sign = mode(P)
        amps.append(float(np.mean(P.pressure[:P.n][f] * sign[f])) - base)
        vmax = max(vmax, s.diagnostics()["max_speed"])
    a = np.array(amps)
    return {"dim": dim, "amplitudes": a, "factor": float(a[1] / a[0]),
            "after": float(abs(a[-1]) / amplitude), "max_speed": vmax,
            "max_speed_without": calm,
            # the speed the same amplitude gives as a smooth gradient, amplitude over dx
            "smooth_kick": s.last_dt * amplitude / (s.prm.rho0 * dx)}
