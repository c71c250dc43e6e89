"""Sea-surface response to a sea-floor uplift: Kajiura (1963) filter, Tanioka & Satake (1996) term.

Kajiura filter.  For an instantaneous bed uplift u_z(x, y) under incompressible water of
constant depth H, the initial sea surface is

    eta_0 = F^-1[ F[u_z](k) / cosh(k H) ],     k = |(k_x, k_y)|,

which removes the short wavelengths (k H >~ 1) that the water column cannot transmit to
its surface; the k = 0 component (the displaced volume) passes unchanged.

Depth awareness.  The ocean's depth varies, so :func:`kajiura_filter` filters u_z with a
small set of representative depths H_0 = 0 (identity) < H_1 < ... < H_m, geometrically
spaced between the shallowest depth that matters and the deepest depth on the grid, and
then takes for each cell the interpolation in depth, through the nearest levels, of
the filtered fields at the cell's own depth (cubic Lagrange in log H, linear between
H_0 and H_1; see kajiura_filter).  For a constant depth this is the exact filter.  Land (depth <= 0) is treated as depth 0, i.e. unfiltered.

Wrap-around.  The transforms are taken on a zero-padded array so that the periodic
image of the field does not leak back: the spatial kernel of 1/cosh(k H) is
(1/2H) sech(pi r / 2H), which decays like exp(-pi r / 2H); a margin of 12 H_max (capped at
the grid's own size) leaves less than 1e-8 of it.  Volume that spreads beyond the grid's
edge is lost with the padding, as the water beyond the grid would carry it.

Horizontal term.  A horizontal bed motion (u_x, u_y) over a sloping bed of depth
H = -z adds the vertical displacement  u_h = u_x dH/dx + u_y dH/dy  at a fixed point
(Tanioka & Satake 1996), which is added to u_z before filtering.
"""
from __future__ import annotations

import numpy as np
from scipy import fft as sfft

__all__ = ["kajiura_filter", "cosh_filter", "horizontal_uplift"]

# Below this depth, in units of the grid spacing, 1/cosh(k H) >= 1/cosh(0.01 pi) differs
# from 1 by < 5e-4 at every resolved wavenumber, so such cells are left unfiltered.
_H_NEGLIGIBLE = 0.01
_PAD_DEPTHS = 12.0


def _inv_cosh(kH):
    # 1/cosh(x) = 2 e^-x / (1 + e^-2x), without overflow for large x
    e = np.exp(-kH)
    return 2.0 * e / (1.0 + e * e)


def _check(uz, dx, dy):
    uz = np.asarray(uz, dtype=float)
    if uz.ndim != 2:
        raise ValueError(f"uz has shape {uz.shape}; must be a 2D (ny, nx) array")
    for name, v in (("dx", dx), ("dy", dy)):
        if not np.isfinite(v) or v <= 0:
            raise ValueError(f"{name} = {v!r}; grid spacing must be finite and > 0 (m)")
    if not np.all(np.isfinite(uz)):
        raise ValueError("uz holds non-finite values; the uplift must be finite everywhere")
    return uz


def cosh_filter(uz, H: float, dx: float, dy: float, pad: int | None = None):
    """uz filtered by 1/cosh(k H) for one constant depth H (m), zero-padded FFT."""
    uz = _check(uz, dx, dy)
    ny, nx = uz.shape
    if H <= 0:
        return uz.copy()
    if pad is None:
        pad_x = min(nx, int(np.ceil(_PAD_DEPTHS * H / dx)))
        pad_y = min(ny, int(np.ceil(_PAD_DEPTHS * H / dy)))
    else:
        pad_x = pad_y = int(pad)
    Nx = sfft.next_fast_len(nx + pad_x, real=True)
    Ny = sfft.next_fast_len(ny + pad_y, real=True)
    spec = sfft.rfft2(uz, s=(Ny, Nx))
    kx = 2.0 * np.pi * sfft.rfftfreq(Nx, dx)
    ky = 2.0 * np.pi * sfft.fftfreq(Ny, dy)
    k = np.sqrt(kx[None, :] ** 2 + ky[:, None] ** 2)
    spec *= _inv_cosh(k * H)
    return sfft.irfft2(spec, s=(Ny, Nx))[:ny, :nx]


def kajiura_filter(uz, depth, dx: float, dy: float, levels: int | None = None):
    """Kajiura (1963) sea-surface elevation eta_0 from the bed uplift uz over depth H.

    Parameters
    ----------
    uz : (ny, nx) array, bed uplift (m).
    depth : float or (ny, nx) array, water depth H >= 0 (m); values <= 0 (land) count as 0.
    dx, dy : grid spacing (m).
    levels : number of representative depths H_1..H_m for a variable depth (default:
        geometric spacing with a ratio <= 1.5 between neighbours, at least 4).

    Between the levels, eta_0 at a cell of depth H is the cubic Lagrange interpolation
    in log H through the four nearest levels (measured: <= 4e-4 of the peak uplift
    against one exact filter per depth, 100-5000 m, ratio 1.5); below H_1 (which is the
    shallowest wet depth, at least 0.01 min(dx, dy)) it is linear between the unfiltered
    uplift at H = 0 and the H_1 filter.  A constant depth uses the exact filter once.

    Returns eta_0, (ny, nx).
    """
    uz = _check(uz, dx, dy)
    H = np.broadcast_to(np.asarray(depth, dtype=float), uz.shape)
    if not np.all(np.isfinite(H)):
        raise ValueError("depth holds non-finite values; water depth must be finite")
    H = np.maximum(H, 0.0)
    h_max = float(H.max())
    h_lo = _H_NEGLIGIBLE * min(dx, dy)
    if h_max <= h_lo:
        return uz.copy()
    if float(H.min()) == h_max:
        return cosh_filter(uz, h_max, dx, dy)
    h_min = max(float(H[H > h_lo].min()), h_lo)
    if levels is None:
        levels = max(4, int(np.ceil(np.log(h_max / h_min) / np.log(1.5))) + 1)
    levels = int(levels)
    if levels < 1:
        raise ValueError(f"levels = {levels!r}; need at least 1 representative depth")
    if h_max / h_min < 1.0 + 1e-6:
        levels = 1
    Hk = np.geomspace(h_min, h_max, levels)
    logk = np.log(Hk)
    n_st = min(4, levels)
    shallow = H < h_min
    deep = ~shallow
    t = np.log(np.where(deep, H, h_min))
    # first stencil node of each deep cell: nearest n_st levels around its interval
    j = np.clip(np.searchsorted(logk, t, side="right") - 1, 0, levels - 1)
    first = np.clip(j - (n_st - 1) // 2, 0, levels - n_st)
    # Lagrange basis weights W[p] of stencil node first + p, at each cell's log-depth t
    nodes = [logk[first + m] for m in range(n_st)]
    W = np.ones((n_st,) + uz.shape)
    for p in range(n_st):
        for m in range(n_st):
            if m != p:
                W[p] *= (t - nodes[m]) / (nodes[p] - nodes[m])
    eta = np.where(shallow, 1.0 - H / h_min, 0.0) * uz      # unfiltered part at H < H_1
    for k in range(levels):
        pos = k - first                                       # level k's place in the stencil
        use = deep & (pos >= 0) & (pos < n_st)
        if not use.any() and k > 0:
            continue
        F = cosh_filter(uz, Hk[k], dx, dy)
        if k == 0:
            eta[shallow] += (H[shallow] / h_min) * F[shallow]
        wk = np.take_along_axis(W, np.clip(pos, 0, n_st - 1)[None], axis=0)[0]
        eta[use] += wk[use] * F[use]
    return eta


def horizontal_uplift(ux, uy, z, dx: float, dy: float):
    """Tanioka & Satake (1996) vertical displacement u_h = ux dH/dx + uy dH/dy, H = -z.

    ux, uy: horizontal bed displacement (m, east and north); z: bed elevation (m, positive
    up), all (ny, nx); the slope is taken with second-order centred differences
    (one-sided at the edges).  Returns u_h (m), to be added to the vertical uplift.
    """
    z = np.asarray(z, dtype=float)
    ux = np.asarray(ux, dtype=float)
    uy = np.asarray(uy, dtype=float)
    if z.ndim != 2 or ux.shape != z.shape or uy.shape != z.shape:
        raise ValueError(f"ux {ux.shape}, uy {uy.shape} and z {z.shape} must be equal 2D shapes")
    for name, v in (("dx", dx), ("dy", dy)):
        if not np.isfinite(v) or v <= 0:
            raise ValueError(f"{name} = {v!r}; grid spacing must be finite and > 0 (m)")
    if min(z.shape) < 2:
        raise ValueError(f"z has shape {z.shape}; need at least 2 nodes each way for a slope")
    dHdy, dHdx = np.gradient(-z, dy, dx)
    return ux * dHdx + uy * dHdy
