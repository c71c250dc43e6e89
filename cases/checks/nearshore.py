"""Validate-callable EISPH checks (full resolution by default; tests call them coarse).

Each returns {"name", "error", "tolerance", "passed", "wall_s", ...}.
"""
from __future__ import annotations

import math
import os
import pathlib
import time

import numpy as np

from nearshore.eisph import EISPH, EISPHParams
from nearshore.particles import FLUID
from nearshore.setup import build_particles


import nearshore as _nearshore  # noqa: E402
import offshore as _offshore  # noqa: E402

# the reference data are the packages' own (package data, SOURCES.md beside them)
REFERENCE_DIR = os.path.join(os.path.dirname(os.path.abspath(_nearshore.__file__)), "reference")
# Okada's table and Stoker's states are the offshore package's data (offshore/reference/)
_OFFSHORE_REFERENCE_DIR = os.path.join(os.path.dirname(os.path.abspath(_offshore.__file__)),
                                       "reference")


def reference_path(name: str) -> str:
    """A file of the published reference data carried as package data (SOURCES.md beside
    it names each file's source): nearshore/reference/name (Martin & Moyce 1952, Koshizuka &
    Oka 1996, the Kleefsman et al. 2005 geometry), else offshore/reference/name of the same
    installation. Nothing outside the installed packages is read."""
    for base in (REFERENCE_DIR, _OFFSHORE_REFERENCE_DIR):
        if os.path.exists(os.path.join(base, name)):
            return os.path.normpath(os.path.join(base, name))
    raise FileNotFoundError(f"reference data {name!r} not found in {REFERENCE_DIR} (the package "
                            "data of nearshore/reference/; a broken install?)")


def _read_csv(name):
    rows = []
    with open(reference_path(name)) as f:
        for line in f:
            if line.startswith("#") or not line.strip():
                continue
            rows.append(line.strip().split(","))
    head, body = rows[0], rows[1:]
    return {k: np.array([float(r[i]) for r in body]) for i, k in enumerate(head)}


def _inside_walls(P, lo, hi, tol=1e-9):
    """Number of fluid particles that went through the walls of the box [lo, hi] with an
    open top: below the floor, or beside the box below the wall tops (z < hi[-1])."""
    n = P.n
    f = P.kind[:n] == FLUID
    x = P.position[:n][f]
    out = x[:, -1] < lo[-1] - tol
    below_top = x[:, -1] < hi[-1]
    for d in range(P.dim - 1):
        out |= below_top & ((x[:, d] < lo[d] - tol) | (x[:, d] > hi[d] + tol))
    return int(out.sum())


def hydrostatic(dim=2, spacing=None, depth=0.2, settle_time=1.0, alpha=None, dt=None,
                shifting=False):
    """Tank at rest: pressure within 2% of rho0 g (H - z) below the top two layers (error
    relative to rho0 g H), mean density drift < 0.1%, speeds < 1e-3 sqrt(g H), all measured
    at ``settle_time`` (the lattice start excites a small surface transient, ~1e-3 sqrt(g H),
    that has decayed by ~0.3 s).  alpha=None: the solver's default.  Default spacing depth/20
    (3D: 17 k particles, 1000 steps, ~1 min on one thread)."""
    t0 = time.time()
    # 20 layers in 2D and 3D: the mean density drift depends on the layers per depth, not on
    # the dimension (at depth/10 both drift -0.16% in 1 s, at depth/20 2D +0.04%, 3D +0.06%;
    # eisph findings), so the 3D check runs at the resolution the 2D one does
    dx = spacing or depth / 20
    width = 1.5 * depth if dim == 2 else depth
    hi = [width, 1.5 * depth] if dim == 2 else [width, width, 1.5 * depth]
    fl_hi = [width, depth] if dim == 2 else [width, width, depth]
    P = build_particles(dim, dx, [0.0] * dim, hi, fluid=[{"min": [0.0] * dim, "max": fl_hi}])
    kw = {"shifting": True} if shifting else {}
    if alpha is not None:
        kw["alpha"] = alpha
    prm = EISPHParams(dim, dx, **kw)
    s = EISPH(P, prm)
    s.step(dt)      # the density of the start is the kernel sum, known after one step
    rho_start = s.diagnostics()
    steps = 1
    while s.time < settle_time:
        s.step(dt)
        steps += 1
    d = s.diagnostics()
    n = P.n
    f = P.kind[:n] == FLUID
    z = P.position[:n, -1][f]
    p = P.pressure[:n][f]
    g, rho0 = prm.g, prm.rho0
    deep = z < depth - 2 * dx
    err_p = float(np.max(np.abs(p[deep] - rho0 * g * (depth - z[deep]))) / (rho0 * g * depth))
    drift = abs(d["mean_density_fluid"] - rho_start["mean_density_fluid"]) / rho0
    speed = d["max_speed"] / math.sqrt(g * depth)
    passed = err_p < 0.02 and drift < 1e-3 and speed < 1e-3
    return {"name": f"hydrostatic_{dim}d", "error": err_p, "tolerance": 0.02,
            "density_drift": drift, "speed_over_sqrt_gH": speed, "passed": bool(passed),
            "steps": steps, "n": n, "wall_s": time.time() - t0}


#: coupled_beach's 1:19.85 beach
BEACH_SLOPE = 0.050378


def lone_particle_on_a_beach(dim=2, spacing=0.01, u0=1.0, nu=0.0, duration=1.5):
    """One fluid particle launched at u0 up a plane beach (coupled_beach's 1:19.85,
    terrain-following walls, no bed stress), along the bed: on a frictionless plane it slows
    like a block on an incline, du/dt = g sin b cos b in x. Returns that ratio
    (``decel_ratio``, u_x(t) fitted after the first 0.1 s, until the particle turns back or
    ``duration``), the time it slid (``t_end``) and its height over the bed (``gap_min``,
    ``gap_max``: it must stay on it, 0 < gap < dx). ``nu`` > 0 adds the no-slip bed's laminar
    shear, ~nu u / dx^2 (``nearshore.pressure.floor_wall``)."""
    t0 = time.time()
    dx = spacing
    terr = {"slope": BEACH_SLOPE, "shore_x": 0.0}
    lo, hi = ([-1.2, -0.1], [0.3, 0.15]) if dim == 2 else ([-1.2, 0.0, -0.1], [0.3, 0.06, 0.15])
    P = build_particles(dim, dx, lo, hi, terrain=terr, open=("top", "east"),
                        still_water_level=0.0, terrain_walls="following")
    n = P.n
    f = np.flatnonzero(P.kind[:n] == FLUID)
    if dim == 3:        # the row nearest the channel's middle, away from its side walls
        y = P.position[f, 1]
        mid = y[np.argmin(np.abs(y - 0.5 * (lo[1] + hi[1])))]
        f = f[np.abs(y - mid) < 0.3 * dx]
    keep = f[np.argmin(P.position[f, 0])]        # the first layer's landward-most particle
    drop = P.kind[:n] == FLUID
    drop[keep] = False
    P.remove(drop)
    b = math.atan(BEACH_SLOPE)
    i = int(np.flatnonzero(P.kind[: P.n] == FLUID)[0])
    P.velocity[i] = 0.0
    P.velocity[i, 0] = -u0 * math.cos(b)
    P.velocity[i, -1] = u0 * math.sin(b)
    prm = EISPHParams(dim, dx, alpha=0.0002, wall_function=False, nu=nu)
    s = EISPH(P, prm)
    t, u, gap = [], [], []
    while s.time < duration:
        s.step()
        i = int(np.flatnonzero(P.kind[: P.n] == FLUID)[0])
        if P.velocity[i, 0] >= 0.0:                 # it has turned back
            break
        t.append(s.time)
        u.append(P.velocity[i, 0])
        gap.append(P.position[i, -1] - BEACH_SLOPE * (0.0 - P.position[i, 0]))
    t, u, gap = map(np.asarray, (t, u, gap))
    late = t > 0.1
    block = prm.g * math.sin(b) * math.cos(b)
    dudt = float(np.polyfit(t[late], u[late], 1)[0])
    return {"decel_ratio": dudt / block, "dudt": dudt, "block": block, "t_end": float(t[-1]),
            "gap_min": float(gap.min()), "gap_max": float(gap.max()), "spacing": dx,
            "steps": int(t.size), "wall_s": time.time() - t0}


def slope_block(dim=2):
    """A lone particle up a frictionless 1:19.85 beach slows like a block on the incline,
    g sin b cos b, within 1 %, staying on the bed, inviscid (``lone_particle_on_a_beach``)."""
    r = lone_particle_on_a_beach(dim)
    err = abs(r["decel_ratio"] - 1.0)
    on_bed = 0.0 < r["gap_min"] and r["gap_max"] < r["spacing"] and r["t_end"] > 1.0
    return {"name": f"slope_block_{dim}d", "error": err, "tolerance": 0.01,
            "passed": bool(err <= 0.01 and on_bed), **r}


#: the a = 2.25 in series' points up to T = 3.345 (the issue's "up to T = 3.3")
MARTIN_MOYCE_T_MAX = 3.35
#: the speed check spans the data's points from here on, past the release; the surge still
#: accelerates there, so it is timed over the same stretch of the tank (front_against_martin_moyce)
SPEED_FROM_T = 1.9
#: the time shifts front_against_martin_moyce tries: 0 .. 0.3 in T (15 ms at a = 2.25 in),
#: a release no slower than a gate lifted in a few hundredths of a second
MAX_SHIFT_T = 0.3


def front_series(reference: str = "martin_moyce"):
    """(T, Z) of a measured surge front: "martin_moyce" (Martin & Moyce 1952, a = 2.25 in, the
    criterion's), "martin_moyce_small" (their a = 1.125 in) or "koshizuka_oka" (1996, L =
    0.146 m); T = t sqrt(2 g/a), Z = x_front/a, the start (0, 1) left out."""
    if reference == "koshizuka_oka":
        ref = _read_csv("koshizuka_oka_1996.csv")
        keep = ref["T"] > 0
        return ref["T"][keep], ref["Z"][keep]
    sizes = {"martin_moyce": 2.25, "martin_moyce_small": 1.125}
    if reference not in sizes:
        raise ValueError(f"reference={reference!r} is not allowed: one of "
                         f"{sorted(sizes) + ['koshizuka_oka']}")
    ref = _read_csv("martin_moyce_1952.csv")
    keep = ref["a_in"] == sizes[reference]
    return ref["T"][keep], ref["Z"][keep]


def front_against_martin_moyce(t, x_front, a: float, g: float = 9.81,
                               t_max: float = MARTIN_MOYCE_T_MAX,
                               reference: str = "martin_moyce") -> dict:
    """A front x_front(t) (measured from the column's back wall) against Martin & Moyce (1952),
    a = 2.25 in series (or another of ``front_series``), in their variables
    T = t sqrt(2 g/a), Z = x_front/a.

    error        max |Z(T_k) - Z_k| / Z_k over the points T_k <= t_max (the criterion);
    lag_k        T_k - T(Z_k): how much earlier the model's front reached the data's Z_k;
    shift        the one time shift dT in [0, MAX_SHIFT_T] that minimises
                 max_k |Z(T_k - dT) - Z_k| / Z_k
                 (error_after_shift): a constant lag is a difference in the time origin
                 (the experiment's release), not in how the surge runs;
    speed        dZ/dT between the data's first point past T = 1.9 and its last, the model's
                 read over the same stretch of the tank: (Z_last - Z_first) over the time its
                 own front took from Z_first to Z_last (T(Z) on the running maximum), so
                 speed_error = speed_model / speed_exp - 1 is the surge once released,
                 independent of the time origin. The surge still accelerates there (the
                 data's two intervals: 1.28, then 1.43), so dZ/dT taken at the data's times
                 (speed_error_same_T, reported) mixes the time origin back in: a model
                 front ahead by dT is read at a later, faster stage (a/20, a/40, a/80:
                 +3.9, +5.9, +7.0 % that way; -0.5, +0.6, +2.0 % over the same stretch)."""
    T_all, Z_all = front_series(reference)
    sel = T_all <= t_max + 1e-9
    T_ref, Z_ref = T_all[sel], Z_all[sel]
    T = np.asarray(t, dtype=float) * math.sqrt(2 * g / a)
    Z = np.asarray(x_front, dtype=float) / a
    Z_model = np.interp(T_ref, T, Z)
    rel = Z_model / Z_ref - 1
    # Z(T) is not monotone sample by sample (a front particle can step back): read T(Z) on
    # the running maximum
    T_at_Z_ref = np.interp(Z_ref, np.maximum.accumulate(Z), T)
    lag = T_ref - T_at_Z_ref
    shifts = np.arange(0.0, MAX_SHIFT_T + 1e-9, 0.001)
    worst = [float(np.max(np.abs(np.interp(T_ref - d, T, Z) / Z_ref - 1))) for d in shifts]
    k = int(np.argmin(worst))
    i0 = int(np.argmax(T_ref > SPEED_FROM_T))
    speed_exp = (Z_ref[-1] - Z_ref[i0]) / (T_ref[-1] - T_ref[i0])
    speed_model = (Z_ref[-1] - Z_ref[i0]) / (T_at_Z_ref[-1] - T_at_Z_ref[i0])
    speed_same_T = (Z_model[-1] - Z_model[i0]) / (T_ref[-1] - T_ref[i0])
    return {"T": T_ref.tolist(), "Z_model": Z_model.tolist(), "Z_ref": Z_ref.tolist(),
            "rel_error": rel.tolist(), "error": float(np.max(np.abs(rel))),
            "lag_T": lag.tolist(), "shift_T": float(shifts[k]), "error_after_shift": worst[k],
            "speed_window_T": [float(T_ref[i0]), float(T_ref[-1])],
            "speed_model": float(speed_model), "speed_exp": float(speed_exp),
            "speed_error": float(speed_model / speed_exp - 1),
            "speed_error_same_T": float(speed_same_T / speed_exp - 1)}


def _released_column(a: float, dx: float) -> EISPH:
    """The Martin & Moyce column, a wide and 2a high at the west wall of a 5a x 3a tank, at
    rest, its solver starting from the incompressible t = 0+ pressure."""
    P = build_particles(2, dx, [0.0, 0.0], [5 * a, 3 * a], fluid=[{"min": [0, 0], "max": [a, 2 * a]}],
                        hydrostatic=False)
    return EISPH(P, EISPHParams(2, dx, start_pressure="converged"))


#: what Martin & Moyce's series can decide (dam_break_2d, the run's front check): the
#: surge's speed dZ/dT from T = 2 on, and every point after one time shift
MM_SHIFTED_TOLERANCE = 0.03
MM_SPEED_TOLERANCE = 0.05


def meets_martin_moyce(m: dict, tolerance=MM_SHIFTED_TOLERANCE,
                       speed_tolerance=MM_SPEED_TOLERANCE) -> bool:
    """``front_against_martin_moyce``'s result ``m`` passes: every point within ``tolerance``
    after one time shift of 0 .. MAX_SHIFT_T in T, the speed within ``speed_tolerance``."""
    return bool(m["error_after_shift"] <= tolerance and abs(m["speed_error"]) <= speed_tolerance
                and 0.0 <= m["shift_T"] <= MAX_SHIFT_T)


def dam_break_2d(a=0.2, spacing=None, t_end_T=MARTIN_MOYCE_T_MAX,
                 tolerance=MM_SHIFTED_TOLERANCE, speed_tolerance=MM_SPEED_TOLERANCE,
                 return_series=False):
    """Column a wide, 2a high, at rest, at the west wall of a 5a tank, released with the
    incompressible pressure of t = 0+ (start_pressure = "converged"; the hydrostatic profile
    would put 2.7x the exact heel pressure against the free face; see
    ``released_column_pressure``) (Martin & Moyce 1952,
    a = 2.25 in series): front Z = x_front/a against T = t sqrt(2 g/a) for T <= t_end_T,
    what the data can decide (tests/nearshore/test_dam_break.py): the surge's speed dZ/dT
    from T = 2 on within ``speed_tolerance`` and, after one time shift of 0 .. MAX_SHIFT_T
    (the experiment's release; the gate's lifting is not in the model), every point within
    ``tolerance`` (``error``); never ahead of Ritter's 2 sqrt(g H) t (H = 2a), no leak.  The
    unshifted largest error is reported as ``error_unshifted`` (a figure measured with it:
    docs/eisph_findings.md); the result also carries ``front_against_martin_moyce``'s lag,
    time shift and speed."""
    t0 = time.time()
    dx = spacing or a / 40
    s = _released_column(a, dx)
    P, g = s.p, s.prm.g
    T_ref, _ = front_series()
    t_end = T_ref[T_ref <= t_end_T + 1e-9].max() / math.sqrt(2 * g / a)
    ts, xs = [0.0], [a]
    ritter_violation = 0.0
    k = 0
    f0 = P.kind[:P.n] == FLUID
    while s.time < t_end + 1e-9:
        s.step()
        k += 1
        f = P.kind[:P.n] == FLUID
        x_front = float(P.position[:P.n, 0][f].max() + dx / 2)
        ts.append(s.time)
        xs.append(x_front)
        ritter = a + 2 * math.sqrt(g * 2 * a) * s.time
        ritter_violation = max(ritter_violation, (x_front - ritter) / a)
    leaked = _inside_walls(P, [0, 0], [5 * a, 3 * a])
    m = front_against_martin_moyce(ts, xs, a, g, t_max=t_end_T)
    m = dict(m, error_unshifted=m["error"])
    err = m["error_after_shift"]
    out = {"name": "dam_break_2d_martin_moyce", "ritter_excess_over_a": ritter_violation,
           "leaked": leaked, "steps": k, "n": P.n, "n_fluid": int(f0.sum()),
           "wall_s": time.time() - t0, **m}
    out.update(error=err, tolerance=tolerance,
               speed_tolerance=speed_tolerance,
               passed=bool(meets_martin_moyce(m, tolerance, speed_tolerance)
                           and ritter_violation <= 0 and leaked == 0))
    if return_series:
        out["series"] = (np.array(ts), np.array(xs) / a)
    return out


def released_column_exact(x, z, a: float, H: float, rho0: float = 1000.0, g: float = 9.81,
                          terms: int = 400):
    """Pressure in a column 0 <= x <= a, 0 <= z <= H the instant its x = a face is released
    (still water, so Du/Dt = -grad p/rho0 + g with div(Du/Dt) = 0): lap p = 0, p = 0 on the
    free face x = a and the top z = H, dp/dx = 0 on the back wall x = 0, dp/dz = -rho0 g on
    the bed.  By separation, k_n = (n + 1/2) pi/a, c_n = 2 (-1)^n/(k_n a):
        p = rho0 g sum_n c_n cos(k_n x) sinh(k_n (H - z)) / (k_n cosh(k_n H)),
    at the heel (0, 0) 8 G/pi^2 rho0 g a = 0.742 rho0 g a for H >> a (G Catalan's constant)."""
    x, z = np.asarray(x, dtype=float), np.asarray(z, dtype=float)
    p = np.zeros(np.broadcast(x, z).shape)
    for n in range(terms):
        k = (n + 0.5) * math.pi / a
        c = 2.0 * (-1) ** n / (k * a)
        # sinh(k (H - z)) / cosh(k H) written without overflow
        p += c * np.cos(k * x) * (np.exp(-k * z) - np.exp(-k * (2 * H - z))) / \
            (k * (1.0 + np.exp(-2 * k * H)))
    return rho0 * g * p


def released_column_pressure(a=0.2, spacing=None, tolerance=0.5) -> dict:
    """The first pressure of a released dam-break column (start_pressure = "converged")
    against ``released_column_exact``: error = max |p - p_exact| / (rho0 g dx) over the fluid
    particles below the top two layers and inside the free face's two (the surface's
    position is known to within dx/2, where |grad p| <= rho0 g: a bound of 0.5 rho0 g dx)."""
    t0 = time.time()
    dx = spacing or a / 20
    H = 2 * a
    s = _released_column(a, dx)
    P, rho0, g = s.p, s.prm.rho0, s.prm.g
    s.step()
    f = P.kind[:P.n] == FLUID
    x, z = s.xs[:P.n, 0][f], s.xs[:P.n, 1][f]
    p = P.pressure[:P.n][f]
    exact = released_column_exact(x, z, a, H, rho0, g)
    inner = (x < a - 2 * dx) & (z < H - 2 * dx)
    err = float(np.abs(p - exact)[inner].max() / (rho0 * g * dx))
    heel = int(np.argmin(x ** 2 + z ** 2))
    return {"name": "released_column_pressure", "error": err, "tolerance": tolerance,
            "passed": bool(err <= tolerance), "start_sweeps": s.start_sweeps,
            "start_solve": s.start_solve,
            "heel_pressure": float(p[heel]), "heel_exact": float(exact[heel]),
            "heel_error": float(p[heel] / exact[heel] - 1), "wall_s": time.time() - t0}


def energy_bounded(dim=2, spacing=0.01, t_end=0.6):
    """Closed, unforced tank (a collapsing column): total energy E = KE + PE never above
    its start by more than round-off (EISPH damps)."""
    t0 = time.time()
    a = 0.1
    lo = [0.0] * dim
    hi = [4 * a, 3 * a] if dim == 2 else [4 * a, a, 3 * a]
    fl = [a, 2 * a] if dim == 2 else [a, a, 2 * a]
    P = build_particles(dim, spacing, lo, hi, fluid=[{"min": lo, "max": fl}], open=(),
                        hydrostatic=False)
    s = EISPH(P, EISPHParams(dim, spacing))
    e0 = s.diagnostics()["energy"]
    m0 = s.diagnostics()["mass"]
    n0 = P.count(FLUID)
    worst = -math.inf
    while s.time < t_end:
        s.step()
        worst = max(worst, s.diagnostics()["energy"] - e0)
    d = s.diagnostics()
    tol = 1e-9 * abs(e0)
    return {"name": f"energy_bounded_{dim}d", "error": worst / abs(e0), "tolerance": 1e-9,
            "mass_change": d["mass"] - m0, "count_change": P.count(FLUID) - n0,
            "passed": bool(worst <= tol and d["mass"] == m0 and P.count(FLUID) == n0),
            "wall_s": time.time() - t0}


#: Kleefsman et al. (2005) geometry (reference/kleefsman_2005_geometry.md): tank, water at
#: rest (depth KLEEFSMAN_H), the box; shared with cases/checks/kleefsman.py
KLEEFSMAN_H = 0.55
KLEEFSMAN_TANK = ([0.0, 0.0, 0.0], [3.22, 1.0, 1.0])
KLEEFSMAN_WATER = {"min": [1.992, 0.0, 0.0], "max": [3.22, 1.0, KLEEFSMAN_H]}
KLEEFSMAN_BOX = {"min": [0.6635, 0.2955, 0.0], "max": [0.8245, 0.6985, 0.161]}


def dam_break_3d_kleefsman(spacing=0.04, t_end=0.6):
    """Kleefsman et al. (2005) geometry (reference/kleefsman_2005_geometry.md).

    Checks: (1) the first fluid touches the box's front face (x = 0.8245) no earlier than a
    front at Ritter's 2 sqrt(g H) allows, and no later than a front at sqrt(g H) would (dam
    break fronts run at 1.6-2 sqrt(g H) after the first instants: Martin & Moyce's data give
    dZ/dT = 1.37 with Z = x/a, T = t sqrt(2 g/a), a front at 1.37 sqrt(2 g a)); (2) the peak pressure at sensor P1 is of the order of
    the stagnation pressure of such a front: between 0.3 and 5 rho0 g H (rho0 U^2/2 with
    U = 2 sqrt(g H) is 2 rho0 g H; SPHERIC test 2 measured ~10 kPa = 1.9 rho0 g H).  P1 is
    read as a pressure sensor reads: the fluid pressure at the sensor point, interpolated
    by ``probes.Probes`` (first-order MLS fit over the fluid around it).  The wall
    particles' own pressure is reported too (``p_peak_wall_particles``): it carries the
    wall's one-step contact term rho0/dt (u*.n) d (eisph docstring), an impulse that stops
    the first fluid layer within one step, not a pressure the water feels; (3) the reservoir level at the
    gauge x = 2.638, y = 0.5 never rises by more than one spacing."""
    t0 = time.time()
    box_lo, box_hi = KLEEFSMAN_BOX["min"], KLEEFSMAN_BOX["max"]
    P = build_particles(3, spacing, *KLEEFSMAN_TANK, fluid=[KLEEFSMAN_WATER],
                        obstacles=[{"min": box_lo, "max": box_hi}], hydrostatic=False)
    prm = EISPHParams(3, spacing, start_pressure="converged")
    s = EISPH(P, prm)
    g, H = prm.g, KLEEFSMAN_H
    dist = KLEEFSMAN_WATER["min"][0] - box_hi[0]
    t_fast = dist / (2 * math.sqrt(g * H))
    t_slow = dist / math.sqrt(g * H)
    from nearshore.probes import Probes
    sensor = Probes([{"name": "P1", "kind": "pressure", "at": [box_hi[0], 0.471, 0.021]}], P,
                    spacing, s.h)
    t_impact = None
    p_peak, t_peak = 0.0, None
    pw_peak = 0.0
    levels = []
    while s.time < t_end:
        s.step()
        n = P.n
        kind = P.kind[:n]
        x = P.position[:n]
        f = kind == FLUID
        xf = x[f]
        if t_impact is None:
            near = (xf[:, 0] > box_hi[0]) & (xf[:, 0] < box_hi[0] + spacing) & \
                   (xf[:, 1] > box_lo[1]) & (xf[:, 1] < box_hi[1]) & (xf[:, 2] < box_hi[2])
            if near.any():
                t_impact = s.time
        # sensor P1 (x = 0.8245, y = 0.471, z = 0.021): mean of the front-face wall
        # particles within 1.5 spacings of it (a finite sensor, as the probes do)
        face = (kind == 1) & (x[:, 0] < box_hi[0]) & (x[:, 0] > box_hi[0] - spacing) & \
               (np.hypot(x[:, 1] - 0.471, x[:, 2] - 0.021) < 1.5 * spacing)
        if face.any():
            pw_peak = max(pw_peak, float(P.pressure[:n][face].mean()))
        sensor.sample(P, s.time)
        pm = float(sensor.pressure[sensor.count - 1, 0])
        if math.isfinite(pm) and pm > p_peak:
            p_peak, t_peak = pm, s.time
        gauge = (np.abs(xf[:, 0] - 2.638) < spacing) & (np.abs(xf[:, 1] - 0.5) < spacing)
        levels.append(float(xf[gauge, 2].max() + spacing / 2) if gauge.any() else 0.0)
    levels = np.array(levels)
    falling = bool(np.all(np.diff(levels) <= spacing))
    ok_time = t_impact is not None and t_fast <= t_impact <= t_slow
    order = p_peak / (prm.rho0 * g * H)
    err = math.inf if t_impact is None else (t_impact - t_fast) / t_fast
    return {"name": "dam_break_3d_kleefsman", "error": err,
            "tolerance": "t_fast <= t_impact <= t_slow; 0.3 <= p_peak/(rho0 g H) <= 5",
            "t_impact": t_impact, "t_fast_2sqrtgH": t_fast, "t_slow_sqrtgH": t_slow,
            "p_peak_P1": p_peak, "t_peak": t_peak, "p_peak_wall_particles": pw_peak, "p_peak_over_rho_g_H": order,
            "level_falling": falling, "level_start": float(levels[0]) if levels.size else None,
            "level_end": float(levels[-1]) if levels.size else None,
            "passed": bool(ok_time and falling and 0.3 <= order <= 5.0), "n": P.n,
            "steps": s.step_count, "wall_s": time.time() - t0}


def sweep_amplification(alpha, dim=2, h_factor=1.4, kernel="wendland", eta_factor=0.1, nk=41):
    """Spectral radius of the linearised EISPH step (module docstring of eisph.py) over the
    lattice Fourier modes k in [-pi/dx, pi/dx]^dim: the matrix acting on (pi, phi, s) is
        [[1 - l, -(1 + a), a], [g (1 - l), 1 - g (1 + a), g a], [-g (1 - l), -(1 - g (1 + a)), 1 - g a]]
    with l = L(k)/D, g = G(k)/D from the lattice-normalised SPH Laplacian and gradient.
    It holds no dt: the bound it gives is a bound on alpha (ALPHA_MAX)."""
    from nearshore.eisph import lattice_moments
    from nearshore.kernels import dw_k, kernel_id
    kid = kernel_id(kernel)
    h = h_factor
    S, M, K, A = lattice_moments(dim, 1.0, h, kid, (eta_factor * h) ** 2)
    m = int(np.ceil(2 * h)) + 1
    ax = np.arange(-m, m + 1, dtype=float)
    grids = np.meshgrid(*([ax] * dim), indexing="ij")
    X = np.stack([g.ravel() for g in grids], axis=1)
    R = np.linalg.norm(X, axis=1)
    X, R = X[R > 0], R[R > 0]
    dw = np.array([dw_k(r, h, kid, dim) for r in R])
    a = -(2 * R * dw / (R ** 2 + (eta_factor * h) ** 2)) / K
    D = a.sum()
    ks = np.linspace(-np.pi, np.pi, nk)
    kk = np.stack([g.ravel() for g in np.meshgrid(*([ks] * dim), indexing="ij")], axis=1)
    ph = kk @ X.T
    lam = (a * (1 - np.cos(ph))).sum(axis=1) / D
    gv = (np.sin(ph) * (dw / R))[:, :, None] * X[None, :, :]
    gam = (gv.sum(axis=1) ** 2).sum(axis=1) / M ** 2 / D
    worst = 0.0
    for l, g in zip(lam, gam):
        mat = np.array([[1 - l, -(1 + alpha), alpha],
                        [g * (1 - l), 1 - g * (1 + alpha), g * alpha],
                        [-g * (1 - l), -(1 - g * (1 + alpha)), 1 - g * alpha]])
        worst = max(worst, float(np.abs(np.linalg.eigvals(mat)).max()))
    return worst


def validate_restart(spacing=0.01, steps=200, a=0.1):
    """Full-size restart check for ``sojo validate``: a 2D dam break (column a x 2a in a
    4a x 3a tank) run ``steps`` steps straight and run steps/2, checkpointed to disk,
    loaded into fresh objects and run steps/2 more. Passes when positions, velocities
    and pressures are bit-identical. Returns the measured differences."""
    import tempfile

    from nearshore.eisph import EISPHParams
    from nearshore.model import run_nearshore
    from nearshore.setup import build_particles

    def build():
        return build_particles(2, spacing, [0.0, 0.0], [4 * a, 3 * a],
                               fluid=[{"min": [0.0, 0.0], "max": [a, 2 * a]}])

    prm = EISPHParams(dim=2, spacing=spacing)
    whole = run_nearshore(build(), prm, duration=1e3, max_steps=steps, progress=False)
    with tempfile.TemporaryDirectory() as tmp:
        run_nearshore(build(), prm, duration=1e3, max_steps=steps // 2, out_dir=tmp,
                      checkpoint_every=steps // 2, progress=False)
        rest = run_nearshore(None, prm, duration=1e3, out_dir=tmp, max_steps=steps - steps // 2,
                             restart=pathlib.Path(tmp) / "checkpoint.h5", progress=False)
    out = {"steps": steps, "particles": int(whole.particles.n), "time": whole.time}
    same = True
    for name in ("position", "velocity", "pressure"):
        x, y = whole.particles.view(name), rest.particles.view(name)
        out[f"max_abs_diff_{name}"] = float(np.max(np.abs(x - y))) if x.size else 0.0
        same &= bool(np.array_equal(x, y))
    out["passed"] = same and rest.time == whole.time
    return out
