"""Kajiura (1963) filter and the Tanioka & Satake (1996) horizontal term."""
import numpy as np
import pytest
from scipy import integrate

from offshore.kajiura import cosh_filter, horizontal_uplift, kajiura_filter


def _gaussian(n, dx, a):
    x = (np.arange(n) - (n - 1) / 2) * dx
    X, Y = np.meshgrid(x, x)
    return X, Y, np.exp(-(X ** 2 + Y ** 2) / a ** 2)


def _hankel_filtered_gaussian(r, a, H):
    """Exact eta_0(r) for uz = exp(-r^2/a^2) over depth H (Hankel transform).

    F[uz](k) = pi a^2 exp(-k^2 a^2 / 4), so
    eta_0(r) = (a^2 / 2) int_0^inf k J0(k r) exp(-k^2 a^2 / 4) / cosh(k H) dk.
    """
    from scipy.special import j0

    def f(k):
        return k * j0(k * r) * np.exp(-k * k * a * a / 4) / np.cosh(k * H)

    val, _ = integrate.quad(f, 0.0, 14.0 / a, limit=400, epsabs=1e-14, epsrel=1e-12)
    return 0.5 * a * a * val


def test_constant_depth_filter_equals_exact_inverse_cosh_spectrum():
    dx, a, H = 0.25, 2.0, 3.0
    X, Y, uz = _gaussian(161, dx, a)
    eta = kajiura_filter(uz, H, dx, dx)
    c = 80
    for i in (0, 4, 8, 16):
        exact = _hankel_filtered_gaussian(i * dx, a, H)
        assert abs(eta[c, c + i] - exact) < 1e-8, (i, eta[c, c + i], exact)


def test_flat_bottom_filter_conserves_volume():
    dx, a, H = 50.0, 400.0, 200.0
    _, _, uz = _gaussian(201, dx, a)
    uz = uz - 0.4 * np.roll(uz, 30, axis=1)      # uplift and subsidence
    eta = kajiura_filter(uz, H, dx, dx)
    assert abs(eta.sum() - uz.sum()) < 1e-10 * np.abs(uz).sum()


def test_wide_source_is_unchanged_and_narrow_source_attenuated():
    dx, H = 0.5, 1.0
    # wide: a = 40 H -> peak reduced by about 2 (H/a)^2 (second moment of the spectrum)
    _, _, uz = _gaussian(401, dx, 40.0)
    eta = kajiura_filter(uz, H, dx, dx)
    assert np.max(np.abs(eta - uz)) < 3 * 2 * (1 / 40.0) ** 2
    assert abs((1 - eta[200, 200]) / (2 * (1 / 40.0) ** 2) - 1) < 0.05
    # narrow: a = H / 2 -> the surface barely feels it, peak matches the exact value
    _, _, uz = _gaussian(161, 0.05, 0.5)
    eta = kajiura_filter(uz, H, 0.05, 0.05)
    exact = _hankel_filtered_gaussian(0.0, 0.5, H)
    assert eta[80, 80] < 0.3
    assert abs(eta[80, 80] - exact) < 1e-6


def test_variable_depth_filter_uses_local_depth():
    # Two halves of very different depth: far from the step each half sees the
    # constant-depth filter of its own depth.
    dx = 100.0
    n = 241
    X, Y, _ = _gaussian(n, dx, 1.0)
    uz = np.exp(-((X + 6000) ** 2 + Y ** 2) / 1500 ** 2) + np.exp(-((X - 6000) ** 2 + Y ** 2) / 1500 ** 2)
    H = np.where(X < 0, 4000.0, 200.0)
    eta = kajiura_filter(uz, H, dx, dx)
    deep = cosh_filter(uz, 4000.0, dx, dx)
    shallow = cosh_filter(uz, 200.0, dx, dx)
    c = n // 2
    assert abs(eta[c, c - 60] - deep[c, c - 60]) < 1e-12
    assert abs(eta[c, c + 60] - shallow[c, c + 60]) < 1e-12
    assert deep[c, c - 60] < 0.8 * shallow[c, c + 60]   # deep water smooths more
    # land (negative depth) is left unfiltered
    land = kajiura_filter(uz, np.where(X < 0, -5.0, 3000.0), dx, dx)
    assert np.array_equal(land[:, : c - 1], uz[:, : c - 1])


def test_variable_depth_interpolation_error_is_small_between_levels():
    # Depth varying smoothly: compare with brute force (one filter per distinct depth)
    dx = 200.0
    _, _, uz = _gaussian(81, dx, 1500.0)
    H = np.linspace(100.0, 5000.0, 81)[None, :].repeat(81, axis=0)
    eta = kajiura_filter(uz, H, dx, dx)
    brute = np.empty_like(uz)
    for i in range(81):
        brute[:, i] = cosh_filter(uz, H[0, i], dx, dx)[:, i]
    # cubic interpolation in log H between levels 1.5 apart: measured 4.0e-4
    assert np.max(np.abs(eta - brute)) < 1e-3 * uz.max()


def test_horizontal_term_on_uniform_slope():
    dx, dy, slope = 10.0, 20.0, 0.05
    x = np.arange(30) * dx
    y = np.arange(20) * dy
    X, Y = np.meshgrid(x, y)
    z = -(100.0 + slope * X - 0.02 * Y)      # depth H = 100 + 0.05 x - 0.02 y
    ux = np.full_like(z, 2.0)
    uy = np.full_like(z, -3.0)
    uh = horizontal_uplift(ux, uy, z, dx, dy)
    assert np.allclose(uh, 2.0 * slope + (-3.0) * (-0.02), rtol=0, atol=1e-12)


def test_bad_inputs_are_refused():
    with pytest.raises(ValueError, match="dx"):
        kajiura_filter(np.zeros((4, 4)), 10.0, 0.0, 1.0)
    with pytest.raises(ValueError, match="2D"):
        kajiura_filter(np.zeros(4), 10.0, 1.0, 1.0)


def test_validate_kajiura_reports_pass():
    from cases.checks.offshore import validate_kajiura

    r = validate_kajiura()
    assert r["passed"] and r["error"] < 1e-8 and r["volume_rel_error"] < 1e-10
