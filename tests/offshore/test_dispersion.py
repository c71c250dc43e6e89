"""Linear Boussinesq dispersion on the staggered leapfrog (offshore.dispersion).

Periods of standing waves are measured from the zero crossings of the mode's amplitude
E^n = sum eta^n phi (phi the mode's shape).  On a flat bed with walls the mode is an exact
eigenvector of the C-grid operators, so E^n is a pure sinusoid at the scheme's frequency
(``scheme_frequency``); the secant through the two samples around a zero of a sine of phase step
h = omega dt misplaces the zero by at most h^3 / (36 sqrt 3) in phase, which bounds the measured
period's error against the discrete relation.  Against the continuous relations the scheme is off
by its truncation error, (k dx)^2/24 (space, period too long) and (omega dt)^2/24 (time, period too
short) at leading order.
"""

import math

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from offshore import leapfrog
from offshore.watch import OFF
from offshore.dispersion import (DispersionOperator, airy_frequency, dispersion_matters,
                                 peregrine_frequency, scheme_frequency)

G = 9.81
CFL = 0.8  # the linear scheme's default Courant number (ShallowWater)


def _run(d, dx, dy, eta0, dt, steps, op=None, each=None):
    """Linear leapfrog with walls (boundary faces stay 0), optionally with ``op.correct`` between
    the momentum and the continuity step (as LinearScheme.step).  The fluxes start at
    rest at t = 0 and their first step is dt/2, so that they live at t^{n+1/2}.  ``each(n, eta,
    eta_old, M, N)`` is called after every step."""
    ny, nx = d.shape
    M = np.zeros((ny, nx + 1))
    N = np.zeros((ny + 1, nx))
    M0, N0 = M.copy(), N.copy()
    eta = np.where(d > 0.0, eta0, 0.0).astype(float)
    z = -d
    h = np.zeros((ny, nx))
    flat = [np.zeros(ny * nx) for _ in range(4)]
    for n in range(steps):
        dt_m = 0.5 * dt if n == 0 else dt
        np.copyto(M0, M)
        np.copyto(N0, N)
        leapfrog.linear_momentum(M, N, eta, d, dt_m, dx, dy, G, 0.0, 0.0)
        if op is not None:
            M -= M0
            N -= N0
            op.correct(M, N)
            M += M0
            N += N0
        eta_old = eta.copy()
        leapfrog.linear_continuity(M, N, eta, d, z, dt, dx, dy, 1e-9, h, *flat, *OFF)
        if each is not None:
            each(n, eta, eta_old, M, N)
    return eta, M, N


def _measured_period(amp, dt):
    """Period from the first and last zero crossings of the sampled sinusoid amp[n] = E(n dt)."""
    s = np.sign(amp)
    idx = np.nonzero(s[:-1] * s[1:] < 0)[0]
    t = (idx + amp[idx] / (amp[idx] - amp[idx + 1])) * dt
    return 2.0 * (t[-1] - t[0]) / (len(t) - 1), (len(t) - 1) / 2.0


def _interp_bound(omega, dt, half_periods):
    """Relative error bound of _measured_period (two crossings, each off by h^3/(36 sqrt 3))."""
    return 2.0 * (omega * dt) ** 3 / (36.0 * math.sqrt(3.0)) / (2.0 * math.pi * half_periods)


def _standing_1d(kd, dispersive, d=1.0, mode=4, cells_per_depth=20, periods=10):
    """Mode ``mode`` of a closed channel of length L = mode pi / k, eta = A cos(k x): returns
    (measured period, k, dx, dt, half periods measured)."""
    k = kd / d
    L = mode * math.pi / k
    nx = int(round(L * cells_per_depth / d))
    dx = L / nx
    x = (np.arange(nx) + 0.5) * dx
    dt = CFL * dx / math.sqrt(G * d)
    shape = np.cos(k * x)
    T_guess = 2 * math.pi / float(peregrine_frequency(k, d) if dispersive else k * math.sqrt(G * d))
    steps = int(periods * T_guess / dt) + 2
    dd = np.full((1, nx), d)
    op = DispersionOperator(dd, dx, dx) if dispersive else None
    amp = np.zeros(steps)

    def each(n, eta, eta_old, M, N):
        amp[n] = eta[0] @ shape

    _run(dd, dx, dx, 1e-6 * shape[None, :], dt, steps, op, each)
    T, half = _measured_period(amp, dt)
    return T, k, dx, dt, half


@pytest.mark.parametrize("kd", [0.5, 1.0, 1.5])
def test_standing_wave_period_follows_peregrine_with_the_correction(kd):
    d = 1.0
    T, k, dx, dt, half = _standing_1d(kd, dispersive=True)
    w_scheme = float(scheme_frequency(k, 0.0, d, dx, dx, dt))
    # the scheme's own relation, to the measurement's interpolation error
    assert abs(T * w_scheme / (2 * math.pi) - 1.0) <= _interp_bound(w_scheme, dt, half) + 1e-12
    # Peregrine's relation, to the scheme's truncation error
    w_p = float(peregrine_frequency(k, d))
    trunc = (k * dx) ** 2 / 24 + (w_p * dt) ** 2 / 24
    assert abs(T * w_p / (2 * math.pi) - 1.0) <= trunc
    # ... which is far below the gap to the long-wave period this test must tell apart
    assert 1.0 / math.sqrt(1.0 + kd ** 2 / 3.0) < 1.0 - 10 * trunc
    # the correction brings the period nearer Airy's (linear potential flow) than long waves are
    w_a = float(airy_frequency(k, d))
    assert abs(T * w_a / (2 * math.pi) - 1.0) < abs(w_a / (k * math.sqrt(G * d)) - 1.0)


@pytest.mark.parametrize("kd", [0.5, 1.0, 1.5])
def test_standing_wave_period_is_non_dispersive_without_the_correction(kd):
    d = 1.0
    T, k, dx, dt, half = _standing_1d(kd, dispersive=False)
    w_scheme = float(scheme_frequency(k, 0.0, d, dx, dx, dt, dispersive=False))
    assert abs(T * w_scheme / (2 * math.pi) - 1.0) <= _interp_bound(w_scheme, dt, half) + 1e-12
    w0 = k * math.sqrt(G * d)
    trunc = (k * dx) ** 2 / 24 + (w0 * dt) ** 2 / 24
    assert abs(T * w0 / (2 * math.pi) - 1.0) <= trunc


def test_oblique_standing_wave_in_a_square_basin_has_the_period_of_the_1d_wave_of_same_k():
    """Mode (3, 4) of a closed square basin against mode 5 of a channel of the same length:
    |k| = 5 pi / L for both; the cross terms d/dx N_yt, d/dy M_xt make the correction depend on
    |k| alone (isotropy), up to the grid's (k dx)^2 anisotropy."""
    d, kd = 1.0, 1.0
    k = kd / d
    L = 5 * math.pi / k
    n = int(round(L * 4 / d))  # d/dx = 4: k dx = 0.25, and CG needs ~ 30 iterations
    dx = L / n
    x = (np.arange(n) + 0.5) * dx
    kx, ky = 3 * math.pi / L, 4 * math.pi / L
    shape = np.cos(ky * x)[:, None] * np.cos(kx * x)[None, :]
    dt = CFL / (math.sqrt(G * d) * math.sqrt(2.0) / dx)
    dd = np.full((n, n), d)
    op = DispersionOperator(dd, dx, dx)
    assert op.solver == "cg"
    w_p = float(peregrine_frequency(k, d))
    steps = int(4 * 2 * math.pi / w_p / dt) + 2
    amp = np.zeros(steps)

    def each(m, eta, eta_old, M, N):
        amp[m] = np.sum(eta * shape)

    _run(dd, dx, dx, 1e-6 * shape, dt, steps, op, each)
    T2, half = _measured_period(amp, dt)
    w2 = float(scheme_frequency(kx, ky, d, dx, dx, dt))
    # the CG tolerance perturbs the frequency by about rtol, relative
    assert abs(T2 * w2 / (2 * math.pi) - 1.0) <= _interp_bound(w2, dt, half) + op.rtol
    # the 1D channel of the same length, dx and dt, mode 5
    amp1 = np.zeros(steps)
    shape1 = np.cos(5 * math.pi / L * x)
    d1 = np.full((1, n), d)

    def each1(m, eta, eta_old, M, N):
        amp1[m] = eta[0] @ shape1

    _run(d1, dx, dx, 1e-6 * shape1[None, :], dt, steps, DispersionOperator(d1, dx, dx), each1)
    T1, _ = _measured_period(amp1, dt)
    assert abs(T2 / T1 - 1.0) <= (k * dx) ** 2 / 24
    assert abs(T2 * w_p / (2 * math.pi) - 1.0) <= (k * dx) ** 2 / 24 + (w_p * dt) ** 2 / 24


def _basin(ny=36, nx=44, island=False, seed=3):
    rng = np.random.default_rng(seed)
    y = (np.arange(ny) + 0.5) / ny
    x = (np.arange(nx) + 0.5) / nx
    d = 1.0 + 0.6 * np.sin(2 * np.pi * x)[None, :] * np.cos(3 * np.pi * y)[:, None]
    if island:
        d[12:20, 15:24] = -0.5
    eta0 = 1e-4 * rng.standard_normal((ny, nx))
    return d, eta0


def _invariant(op, d, dx, dy, eta_new, eta, M, N):
    """Leapfrog invariant of the corrected scheme (the module docstring):
    I = |q|^2 + sum_f C_f (grad q)_f^2 + g sum_f d_f (grad eta^{n+1})_f (grad eta^n)_f,
    q = div M^{n+1/2}, sums over open faces, times dx dy."""
    q = (M[:, 1:] - M[:, :-1]) / dx + (N[1:, :] - N[:-1, :]) / dy
    gx = lambda a: (a[:, 1:] - a[:, :-1]) / dx  # noqa: E731
    gy = lambda a: (a[1:, :] - a[:-1, :]) / dy  # noqa: E731
    ox, oy = op.open_x[:, 1:-1], op.open_y[1:-1, :]
    dfx = 0.5 * (d[:, 1:] + d[:, :-1])
    dfy = 0.5 * (d[1:, :] + d[:-1, :])
    kin = np.sum(q ** 2) + np.sum((op.cx[:, 1:-1] * gx(q) ** 2)[ox]) \
        + np.sum((op.cy[1:-1, :] * gy(q) ** 2)[oy])
    pot = G * (np.sum((dfx * gx(eta_new) * gx(eta))[ox])
               + np.sum((dfy * gy(eta_new) * gy(eta))[oy]))
    return (kin + pot) * dx * dy


@pytest.mark.parametrize("solver", ["direct", "cg"])
def test_volume_and_leapfrog_invariant_are_conserved_at_the_hydrostatic_cfl_limit(solver):
    """Random small eta over a varying bed, walls, 2000 steps at cfl 0.8 of the hydrostatic
    scheme (dt (sqrt(g d_max)) sqrt(1/dx^2 + 1/dy^2) = 0.8): the volume sum(eta) dx dy is
    conserved to round-off (the flux-form continuity step), and the quadratic invariant of the
    corrected leapfrog (positive under the CFL limit, so the energy stays bounded) to round-off
    with the direct solver, to the accumulated CG tolerance with CG.  (Measured: 4e-16 direct,
    1.3e-7 with CG at rtol 1e-8.)"""
    d, eta0 = _basin()
    ny, nx = d.shape
    dx, dy = 1.0, 0.8  # d/dx of order 1, as where dispersion is resolved
    dt = CFL / (math.sqrt(G * d.max()) * math.sqrt(1 / dx ** 2 + 1 / dy ** 2))
    op = DispersionOperator(d, dx, dy, solver=solver)
    steps = 2000
    inv = np.zeros(steps)
    vol = np.zeros(steps)

    def each(n, eta, eta_old, M, N):
        inv[n] = _invariant(op, d, dx, dy, eta, eta_old, M, N)
        vol[n] = eta.sum() * dx * dy

    eta, M, N = _run(d, dx, dy, eta0, dt, steps, op, each)
    assert np.all(np.isfinite(eta))
    v0 = eta0.sum() * dx * dy
    assert np.max(np.abs(vol - v0)) <= 1e-14 * np.abs(eta0).sum() * dx * dy * math.sqrt(steps)
    assert inv.min() > 0.0
    drift = np.max(np.abs(inv / inv[0] - 1.0))
    # direct: round-off, growing as a random walk; CG: each solve moves the invariant by about
    # rtol (relative), accumulated linearly in the worst case
    eps = np.finfo(float).eps
    tol = 100 * eps * math.sqrt(steps) if solver == "direct" else op.rtol * steps
    assert drift <= tol


def test_faces_next_to_land_and_walls_keep_no_flux_with_the_correction():
    d, eta0 = _basin(island=True)
    ny, nx = d.shape
    dx = dy = 1.0
    dt = CFL / (math.sqrt(G * d.max()) * math.sqrt(2.0) / dx)
    op = DispersionOperator(d, dx, dy)
    wet = d > 0
    land_x = np.zeros((ny, nx + 1), bool)
    land_x[:, 1:-1] = ~(wet[:, :-1] & wet[:, 1:])
    land_y = np.zeros((ny + 1, nx), bool)
    land_y[1:-1, :] = ~(wet[:-1, :] & wet[1:, :])
    assert land_x.any() and not (op.open_x & land_x).any() and not (op.open_y & land_y).any()
    eta, M, N = _run(d, dx, dy, eta0, dt, 300, op)
    assert np.abs(M).max() > 0.0
    assert np.all(M[land_x] == 0.0) and np.all(N[land_y] == 0.0)
    assert np.all(M[:, [0, -1]] == 0.0) and np.all(N[[0, -1], :] == 0.0)
    assert np.all(eta[~wet] == 0.0)
    # closed faces are identity rows: whatever increment they carry is handed back unchanged
    rng = np.random.default_rng(1)
    dM, dN = rng.standard_normal((ny, nx + 1)), rng.standard_normal((ny + 1, nx))
    keep_M, keep_N = dM[~op.open_x].copy(), dN[~op.open_y].copy()
    op.correct(dM, dN)
    assert np.array_equal(dM[~op.open_x], keep_M) and np.array_equal(dN[~op.open_y], keep_N)


@pytest.mark.parametrize("solver", ["cg", "direct"])
def test_correct_solves_the_face_system_of_the_boussinesq_term(solver):
    """Against A x = b assembled on the open faces, A = I - C G D with C = diag(d_f^2/3), G the
    face gradient, D the cell divergence, the closed faces' increments moved to the right side as
    known values: the cell Helmholtz reduction solves the same system."""
    d, _ = _basin(ny=14, nx=17, island=False, seed=5)
    d[5:8, 6:9] = -1.0
    ny, nx = d.shape
    dx, dy = 0.3, 0.2
    op = DispersionOperator(d, dx, dy, solver=solver, rtol=1e-13)
    rng = np.random.default_rng(2)
    dM, dN = rng.standard_normal((ny, nx + 1)), rng.standard_normal((ny + 1, nx))
    # face lists and the divergence D (cells x faces) over every face
    fx = [(j, f) for j in range(ny) for f in range(nx + 1)]
    fy = [(f, i) for f in range(ny + 1) for i in range(nx)]
    Dm = sp.lil_matrix((ny * nx, len(fx) + len(fy)))
    for k, (j, f) in enumerate(fx):
        if f > 0:
            Dm[j * nx + f - 1, k] = 1 / dx
        if f < nx:
            Dm[j * nx + f, k] = -1 / dx
    for k, (f, i) in enumerate(fy):
        if f > 0:
            Dm[(f - 1) * nx + i, len(fx) + k] = 1 / dy
        if f < ny:
            Dm[f * nx + i, len(fx) + k] = -1 / dy
    Dm = Dm.tocsc()
    Gm = -Dm.T  # the C-grid's face gradient
    dpad = np.pad(d, 1, constant_values=0.0)
    c = np.array([(0.5 * (dpad[j + 1, f] + dpad[j + 1, f + 1])) ** 2 / 3 for j, f in fx]
                 + [(0.5 * (dpad[f, i + 1] + dpad[f + 1, i + 1])) ** 2 / 3 for f, i in fy])
    is_open = np.concatenate([op.open_x.ravel(), op.open_y.ravel()])
    b = np.concatenate([dM.ravel(), dN.ravel()])
    a, cl = np.nonzero(is_open)[0], np.nonzero(~is_open)[0]
    K = sp.diags(c) @ Gm @ Dm
    A_aa = sp.eye(len(a)) - K[a][:, a]
    x_a = spla.spsolve(A_aa.tocsc(), b[a] + K[a][:, cl] @ b[cl])
    op.correct(dM, dN)
    x = np.concatenate([dM.ravel(), dN.ravel()])
    assert np.max(np.abs(x[a] - x_a)) <= 1e-11 * np.max(np.abs(x_a))
    assert np.array_equal(x[cl], b[cl])


def test_row_solver_of_a_channel_equals_the_2d_solvers():
    d, _ = _basin(ny=6, nx=40, island=True)
    dx, dy = 0.1, 0.1
    rng = np.random.default_rng(4)
    dM = rng.standard_normal((6, 41))
    out = []
    for solver in ("thomas", "cg", "direct"):
        op = DispersionOperator(d, dx, dy, use_y=False, solver=solver, rtol=1e-14)
        a, b = dM.copy(), np.zeros((7, 40))
        op.correct(a, b)
        assert not b.any()
        out.append(a)
    assert np.max(np.abs(out[0] - out[2])) <= 1e-13 * np.abs(out[2]).max()
    assert np.max(np.abs(out[0] - out[1])) <= 1e-12 * np.abs(out[2]).max()
    with pytest.raises(ValueError, match="thomas"):
        DispersionOperator(d, dx, dy, solver="thomas")


def test_dispersion_matters_compares_airy_phase_speed_with_the_long_wave_speed():
    # a 200 km tsunami over 4 km of ocean: kd = 0.13, Airy's c/sqrt(g d) = 0.997
    matters, err = dispersion_matters(4000.0, 200e3)
    k = 2 * math.pi / 200e3
    assert math.isclose(err, 1.0 - float(airy_frequency(k, 4000.0)) / k / math.sqrt(G * 4000.0),
                        rel_tol=1e-12)
    assert not matters and err < 0.02
    # a 20 km wave there (a landslide tsunami): kd = 1.26, 14 % slower
    matters, err = dispersion_matters(4000.0, 20e3)
    assert matters and err > 0.1
    with pytest.raises(ValueError, match="depth"):
        dispersion_matters(-1.0, 10.0)


# ------------------------------------------------------------------ the ShallowWater component
def _component_period(scheme, dispersion, kd=1.0, d=1.0, mode=2, cells_per_depth=20, periods=4):
    """Standing mode of a closed 1D channel run by ShallowWater: (period measured at the
    mode's amplitude, k, dx, dt)."""
    from offshore.bathymetry import make_grid
    from offshore.shallow_water import ShallowWater

    k = kd / d
    L = mode * math.pi / k
    nx = int(round(L * cells_per_depth / d))
    dx = L / nx
    grid = make_grid((0.5 * dx, L - 0.5 * dx, 0.0, dx), dx, {"profile": "flat", "depth": d})
    x = grid.x_of_node
    shape = np.cos(k * x)
    grid.add_field("surface_water__depth", d + 1e-6 * shape, at="node", clobber=True)
    sw = ShallowWater(grid, scheme=scheme, dispersion=dispersion)
    dt = 0.95 * sw.calc_time_step()      # fixed: the nonlinear scheme's limit moves with the wave
    w_guess = float(peregrine_frequency(k, d)) if dispersion else k * math.sqrt(G * d)
    steps = int(periods * 2 * math.pi / w_guess / dt) + 2
    amp = np.zeros(steps)
    for n in range(steps):
        sw.run_one_step(dt)
        amp[n] = (grid.at_node["water_surface__elevation"] + d) @ shape
    T, _ = _measured_period(amp, dt)
    return T, k, dx, dt


@pytest.mark.parametrize("scheme", ["linear", "nonlinear"])
def test_shallow_water_with_dispersion_follows_peregrine_and_without_it_long_waves(scheme):
    """ShallowWater(dispersion=True), k d = 1: the standing wave's period is Peregrine's
    2 pi / omega, omega^2 = g d k^2 / (1 + (k d)^2 / 3) (6.9 % longer than the long-wave
    period), to the scheme's truncation error (k dx)^2/24 + (omega dt)^2/24; without it the
    long-wave period 2 pi / (k sqrt(g d)) to the same error.  Amplitude 1e-6 d: the nonlinear
    scheme's own terms are O(1e-6) of these."""
    d = 1.0
    T, k, dx, dt = _component_period(scheme, True)
    w_p = float(peregrine_frequency(k, d))
    trunc = (k * dx) ** 2 / 24 + (w_p * dt) ** 2 / 24
    assert abs(T * w_p / (2 * math.pi) - 1.0) <= trunc + 1e-5
    T0, *_ = _component_period(scheme, False)
    w0 = k * math.sqrt(G * d)
    assert abs(T0 * w0 / (2 * math.pi) - 1.0) <= (k * dx) ** 2 / 24 + (w0 * dt) ** 2 / 24 + 1e-5
    assert T / T0 - 1.0 > 0.06


def test_shallow_water_refuses_dispersion_on_fv2():
    from offshore.bathymetry import make_grid
    from offshore.shallow_water import ShallowWater

    grid = make_grid((0.0, 1.0, 0.0, 0.1), 0.1, {"profile": "flat", "depth": 1.0})
    with pytest.raises(ValueError, match="dispersion.*fv2"):
        ShallowWater(grid, scheme="fv2", dispersion=True)
