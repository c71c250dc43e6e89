"""`sojo validate`: the bundled analytic and experimental checks at full resolution, as a table.

Each check is a function elsewhere in the project (next to the solver it checks) that runs
the case and returns ``{"name", "error", "tolerance", "passed", "wall_s", ...}``; this
module only finds them, runs them and prints the table. The same cases run coarser in the
test suite.
"""
from __future__ import annotations

import importlib
import math
import time
import traceback

# name -> (module, function, kwargs, what the error is measured against)
CHECKS = {
    "okada": ("cases.validate", "okada_table", {}, "Okada (1985) Table 2, 4 significant digits"),
    "lake_at_rest": ("cases.checks.offshore", "lake_at_rest", {}, "exact rest state (well-balanced)"),
    "ritter": ("cases.checks.offshore", "ritter", {}, "Ritter (1892) dry dam break, L1 of depth"),
    "stoker": ("cases.checks.offshore", "stoker", {}, "Stoker (1957) wet dam break, L1 of depth"),
    "thacker": ("cases.checks.offshore", "thacker", {}, "Thacker (1981) planar bowl, L1 of depth"),
    "solitary_runup": ("cases.checks.offshore", "solitary_runup", {}, "Synolakis (1987) run-up law"),
    "hydrostatic_2d": ("cases.checks.nearshore", "hydrostatic", {"dim": 2}, "rho0 g (H - z)"),
    "hydrostatic_3d": ("cases.checks.nearshore", "hydrostatic", {"dim": 3}, "rho0 g (H - z)"),
    "released_column": ("cases.checks.nearshore", "released_column_pressure", {},
                        "Laplace pressure of a released column at t = 0+"),
    "dam_break_2d": ("cases.checks.nearshore", "dam_break_2d", {},
                     "Martin & Moyce (1952) front: speed 5 %, every point after one time shift"),
    "dam_break_3d": ("cases.checks.kleefsman", "validate", {},
                     "Kleefsman et al. (2005): onset window, P1 peak 0.5-2.5 rho0 g H"),
    "energy_bounded": ("cases.checks.nearshore", "energy_bounded", {}, "energy never above its start"),
    "cantilever": ("cases.checks.fem", "check_cantilever_uniform", {},
                   "beam theory q L^4 / (8 E I)"),
    "cantilever_hydrostatic": ("cases.checks.fem", "check_cantilever_hydrostatic", {},
                               "beam theory q0 L^4 / (30 E I)"),
    "plate": ("cases.checks.fem", "check_clamped_plate", {"size": 1.0 / 32},
              "Kirchhoff clamped plate 0.00126 q a^4 / D"),
    "equilibrium": ("cases.checks.fem", "check_equilibrium", {},
                    "sum of reactions = applied load"),
    "hydrostatic_wall": ("cases.checks.fem", "check_hydrostatic_wall_reaction", {},
                         "base reaction = 1/2 rho g b h^2"),
    "fem_locking": ("cases.checks.fem", "check_locking", {},
                    "first-order hexahedra lock in bending"),
    "balance_static": ("cases.checks.balance", "validate_static_balance", {},
                       "imbalance max(T)/mean(T) - 1 < 5% in 20 rounds"),
    "balance_moving_front": ("cases.checks.balance", "validate_moving_front", {},
                             "imbalance < 15% on a moving dam-break front"),
    "kajiura": ("cases.checks.offshore", "validate_kajiura", {}, "exact 1/cosh(kH) spectrum, volume"),
    "expanding_walls": ("cases.checks.expanding", "validate_expanding", {},
                        "the same run with every wall built up front; walls made <= 1.5x needed"),
    "steady_inflow": ("cases.checks.coupling", "validate_steady_inflow", {},
                      "prescribed discharge h u through a cross-section, 2%"),
    "withdrawal": ("cases.checks.coupling", "validate_withdrawal", {},
                   "a leading depression empties the buffer, nothing made or left"),
    "inflow_reflection": ("cases.checks.coupling", "validate_reflection", {},
                          "the reflected wave leaves through the characteristic face"),
    "inflow_still_sea": ("cases.checks.coupling", "validate_still_sea", {},
                         "a still sea on a 1:19.85 slope: the face carries nothing"),
    "inflow_restart": ("cases.checks.coupling", "validate_restart", {},
                       "a run split by a restart equals the unbroken run, bit for bit"),
    "coupled_beach_balance": ("cases.checks.coupled_beach", "validate_coupled_beach_balance", {},
                              "volume through the offshore line = volume entered, 2%"),
    "coupled_beach_runup": ("cases.checks.coupled_beach", "validate_coupled_beach_runup", {},
                            "offshore-only run-up, both at >= one particle spacing deep"),
    "nest_lake_at_rest": ("cases.checks.nests", "nest_lake_at_rest", {},
                          "exact rest on 3 nested levels, rough bed, dry islands"),
    "nest_mass": ("cases.checks.nests", "nest_mass", {},
                  "water of the hierarchy conserved, wet/dry fronts crossing nest edges"),
    "nest_interface_wave": ("cases.checks.nests", "nest_interface_wave", {},
                            "reflection; amplitude, phase vs the uniform fine run, 1%"),
    "nest_runup": ("cases.checks.nests", "nest_runup", {},
                   "Synolakis run-up, beach in a nest, vs the uniform fine run, 1%"),
    "coupled_beach_runup_law": ("cases.checks.coupled_beach", "validate_coupled_beach_runup_law",
                                {}, "Synolakis (1987) run-up law: SPH shoreline vs the h -> 0 shoreline"),
}


def okada_table() -> dict:
    """Every value of Okada's (1985) check list against offshore.okada.okada85."""
    import csv
    import pathlib

    import numpy as np

    from offshore.okada import okada85

    t0 = time.perf_counter()
    ref = _reference("okada1985_checklist.csv")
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
    del pathlib
    return {"name": "okada", "error": worst, "tolerance": 1.0, "passed": worst <= 1.0,
            "wall_s": time.perf_counter() - t0,
            "note": "error = worst |computed - published| in units of half the 4th digit"}


def _reference(name: str):
    """A file of the reference data carried in the packages (cases.checks.nearshore.reference_path:
    nearshore/reference, then offshore/reference; SOURCES.md beside each names its source)."""
    import pathlib

    from cases.checks.nearshore import reference_path
    return pathlib.Path(reference_path(name))


def run_one(name: str) -> dict:
    """Run one check; whatever it does (returns any of the shapes below, raises), the result
    is one normalised row: a crashing check is a failed check, reported in the table."""
    mod, fn, kw, ref = CHECKS[name]
    t0 = time.perf_counter()
    try:
        res = getattr(importlib.import_module(mod), fn)(**kw)
    except Exception as err:
        traceback.print_exc()
        res = {"name": name, "error": None, "passed": False,
               "note": f"raised {type(err).__name__}: {err}"}
    row = normalise(res)
    row.setdefault("wall_s", time.perf_counter() - t0)
    row["reference"] = ref
    return row


def _number(v) -> float | None:
    """v as a float when it is a real number (numpy scalars included), else None."""
    import numbers
    if isinstance(v, bool) or not isinstance(v, numbers.Real):
        return None
    return float(v)


def normalise(res) -> dict:
    """Checks written beside their solvers report in a few shapes; give them one, and never
    raise: the row of a check that yields no number is a FAIL that says why.

    Shapes met: ``{"error": float, "tolerance": float, "passed"}`` (most); a ``tolerance`` that
    is a criterion in words (dam_break_3d: a time window); ``"pass"`` for ``"passed"``
    (balancers); no ``error`` but ``max_abs_error`` (kajiura) or one dict per slice-grid
    layout (balancers); an error that is not a number (None, a string, NaN)."""
    import numpy as np
    if not isinstance(res, dict):
        return {"error": None, "tolerance": None, "passed": False,
                "note": f"the check returned {type(res).__name__}, not a result table"}
    res = dict(res)
    notes = [str(res["note"])] if res.get("note") else []
    if "passed" not in res and "pass" in res:
        res["passed"] = bool(res.pop("pass"))
    if "error" not in res:
        try:
            if "max_abs_error" in res:                          # offshore.kajiura
                res["error"], res["tolerance"] = res["max_abs_error"], 1e-8
            else:                                               # balancer checks, per layout
                layouts = {k: v for k, v in res.items() if isinstance(v, dict)}
                moving = any("time_balancer_max" in v for v in layouts.values())
                key = "_max" if moving else ""
                if layouts:
                    res["error"] = max(v[f"time_balancer{key}"] for v in layouts.values())
                    res.setdefault("tolerance", 0.15 if moving else 0.05)
                    notes.append("imbalance per layout, time | count balancer: " + "; ".join(
                        f"{k} {v[f'time_balancer{key}']:.3g} | {v[f'count_balancer{key}']:.3g}"
                        for k, v in layouts.items()))
        except (KeyError, TypeError, ValueError) as err:
            notes.append(f"result not understood ({type(err).__name__}: {err})")
    err, tol = _number(res.get("error")), _number(res.get("tolerance"))
    if tol is None and res.get("tolerance") is not None:
        notes.append(f"criterion: {res['tolerance']}")      # a tolerance in words
    passed = res.get("passed")
    if err is None or math.isnan(err):
        why = ("no error figure" if res.get("error") is None
               else f"error = {res['error']!r} is not a number")
        notes.insert(0, f"FAIL: {why}")
        passed = False
    elif not isinstance(passed, (bool, np.bool_)):
        notes.append(f"passed = {passed!r} is not true/false")
        passed = False
    res.update(error=err, tolerance=tol, passed=bool(passed))
    res["note"] = "; ".join(notes)
    if _number(res.get("wall_s")) is None:
        res.pop("wall_s", None)
    return res


HEADER = f"{'check':24s} {'error':>11s} {'tolerance':>10s} {'result':6s} {'wall_s':>8s}  reference"


def _g(v, spec: str, width: int) -> str:
    return f"{v:{width}{spec}}" if v is not None else f"{'-':>{width}s}"


def format_row(name: str, row: dict) -> str:
    """One line of the table for a normalised row (:func:`normalise`); '-' where no number."""
    return (f"{name:24s} {_g(row.get('error'), '.4g', 11)} {_g(row.get('tolerance'), '.3g', 10)} "
            f"{'PASS' if row.get('passed') else 'FAIL':6s} {_g(row.get('wall_s'), '.1f', 8)}  "
            f"{row.get('reference', '')}" + (f"  [{row['note']}]" if row.get("note") else ""))


def run_validate(names=()) -> bool:
    """Every named check (all by default) runs and prints its row, whatever the others do."""
    from .validation import SceneError, suggest
    names = list(names) or list(CHECKS)
    for n in names:
        if n not in CHECKS:
            raise SceneError(f"unknown check {n!r}{suggest(n, CHECKS)}; have: " + ", ".join(CHECKS))
    print(HEADER)
    ok = True
    for n in names:
        r = run_one(n)
        ok &= r["passed"]
        print(format_row(n, r), flush=True)
    print("all checks passed" if ok else "SOME CHECKS FAILED")
    return ok
