"""Quasi-static building loads from SPH wall-force histories, code estimates, loads.nc.

Quasi-static load (the definition sojo uses)
--------------------------------------------
SPH wall forces carry impulsive spikes (slamming at first contact, particle noise) that a
structure answering quasi-statically does not feel. With F(t) the force history on a face
and tau = ``spike_duration`` (s), the quasi-static load is

    F_qs = max_t  M_tau[F](t),     M_tau[F](t) = median{ F(s) : |s - t| <= T_half },

a centred running median over a window of 2 k + 1 samples, k = floor(tau / dt) + 1,
T_half = k dt (so the window spans a little more than 2 tau). A median of 2k + 1 samples
ignores any excursion that covers at most k samples, so every spike shorter than tau
(at most floor(tau/dt) + 1 samples) is removed *exactly*, while constants, steps and
monotone ramps pass unchanged (a moving average or a Butterworth filter would instead
smear a fraction of the spike into the result). Unevenly sampled histories are linearly
resampled at their median dt first. The raw peak max_t F(t) is kept beside it.

Only a full window decides: within T_half of the record's start or end the window would
hold fewer than 2 k + 1 samples (padded with the end value, the last sample is the median
whatever it is: a 9 ms spike in the last 9 ms of a record was returned as the load), so
there M_tau holds the value of the nearest full window, and F_qs is the largest value over
the full windows, t in [t_0 + T_half, t_end - T_half]. ``at_end`` says F_qs is the last
full window's: the filtered force was still rising when the record ended, and the peak may
come later (run longer). A record shorter than one window is one window: M_tau is its
median throughout.

Code estimates (FEMA P-646, 2012, "Guidelines for Design of Structures for Vertical
Evacuation from Tsunamis", section 6.5; the same forms appear in ASCE 7-16 ch. 6)
-----------------------------------------------------------------------------------
    hydrostatic  F_h = 1/2 rho g b h_max^2                (sec. 6.5.1, on a wall of breadth b)
    drag         F_d = 1/2 rho C_d B (h u^2)_max           (sec. 6.5.3, Eq. 6-5; C_d = 2.0)
    impulsive    F_s = 1.5 F_d                             (sec. 6.5.4, Eq. 6-7, bore front)
FEMA takes rho_s = 1100 kg/m^3 (sea water with sediment); sojo defaults to rho = 1000
kg/m^3, the density of its SPH fluid, so that the estimates compare like with like.
"""
from __future__ import annotations

import os

import numpy as np

__all__ = ["quasi_static_load", "fema_p646_estimates", "write_loads", "particle_pressure"]


def quasi_static_load(t, force, spike_duration):
    """Quasi-static load of one force history (see the module docstring for the filter).

    Returns {"quasi_static": max of the filtered history (over full windows), "raw_peak": max
    of the raw one, "filtered": the filtered history on ``t``, "window_s": the median window
    width, "at_end": whether the maximum is the last full window's (still rising),
    "last_full_t": the time of that window's centre}."""
    t = np.asarray(t, dtype=float).ravel()
    f = np.asarray(force, dtype=float).ravel()
    if t.size != f.size or t.size < 2:
        raise ValueError(f"t and force: need the same length >= 2, got {t.size} and {f.size}")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(f))):
        raise ValueError("t, force: must be finite")
    dt_all = np.diff(t)
    if np.any(dt_all <= 0):
        raise ValueError("t: must be strictly increasing")
    tau = float(spike_duration)
    if not (np.isfinite(tau) and tau >= 0):
        raise ValueError(f"spike_duration = {spike_duration!r}: must be >= 0 (s)")
    from scipy.ndimage import median_filter
    dt = float(np.median(dt_all))
    uniform = np.allclose(dt_all, dt, rtol=1e-6, atol=0.0)
    if uniform:
        tu, fu = t, f
    else:
        n = int(np.floor((t[-1] - t[0]) / dt)) + 1
        tu = t[0] + dt * np.arange(n)
        fu = np.interp(tu, t, f)
    k = int(np.floor(tau / dt + 1e-9)) + 1 if tau > 0 else 0
    full = 2 * k + 1 <= fu.size            # a window fits in the record
    if not full:
        filt = np.full_like(fu, np.median(fu))          # one window: the whole record
    elif k > 0:
        filt = median_filter(fu, size=2 * k + 1, mode="nearest")
        # the ends' windows are not full: hold the nearest full window's value
        filt[:k] = filt[k]
        filt[-k:] = filt[-k - 1]
    else:
        filt = fu.copy()
    at_end = bool(k > 0 and full and filt[-k - 1] > filt[: -k - 1].max(initial=-np.inf))
    last_full_t = float(tu[-k - 1] if full else tu[0])
    if not uniform:
        filt = np.interp(t, tu, filt)
    return {"quasi_static": float(filt.max()), "raw_peak": float(f.max()), "filtered": filt,
            "window_s": 2 * k * dt, "at_end": at_end, "last_full_t": last_full_t}


def fema_p646_estimates(h_max, hu2_max, B, rho=1000.0, Cd=2.0, g=9.81):
    """FEMA P-646 (2012) sec. 6.5 / ASCE 7-16 ch. 6 estimates (see the module docstring).

    h_max: maximum inundation depth at the building (m); hu2_max: maximum of the momentum
    flux h u^2 there (m^3/s^2); B: breadth of the building face normal to the flow (m),
    also used as the wall breadth b of the hydrostatic force. Returns forces in N:
    {"hydrostatic": 1/2 rho g B h_max^2, "drag": 1/2 rho Cd B hu2_max, "surge": 1.5 drag}."""
    vals = {"h_max": h_max, "hu2_max": hu2_max, "B": B, "rho": rho, "Cd": Cd, "g": g}
    for k, v in vals.items():
        v = float(v)
        if not np.isfinite(v) or v < 0 or (k in ("B", "rho", "Cd", "g") and v == 0):
            raise ValueError(f"{k} = {v!r}: must be finite and " + (">= 0" if k in ("h_max", "hu2_max") else "> 0"))
    F_h = 0.5 * rho * g * B * h_max ** 2
    F_d = 0.5 * rho * Cd * B * hu2_max
    return {"hydrostatic": float(F_h), "drag": float(F_d), "surge": float(1.5 * F_d)}


def write_loads(path, faces, times, force, pressure, quasi_static, raw_peak, displacement_max,
                von_mises_max, reactions, attrs=None, force_wall=None, force_fluid=None,
                load_at_t_star=None):
    """loads.nc (CF-style, xarray/netCDF4, written to ``path.part`` then renamed).

    faces: face names (string coordinate ``face``, e.g. "B1.west.outer"); times (s);
    force(time, face) N (normal force, positive into the wall); pressure(time, face) Pa
    (face-mean); quasi_static(face), raw_peak(face) N; displacement_max (m) and
    von_mises_max (Pa): scalars or per building; reactions: (3,) N base reaction
    (x, y, z) of the structure, or (building, 3). Optional: force_wall and force_fluid
    (time, face) N, the two face forces of probes.nc beside the one ``force`` holds (the
    attribute ``face_force`` names which); load_at_t_star(face) N, the filtered force the
    FEM was loaded with. NaN response values: a building that got no load."""
    import xarray as xr

    import offshore.output as _cf       # the project's CF attributes (time, history)
    faces = [str(f) for f in faces]
    nt, nf = len(times), len(faces)
    force = np.asarray(force, float).reshape(nt, nf)
    pressure = np.asarray(pressure, float).reshape(nt, nf)
    qs = np.asarray(quasi_static, float).reshape(nf)
    rp = np.asarray(raw_peak, float).reshape(nf)
    reactions = np.atleast_2d(np.asarray(reactions, float))
    if reactions.shape[-1] != 3:
        raise ValueError(f"reactions: expected (3,) or (building, 3), got {reactions.shape}")
    dmax = np.atleast_1d(np.asarray(displacement_max, float))
    vmax = np.atleast_1d(np.asarray(von_mises_max, float))
    nb = reactions.shape[0]
    if dmax.size != nb or vmax.size != nb:
        raise ValueError("displacement_max, von_mises_max, reactions: one value per building")
    ds = xr.Dataset(
        {
            "force": (("time", "face"), force, {"units": "N", "long_name": "normal force on face (positive into the wall)"}),
            "pressure": (("time", "face"), pressure, {"units": "Pa", "long_name": "face-mean wall pressure"}),
            "quasi_static": (("face",), qs, {"units": "N", "long_name": "max of running-median-filtered force"}),
            "raw_peak": (("face",), rp, {"units": "N", "long_name": "max of the raw force history"}),
            "displacement_max": (("building",), dmax, {"units": "m", "long_name": "maximum displacement magnitude"}),
            "von_mises_max": (("building",), vmax, {"units": "Pa", "long_name": "maximum von Mises stress"}),
            "reaction": (("building", "component"), reactions, {"units": "N", "long_name": "base reaction force on the structure"}),
        },
        coords={"time": ("time", np.asarray(times, float), _cf.TIME_ATTRS),
                "face": ("face", np.array(faces, dtype=object), {"long_name": "building face"}),
                "component": ("component", np.array(["x", "y", "z"], dtype=object),
                              {"long_name": "force component"})},
        attrs=_cf.cf_global_attrs("sojo building loads", "sojo nearshore EISPH wall pressures "
                                  "and scikit-fem structural model", attrs),
    )
    extra = {"force_wall": (force_wall, "normal force from the wall particles' pressures, sum p+ A"),
             "force_fluid": (force_fluid, "normal force from the fluid side: its pair forces on "
                             "the face's wall particles")}
    for name, (arr, long_name) in extra.items():
        if arr is not None:
            ds[name] = (("time", "face"), np.asarray(arr, float).reshape(nt, nf),
                        {"units": "N", "long_name": long_name})
    if load_at_t_star is not None:
        ds["load_at_t_star"] = (("face",), np.asarray(load_at_t_star, float).reshape(nf),
                                {"units": "N", "long_name": "filtered face force at the building's "
                                 "t*, the FEM's load on that face (NaN: not loaded)"})
    path = os.fspath(path)
    part = path + ".part"
    ds.to_netcdf(part, engine="netcdf4", encoding={"time": dict(_cf.COORD_ENCODING)})
    os.replace(part, path)
    return path


def particle_pressure(points, pressure, k=4, max_distance=None):
    """Pressure field p(x, y, z) interpolated from SPH wall particles, for ``solve_static``
    and ``face_loads``: inverse-distance weights of the k nearest particles,
        p(x) = sum_i w_i p_i / sum_i w_i,   w_i = 1 / max(|x - x_i|, eps)^2,
    and p = 0 where the nearest particle is farther than ``max_distance`` (a dry face).
    points: (N, 3) particle positions (m); pressure: (N,) Pa."""
    from scipy.spatial import cKDTree
    pts = np.asarray(points, float)
    pr = np.asarray(pressure, float).ravel()
    if pts.ndim != 2 or pts.shape[1] != 3 or pts.shape[0] != pr.size or pr.size == 0:
        raise ValueError(f"points {pts.shape}, pressure {pr.shape}: need (N, 3) and (N,) with N > 0")
    k = int(min(k, pr.size))
    if k < 1:
        raise ValueError(f"k = {k!r}: must be >= 1")
    tree = cKDTree(pts)
    scale = float(np.ptp(pts, axis=0).max()) or 1.0

    def p(x, y, z):
        q = np.stack([np.asarray(x, float), np.asarray(y, float), np.asarray(z, float)], axis=-1)
        shape = q.shape[:-1]
        d, i = tree.query(q.reshape(-1, 3), k=k)
        d, i = d.reshape(-1, k), i.reshape(-1, k)
        w = 1.0 / np.maximum(d, 1e-12 * scale) ** 2
        val = (w * pr[i]).sum(axis=1) / w.sum(axis=1)
        if max_distance is not None:
            val[d[:, 0] > max_distance] = 0.0
        return val.reshape(shape)

    return p
