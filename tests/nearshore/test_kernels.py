"""SPH kernels: normalisation, gradient against finite differences of W, partition of unity on a lattice."""
import math

import numpy as np
import pytest
from scipy import integrate

from nearshore.kernels import SUPPORT, kernel_by_name


@pytest.mark.parametrize("name", ["wendland", "cubic"])
@pytest.mark.parametrize("dim", [2, 3])
def test_kernel_integrates_to_one(name, dim):
    k = kernel_by_name(name, dim)
    h = 0.7
    shell = (lambda r: 2 * math.pi * r) if dim == 2 else (lambda r: 4 * math.pi * r * r)
    val, _ = integrate.quad(lambda r: k.w(r, h) * shell(r), 0, SUPPORT * h, limit=200)
    assert abs(val - 1.0) < 1e-10


@pytest.mark.parametrize("name", ["wendland", "cubic"])
@pytest.mark.parametrize("dim", [2, 3])
def test_derivative_matches_finite_difference_and_vanishes_at_support(name, dim):
    k = kernel_by_name(name, dim)
    h = 1.3
    for r in np.linspace(0.05, 2.5, 23):
        fd = (k.w(r + 1e-6, h) - k.w(r - 1e-6, h)) / 2e-6
        assert abs(k.dw_dr(r, h) - fd) < 1e-6 * max(1.0, abs(fd))
        assert k.dw_dr(r, h) <= 0.0
    assert k.w(SUPPORT * h, h) == 0.0 and k.dw_dr(SUPPORT * h * 1.01, h) == 0.0


@pytest.mark.parametrize("name", ["wendland", "cubic"])
@pytest.mark.parametrize("dim", [2, 3])
def test_gradient_vector_is_the_derivative_of_w(name, dim):
    """grad_i W(|r_i - r_j|) = dW/dr r_ij / r (the form every hot loop uses) equals the central
    difference of W in r_i, component by component: checked against W itself, not against
    the formula. (Antisymmetry, grad_j W_ij = -grad_i W_ij, is then a property of this radial
    form; that the pair sums built on it conserve momentum is checked in test_momentum.py.)"""
    k = kernel_by_name(name, dim)
    rng = np.random.default_rng(1)
    h, eps = 1.0, 1e-6
    for _ in range(50):
        ri, rj = rng.uniform(-1, 1, dim), rng.uniform(-1, 1, dim)
        rij = ri - rj
        r = np.linalg.norm(rij)
        if not 0.05 < r < 1.95 * h:
            continue
        grad_i = k.dw_dr(r, h) * rij / r
        fd_i = np.array([(k.w(np.linalg.norm(ri + eps * e - rj), h)
                          - k.w(np.linalg.norm(ri - eps * e - rj), h)) / (2 * eps)
                         for e in np.eye(dim)])
        scale = max(1.0, np.abs(fd_i).max())
        assert np.allclose(grad_i, fd_i, rtol=0, atol=1e-6 * scale)


@pytest.mark.parametrize("name", ["wendland", "cubic"])
@pytest.mark.parametrize("dim", [2, 3])
def test_partition_of_unity_on_lattice(name, dim):
    """sum_j V_j W(r - r_j) = 1 within 2% at any point of a lattice (h = 1.3 dx), and the
    lattice sum of V_j grad W vanishes by symmetry at a lattice point."""
    k = kernel_by_name(name, dim)
    dx = 1.0
    h = 1.3 * dx
    ax = np.arange(-5, 6) * dx
    pts = np.stack([g.ravel() for g in np.meshgrid(*([ax] * dim), indexing="ij")], axis=1)
    rng = np.random.default_rng(0)
    for _ in range(10):
        x = rng.uniform(-0.5, 0.5, dim)
        d = np.linalg.norm(pts - x, axis=1)
        s = sum(k.w(r, h) for r in d) * dx ** dim
        assert abs(s - 1.0) < 0.02
    d = np.linalg.norm(pts, axis=1)
    g = sum(k.dw_dr(r, h) * p / r for r, p in zip(d, pts) if r > 0)
    assert np.allclose(g, 0.0, atol=1e-12)


def test_unknown_kernel_is_refused():
    with pytest.raises(ValueError, match="kernel"):
        kernel_by_name("gauss", 2)


@pytest.mark.parametrize("name", ["wendland", "cubic"])
@pytest.mark.parametrize("dim", [2, 3])
def test_division_free_forms_match_w_and_dw(name, dim):
    """The hot loops' w_q(q) and f_q(q) = (dW/dr)/r equal w_k and dw_k / r to round-off."""
    from nearshore.kernels import dw_k, f_q, kernel_id, kernel_norm, w_k, w_q
    kid, h = kernel_id(name), 0.028
    s = kernel_norm(h, kid, dim)
    for r in np.linspace(1e-4, 2.1 * h, 57):
        q = r / h
        assert w_q(q, kid, s) == pytest.approx(w_k(r, h, kid, dim), rel=1e-13, abs=1e-300)
        assert f_q(q, kid, s / h ** 2) * r == pytest.approx(dw_k(r, h, kid, dim), rel=1e-13,
                                                            abs=1e-300)
