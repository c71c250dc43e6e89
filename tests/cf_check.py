"""The IOOS compliance checker's CF-1.11 suite on a netCDF file: its high-priority findings.

``compliance-checker`` (PyPI; in the project's test extra) is an optional tool: the tests
that use it skip, saying so, where it is not installed.
"""
from __future__ import annotations

import pathlib

import pytest

SUITE = "cf:1.11"


def checker():
    """The loaded CheckSuite, or a pytest skip naming the missing tool."""
    runner = pytest.importorskip("compliance_checker.runner",
                                 reason="optional tool compliance-checker is not installed "
                                        "(pip install compliance-checker)")
    cs = runner.CheckSuite()
    cs.load_all_available_checkers()
    return cs


def high_priority_findings(path, cs=None) -> list[str]:
    """'FILE: SECTION: message' for every high-priority (weight 3) check of the CF-1.11 suite
    that does not score full marks."""
    cs = checker() if cs is None else cs
    path = pathlib.Path(path)
    ds = cs.load_dataset(str(path))
    try:
        groups, _errors = cs.run_all(ds, [SUITE], skip_checks=[])[SUITE]
        struct = cs.build_structure(SUITE, groups, str(path))
    finally:
        close = getattr(ds, "close", None)
        if close is not None:
            close()
    found = []
    for r in struct["high_priorities"]:
        scored, possible = r.value if isinstance(r.value, tuple) else (int(bool(r.value)), 1)
        if scored < possible:
            msgs = r.msgs or ["(no message)"]
            found += [f"{path.name}: {r.name}: {m}" for m in msgs]
    return found
