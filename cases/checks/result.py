"""The one result a check of ``sojo validate`` returns, and its row in the table.

Every check registered in ``cases.validate.CHECKS`` returns a dict with at least

    error      the measured error (a real number, in the check's own units)
    tolerance  the bound it must stay within (a number), or None where the criterion is
               not one number (``criterion`` then says it in words)
    passed     whether the check passed (the check decides: some pass on more than error)

and optionally ``note`` (what the table prints beside the row), ``criterion`` and ``wall_s``;
any other keys are the check's own figures, for the tests and benchmarks that call it.
``CheckResult.of`` reads that one shape and never raises: a result without a real error
figure, or without a true/false ``passed``, is a FAIL row that says why.
"""
from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class CheckResult:
    error: float | None
    tolerance: float | None
    passed: bool
    note: str = ""
    criterion: str | None = None
    wall_s: float | None = None

    @classmethod
    def of(cls, res) -> "CheckResult":
        if not isinstance(res, dict):
            return cls(None, None, False, f"FAIL: the check returned {type(res).__name__}, "
                       "not a result (error, tolerance, passed)")
        notes = [str(res["note"])] if res.get("note") else []
        error, tolerance = _real(res.get("error")), _real(res.get("tolerance"))
        passed = res.get("passed")
        if error is None or math.isnan(error):
            why = ("no error figure" if res.get("error") is None
                   else f"error = {res['error']!r} is not a number")
            notes.insert(0, f"FAIL: {why}")
            passed = False
        elif not isinstance(passed, (bool, np.bool_)):
            notes.insert(0, f"FAIL: passed = {passed!r} is not true/false")
            passed = False
        if tolerance is None and res.get("tolerance") is not None:
            notes.insert(0, f"FAIL: tolerance = {res['tolerance']!r} is not a number "
                         "(a criterion in words goes in 'criterion')")
            passed = False
        criterion = res.get("criterion")
        if criterion:
            notes.append(f"criterion: {criterion}")
        return cls(error, tolerance, bool(passed), "; ".join(notes),
                   None if criterion is None else str(criterion), _real(res.get("wall_s")))


def _real(v) -> float | None:
    """v as a float when it is a real number (numpy scalars included), else None."""
    if isinstance(v, bool) or not isinstance(v, numbers.Real):
        return None
    return float(v)
