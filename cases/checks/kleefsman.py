"""The 3D dam break on a box (Kleefsman et al. 2005, J. Comput. Phys. 206, 363-393; SPHERIC
test 2): what its pressure sensors and water-height gauges read, and how that moves with the
particle spacing and the time step.

Geometry (nearshore/reference/kleefsman_2005_geometry.md): tank 3.22 x 1 x 1 m, water
x in [1.992, 3.22], z < H = 0.55 m at rest, box (0.6635, 0.2955, 0)-(0.8245, 0.6985, 0.161).
Sensors on the box face towards the water (x = 0.8245), y = 0.471: P1..P4 at z = 0.021,
0.061, 0.101, 0.141.  The measured series are not in this repository, so the check is the
model against itself and against bounds no one here chose:

* arrival: the first water at the box face no earlier than a front at Ritter's 2 sqrt(g H)
  and no later than one at sqrt(g H) (dam-break fronts run at 1.6-2 sqrt(g H); Martin &
  Moyce 1952: dZ/dT = 1.37 with Z = x/a, T = t sqrt(2 g/a), a front at 1.37 sqrt(2 g a));
* the sensor reading: a sensor reads the wall's load pressure (Particles.load_pressure, the
  fluid's pressure at the wall surface) averaged over the face particles within one spacing
  of the sensor point (the sensor's face in the model), and the fluid-side probe
  (nearshore.probes, the interpolated fluid pressure at the point) beside it;
* P1's peak, its impulse over the first 50 ms after the onset, its plateau mean over
  0.5-0.8 s, and the ringing in that plateau: the residual after a cubic trend, its amplitude
  (sqrt(2) x RMS) against the plateau mean and its dominant frequency, and its part above
  RING_CUT_HZ (``ring_above``). That ring is not the lagged sweep's sound speed: with the
  pressure solved every step (``pressure_solve="every_step"``) it stays (26 against 24 % at
  0.055 m), and particle shifting cuts it by a third -- the particles' disorder at the face
  (README, "What rings at Kleefsman's P1");
* the reservoir gauge (x = 2.638, y = 0.5) and gauges between the reservoir and the box:
  the highest fluid particle top within one h in plan (probes' water level).
"""
from __future__ import annotations

import math
import time

import numpy as np

from cases.checks.nearshore import KLEEFSMAN_BOX as BOX
from cases.checks.nearshore import KLEEFSMAN_H as H
from cases.checks.nearshore import KLEEFSMAN_TANK as TANK
from cases.checks.nearshore import KLEEFSMAN_WATER as WATER
from cases.checks.sweep_acoustics import solver_class
from nearshore.eisph import EISPHParams
from nearshore.particles import WALL
from nearshore.probes import Probes
from nearshore.setup import build_particles

SENSORS = {"P1": 0.021, "P2": 0.061, "P3": 0.101, "P4": 0.141}
SENSOR_Y = 0.471
GAUGES = {"H_2.638": 2.638, "H_2.228": 2.228, "H_1.732": 1.732, "H_1.000": 1.000}
GAUGE_Y = 0.5
#: the water level just in front of P1 (x = 0.8245 + 0.03, y = 0.471): the head the
#: plateau's quasi-static pressure is checked against, rho0 g (eta - z_P1)
FRONT_GAUGE = [0.8545, SENSOR_Y]
PLATEAU = (0.5, 0.8)
IMPULSE_WINDOW = 0.05


def _sensor_rows(P, spacing):
    """For each sensor, the box-face wall particles of the layer facing the water within one
    spacing of the sensor point in the face plane."""
    n = P.n
    x = P.position[:n]
    face = (P.kind[:n] == WALL) & (x[:, 0] < BOX["max"][0]) & \
           (x[:, 0] > BOX["max"][0] - spacing) & (x[:, 1] > BOX["min"][1]) & \
           (x[:, 1] < BOX["max"][1]) & (x[:, 2] < BOX["max"][2])
    rows = {}
    for name, z in SENSORS.items():
        d = np.hypot(x[:, 1] - SENSOR_Y, x[:, 2] - z)
        sel = np.flatnonzero(face & (d <= spacing + 1e-9))
        if sel.size == 0:
            sel = np.flatnonzero(face)[[int(np.argmin(d[face]))]]
        rows[name] = sel
    return rows


#: the residual above this frequency is the ring (the sweep's quarter-wave ring and the
#: particles' noise sit at 15-35 Hz at spacings 0.055-0.015); below it, over a 0.3 s window,
#: is the flow's own slow change that a cubic does not follow
RING_CUT_HZ = 10.0


def _plateau_residual(t, p, window):
    """p over window less its cubic trend: (residual, the same resampled on a uniform time
    grid -- dt varies a little --, that grid's step, the mean of p), or None with fewer than
    16 samples."""
    t, p = np.asarray(t), np.asarray(p)
    sel = (t >= window[0]) & (t <= window[1])
    if sel.sum() < 16:
        return None
    tt, pp = t[sel], p[sel]
    res = pp - np.polyval(np.polyfit(tt, pp, 3), tt)
    tu = np.linspace(tt[0], tt[-1], tt.size)
    return res, np.interp(tu, tt, res), tu[1] - tu[0], float(np.mean(pp))


def ring_above(t, p, cut_hz=RING_CUT_HZ, window=PLATEAU):
    """sqrt(2) x RMS of p's residual about a cubic trend over window, its spectrum above
    cut_hz only (uniform resampling, a sharp cut in the discrete Fourier transform)."""
    r = _plateau_residual(t, p, window)
    if r is None:
        return math.nan
    _, ru, step, _ = r
    spec = np.fft.rfft(ru)
    spec[np.fft.rfftfreq(ru.size, step) < cut_hz] = 0.0
    return math.sqrt(2.0) * float(np.sqrt(np.mean(np.fft.irfft(spec, ru.size) ** 2)))


def ringing(t, p, window=PLATEAU):
    """(amplitude, frequency, mean) of p's oscillation about a cubic trend over window."""
    r = _plateau_residual(t, p, window)
    if r is None:
        return math.nan, math.nan, math.nan
    res, ru, step, mean = r
    amp = math.sqrt(2.0) * float(np.sqrt(np.mean(res ** 2)))
    # dominant frequency of the residual
    spec = np.abs(np.fft.rfft(ru * np.hanning(ru.size)))
    k = int(np.argmax(spec[1:])) + 1
    return amp, float(np.fft.rfftfreq(ru.size, step)[k]), mean


def run(spacing=0.055, t_end=0.85, pressure_cfl=None, progress=None, shifting=False,
        pressure_solve="sweep") -> dict:
    """Run the case and return its series and metrics (module docstring). ``shifting``:
    particle shifting (EISPHParams.shifting, Lind et al. 2012); ``pressure_solve``: "sweep"
    (the method) or "every_step" (sweep_acoustics.SolvedEveryStep, a diagnostic)."""
    solver = solver_class(pressure_solve)
    t0 = time.time()
    P = build_particles(3, spacing, *TANK, fluid=[WATER], obstacles=[BOX], hydrostatic=False)
    kw = {"start_pressure": "converged", "shifting": bool(shifting)}
    if pressure_cfl is not None:
        kw["pressure_cfl"] = pressure_cfl
    prm = EISPHParams(3, spacing, **kw)
    s = solver(P, prm)
    specs = [{"name": k, "kind": "pressure", "at": [BOX["max"][0], SENSOR_Y, z]}
             for k, z in SENSORS.items()]
    specs += [{"name": k, "kind": "water_level", "at": [x, GAUGE_Y]} for k, x in GAUGES.items()]
    specs += [{"name": "H_front", "kind": "water_level", "at": FRONT_GAUGE}]
    probes = Probes(specs, P, spacing, s.h)
    # the sensors' wall particles by id: the solver reorders the rows by cell
    ids = {k: np.sort(P.id[r]) for k, r in _sensor_rows(P, spacing).items()}
    names = list(SENSORS)
    ts, load, fluid_side = [], [], []
    while s.time < t_end:
        s.step()
        ts.append(s.time)
        live = P.id[:P.n]
        load.append([float(P.load_pressure[:P.n][np.isin(live, ids[k])].mean()) for k in names])
        probes.sample(P, s.time)
        fluid_side.append(probes.pressure[probes.count - 1, :len(names)].copy())
        if progress:
            progress(s.time)
    t = np.array(ts)
    load = np.array(load)
    fluid_side = np.array(fluid_side)
    levels = probes.water_level[:probes.count, len(names):]
    g = prm.g
    dist = WATER["min"][0] - BOX["max"][0]
    t_fast, t_slow = dist / (2 * math.sqrt(g * H)), dist / math.sqrt(g * H)
    p1 = load[:, 0]
    onset_k = np.flatnonzero(p1 > 0.05 * prm.rho0 * g * H)
    t_on = float(t[onset_k[0]]) if onset_k.size else None
    out = {"name": "dam_break_3d_kleefsman", "spacing": spacing,
           "pressure_cfl": prm.pressure_cfl, "shifting": bool(shifting),
           "pressure_solve": pressure_solve, "n": P.n, "steps": s.step_count,
           "dt_mean": float(t[-1] / s.step_count), "t_fast_2sqrtgH": t_fast,
           "t_slow_sqrtgH": t_slow, "t_onset_P1": t_on,
           "t": t, "load": load, "fluid_side": fluid_side, "levels": levels,
           "sensors": names, "gauges": list(GAUGES)}
    if t_on is not None:
        k = int(np.argmax(p1))
        out["P1_peak"] = float(p1[k])
        out["P1_t_peak"] = float(t[k])
        w = (t >= t_on) & (t <= t_on + IMPULSE_WINDOW)
        dt = np.diff(t, prepend=t[0] - (t[1] - t[0]))
        out["P1_impulse_50ms"] = float(np.sum(p1[w] * dt[w]))
        amp, freq, mean = ringing(t, p1)
        out["P1_plateau"] = mean
        out["P1_ringing"] = amp
        out["P1_ringing_hz"] = freq
        out["P1_ringing_rel"] = amp / mean if mean and mean > 0 else math.nan
        out["P1_ring_above_10hz_rel"] = (ring_above(t, p1) / mean if mean and mean > 0
                                         else math.nan)
        out["P1_fluid_side_peak"] = float(np.nanmax(fluid_side[:, 0]))
        amp_f, freq_f, mean_f = ringing(t, fluid_side[:, 0])
        out["P1_fluid_side_plateau"] = mean_f
        out["P1_fluid_side_ringing_rel"] = amp_f / mean_f if mean_f and mean_f > 0 else math.nan
    front = levels[:, len(GAUGES)]
    sel = (t >= PLATEAU[0]) & (t <= PLATEAU[1]) & np.isfinite(front)
    if sel.any() and "P1_plateau" in out:
        head = prm.rho0 * g * (float(np.mean(front[sel])) - SENSORS["P1"])
        out["P1_head_plateau"] = head
        out["P1_plateau_over_head"] = out["P1_plateau"] / head if head > 0 else math.nan
    for j, gname in enumerate(GAUGES):
        lv = levels[:, j]
        out[f"{gname}_start"] = float(lv[0]) if lv.size else math.nan
        out[f"{gname}_min"] = float(np.nanmin(lv)) if np.isfinite(lv).any() else math.nan
        out[f"{gname}_max"] = float(np.nanmax(lv)) if np.isfinite(lv).any() else math.nan
    out["arrival_ok"] = bool(t_on is not None and t_fast <= t_on <= t_slow)
    # every sensor probe's reading within the range of the particle pressures it
    # interpolates (nearshore.probes clamps its fit; issue 15: the fit read -7.3 kPa at P3)
    c, k = probes.count, len(names)
    pp = probes.pressure[:c, :k]
    lo, hi = probes.pressure_support_min[:c, :k], probes.pressure_support_max[:c, :k]
    wet = np.isfinite(pp) & np.isfinite(lo)
    slack = 1e-9 * prm.rho0 * g * H
    out["probes_within_range"] = bool(np.all((pp[wet] >= lo[wet] - slack) &
                                             (pp[wet] <= hi[wet] + slack)))
    out["probe_samples_wet"] = int(wet.sum())
    out["wall_s"] = time.time() - t0
    return out


def validate(spacing=0.03, t_end=0.85, pressure_cfl=None) -> dict:
    """`sojo validate dam_break_3d`: one run at ``spacing`` as a table row. Passed when the
    P1 onset lies between the 2 sqrt(g H) and sqrt(g H) fronts' arrivals, every sensor probe
    reads within its particles' range, and P1's peak load pressure is within 0.5-2.5 rho0 g H
    (2 rho0 g H is the stagnation pressure of a front at 2 sqrt(g H); SPHERIC test 2 ~1.9).
    ``error`` is that peak in units of rho0 g H; the note carries onset, impulse, plateau,
    ringing and the gauges (benchmarks/kleefsman_study.py runs the spacing and dt study)."""
    r = run(spacing=spacing, t_end=t_end, pressure_cfl=pressure_cfl)
    rgh = 1000.0 * 9.81 * H
    peak = r.get("P1_peak", math.nan) / rgh
    keys = ("t_onset_P1", "P1_peak", "P1_impulse_50ms", "P1_plateau", "P1_ringing_rel",
            "P1_ring_above_10hz_rel",
            "P1_ringing_hz", "P1_plateau_over_head", "H_2.638_start", "H_2.638_min")
    note = ", ".join(f"{k} {r[k]:.4g}" for k in keys if isinstance(r.get(k), float))
    row = {k: v for k, v in r.items() if not isinstance(v, np.ndarray)}
    row.update(error=peak, tolerance=2.5, note=f"spacing {spacing}: {note}",
               passed=bool(r["arrival_ok"] and r["probes_within_range"]
                           and 0.5 <= peak <= 2.5))
    return row
