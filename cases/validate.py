"""`sojo validate`: the bundled analytic and experimental checks at full resolution, as a table.

Each check is a function in ``cases.checks`` (one module per stage) that runs the case and
returns the one result of ``cases.checks.result`` (error, tolerance, passed, and its own
figures); this module lists them (``CHECKS``), runs them and prints the table. The same
cases run coarser in the test suite.
"""
from __future__ import annotations

import time
import traceback
from dataclasses import dataclass, field, replace
from typing import Callable

from cases.checks import (balance, coupled_beach, coupling, expanding, fem, kleefsman, nearshore,
                          nests, offshore)
from cases.checks.result import CheckResult


@dataclass(frozen=True)
class Check:
    """A registered check: the function, its arguments, and what its error is measured
    against (the table's reference column)."""
    run: Callable[..., dict]
    reference: str
    kwargs: dict = field(default_factory=dict)


CHECKS = {
    "okada": Check(offshore.okada_table, "Okada (1985) Table 2, 4 significant digits"),
    "lake_at_rest": Check(offshore.lake_at_rest, "exact rest state (well-balanced)"),
    "ritter": Check(offshore.ritter, "Ritter (1892) dry dam break, L1 of depth"),
    "stoker": Check(offshore.stoker, "Stoker (1957) wet dam break, L1 of depth"),
    "thacker": Check(offshore.thacker, "Thacker (1981) planar bowl, L1 of depth"),
    "solitary_runup": Check(offshore.solitary_runup, "Synolakis (1987) run-up law"),
    "hydrostatic_2d": Check(nearshore.hydrostatic, "rho0 g (H - z)", {"dim": 2}),
    "hydrostatic_3d": Check(nearshore.hydrostatic, "rho0 g (H - z)", {"dim": 3}),
    "released_column": Check(nearshore.released_column_pressure,
                             "Laplace pressure of a released column at t = 0+"),
    "dam_break_2d": Check(nearshore.dam_break_2d, "Martin & Moyce (1952) front: speed 5 %, "
                          "every point after one time shift"),
    "dam_break_3d": Check(kleefsman.validate, "Kleefsman et al. (2005): onset window, P1 peak "
                          "0.5-2.5 rho0 g H"),
    "energy_bounded": Check(nearshore.energy_bounded, "energy never above its start"),
    "slope_block_2d": Check(nearshore.slope_block, "a frictionless block on the incline: "
                            "du/dt = g sin b cos b, 1 %", {"dim": 2}),
    "slope_block_3d": Check(nearshore.slope_block, "a frictionless block on the incline: "
                            "du/dt = g sin b cos b, 1 %", {"dim": 3}),
    "cantilever": Check(fem.check_cantilever_uniform, "beam theory q L^4 / (8 E I)"),
    "cantilever_hydrostatic": Check(fem.check_cantilever_hydrostatic,
                                    "beam theory q0 L^4 / (30 E I)"),
    "plate": Check(fem.check_clamped_plate, "Kirchhoff clamped plate 0.00126 q a^4 / D",
                   {"size": 1.0 / 32}),
    "equilibrium": Check(fem.check_equilibrium, "sum of reactions = applied load"),
    "hydrostatic_wall": Check(fem.check_hydrostatic_wall_reaction,
                              "base reaction = 1/2 rho g b h^2"),
    "fem_locking": Check(fem.check_locking, "first-order hexahedra lock in bending"),
    "balance_static": Check(balance.validate_static_balance,
                            "imbalance max(T)/mean(T) - 1 < 5% in 20 rounds"),
    "balance_moving_front": Check(balance.validate_moving_front,
                                  "imbalance < 15% on a moving dam-break front"),
    "kajiura": Check(offshore.validate_kajiura, "exact 1/cosh(kH) spectrum, volume"),
    "expanding_walls": Check(expanding.validate_expanding, "the same run with every wall "
                             "built up front; walls made <= 1.5x needed"),
    "steady_inflow": Check(coupling.validate_steady_inflow,
                           "prescribed discharge h u through a cross-section, 2%"),
    "withdrawal": Check(coupling.validate_withdrawal,
                        "a leading depression empties the buffer, nothing made or left"),
    "inflow_reflection": Check(coupling.validate_reflection,
                               "the reflected wave leaves through the characteristic face"),
    "inflow_still_sea": Check(coupling.validate_still_sea,
                              "a still sea on a 1:19.85 slope: the face carries nothing"),
    "inflow_restart": Check(coupling.validate_restart,
                            "a run split by a restart equals the unbroken run, bit for bit"),
    "coupled_beach_balance": Check(coupled_beach.validate_coupled_beach_balance,
                                   "volume through the offshore line = volume entered, 2%"),
    "coupled_beach_runup": Check(coupled_beach.validate_coupled_beach_runup,
                                 "offshore-only run-up, both at >= one particle spacing deep"),
    "nest_lake_at_rest": Check(nests.nest_lake_at_rest,
                               "exact rest on 3 nested levels, rough bed, dry islands"),
    "nest_mass": Check(nests.nest_mass, "water of the hierarchy conserved, wet/dry fronts "
                       "crossing nest edges"),
    "nest_interface_wave": Check(nests.nest_interface_wave,
                                 "reflection; amplitude, phase vs the uniform fine run, 1%"),
    "nest_runup": Check(nests.nest_runup,
                        "Synolakis run-up, beach in a nest, vs the uniform fine run, 1%"),
    "coupled_beach_runup_law": Check(coupled_beach.validate_coupled_beach_runup_law,
                                     "Synolakis (1987) run-up law: SPH shoreline vs the h -> 0 "
                                     "shoreline"),
}


def run_one(name: str) -> CheckResult:
    """Run one check; whatever it does (returns, raises), the result is one row: a crashing
    check is a failed check, reported in the table."""
    check = CHECKS[name]
    t0 = time.perf_counter()
    try:
        row = CheckResult.of(check.run(**check.kwargs))
    except Exception as err:
        traceback.print_exc()
        row = CheckResult(None, None, False, f"raised {type(err).__name__}: {err}")
    if row.wall_s is None:
        row = replace(row, wall_s=time.perf_counter() - t0)
    return row


HEADER = f"{'check':24s} {'error':>11s} {'tolerance':>10s} {'result':6s} {'wall_s':>8s}  reference"


def _g(v, spec: str, width: int) -> str:
    return f"{v:{width}{spec}}" if v is not None else f"{'-':>{width}s}"


def format_row(name: str, row: CheckResult, reference: str = "") -> str:
    """One line of the table; '-' where no number."""
    return (f"{name:24s} {_g(row.error, '.4g', 11)} {_g(row.tolerance, '.3g', 10)} "
            f"{'PASS' if row.passed else 'FAIL':6s} {_g(row.wall_s, '.1f', 8)}  "
            f"{reference}" + (f"  [{row.note}]" if row.note else ""))


def list_checks() -> str:
    """Each check's name and reference, one a line (``sojo validate --list``)."""
    return "\n".join(f"{name:24s} {c.reference}" for name, c in CHECKS.items())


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
        ok &= r.passed
        print(format_row(n, r, CHECKS[n].reference), flush=True)
    print("all checks passed" if ok else "SOME CHECKS FAILED")
    return ok
