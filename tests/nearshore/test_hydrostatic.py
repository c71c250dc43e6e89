"""Hydrostatic tank: the pressure profile, density and speeds of water at rest."""
import math

import numpy as np

from cases.checks.nearshore import hydrostatic
from nearshore.eisph import EISPH, EISPHParams
from nearshore.particles import FLUID
from nearshore.setup import build_particles

def test_tank_at_rest_keeps_hydrostatic_pressure_and_density_2d():
    """After 0.2 s (216 steps): p within 2% of rho0 g (H - z) below the top two layers,
    mean density drift < 0.1%."""
    r = hydrostatic(dim=2, spacing=0.01, depth=0.2, settle_time=0.2)
    assert r["error"] < 0.02
    assert r["density_drift"] < 1e-3


def test_tank_at_rest_stays_at_rest_2d():
    """After settling (0.4 s, ~400 steps) every fluid particle is slower than 1e-3 sqrt(g H)
    and pressure and density still hold: the wall columns no longer slide (h = 1.4 dx makes
    the lattice stable under the symmetric pressure gradient, eisph docstring)."""
    r = hydrostatic(dim=2, spacing=0.01, depth=0.2, settle_time=0.4)
    assert r["speed_over_sqrt_gH"] < 1e-3
    assert r["error"] < 0.02
    assert r["density_drift"] < 1e-3


def test_tank_at_rest_stays_at_rest_with_particle_shifting():
    """nearshore.shifting = true (Lind et al. 2012) leaves water at rest at rest, as the
    method does without it: the shift skips the particles with the surface band in their
    support (measured after 0.4 s: 4e-4 sqrt(g H); 0.117 sqrt(g H) and 1.3 % density drift
    when the layer under the band was shifted, pushed up by the cap every step)."""
    r = hydrostatic(dim=2, spacing=0.01, depth=0.2, settle_time=0.4, shifting=True)
    assert r["speed_over_sqrt_gH"] < 1e-3 and r["density_drift"] < 1e-3
    assert r["error"] < 0.02


def test_first_step_from_hydrostatic_start_balances_gravity_in_the_interior():
    """One step from p = rho0 g (H - z): below the top two layers the corrected velocity is
    < 1% of g dt (the lattice-normalised gradient balances gravity exactly on a lattice)."""
    dx, H = 0.01, 0.2
    P = build_particles(2, dx, [0, 0], [0.3, 0.3], fluid=[{"min": [0, 0], "max": [0.3, H]}])
    s = EISPH(P, EISPHParams(2, dx))
    dt = 0.5 * s.dt_pressure_limit()
    s.step(dt)
    f = P.kind[: P.n] == FLUID
    z = P.position[: P.n, 1][f]
    x = P.position[: P.n, 0][f]
    w = P.velocity[: P.n, 1][f]
    interior = (z < H - 3 * dx) & (z > 3 * dx) & (x > 3 * dx) & (x < 0.3 - 3 * dx)
    assert np.max(np.abs(w[interior])) < 0.01 * 9.81 * dt
    p = P.pressure[: P.n][f]
    deep = z < H - 2 * dx
    assert np.max(np.abs(p[deep] - 1000 * 9.81 * (H - z[deep]))) < 0.02 * 1000 * 9.81 * H


def test_tiny_3d_tank_first_steps_keep_pressure_profile():
    dx, H = 0.02, 0.12
    P = build_particles(3, dx, [0, 0, 0], [0.12, 0.12, 0.2],
                        fluid=[{"min": [0, 0, 0], "max": [0.12, 0.12, H]}])
    s = EISPH(P, EISPHParams(3, dx))
    for _ in range(5):
        s.step()
    f = P.kind[: P.n] == FLUID
    z = P.position[: P.n, 2][f]
    p = P.pressure[: P.n][f]
    deep = z < H - 2 * dx
    assert np.max(np.abs(p[deep] - 1000 * 9.81 * (H - z[deep]))) < 0.05 * 1000 * 9.81 * H
    assert s.diagnostics()["max_speed"] < 0.05 * math.sqrt(9.81 * H)


def test_mass_and_count_are_exact():
    dx = 0.02
    P = build_particles(2, dx, [0, 0], [0.4, 0.4], fluid=[{"min": [0, 0], "max": [0.2, 0.3]}])
    s = EISPH(P, EISPHParams(2, dx))
    d0 = s.diagnostics()
    for _ in range(30):
        s.step()
    d = s.diagnostics()
    assert d["mass"] == d0["mass"] and d["n_fluid"] == d0["n_fluid"]
    assert len(set(P.id[: P.n].tolist())) == P.n


class _RecordingHalo:
    """A one-rank halo: sync does nothing, reduce_min returns its argument."""

    def __init__(self, solver):
        self.solver, self.calls, self.reduced = solver, [], 0

    def sync(self, names):
        for k in names:
            assert k in self.solver.work
        self.calls.append(tuple(names))

    def reduce_min(self, x):
        self.reduced += 1
        return x


def test_halo_hooks_are_called_and_change_nothing_on_one_rank():
    """With a no-op halo the step is bit-identical to halo=None, sync is called after each
    phase that neighbours read, and stable_dt goes through reduce_min."""
    dx = 0.02
    runs = []
    for with_halo in (False, True):
        P = build_particles(2, dx, [0, 0], [0.3, 0.3], fluid=[{"min": [0, 0], "max": [0.1, 0.2]}],
                            hydrostatic=False)
        s = EISPH(P, EISPHParams(2, dx))
        if with_halo:
            s.halo = _RecordingHalo(s)
        for _ in range(5):
            s.step()
        runs.append((P.position[: P.n].copy(), P.velocity[: P.n].copy(), P.pressure[: P.n].copy(),
                     s.halo))
    for a, b in zip(runs[0][:3], runs[1][:3]):
        assert np.array_equal(a, b)
    halo = runs[1][3]
    assert halo.reduced == 5
    assert halo.calls[:6] == [("xs", "us"), ("rho", "free"), ("p", "us"), ("p_new",), ("p", "us"),
                              ("x", "vel")]
