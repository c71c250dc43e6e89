"""The converged start's linear solve (nearshore.ppe): GMRES + AMG with its loose active-set
rounds reaches the fixed point that the direct factorisation reaches."""
import numpy as np
import pytest

from nearshore import ppe
from nearshore.eisph import EISPH, EISPHParams
from nearshore.particles import FLUID
from nearshore.setup import build_particles

DX = 0.04


def _first_step(monkeypatch, small):
    monkeypatch.setitem(ppe.SMALL_SYSTEM, 3, small)
    lo, hi = [0.0, 0.0, 0.0], [1.0, 0.4, 0.5]
    P = build_particles(3, DX, lo, hi, fluid=[{"min": lo, "max": [0.4, 0.4, 0.4]}],
                        hydrostatic=False)
    s = EISPH(P, EISPHParams(3, DX, start_pressure="converged"))
    s.step()
    order = np.argsort(P.id[:P.n])
    return s, P.pressure[:P.n][order], P.kind[:P.n][order]


def test_iterative_start_solve_meets_the_direct_one(monkeypatch):
    direct, p_lu, kind = _first_step(monkeypatch, 10 ** 9)
    iterative, p_it, _ = _first_step(monkeypatch, 0)
    assert direct.start_solve["method"] == "superlu"
    assert iterative.start_solve["method"] == "gmres+amg"
    # the same clipped rows, and the tight residual after the loose rounds
    assert iterative.start_solve["clipped"] == direct.start_solve["clipped"]
    assert iterative.start_solve["residual"] <= ppe.RTOL
    f = kind == FLUID
    scale = 1000.0 * 9.81 * DX
    assert np.max(np.abs(p_it[f] - p_lu[f])) < 1e-4 * scale
    # a fixed point: the confirming sweeps stop at once
    assert iterative.start_sweeps <= 3
