"""The pressure kernels alone, on a lattice block: the density pass gives rho0 on the lattice,
and the Laplacian operator of the pressure sweep, <lap p>_i = sum_j A_ij (p_i - p_j) / K
(DESIGN.md eq. 2 with A_ij = m_j (2/rho0) r_ij . grad W_ij / (r_ij^2 + eta^2) and K the
lattice constant of eisph.lattice_moments), is the exact Laplacian of a quadratic field where
the support is full.

Only the operator is tested, not the sweep's fixed point: with u* = 0 and alpha = 0 the
sweep's source B vanishes and one sweep returns p_new_i = sum_j A_ij p_j / sum_j A_ij, so
sum_j A_ij (p_i - p_j) = (sum_j A_ij) (p_i - p_new_i), and sum_j A_ij over a full support is
the lattice sum A."""
import numpy as np
import pytest

from nearshore.forms import FREE_SURFACE_FORMS as _FREE
from nearshore.pressure import density, pressure_sweep
from tests.nearshore.lattice import RHO0, Lattice

DT = 1.0e-3


def _sweep(L, p_old, use_list=0):
    n, dim = L.n, L.dim
    p_new = np.zeros(n)
    pressure_sweep(L.x, np.zeros((n, dim)), p_old, L.kind, L.mass, L.rho, L.free, n, dim,
                   *L.cell_args(), *L.list_args(use_list), L.h, L.kid, RHO0, 0.0, L.eta2, DT,
                   1.0 / L.M, 1.0 / L.K, L.A * L.K, _FREE["surface_mirror"][1], 1.0, p_new)
    return p_new


def _density(L, use_list=0):
    rho, free = np.zeros(L.n), np.zeros(L.n, dtype=np.int8)
    cmat = np.zeros((1, L.dim * L.dim))
    if use_list:
        for _ in range(2):                 # as EISPH.step: plan, fill, re-plan from the counts
            L.nlist.plan(L.n)
            density(L.x, L.kind, L.mass, L.n, L.dim, *L.cell_args(), L.h, L.kid, RHO0, 0.95,
                    1.0 / L.S, L.M, 1, rho, free, cmat, 0, *L.writer_args(1), 2.0 * L.h,
                    *L.walls_args())
            if L.nlist.overflowed(L.n) is not None:
                break
    else:
        density(L.x, L.kind, L.mass, L.n, L.dim, *L.cell_args(), L.h, L.kid, RHO0, 0.95,
                1.0 / L.S, L.M, 1, rho, free, cmat, 0, *L.writer_args(0), 2.0 * L.h,
                *L.walls_args())
    return rho, free


@pytest.mark.parametrize("kernel", ["wendland", "cubic"])
@pytest.mark.parametrize("dim", [2, 3])
def test_density_is_rho0_inside_the_lattice_and_flags_only_the_surface(dim, kernel):
    """<rho_i> = sum_j m_j W_ij / S = rho0 where the support is full; the block's outer
    layer (half its support empty) falls below 0.95 rho0 and is flagged free."""
    L = Lattice(dim, side=11 if dim == 2 else 8, kernel=kernel)
    rho, free = _density(L)
    np.testing.assert_allclose(rho[L.interior], RHO0, rtol=1e-12)
    outer = np.any(np.abs(np.abs(L.x) - np.abs(L.x).max()) < 1e-9, axis=1)
    assert free[outer].all() and not free[L.interior].any()
    assert np.all(rho[outer] < 0.95 * RHO0)


@pytest.mark.parametrize("kernel", ["wendland", "cubic"])
@pytest.mark.parametrize("dim", [2, 3])
def test_sweep_laplacian_of_a_quadratic_pressure_is_exact_inside_the_lattice(dim, kernel):
    L = Lattice(dim, side=13 if dim == 2 else 9, kernel=kernel)
    assert L.A < 0 and L.K > 0          # A_ij < 0 (DESIGN.md's sign note), K > 0
    rng = np.random.default_rng(2)
    b = rng.uniform(0.5, 2.0, dim) * 1.0e4          # p = p0 + sum_d b_d x_d^2 + cross + linear
    cross = 3.0e3 * L.x[:, 0] * L.x[:, 1]
    lin = L.x @ rng.uniform(-1.0, 1.0, dim) * 1.0e3
    p = 5.0e4 + (L.x ** 2) @ b + cross + lin        # > 0 everywhere: the sweep's cut at 0 is idle
    p_new = _sweep(L, p)
    lap = L.A * (p - p_new) / L.K
    exact = 2.0 * b.sum()
    np.testing.assert_allclose(lap[L.interior], exact, rtol=1e-9)
    # a linear field has no Laplacian: the sweep returns it unchanged inside
    p_lin = 5.0e4 + lin
    np.testing.assert_allclose(_sweep(L, p_lin)[L.interior], p_lin[L.interior], rtol=0,
                               atol=1e-9 * np.abs(p_lin).max())


def test_sweep_over_the_neighbour_list_equals_the_sweep_over_the_cells():
    """EISPHParams.neighbour_list: the density pass's list and the cell search give the same
    numbers bit for bit (here on a jittered block with a random pressure)."""
    L = Lattice(2, side=13)
    rng = np.random.default_rng(5)
    L.x += rng.uniform(-0.2, 0.2, L.x.shape) * L.dx
    L.grid.build(L.x, L.n)
    rho0, free0 = _density(L, use_list=0)
    rho1, free1 = _density(L, use_list=1)
    assert np.array_equal(rho0, rho1) and np.array_equal(free0, free1)
    L.rho[:] = rho0
    p = 1.0e3 * rng.random(L.n)
    assert np.array_equal(_sweep(L, p, use_list=0), _sweep(L, p, use_list=1))


@pytest.mark.parametrize("rejected", ["adami", "adami_div", "projection"])
def test_the_rejected_wall_pressure_variants_are_refused_naming_the_one_model(rejected):
    # measured and removed from the code (docs/eisph_findings.md): only "kinematic" stays
    from nearshore.eisph import EISPHParams
    with pytest.raises(ValueError, match=r"wall_pressure.*kinematic"):
        EISPHParams(dim=2, spacing=0.01, wall_pressure=rejected)
    assert EISPHParams(dim=2, spacing=0.01).wall_pressure == "kinematic"
