"""`sojo validate`'s table: every row prints what its check returns, or why it failed.

The checks themselves are slow (they run in `sojo validate`, not here); the table is fed
synthetic results: the one shape every registered check returns (cases.checks.result) with
plain and numpy numbers and with a criterion in words, and the shapes a broken check gives
(no number, NaN, a string, a tolerance that is not a number, not a dict, an exception)."""
import inspect

import numpy as np
import pytest

from cases import validate
from cases.checks.result import CheckResult

SHAPES = {
    "row": {"name": "ritter", "error": 0.0009, "tolerance": 0.0012, "passed": True, "wall_s": 3.2},
    "numpy_scalars": {"name": "hydrostatic_2d", "error": np.float64(0.011), "tolerance": 0.02,
                      "passed": np.bool_(True), "wall_s": 9.0},
    "criterion_in_words": {"error": 0.21, "tolerance": None, "passed": True,
                           "criterion": "t_fast <= t_impact <= t_slow"},
    "failed_check": {"error": 0.18, "tolerance": 0.15, "passed": False, "note": "4x1 0.18 | 0.3"},
    # what broken checks give
    "error_is_text": {"name": "x", "error": "impact not seen", "tolerance": 0.1, "passed": True},
    "error_is_none": {"name": "x", "error": None, "tolerance": 0.1, "passed": True},
    "error_is_nan": {"name": "x", "error": float("nan"), "tolerance": 0.1, "passed": True},
    "no_error_key": {"name": "x", "passed": True},
    "passed_is_text": {"error": 0.01, "tolerance": 0.1, "passed": "yes"},
    "tolerance_is_text": {"error": 0.01, "tolerance": "a window", "passed": True},
    "old_balancer_shape": {"pass": True, "2x2": {"start": 0.4, "time_balancer": 0.03}},
    "not_a_dict": [1, 2, 3],
}

# the rows that carry a number and say they passed: the others must read FAIL
PASSING = {"row", "numpy_scalars", "criterion_in_words"}
# the rows whose check ran and gave its figures, but did not pass: no "FAIL:" reason needed
RAN = PASSING | {"failed_check"}


@pytest.mark.parametrize("shape", sorted(SHAPES))
def test_every_result_formats_into_one_row(shape):
    row = CheckResult.of(SHAPES[shape])
    line = validate.format_row("some_check", row, "ref")
    assert line.startswith("some_check") and "\n" not in line
    assert ("PASS" in line.split()) == (shape in PASSING), line
    if shape not in RAN:
        # a broken result: a FAIL that says why
        assert row.note.startswith("FAIL:"), row.note


def test_the_numbers_in_the_rows_are_the_checks_own():
    line = validate.format_row("ritter", CheckResult.of(SHAPES["row"]))
    assert line.split()[1:5] == ["0.0009", "0.0012", "PASS", "3.2"]
    w = CheckResult.of(SHAPES["criterion_in_words"])
    assert w.tolerance is None and w.criterion.startswith("t_fast") and "criterion: t_fast" in w.note
    f = CheckResult.of(SHAPES["failed_check"])
    assert f.error == 0.18 and not f.passed and f.note == "4x1 0.18 | 0.3"


def test_every_registered_check_is_a_function_with_the_arguments_it_is_given():
    for name, check in validate.CHECKS.items():
        params = inspect.signature(check.run).parameters
        assert set(check.kwargs) <= set(params), name
        assert check.reference, name


def boom():
    raise RuntimeError("kernel exploded")


def fine():
    return {"name": "fine", "error": 1e-3, "tolerance": 1e-2, "passed": True}


def words():
    return dict(SHAPES["criterion_in_words"])


def test_a_check_that_raises_fails_its_row_and_the_others_still_run(monkeypatch, capsys):
    monkeypatch.setitem(validate.CHECKS, "boom", validate.Check(boom, "nothing"))
    monkeypatch.setitem(validate.CHECKS, "fine", validate.Check(fine, "something"))
    monkeypatch.setitem(validate.CHECKS, "words", validate.Check(words, "a window"))
    ok = validate.run_validate(["boom", "words", "fine"])
    out = capsys.readouterr().out.splitlines()
    rows = {line.split()[0]: line for line in out[1:-1]}
    assert not ok and out[-1] == "SOME CHECKS FAILED"
    assert set(rows) == {"boom", "words", "fine"}
    assert "FAIL" in rows["boom"].split() and "raised RuntimeError: kernel exploded" in rows["boom"]
    assert "PASS" in rows["words"].split() and "PASS" in rows["fine"].split()
    assert rows["fine"].rstrip().endswith("something")
