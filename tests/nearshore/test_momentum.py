"""The momentum kernels alone, on a lattice block: the corrector's pressure gradient of a linear
field and the predictor's Morris Laplacian of a quadratic velocity field are exact where the
kernel support is full (the lattice moments M and K are what make them so), the corrected
gradient stays exact where the support is cut, and the symmetric gradient conserves
momentum pair by pair on any particle cloud.

Independent values: the exact gradient (a) of p = a . x + c and the exact Laplacian
(2 sum_d b_d) of u = sum_d b_d x_d^2 + cross and linear terms."""
import numpy as np
import pytest

from nearshore.momentum import correct, predict
from nearshore.particles import INFLOW, WALL
from nearshore.pressure import density
from tests.nearshore.lattice import RHO0, Lattice

DT = 1.0e-3
GRAD_FORMS = {"corrected": 0, "symmetric": 1, "difference": 2, "symmetric_rho0": 4}


def _gradient(L, p, form, cmat=None):
    """<grad p>_i from the corrector: u^{n+1} = u* - dt/rho0 <grad p>, with u* = 0."""
    n, dim = L.n, L.dim
    xs = L.x.copy()
    us = np.zeros((n, dim))
    x_new, vel = L.x.copy(), np.zeros((n, dim))
    cmat = np.zeros((1, dim * dim)) if cmat is None else cmat
    correct(xs, us, p, L.kind, L.mass, L.rho, n, dim, *L.cell_args(), *L.list_args(), L.h, L.kid,
            RHO0, DT, form, 1.0 / L.M, cmat, L.free, 0, x_new, vel)
    # the corrector also moves the particles: r^{n+1} = r^n + dt u^{n+1}
    np.testing.assert_allclose(x_new, L.x + DT * vel, rtol=0, atol=1e-15)
    return -vel * RHO0 / DT


def _corrected_cmat(L):
    """C_i^-1 from the density pass (want_c = 1), as EISPH builds it for the 'corrected' form."""
    cmat = np.zeros((L.n, L.dim * L.dim))
    rho, free = np.zeros(L.n), np.zeros(L.n, dtype=np.int8)
    density(L.x, L.kind, L.mass, L.n, L.dim, *L.cell_args(), L.h, L.kid, RHO0, 0.95, 1.0 / L.S,
            L.M, 1, rho, free, cmat, 1, *L.writer_args(), 2.0 * L.h,
            *L.walls_args())
    return cmat, rho


@pytest.mark.parametrize("kernel", ["wendland", "cubic"])
@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("form", sorted(GRAD_FORMS))
def test_corrector_gradient_of_a_linear_pressure_is_exact_inside_the_lattice(dim, kernel, form):
    L = Lattice(dim, side=13 if dim == 2 else 9, kernel=kernel)
    a = np.array([3.0e3, -1.7e3, 2.2e3][:dim])
    p = 5.0e3 + L.x @ a
    cmat = _corrected_cmat(L)[0] if form == "corrected" else None
    g = _gradient(L, p, GRAD_FORMS[form], cmat)
    # exact to round-off: sum_j V_j (p_j -+ p_i) grad W_ij over a full support, divided by M
    np.testing.assert_allclose(g[L.interior], np.broadcast_to(a, g[L.interior].shape),
                               rtol=0, atol=1e-9 * np.abs(a).max())


@pytest.mark.parametrize("dim", [2, 3])
def test_corrected_gradient_is_exact_also_where_the_support_is_cut(dim):
    """Bonet & Lok's C_i^-1 makes the gradient of a linear field exact at the block's faces
    and edges (where the free surface cuts the support); the uncorrected difference form is
    not (the check that those particles are a real test). At a cube's corners (1/8 of the
    support, det C < 0.05 M^3) the documented fallback C^-1 = I/M gives the difference form."""
    L = Lattice(dim, side=11 if dim == 2 else 8)
    a = np.array([1.0e3, 2.0e3, -4.0e3][:dim])
    p = 1.0e3 + L.x @ a
    cmat, _ = _corrected_cmat(L)
    half = np.abs(L.x).max()
    corner = np.all(np.abs(np.abs(L.x) - half) < 1e-9, axis=1) if dim == 3 else np.zeros(L.n, bool)
    edge = ~L.interior & ~corner
    g = _gradient(L, p, GRAD_FORMS["corrected"], cmat)
    np.testing.assert_allclose(g[edge], np.broadcast_to(a, g[edge].shape), rtol=0,
                               atol=1e-9 * np.abs(a).max())
    g2 = _gradient(L, p, GRAD_FORMS["difference"])
    assert np.abs(g2[edge] - a).max() > 0.1 * np.abs(a).max()
    assert corner.sum() == (8 if dim == 3 else 0)
    np.testing.assert_allclose(g[corner], g2[corner], rtol=1e-12, atol=0)


@pytest.mark.parametrize("dim", [2, 3])
def test_symmetric_gradient_conserves_momentum_on_a_random_cloud(dim):
    """sum_j m_j/rho0 (p_i + p_j) grad W_ij is antisymmetric in i, j for equal masses: the
    pressure forces of all particles sum to zero (to round-off) on any cloud, here a jittered
    lattice with a random pressure field."""
    L = Lattice(dim, side=11 if dim == 2 else 7)
    rng = np.random.default_rng(4)
    L.x += rng.uniform(-0.3, 0.3, L.x.shape) * L.dx
    L.grid.build(L.x, L.n)
    p = 1.0e3 * rng.random(L.n)
    for form in ("symmetric_rho0", "symmetric"):
        g = _gradient(L, p, GRAD_FORMS[form])
        total = (L.mass[:, None] * g).sum(axis=0)
        scale = (L.mass[:, None] * np.abs(g)).sum()
        assert np.abs(total).max() < 1e-12 * scale, (form, total, scale)
    # the difference form is not antisymmetric: its forces do not cancel (the test can fail)
    g = _gradient(L, p, GRAD_FORMS["difference"])
    assert np.abs((L.mass[:, None] * g).sum(axis=0)).max() > 1e-3 * (L.mass[:, None] * np.abs(g)).sum()


def _predict(L, vel, nu, g, kind=None):
    n, dim = L.n, L.dim
    kind = L.kind if kind is None else kind
    xs, us = np.zeros((n, dim)), np.zeros((n, dim))
    predict(L.x, vel, kind, L.mass, n, dim, *L.cell_args(), *L.list_args(),
            *L.appended_args(), L.h, L.kid, RHO0,
            nu / L.K, L.eta2, g, DT, np.zeros((n, dim)), L.dx, max(nu, 1e-12), 0, 0.0, 0, np.zeros(1), 1.0 / L.K,
            xs, us)
    return xs, us


@pytest.mark.parametrize("kernel", ["wendland", "cubic"])
@pytest.mark.parametrize("dim", [2, 3])
def test_predictor_viscous_term_is_the_exact_laplacian_of_a_quadratic_velocity(dim, kernel):
    """u* = u + dt (nu <lap u> + g): with u_a = sum_d b_ad x_d^2 + c_a x_0 x_1 + linear terms,
    nu lap u_a = 2 nu sum_d b_ad exactly (Morris 1997 form, divided by the lattice K);
    r* = r + dt u*."""
    L = Lattice(dim, side=13 if dim == 2 else 9, kernel=kernel)
    rng = np.random.default_rng(7)
    b = rng.uniform(-2.0, 2.0, (dim, dim))
    c = rng.uniform(-1.0, 1.0, dim)
    lin = rng.uniform(-1.0, 1.0, (dim, dim))
    vel = np.ascontiguousarray((L.x ** 2) @ b.T + np.outer(L.x[:, 0] * L.x[:, 1], c) + L.x @ lin.T + 0.3)
    nu, gvec = 1.0e-3, np.array([0.0] * (dim - 1) + [-9.81])
    xs, us = _predict(L, vel, nu, gvec)
    lap = 2.0 * b.sum(axis=1)
    got = (us - vel) / DT - gvec
    np.testing.assert_allclose(got[L.interior], np.broadcast_to(nu * lap, got[L.interior].shape),
                               rtol=0, atol=1e-8 * nu * np.abs(lap).max())
    np.testing.assert_allclose(xs, L.x + DT * us, rtol=0, atol=1e-15)


def test_predictor_leaves_walls_in_place_and_moves_buffers_with_their_own_velocity():
    L = Lattice(2, side=9)
    kind = L.kind.copy()
    kind[:9] = WALL
    kind[9:18] = INFLOW
    vel = np.ascontiguousarray(np.tile([0.2, -0.1], (L.n, 1)))
    gvec = np.array([0.0, -9.81])
    xs, us = _predict(L, vel, 1.0e-6, gvec, kind=kind)
    assert np.array_equal(xs[:9], L.x[:9]) and not us[:9].any()
    np.testing.assert_array_equal(us[9:18], vel[9:18])
    np.testing.assert_allclose(xs[9:18], L.x[9:18] + DT * vel[9:18], rtol=0, atol=1e-15)
    # a uniform flow far from the walls only feels gravity
    far = L.interior.copy()
    far[:18] = False
    np.testing.assert_allclose(us[far], vel[far] + DT * gvec, rtol=0, atol=1e-12)
