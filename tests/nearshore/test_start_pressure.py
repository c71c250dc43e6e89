"""start_pressure = "converged": the first step's sweep iterated to the incompressible
pressure of t = 0+ (nearshore.eisph), checked against the exact pressure of a released column
and the rest state of a tank."""
import warnings

import numpy as np
import pytest

from nearshore import eisph, mpi, ppe
from cases.checks.nearshore import released_column_pressure
from nearshore.eisph import EISPH, EISPHParams
from nearshore.particles import FLUID
from nearshore.setup import build_particles


def test_a_released_column_starts_with_the_laplace_pressure():
    """Column a x 2a released at x = a: lap p = 0, p = 0 on the free faces, the walls'
    Neumann conditions (checks.released_column_exact), within 0.5 rho0 g dx (the surface's
    position is known to dx/2); the heel 0.74 rho0 g a, not the hydrostatic 2 rho0 g a."""
    r = released_column_pressure(a=0.2, spacing=0.01)
    assert r["error"] <= 0.5, r
    assert abs(r["heel_error"]) <= 0.02, r
    # solved at once (nearshore.ppe), the sweeps after it only confirm the fixed point
    assert r["start_solve"]["method"] == "superlu" and r["start_solve"]["residual"] < 1e-12
    assert r["start_sweeps"] <= 2


def test_a_tank_at_rest_converges_to_the_hydrostatic_pressure():
    dx, depth = 0.01, 0.2
    P = build_particles(2, dx, [0, 0], [0.3, 0.3], fluid=[{"min": [0, 0], "max": [0.3, depth]}],
                        hydrostatic=False)
    s = EISPH(P, EISPHParams(2, dx, start_pressure="converged"))
    s.step()
    f = P.kind[:P.n] == FLUID
    z, p = s.xs[:P.n, 1][f], P.pressure[:P.n][f]
    deep = z < depth - 2 * dx
    rgz = 1000.0 * 9.81 * (depth - z[deep])
    assert np.abs(p[deep] - rgz).max() <= 0.5 * 1000.0 * 9.81 * dx


def test_the_given_start_sweeps_once_and_converged_only_on_the_first_step():
    def run(mode, steps):
        P = build_particles(2, 0.02, [0, 0], [0.6, 0.4], fluid=[{"min": [0, 0], "max": [0.1, 0.2]}],
                            hydrostatic=False)
        s = EISPH(P, EISPHParams(2, 0.02, start_pressure=mode))
        for _ in range(steps):
            s.step()
        return s
    given = run("given", 3)
    assert given.start_sweeps == 0 and given.pressure_solves == 0
    s = run("converged", 3)
    assert s.pressure_solves == 1 and s.start_solve is not None
    assert s.start_sweeps <= 2 and s.start_change <= eisph.START_TOL * 1000 * 9.81 * 0.02


class _OneRankHalo:
    """A halo of one rank: the solver then takes the distributed path (rank 0 solves the
    gathered system) with nothing to exchange."""

    comm = mpi.SerialComm()

    def sync(self, names):
        pass

    def reduce_min(self, x):
        return x


def _column(dx=0.02):
    return build_particles(2, dx, [0, 0], [0.6, 0.4], fluid=[{"min": [0, 0], "max": [0.1, 0.2]}],
                           hydrostatic=False)


def _no_solve(solver, dt, walls_solved=True):
    """nearshore.ppe.solve_pressure left out: the start is the sweeps' alone."""
    return None


def test_the_solved_start_is_the_fixed_point_the_sweeps_converge_to(monkeypatch):
    """Two routes to the t = 0+ pressure of a released column: the sparse solve
    (nearshore.ppe, with its active set for the clips) and Jacobi sweeps to START_TOL (the
    path distributed runs took before rank 0 solved for them).  They agree to a few
    START_TOL: the solve assembles the sweep's own coefficients, walls and surface ghosts
    included."""
    solved = EISPH(_column(), EISPHParams(2, 0.02, start_pressure="converged"))
    with monkeypatch.context() as m:
        # one sweep after the solve, so that the comparison is of the solve itself
        m.setattr(eisph, "START_SWEEPS_MAX", 1)
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            solved.step()
    swept = EISPH(_column(), EISPHParams(2, 0.02, start_pressure="converged"))
    monkeypatch.setattr(ppe, "solve_pressure", _no_solve)
    swept.step()
    assert swept.start_sweeps > 100
    n = solved.p.n
    dp = np.abs(solved.p.pressure[:n] - swept.p.pressure[:n]).max()
    # Jacobi stops when a sweep changes p by < START_TOL rho0 g dx; its distance to the
    # fixed point is that over (1 - spectral radius), a few hundred times more at most
    assert dp <= 2e-3 * 1000 * 9.81 * 0.02, dp


def test_an_unknown_start_pressure_is_refused_naming_the_choices():
    with pytest.raises(ValueError, match="start_pressure.*'given'.*'converged'"):
        EISPHParams(2, 0.01, start_pressure="hydrostatic")


def test_a_start_that_does_not_settle_warns(monkeypatch):
    """Jacobi sweeps without the solve, cut short at 3, say so."""
    monkeypatch.setattr(eisph, "START_SWEEPS_MAX", 3)
    monkeypatch.setattr(ppe, "solve_pressure", _no_solve)
    s = EISPH(_column(), EISPHParams(2, 0.02, start_pressure="converged"))
    with pytest.warns(UserWarning, match="after 3 sweeps"):
        s.step()


def test_the_gathered_solve_of_one_rank_is_the_local_solve():
    """The N-rank route (every rank's rows gathered on rank 0 by particle id, solved, handed
    back: nearshore.ppe) on one rank gives the local route's pressure bit for bit."""
    local = EISPH(_column(), EISPHParams(2, 0.02, start_pressure="converged"))
    local.step()
    gathered = EISPH(_column(), EISPHParams(2, 0.02, start_pressure="converged"))
    gathered.halo = _OneRankHalo()
    gathered.step()
    assert gathered.start_solve["method"] == local.start_solve["method"] == "superlu"
    n = local.p.n
    assert np.array_equal(local.p.pressure[:n], gathered.p.pressure[:n])
    assert gathered.start_sweeps == local.start_sweeps <= 2
