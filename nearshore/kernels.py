"""SPH smoothing kernels W(r, h) and dW/dr, 2D and 3D, as numba functions.

Both kernels have support radius ``SUPPORT * h`` with SUPPORT = 2 and q = r / h:

Wendland C2 (default; Wendland 1995, Dehnen & Aly 2012), positive Fourier transform so no
pairing instability at large neighbour counts:
    W = sigma (1 - q/2)^4 (2 q + 1),            sigma_2D = 7 / (4 pi h^2), sigma_3D = 21 / (16 pi h^3)
    dW/dr = -5 sigma q (1 - q/2)^3 / h

Cubic spline (Monaghan & Lattanzio 1985):
    W = sigma (1 - 3/2 q^2 + 3/4 q^3)  for q < 1,  sigma (2 - q)^3 / 4  for 1 <= q < 2
    sigma_2D = 10 / (7 pi h^2), sigma_3D = 1 / (pi h^3)

In the hot loops the kernel is chosen by an integer ``kid`` (WENDLAND = 0, CUBIC = 1)
through ``w_k(r, h, kid, dim)`` / ``dw_k``; the branch is perfectly predictable.
"""
from __future__ import annotations

import math
from collections import namedtuple

from numba import njit

SUPPORT = 2.0
WENDLAND, CUBIC = 0, 1
_NAMES = {"wendland": WENDLAND, "wendland_c2": WENDLAND, "cubic": CUBIC, "cubic_spline": CUBIC}


@njit(cache=True, inline="always")
def _sigma(h, kid, dim):
    if kid == WENDLAND:
        if dim == 2:
            return 7.0 / (4.0 * math.pi * h * h)
        return 21.0 / (16.0 * math.pi * h * h * h)
    if dim == 2:
        return 10.0 / (7.0 * math.pi * h * h)
    return 1.0 / (math.pi * h * h * h)


@njit(cache=True, inline="always")
def w_k(r, h, kid, dim):
    q = r / h
    if q >= 2.0:
        return 0.0
    s = _sigma(h, kid, dim)
    if kid == WENDLAND:
        t = 1.0 - 0.5 * q
        return s * t * t * t * t * (2.0 * q + 1.0)
    if q < 1.0:
        return s * (1.0 - 1.5 * q * q + 0.75 * q * q * q)
    t = 2.0 - q
    return s * 0.25 * t * t * t


@njit(cache=True, inline="always")
def dw_k(r, h, kid, dim):
    q = r / h
    if q >= 2.0:
        return 0.0
    s = _sigma(h, kid, dim)
    if kid == WENDLAND:
        t = 1.0 - 0.5 * q
        return -5.0 * s * q * t * t * t / h
    if q < 1.0:
        return s * (-3.0 * q + 2.25 * q * q) / h
    t = 2.0 - q
    return -0.75 * s * t * t / h


@njit(cache=True, inline="always")
def kernel_norm(h, kid, dim):
    """sigma, the normalisation of W (W = sigma f(q)); the hot loops take it, 1/h and
    sigma/h^2 once per call and evaluate W and (dW/dr)/r from q = r/h by ``w_q``/``f_q``."""
    return _sigma(h, kid, dim)


@njit(cache=True, inline="always")
def w_q(q, kid, s):
    """W at q = r/h, s = sigma (the same as ``w_k`` without its divisions)."""
    if q >= 2.0:
        return 0.0
    if kid == WENDLAND:
        t = 1.0 - 0.5 * q
        t2 = t * t
        return s * t2 * t2 * (2.0 * q + 1.0)
    if q < 1.0:
        return s * (1.0 - q * q * (1.5 - 0.75 * q))
    t = 2.0 - q
    return s * 0.25 * t * t * t


@njit(cache=True, inline="always")
def f_q(q, kid, s2):
    """(dW/dr) / r at q = r/h, s2 = sigma / h^2.  Wendland C2: -5 s2 (1 - q/2)^3, finite at
    r = 0 and free of divisions; cubic: s2 (-3 + 9/4 q) for q < 1, -3/4 s2 (2 - q)^2 / q."""
    if q >= 2.0:
        return 0.0
    if kid == WENDLAND:
        t = 1.0 - 0.5 * q
        return -5.0 * s2 * t * t * t
    if q < 1.0:
        return s2 * (-3.0 + 2.25 * q)
    t = 2.0 - q
    return -0.75 * s2 * t * t / q


def kernel_id(name: str) -> int:
    key = str(name).lower()
    if key not in _NAMES:
        raise ValueError(f"kernel={name!r} is not allowed; use 'wendland' or 'cubic'")
    return _NAMES[key]


Kernel = namedtuple("Kernel", "name kid dim support w dw_dr")


def _make(kid, dim):
    @njit(cache=False)
    def w(r, h):
        return w_k(r, h, kid, dim)

    @njit(cache=False)
    def dw_dr(r, h):
        return dw_k(r, h, kid, dim)

    return w, dw_dr


_CACHE = {}


def kernel_by_name(name: str, dim: int) -> Kernel:
    """Kernel(name, kid, dim, support, w(r, h), dw_dr(r, h)) with numba-compiled w, dw_dr."""
    kid = kernel_id(name)
    if dim not in (2, 3):
        raise ValueError(f"dim={dim!r} is not allowed: use 2 or 3")
    key = (kid, dim)
    if key not in _CACHE:
        w, dw = _make(kid, dim)
        _CACHE[key] = Kernel(str(name).lower(), kid, dim, SUPPORT, w, dw)
    return _CACHE[key]
