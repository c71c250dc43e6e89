"""Initial conditions of the offshore stage (DESIGN.md section 3, `offshore.source`).

All fields are on the grid's nodes, shape (ny, nx), with bed elevation z (m, positive up)
and still water at z = 0.  eta is the water-surface elevation; where a node is dry
(depth h = eta - z = 0) eta equals the (possibly moved) bed.

Types:
- ``okada``: bed moves by dz = u_z (+ u_h, Tanioka & Satake, if ``horizontal``); over the
  water (h0 = max(-z, 0) > 0) the sea surface is eta = K[dz] (Kajiura filter over depth
  h0 if ``kajiura``, else dz itself); dry nodes stay dry on the moved bed z + dz.
- ``gaussian``: eta = A exp(-r^2 / radius^2) over water.
- ``solitary``: eta = H sech^2(k (x - x0)), k = sqrt(3 H / (4 d^3)), c = sqrt(g (d + H)),
  u = +-c eta / (d + eta) towards ``direction``; d = -z at x0 (mean over y).
- ``dam_break``: depth h_left for x < x0, h_right for x >= x0, at rest.
- ``file``: eta (and optional u, v) from a netCDF file on coordinates x, y, linearly
  interpolated onto the grid.
"""
from __future__ import annotations

import dataclasses
import pathlib
from collections.abc import Mapping

import numpy as np

from .kajiura import horizontal_uplift, kajiura_filter
from .okada import fault_displacement

__all__ = ["InitialState", "initial_condition", "GRAVITY"]

GRAVITY = 9.81

_KEYS = {
    "okada": ({"faults"}, {"kajiura", "horizontal", "poisson"}),
    "gaussian": ({"amplitude", "x0", "y0", "radius"}, set()),
    "solitary": ({"height", "x0"}, {"direction"}),
    "dam_break": ({"x0", "h_left", "h_right"}, set()),
    "file": ({"file"}, {"eta", "u", "v"}),
}


@dataclasses.dataclass(frozen=True)
class InitialState:
    """Initial water surface eta, velocities u (east), v (north) and bed change dz; (ny, nx), m and m/s."""

    eta: np.ndarray
    u: np.ndarray
    v: np.ndarray
    dz: np.ndarray


def _num(source, key, positive=False, nonneg=False):
    v = source[key]
    if isinstance(v, bool):
        raise ValueError(f"source.{key} = {v!r}; must be a number")
    try:
        v = float(v)
    except (TypeError, ValueError):
        raise ValueError(f"source.{key} = {v!r}; must be a number") from None
    if not np.isfinite(v):
        raise ValueError(f"source.{key} = {v!r}; must be finite")
    if positive and v <= 0:
        raise ValueError(f"source.{key} = {v!r}; must be > 0")
    if nonneg and v < 0:
        raise ValueError(f"source.{key} = {v!r}; must be >= 0")
    return v


def _spacing(a, name):
    d = np.diff(a)
    if a.ndim != 1 or a.size < 2 or np.any(d <= 0):
        raise ValueError(f"{name} must be a 1-D increasing array of at least 2 node coordinates")
    if not np.allclose(d, d[0], rtol=1e-6, atol=0):
        raise ValueError(f"{name} must be uniformly spaced (spacing ranges {d.min():g}..{d.max():g})")
    return float(d[0])


def _surface(eta, z, wet):
    """eta where wet and above the bed, else the bed itself (dry)."""
    wet = wet & (eta > z)
    return np.where(wet, eta, z), wet


def initial_condition(source: Mapping, x, y, z, base_dir=".") -> InitialState:
    """Initial state for a source mapping (see module docstring) on nodes x (nx,), y (ny,), z (ny, nx)."""
    if not isinstance(source, Mapping):
        raise ValueError(f"source = {source!r}; must be a mapping with a 'type'")
    kind = source.get("type")
    if kind not in _KEYS:
        raise ValueError(f"source.type = {kind!r}; allowed: {', '.join(sorted(_KEYS))}")
    need, opt = _KEYS[kind]
    missing = sorted(need - set(source))
    if missing:
        raise ValueError(f"source (type {kind}): missing key(s) {', '.join(missing)}")
    extra = sorted(set(source) - need - opt - {"type"})
    if extra:
        raise ValueError(f"source (type {kind}): unknown key(s) {', '.join(map(str, extra))}; "
                         f"allowed: {', '.join(sorted(need | opt))}")
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    z = np.asarray(z, dtype=float)
    dx, dy = _spacing(x, "x"), _spacing(y, "y")
    if z.shape != (y.size, x.size):
        raise ValueError(f"z has shape {z.shape}; must be (ny, nx) = ({y.size}, {x.size})")
    if not np.all(np.isfinite(z)):
        raise ValueError("z holds non-finite values")
    X, Y = np.meshgrid(x, y)
    zero = np.zeros_like(z)
    h0 = np.maximum(-z, 0.0)
    wet0 = h0 > 0

    if kind == "okada":
        for key in ("kajiura", "horizontal"):
            if key in source and not isinstance(source[key], bool):
                raise ValueError(f"source.{key} = {source[key]!r}; must be true or false")
        poisson = _num(source, "poisson", positive=True) if "poisson" in source else 0.25
        faults = source["faults"]
        if isinstance(faults, Mapping) or not hasattr(faults, "__iter__"):
            raise ValueError(f"source.faults = {faults!r}; must be a list of fault mappings")
        ux, uy, uz = fault_displacement(X, Y, faults, poisson=poisson)
        dz = uz + (horizontal_uplift(ux, uy, z, dx, dy) if source.get("horizontal", True) else 0.0)
        rise = kajiura_filter(dz, h0, dx, dy) if source.get("kajiura", True) else dz
        eta, _ = _surface(rise, z + dz, wet0)
        return InitialState(eta, zero, zero.copy(), dz)

    if kind == "gaussian":
        A = _num(source, "amplitude")
        x0, y0 = _num(source, "x0"), _num(source, "y0")
        radius = _num(source, "radius", positive=True)
        bump = A * np.exp(-((X - x0) ** 2 + (Y - y0) ** 2) / radius ** 2)
        eta, _ = _surface(bump, z, wet0)
        return InitialState(eta, zero, zero.copy(), zero.copy())

    if kind == "solitary":
        Hs = _num(source, "height", positive=True)
        x0 = _num(source, "x0")
        direction = source.get("direction", "west")
        if direction not in ("west", "east"):
            raise ValueError(f"source.direction = {direction!r}; allowed: west, east")
        if not (x[0] <= x0 <= x[-1]):
            raise ValueError(f"source.x0 = {x0!r}; must lie in the grid [{x[0]}, {x[-1]}]")
        d = -float(np.mean([np.interp(x0, x, row) for row in z]))
        if d <= 0:
            raise ValueError(f"source.x0 = {x0!r}: the bed there is at z = {-d:g} m; "
                             f"a solitary wave needs water (z < 0) at its crest")
        k = np.sqrt(3.0 * Hs / (4.0 * d ** 3))
        c = np.sqrt(GRAVITY * (d + Hs))
        wave = Hs / np.cosh(k * (X - x0)) ** 2
        eta, wet = _surface(wave, z, wet0)
        sign = -1.0 if direction == "west" else 1.0
        u = np.where(wet, sign * c * wave / (d + wave), 0.0)
        return InitialState(eta, u, zero, zero.copy())

    if kind == "dam_break":
        x0 = _num(source, "x0")
        hl = _num(source, "h_left", nonneg=True)
        hr = _num(source, "h_right", nonneg=True)
        h = np.where(X < x0, hl, hr)
        eta = np.where(h > 0, z + h, z)
        return InitialState(eta, zero, zero.copy(), zero.copy())

    # file
    return _from_file(source, x, y, z, base_dir, zero)


COVER_TOLERANCE = 1e-6    # of a grid cell: how far a file's coordinates may fall short


def covers(fx, fy, x, y) -> bool:
    """Whether a file on coordinates (fx, fy) covers the grid nodes x, y (1D, ascending), up
    to COVER_TOLERANCE of a cell: coordinates made by summing or ``numpy.arange`` miss an
    edge by rounding (78.34999999999971 for 78.35), which is no gap in the data."""
    fx, fy, x, y = (np.asarray(a, dtype=float) for a in (fx, fy, x, y))
    dx = float(np.min(np.diff(x))) if x.size > 1 else 1.0
    dy = float(np.min(np.diff(y))) if y.size > 1 else dx
    tx, ty = COVER_TOLERANCE * dx, COVER_TOLERANCE * dy
    return bool(fx.min() <= x[0] + tx and fx.max() >= x[-1] - tx
                and fy.min() <= y[0] + ty and fy.max() >= y[-1] - ty)


def _from_file(source, x, y, z, base_dir, zero):
    import xarray as xr

    path = pathlib.Path(str(source["file"]))
    if not path.is_absolute():
        path = pathlib.Path(base_dir) / path
    if not path.is_file():
        raise ValueError(f"source.file = {str(source['file'])!r}: no such file ({path})")
    names = {"eta": source.get("eta", "eta"), "u": source.get("u"), "v": source.get("v")}
    out = {}
    with xr.open_dataset(path) as ds:
        for q, var in names.items():
            if var is None:
                continue
            if var not in ds:
                raise ValueError(f"source.{q} = {var!r}: {path.name} has no such variable "
                                 f"(has {', '.join(map(str, ds.data_vars))})")
            da = ds[var]
            if set(da.dims) != {"x", "y"}:
                raise ValueError(f"source.{q} = {var!r}: dims are {da.dims}; must be (y, x)")
            fx, fy = da["x"].values, da["y"].values
            if not covers(fx, fy, x, y):
                raise ValueError(f"source.file = {str(source['file'])!r}: covers x {fx.min()}..{fx.max()}, "
                                 f"y {fy.min()}..{fy.max()}; the grid needs x {x[0]}..{x[-1]}, y {y[0]}..{y[-1]}")
            # nodes within the rounding tolerance outside the file's edge take its edge value
            xi = np.clip(x, fx.min(), fx.max())
            yi = np.clip(y, fy.min(), fy.max())
            vals = da.interp(x=xi, y=yi, method="linear").transpose("y", "x").values.astype(float)
            if not np.all(np.isfinite(vals)):
                raise ValueError(f"source.{q} = {var!r}: non-finite values on the grid")
            out[q] = vals
    eta, wet = _surface(out["eta"], z, out["eta"] > z)
    u = np.where(wet, out.get("u", zero), 0.0)
    v = np.where(wet, out.get("v", zero), 0.0)
    return InitialState(eta, u, v, zero.copy())
