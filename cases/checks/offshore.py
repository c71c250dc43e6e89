"""Validation runs of the shallow-water solver against exact solutions and conservation laws.

The ``run_*`` functions take the resolution as a parameter (the tests call them on coarse grids);
``ritter()``, ``stoker()``, ``thacker()``, ``solitary_runup()``, ``lake_at_rest()`` run them at the
issue's full resolution and return ``{"name", "error", "tolerance", "passed", "wall_s", ...}``,
the rows ``sojo validate`` prints; ``convergence(scheme, case)`` measures the order.

Errors: ``l1_relative`` = sum |h - h_exact| / sum |h_exact| over the domain's cells (depth).
"""

from __future__ import annotations

import math
import os
import time

import numpy as np

from offshore import analytic
from offshore.bathymetry import make_grid
from offshore.shallow_water import ShallowWater

__all__ = ["reference_path", "run_dam_break", "run_thacker", "run_runup", "run_lake_at_rest", "run_standing_wave",
           "ritter", "stoker", "thacker", "solitary_runup", "lake_at_rest", "convergence", "ALL"]

G = 9.81

import offshore as _offshore  # noqa: E402

# the reference data are the offshore package's own (package data, SOURCES.md beside them)
REFERENCE_DIR = os.path.join(os.path.dirname(os.path.abspath(_offshore.__file__)), "reference")


def reference_path(name: str) -> str:
    """A file of the published reference data this package carries (offshore/reference/,
    package data; SOURCES.md there names each file's source): ``okada1985_checklist.csv``
    (Okada 1985, Table 2), ``stoker_1957.csv`` (Stoker's exact wet-bed dam-break states)."""
    path = os.path.join(REFERENCE_DIR, name)
    if not os.path.exists(path):
        have = ", ".join(sorted(f for f in os.listdir(REFERENCE_DIR) if not f.endswith(".md")))
        raise FileNotFoundError(f"reference data {name!r} not found in {REFERENCE_DIR} "
                                f"(it holds: {have})")
    return path


def _set_state(grid, h, u=None, v=None):
    zeros = np.zeros(grid.number_of_nodes)
    for name, val in (("surface_water__depth", h), ("surface_water__x_velocity", u),
                      ("surface_water__y_velocity", v)):
        grid.add_field(name, np.array(zeros if val is None else val, dtype=float), at="node",
                       clobber=True)


def run_dam_break(case: str = "ritter", dx: float = 0.125, scheme: str = "fv2",
                  t_end: float = 5.0, h_l: float = 1.0, h_r: float = 0.1, **kw) -> dict:
    """Dam break on [-50, 50] m, dam at x = 0, flat bed, walls (no wave reaches them by 5 s).

    The initial depth is the exact cell average (the cell holding the dam is half full).
    """
    if case not in ("ritter", "stoker"):
        raise ValueError(f"case = {case!r}: allowed 'ritter', 'stoker'")
    h_right = 0.0 if case == "ritter" else h_r
    grid = make_grid((-50.0, 50.0, 0.0, dx), dx, {"profile": "flat", "depth": 1.0})
    grid.at_node["topographic__elevation"][:] = 0.0
    x = grid.x_of_node
    frac = np.clip((0.0 - (x - 0.5 * dx)) / dx, 0.0, 1.0)
    _set_state(grid, frac * h_l + (1.0 - frac) * h_right)
    sw = ShallowWater(grid, scheme=scheme, **kw)
    t0 = time.perf_counter()
    steps = sw.run_for(t_end)
    wall = time.perf_counter() - t0
    if case == "ritter":
        h_ex, _ = analytic.ritter(x, t_end, h_l)
    else:
        h_ex, _ = analytic.stoker(x, t_end, h_l, h_right)
    h = grid.at_node["surface_water__depth"]
    return {"error": analytic.l1_relative(h, h_ex), "steps": steps, "wall_s": wall,
            "cells": int(x.size), "dx": dx, "scheme": scheme, "x": x, "h": h.copy(),
            "h_exact": h_ex}


def run_thacker(dx: float = 0.025, scheme: str = "fv2", periods: float = 1.0,
                a: float = 1.0, h0: float = 0.1, sigma: float = 0.5, **kw) -> dict:
    """Thacker's planar oscillation on [-2, 2]^2 (walls, never reached), after ``periods``."""
    grid = make_grid((-2.0, 2.0, -2.0, 2.0), dx, {"profile": "parabolic_bowl", "h0": h0, "a": a})
    x, y = grid.x_of_node, grid.y_of_node
    h, u, v = analytic.thacker_planar(x, y, 0.0, a, h0, sigma)
    _set_state(grid, h, u, v)
    sw = ShallowWater(grid, scheme=scheme, **kw)
    v0 = sw.volume()
    t_end = periods * analytic.thacker_period(a, h0)
    t0 = time.perf_counter()
    steps = sw.run_for(t_end)
    wall = time.perf_counter() - t0
    h_ex, _, _ = analytic.thacker_planar(x, y, t_end, a, h0, sigma)
    hn = grid.at_node["surface_water__depth"]
    vol = hn.sum()
    return {"error": analytic.l1_relative(hn, h_ex), "l1_mean_abs": float(np.abs(hn - h_ex).mean()),
            "mass_error": abs(sw.volume() / v0 - 1.0), "min_depth": float(hn.min()),
            "centroid": (float((hn * x).sum() / vol), float((hn * y).sum() / vol)),
            "steps": steps, "wall_s": wall, "cells": int(x.size), "dx": dx, "scheme": scheme}


def run_runup(dx: float = 0.025, scheme: str = "fv2", H: float = 0.0185, cot_beta: float = 19.85,
              d: float = 1.0, t_end: float = 25.0, wet: float = 1e-3, **kw) -> dict:
    """Solitary wave H/d on a 1:cot_beta plane beach (Synolakis 1987), 1D channel, east open.

    The crest starts half a wavelength, arccosh(sqrt(20))/k, seaward of the beach toe (where the
    wave has fallen to H/20).  The run-up is the highest water level eta = h + z reached by a cell
    deeper than ``wet`` * d (films thinner than 1 mm on a 1 m flume are below what a run-up gauge
    registers, and their reach depends on the grid).
    """
    grid = make_grid((-5.0, 70.0, 0.0, dx), dx,
                     {"profile": "plane_beach", "depth": d, "slope": 1.0 / cot_beta})
    x = grid.x_of_node
    z = grid.at_node["topographic__elevation"]
    k = math.sqrt(3.0 * H / (4.0 * d ** 3))
    x0 = d * cot_beta + math.acosh(math.sqrt(20.0)) / k
    eta, u = analytic.solitary_wave(x, H, d, x0, "west")
    h = np.maximum(eta - z, 0.0)
    _set_state(grid, h, np.where(h > 0, u, 0.0))
    sw = ShallowWater(grid, scheme=scheme, boundaries={"east": "open"}, **kw)
    hf = grid.at_node["surface_water__depth"]
    runup = -math.inf
    t0 = time.perf_counter()
    while sw.time < t_end * (1 - 1e-14):
        sw.run_one_step(min(sw.calc_time_step(), t_end - sw.time))
        w = hf > wet * d
        if w.any():
            runup = max(runup, float((hf[w] + z[w]).max()))
    wall = time.perf_counter() - t0
    exact = analytic.synolakis_runup(H / d, cot_beta) * d
    return {"error": abs(runup / exact - 1.0), "runup": runup, "runup_law": exact,
            "steps": sw.steps, "wall_s": wall, "cells": int(x.size), "dx": dx, "scheme": scheme,
            "nonlinear_faces": sw.nonlinear_face_fraction()}


def rough_bed_with_islands(dx: float = 0.05, seed: int = 1):
    """A grid over [0, 2] x [0, 1.5] with a random bed around -0.5 and a dry Gaussian island."""
    grid = make_grid((0.0, 2.0, 0.0, 1.5), dx, {"profile": "flat", "depth": 1.0})
    rng = np.random.default_rng(seed)
    x, y = grid.x_of_node, grid.y_of_node
    z = (-0.5 + 0.2 * rng.standard_normal(x.size)
         + 0.8 * np.exp(-((x - 1.0) ** 2 + (y - 0.7) ** 2) / 0.05))
    grid.at_node["topographic__elevation"][:] = z
    return grid


def run_lake_at_rest(scheme: str = "fv2", dx: float = 0.05, steps: int = 300, **kw) -> dict:
    """Still water eta = 0 over ``rough_bed_with_islands``: the error is the largest change of
    the water-surface elevation eta = h + z (m) or of the speed (m/s) over all cells after
    ``steps`` (dry cells keep eta = z; round-off films of 1e-27 m on them count as what they are)."""
    grid = rough_bed_with_islands(dx)
    z = grid.at_node["topographic__elevation"]
    _set_state(grid, np.maximum(-z, 0.0))
    eta0 = np.maximum(-z, 0.0) + z
    sw = ShallowWater(grid, scheme=scheme, **kw)
    v0 = sw.volume()
    t0 = time.perf_counter()
    for _ in range(steps):
        sw.run_one_step(sw.calc_time_step())
    wall = time.perf_counter() - t0
    f = grid.at_node
    wet = f["surface_water__depth"] > 1e-12
    err = max(float(np.abs(f["water_surface__elevation"] - eta0).max()),
              float(np.abs(f["surface_water__x_velocity"]).max()),
              float(np.abs(f["surface_water__y_velocity"]).max()))
    return {"error": err, "dry_cells": int((~wet).sum()), "mass_error": abs(sw.volume() / v0 - 1),
            "steps": steps, "wall_s": wall, "cells": int(z.size), "scheme": scheme}


def run_standing_wave(dx: float = 0.05, scheme: str = "linear", A: float = 1e-5,
                      L: float = 10.0, d: float = 1.0, periods: float = 1.125, **kw) -> dict:
    """Linear standing wave eta = A cos(pi x / L) cos(w t), w = pi sqrt(g d)/L, in a closed
    1D basin [0, L] (cell centres at dx/2 ...): L1 relative error of eta after 1.125 periods
    (cos(w t) = 1/sqrt(2): a phase error shows at first order there, not at second as at t = T).
    A/d = 1e-5 keeps the nonlinear schemes' departure from linear theory below the errors."""
    nx = int(round(L / dx))
    grid = make_grid((0.5 * dx, L - 0.5 * dx, 0.0, dx), dx, {"profile": "flat", "depth": d})
    x = grid.x_of_node
    kx = math.pi / L
    _set_state(grid, d + A * np.cos(kx * x))
    sw = ShallowWater(grid, scheme=scheme, **kw)
    w = kx * math.sqrt(G * d)
    t_end = periods * 2.0 * math.pi / w
    t0 = time.perf_counter()
    steps = sw.run_for(t_end)
    wall = time.perf_counter() - t0
    eta = grid.at_node["water_surface__elevation"]
    eta_ex = A * np.cos(kx * x) * math.cos(w * t_end)
    assert eta.size == 2 * nx
    return {"error": analytic.l1_relative(eta, eta_ex), "steps": steps, "wall_s": wall,
            "cells": int(x.size), "dx": dx, "scheme": scheme}


# ---------------------------------------------------------------- full-resolution checks
def _row(name, res, tol, **extra):
    out = {"name": name, "error": float(res["error"]), "tolerance": tol,
           "passed": bool(res["error"] <= tol), "wall_s": float(res["wall_s"])}
    out.update({k: v for k, v in res.items() if isinstance(v, (int, float, str, tuple))
                and k not in out})
    out.update(extra)
    return out


def ritter(dx: float = 0.125) -> dict:
    """Ritter dry dam break, fv2, dx = 0.125 m: L1 relative depth error <= 0.12% (issue 2)."""
    return _row("ritter", run_dam_break("ritter", dx), 1.2e-3)


def stoker(dx: float = 0.125) -> dict:
    """Stoker wet dam break h_r/h_l = 0.1, fv2, dx = 0.125 m: L1 relative <= 0.12% (issue 2)."""
    return _row("stoker", run_dam_break("stoker", dx), 1.2e-3)


def thacker(dx: float = 0.025) -> dict:
    """Thacker planar oscillation, fv2, dx = 0.025, one period.

    The issue's bound 2.1e-4 is compared with the mean absolute depth error over the cells, in
    metres (the SWASHES-style L1 norm); the relative L1 error is reported as ``l1_relative``.
    """
    res = run_thacker(dx)
    row = _row("thacker", dict(res, error=res["l1_mean_abs"]), 2.1e-4,
               l1_relative=res["error"], norm="mean |h - h_exact| over cells (m)")
    row["passed"] = row["passed"] and res["mass_error"] < 1e-12 and res["min_depth"] >= 0.0
    return row


def solitary_runup(dx: float = 0.025) -> dict:
    """Solitary wave H/d = 0.0185 on a 1:19.85 beach: run-up within 2% of Synolakis' law."""
    return _row("solitary_runup", run_runup(dx), 0.02)


def lake_at_rest() -> dict:
    """Lake at rest over a rough bed with a dry island, every scheme: |eta|, |u| <= 1e-12."""
    rows = [run_lake_at_rest(s, dx=0.02, steps=1000) for s in ("fv2", "nonlinear", "linear")]
    worst = max(r["error"] for r in rows)
    return {"name": "lake_at_rest", "error": worst, "tolerance": 1e-12,
            "passed": worst <= 1e-12 and all(r["mass_error"] <= 1e-12 for r in rows),
            "wall_s": sum(r["wall_s"] for r in rows),
            "per_scheme": {r["scheme"]: r["error"] for r in rows}}


def convergence(scheme: str = "fv2", case: str = "ritter", dxs=None) -> dict:
    """Errors at successive resolutions and the measured order log2(e(dx)/e(dx/2)).

    ``case``: "ritter", "stoker" (dam breaks, expect order ~1 in L1: discontinuities),
    "thacker" (fv2/nonlinear), "standing_wave" (any scheme, smooth: expect ~2 for the leapfrogs).
    """
    runners = {
        "ritter": lambda dx: run_dam_break("ritter", dx, scheme),
        "stoker": lambda dx: run_dam_break("stoker", dx, scheme),
        "thacker": lambda dx: run_thacker(dx, scheme),
        "standing_wave": lambda dx: run_standing_wave(dx, scheme),
    }
    if case not in runners:
        raise ValueError(f"case = {case!r}: allowed {sorted(runners)}")
    if dxs is None:
        dxs = {"ritter": (1.0, 0.5, 0.25, 0.125), "stoker": (1.0, 0.5, 0.25, 0.125),
               "thacker": (0.1, 0.05, 0.025), "standing_wave": (0.5, 0.25, 0.125, 0.0625)}[case]
    errors, walls = [], []
    for dx in dxs:
        r = runners[case](dx)
        errors.append(r["error"])
        walls.append(r["wall_s"])
    orders = [math.log(errors[i] / errors[i + 1]) / math.log(dxs[i] / dxs[i + 1])
              for i in range(len(dxs) - 1)]
    return {"name": f"convergence_{case}_{scheme}", "scheme": scheme, "case": case,
            "dx": list(dxs), "errors": errors, "wall_s": walls, "orders": orders,
            "order": orders[-1]}


ALL = {"ritter": ritter, "stoker": stoker, "thacker": thacker, "solitary_runup": solitary_runup,
       "lake_at_rest": lake_at_rest}


def validate_kajiura(n: int = 161, dx: float = 0.25, a: float = 2.0, H: float = 3.0) -> dict:
    """Kajiura filter against the exact Hankel-transform solution and volume conservation.

    uz = exp(-r^2/a^2) over constant depth H has F[uz] = pi a^2 exp(-k^2 a^2/4), so
    eta_0(r) = (a^2/2) int_0^inf k J0(k r) exp(-k^2 a^2/4) / cosh(k H) dk  (quadrature).
    Passes when the error at r = 0, 1, 2, 4 m (``error``) is < 1e-8 (uz peak 1) and the volume
    of an uplift/subsidence pair over a flat bottom is kept to 1e-10 relative.
    """
    from scipy import integrate
    from scipy.special import j0

    x = (np.arange(n) - (n - 1) / 2) * dx
    X, Y = np.meshgrid(x, x)
    uz = np.exp(-(X ** 2 + Y ** 2) / a ** 2)
    from offshore.kajiura import kajiura_filter
    eta = kajiura_filter(uz, H, dx, dx)
    c = n // 2
    err = 0.0
    for r in (0.0, 1.0, 2.0, 4.0):
        i = int(round(r / dx))
        val, _ = integrate.quad(lambda k: k * j0(k * i * dx) * np.exp(-k * k * a * a / 4) / np.cosh(k * H),
                                0.0, 14.0 / a, limit=400, epsabs=1e-14, epsrel=1e-12)
        err = max(err, abs(eta[c, c + i] - 0.5 * a * a * val))
    # volume: a source far (25 H) from the edges, where the kernel's tail is < 1e-16
    xv = (np.arange(201) - 100) * 50.0
    XV, YV = np.meshgrid(xv, xv)
    uv = np.exp(-(XV ** 2 + YV ** 2) / 400.0 ** 2)
    uv = uv - 0.4 * np.roll(uv, 30, axis=1)
    vol = abs(kajiura_filter(uv, 200.0, 50.0, 50.0).sum() - uv.sum()) / np.abs(uv).sum()
    return {"error": float(err), "tolerance": 1e-8, "volume_rel_error": float(vol),
            "note": f"volume kept to {vol:.2g} relative (bound 1e-10)",
            "passed": bool(err < 1e-8 and vol < 1e-10)}


def validate_okada(checklist_path) -> dict:
    """Okada (1985) Table 2 check: every value of the check list to 4 significant digits.

    ``checklist_path``: the CSV (columns case, x, y, d, dip, L, W, component and the nine
    COMPONENTS; '#' lines are comments), e.g. offshore/reference/okada1985_checklist.csv
    (``cases.checks.offshore.reference_path("okada1985_checklist.csv")``).
    A value passes when |got - ref| <= 5e-4 |ref| (or <= 5e-7 where ref = 0).
    Returns {"values", "failures", "max_rel_error", "max_abs_error_at_zeros", "passed"}.
    """
    import csv

    from offshore.okada import COMPONENTS, okada85

    unit = {"strike": (1.0, 0.0, 0.0), "dip": (0.0, 1.0, 0.0), "tensile": (0.0, 0.0, 1.0)}
    with open(checklist_path) as fh:
        rows = list(csv.DictReader(line for line in fh if not line.startswith("#")))
    n = fails = 0
    max_rel = max_zero = 0.0
    for row in rows:
        f = {k: float(row[k]) for k in ("x", "y", "d", "dip", "L", "W")}
        got = okada85(f["x"], f["y"], f["d"], f["dip"], f["L"], f["W"], *unit[row["component"]])
        for c in COMPONENTS:
            ref, val = float(row[c]), float(got[c])
            n += 1
            if ref == 0.0:
                max_zero = max(max_zero, abs(val))
                fails += abs(val) > 5e-7
            else:
                rel = abs(val - ref) / abs(ref)
                max_rel = max(max_rel, rel)
                fails += rel > 5e-4
    return {"values": n, "failures": int(fails), "max_rel_error": max_rel,
            "max_abs_error_at_zeros": max_zero, "passed": n > 0 and fails == 0}


def okada_table() -> dict:
    """Every value of Okada's (1985) check list against offshore.okada.okada85."""
    import csv
    import pathlib
    import time

    from offshore.okada import okada85

    from .nearshore import reference_path

    t0 = time.perf_counter()
    ref = pathlib.Path(reference_path("okada1985_checklist.csv"))
    rows = [r for r in csv.DictReader(line for line in ref.read_text().splitlines()
                                      if not line.startswith("#"))]
    keys = ["ux", "uy", "uz", "dux_dx", "dux_dy", "duy_dx", "duy_dy", "duz_dx", "duz_dy"]
    worst = 0.0
    for r in rows:
        u = {"strike": (1, 0, 0), "dip": (0, 1, 0), "tensile": (0, 0, 1)}[r["component"]]
        got = okada85(float(r["x"]), float(r["y"]), float(r["d"]), float(r["dip"]),
                      float(r["L"]), float(r["W"]), *u)
        for k in keys:
            want = float(r[k])
            have = float(np.asarray(got[k]))
            # 4 significant digits: half a unit in the 4th digit of the published value
            unit = 0.5 * 10 ** (np.floor(np.log10(abs(want))) - 3) if want else 5e-7
            worst = max(worst, abs(have - want) / unit)
    return {"name": "okada", "error": worst, "tolerance": 1.0, "passed": worst <= 1.0,
            "wall_s": time.perf_counter() - t0,
            "note": "error = worst |computed - published| in units of half the 4th digit"}
