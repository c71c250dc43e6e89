"""`sojo validate`'s table: every row prints whatever its check returns or raises.

The checks themselves are slow (they run in `sojo validate`, not here); the table is fed
synthetic results of each shape the registry's checks return (cases/validate.py CHECKS:
the ``_row`` of cases.checks.offshore, .fem and .coupling, dam_break_3d's tolerance in words, kajiura's
``max_abs_error``, the balancers' per-layout dicts with ``pass``) plus the shapes a broken
check gives (no number, NaN, a string, an exception)."""
import math

import numpy as np
import pytest

from cases import validate

SHAPES = {
    # cases.checks.offshore._row / cases.checks.fem._row / cases.checks.coupling._row
    "row": {"name": "ritter", "error": 0.0009, "tolerance": 0.0012, "passed": True, "wall_s": 3.2},
    "numpy_scalars": {"name": "hydrostatic_2d", "error": np.float64(0.011), "tolerance": 0.02,
                      "passed": np.bool_(True), "wall_s": 9.0},
    # cases.checks.nearshore.dam_break_3d_kleefsman: the tolerance is a time window in words
    "criterion_in_words": {"name": "dam_break_3d_kleefsman", "error": 0.21,
                           "tolerance": "t_fast <= t_impact <= t_slow; 0.3 <= p_peak/(rho0 g H) <= 5",
                           "passed": True, "wall_s": 700.0},
    "no_impact": {"name": "dam_break_3d_kleefsman", "error": math.inf,
                  "tolerance": "t_fast <= t_impact <= t_slow", "passed": False},
    # cases.checks.offshore.validate_kajiura
    "kajiura": {"max_abs_error": 8e-17, "volume_rel_error": 2e-12, "passed": True},
    # cases.checks.balance.validate_static_balance / validate_moving_front
    "balance_static": {"pass": True, "2x2": {"start": 0.4, "time_balancer": 0.03,
                                             "count_balancer": 0.2, "rounds_to_5_percent": 7},
                       "4x1": {"start": 0.5, "time_balancer": 0.04, "count_balancer": 0.3,
                               "rounds_to_5_percent": 9}},
    "balance_moving": {"pass": False, "4x1": {"time_balancer_max": 0.18, "time_balancer_mean": 0.1,
                                              "count_balancer_max": 0.3, "count_balancer_mean": 0.2}},
    # what broken checks give
    "error_is_text": {"name": "x", "error": "impact not seen", "tolerance": 0.1, "passed": True},
    "error_is_none": {"name": "x", "error": None, "tolerance": 0.1, "passed": True},
    "error_is_nan": {"name": "x", "error": float("nan"), "tolerance": 0.1, "passed": True},
    "no_error_key": {"name": "x", "passed": True},
    "not_a_dict": [1, 2, 3],
    "balance_without_keys": {"pass": True, "2x2": {"start": 0.4}},
}

# the rows that carry a number and say they passed: the others must read FAIL
PASSING = {"row", "numpy_scalars", "criterion_in_words", "kajiura", "balance_static"}


@pytest.mark.parametrize("shape", sorted(SHAPES))
def test_every_result_shape_formats_into_one_row(shape):
    row = validate.normalise(SHAPES[shape])
    row["reference"] = "ref"
    line = validate.format_row("some_check", row)
    assert line.startswith("some_check") and "\n" not in line
    assert ("PASS" in line.split()) == (shape in PASSING), line
    if shape not in PASSING and shape not in ("no_impact", "balance_moving"):
        # yields no number: a FAIL that says why
        assert "FAIL:" in row["note"] or "not understood" in row["note"] or "not a result" in row["note"]


def test_the_numbers_in_the_rows_are_the_checks_own():
    line = validate.format_row("ritter", {**validate.normalise(SHAPES["row"]), "reference": ""})
    assert line.split()[1:4] == ["0.0009", "0.0012", "PASS"]
    # kajiura: the spectrum's error against its own pass bound
    k = validate.normalise(SHAPES["kajiura"])
    assert k["error"] == 8e-17 and k["tolerance"] == 1e-8 and k["passed"]
    # balancers: the worst layout's time-balancer imbalance, each layout in the note
    b = validate.normalise(SHAPES["balance_static"])
    assert b["error"] == 0.04 and b["tolerance"] == 0.05 and "2x2 0.03 | 0.2" in b["note"]
    m = validate.normalise(SHAPES["balance_moving"])
    assert m["error"] == 0.18 and m["tolerance"] == 0.15 and not m["passed"]
    w = validate.normalise(SHAPES["criterion_in_words"])
    assert w["tolerance"] is None and "criterion: t_fast <= t_impact" in w["note"]


def boom():
    raise RuntimeError("kernel exploded")


def fine():
    return {"name": "fine", "error": 1e-3, "tolerance": 1e-2, "passed": True}


def words():
    return dict(SHAPES["criterion_in_words"])


def test_a_check_that_raises_fails_its_row_and_the_others_still_run(monkeypatch, capsys):
    here = __name__
    monkeypatch.setitem(validate.CHECKS, "boom", (here, "boom", {}, "nothing"))
    monkeypatch.setitem(validate.CHECKS, "fine", (here, "fine", {}, "something"))
    monkeypatch.setitem(validate.CHECKS, "words", (here, "words", {}, "a window"))
    ok = validate.run_validate(["boom", "words", "fine"])
    out = capsys.readouterr().out.splitlines()
    rows = {line.split()[0]: line for line in out[1:-1]}
    assert not ok and out[-1] == "SOME CHECKS FAILED"
    assert set(rows) == {"boom", "words", "fine"}
    assert "FAIL" in rows["boom"].split() and "raised RuntimeError: kernel exploded" in rows["boom"]
    assert "PASS" in rows["words"].split() and "PASS" in rows["fine"].split()
