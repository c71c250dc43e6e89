"""Bathymetry: a landlab ``RasterModelGrid`` with the bed elevation ``topographic__elevation``.

The bed elevation z (m) is positive up; still water lies at z = 0, so the still-water depth is
``max(0, -z)``.  Nodes are the cell centres of the shallow-water solver: node spacing ``dx``,
``nx = round((xmax - xmin)/dx) + 1`` columns, ``ny = round((ymax - ymin)/dx) + 1`` rows (at least
2: landlab refuses a single row, and a two-row grid with walls north and south is a 1D channel).

Profiles (DESIGN.md section 3):

- ``flat``: ``depth`` (>= 0; 0 is a dry bed) -> z = -depth.
- ``plane_beach``: ``depth``, ``slope``, ``shore_x`` (0) -> z = max(-depth, -slope (x - shore_x));
  the sea lies towards +x, the bed rises through z = 0 at ``shore_x`` and on onto land towards -x.
- ``parabolic_bowl``: ``h0``, ``a``, ``x0`` (0), ``y0`` (0) -> z = -h0 (1 - r^2/a^2), r the distance
  from (x0, y0) (Thacker 1981).
- ``conical_island``: ``depth``, ``radius_base``, ``radius_top``, ``height``, ``x0``, ``y0`` -> a
  truncated cone standing on a flat bed at -depth: z = -depth + height for r <= radius_top,
  linear down to -depth at r = radius_base (Briggs et al. 1995 geometry when height > depth).
- ``{file, variable}``: a netCDF DEM on coordinates ``x`` and ``y`` (m), bed elevation positive up,
  read with xarray and bilinearly interpolated onto the nodes.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:     # landlab (and the matplotlib it imports) only where a grid is made
    from landlab import RasterModelGrid

__all__ = ["make_grid", "bed_elevation", "bed_at", "PROFILES"]

# Each profile: required keys, optional keys with defaults.
PROFILES: dict[str, tuple[tuple[str, ...], dict[str, float]]] = {
    "flat": (("depth",), {}),
    "plane_beach": (("depth", "slope"), {"shore_x": 0.0}),
    "parabolic_bowl": (("h0", "a"), {"x0": 0.0, "y0": 0.0}),
    "conical_island": (("depth", "radius_base", "radius_top", "height"), {"x0": 0.0, "y0": 0.0}),
}
_POSITIVE = {"depth", "slope", "h0", "a", "radius_base", "height"}


def _number(key: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"bathymetry.{key} = {value!r}: expected a finite number")
    return float(value)


def _profile_params(bathymetry: Mapping) -> tuple[str, dict[str, float]]:
    name = bathymetry["profile"]
    if name not in PROFILES:
        raise ValueError(
            f"bathymetry.profile = {name!r}: unknown profile; allowed: {sorted(PROFILES)} "
            "or {file, variable}"
        )
    required, optional = PROFILES[name]
    allowed = set(required) | set(optional) | {"profile"}
    for key in bathymetry:
        if key not in allowed:
            raise ValueError(
                f"bathymetry.{key}: unknown key for profile {name!r}; allowed: {sorted(allowed)}"
            )
    params = dict(optional)
    for key in required:
        if key not in bathymetry:
            raise ValueError(f"bathymetry.{key}: missing, profile {name!r} needs {list(required)}")
    for key in bathymetry:
        if key == "profile":
            continue
        params[key] = _number(key, bathymetry[key])
        # a flat bed may be dry (depth 0: Ritter's dam break onto a dry bed)
        if name == "flat" and key == "depth":
            if params[key] < 0.0:
                raise ValueError(f"bathymetry.depth = {params[key]!r}: must be >= 0")
        elif key in _POSITIVE and params[key] <= 0.0:
            raise ValueError(f"bathymetry.{key} = {params[key]!r}: must be > 0")
    if name == "conical_island":
        if params["radius_top"] < 0.0 or params["radius_top"] >= params["radius_base"]:
            raise ValueError(
                f"bathymetry.radius_top = {params['radius_top']!r}: must be in [0, radius_base)"
            )
    return name, params


def bed_elevation(name: str, params: Mapping[str, float], x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Bed elevation z(x, y) (m, positive up) of an analytic profile (see the module docstring)."""
    if name == "flat":
        return np.full(np.broadcast(x, y).shape, -params["depth"])
    if name == "plane_beach":
        z = -params["slope"] * (x - params["shore_x"])
        return np.maximum(z, -params["depth"]) + 0.0 * y
    r2 = (x - params["x0"]) ** 2 + (y - params["y0"]) ** 2
    if name == "parabolic_bowl":
        return -params["h0"] * (1.0 - r2 / params["a"] ** 2)
    if name == "conical_island":
        r = np.sqrt(r2)
        rb, rt = params["radius_base"], params["radius_top"]
        frac = np.clip((rb - r) / (rb - rt), 0.0, 1.0)
        return -params["depth"] + params["height"] * frac
    raise ValueError(f"bathymetry.profile = {name!r}: unknown profile; allowed: {sorted(PROFILES)}")


def _read_dem(bathymetry: Mapping, base_dir: str, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    import xarray as xr

    for key in bathymetry:
        if key not in ("file", "variable"):
            raise ValueError(f"bathymetry.{key}: unknown key for a DEM; allowed: ['file', 'variable']")
    if "variable" not in bathymetry:
        raise ValueError("bathymetry.variable: missing, a DEM needs {file, variable}")
    path = os.path.join(base_dir, str(bathymetry["file"]))
    if not os.path.isfile(path):
        raise ValueError(f"bathymetry.file = {bathymetry['file']!r}: no such file ({path})")
    var = bathymetry["variable"]
    with xr.open_dataset(path) as ds:
        if var not in ds.variables:
            raise ValueError(
                f"bathymetry.variable = {var!r}: not in {bathymetry['file']!r} "
                f"(it has {sorted(map(str, ds.data_vars))})"
            )
        da = ds[var]
        if set(da.dims) != {"x", "y"}:
            raise ValueError(
                f"bathymetry.variable = {var!r}: dims {da.dims}, expected ('y', 'x')"
            )
        da = da.transpose("y", "x").sortby("x").sortby("y").load()
    z = np.asarray(da.values, dtype=np.float64)
    if not np.all(np.isfinite(z)):
        raise ValueError(f"bathymetry.variable = {var!r}: the DEM has NaN or infinite values")
    xs, ys = np.asarray(da["x"].values, float), np.asarray(da["y"].values, float)
    tol = 1e-9 * max(1.0, float(np.ptp(x)), float(np.ptp(y)))
    if x.min() < xs[0] - tol or x.max() > xs[-1] + tol or y.min() < ys[0] - tol or y.max() > ys[-1] + tol:
        raise ValueError(
            f"bathymetry.file = {bathymetry['file']!r}: the DEM covers x [{xs[0]}, {xs[-1]}], "
            f"y [{ys[0]}, {ys[-1]}], which does not cover the grid x [{x.min()}, {x.max()}], "
            f"y [{y.min()}, {y.max()}]"
        )
    return _bilinear(xs, ys, z, x, y)


def _bilinear(xs, ys, z, x, y):
    """Bilinear interpolation of z(ys, xs) at points (x, y) inside the table (clamped at the edges)."""
    def weights(axis, p):
        if axis.size == 1:
            return np.zeros(p.shape, int), np.zeros(p.shape, int), np.zeros(p.shape)
        i = np.clip(np.searchsorted(axis, p) - 1, 0, axis.size - 2)
        w = np.clip((p - axis[i]) / (axis[i + 1] - axis[i]), 0.0, 1.0)
        return i, i + 1, w

    i0, i1, wx = weights(xs, x)
    j0, j1, wy = weights(ys, y)
    return ((1 - wy) * ((1 - wx) * z[j0, i0] + wx * z[j0, i1])
            + wy * ((1 - wx) * z[j1, i0] + wx * z[j1, i1]))


def bed_at(bathymetry: Mapping, x: np.ndarray, y: np.ndarray, base_dir: str = ".") -> np.ndarray:
    """Bed elevation z (m, positive up) at points (x, y): a profile or a DEM, as ``make_grid``."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    if "profile" in bathymetry:
        return bed_elevation(*_profile_params(bathymetry), x, y)
    return _read_dem(bathymetry, base_dir, x, y)


def make_grid(extent, dx: float, bathymetry: Mapping, base_dir: str = ".") -> RasterModelGrid:
    """A ``RasterModelGrid`` over ``extent = (xmin, xmax, ymin, ymax)`` (m) with node spacing ``dx``
    and the at-node field ``topographic__elevation`` from ``bathymetry`` (see the module docstring).
    """
    if isinstance(dx, bool) or not isinstance(dx, (int, float)) or not math.isfinite(dx) or dx <= 0:
        raise ValueError(f"dx = {dx!r}: must be a finite number > 0")
    try:
        xmin, xmax, ymin, ymax = (float(v) for v in extent)
    except (TypeError, ValueError):
        raise ValueError(f"extent = {extent!r}: expected [xmin, xmax, ymin, ymax] in metres") from None
    if not all(math.isfinite(v) for v in (xmin, xmax, ymin, ymax)):
        raise ValueError(f"extent = {extent!r}: values must be finite")
    if not xmax > xmin:
        raise ValueError(f"extent = {extent!r}: xmax must be > xmin")
    if not ymax > ymin:
        raise ValueError(f"extent = {extent!r}: ymax must be > ymin")
    nx = int(round((xmax - xmin) / dx)) + 1
    ny = int(round((ymax - ymin) / dx)) + 1
    if nx < 2 or ny < 2:
        raise ValueError(
            f"extent = {extent!r} with dx = {dx!r}: gives {ny} x {nx} nodes; need at least 2 each"
        )
    if not isinstance(bathymetry, Mapping):
        raise ValueError(f"bathymetry = {bathymetry!r}: expected a table")
    from .raster import raster_grid
    grid = raster_grid((ny, nx), dx, (xmin, ymin))
    x, y = grid.x_of_node, grid.y_of_node
    if "profile" in bathymetry:
        name, params = _profile_params(bathymetry)
        z = bed_elevation(name, params, x, y)
    elif "file" in bathymetry:
        z = _read_dem(bathymetry, base_dir, x, y)
    else:
        raise ValueError(
            f"bathymetry = {dict(bathymetry)!r}: needs 'profile' (one of {sorted(PROFILES)}) "
            "or 'file' and 'variable'"
        )
    grid.add_field("topographic__elevation", np.ascontiguousarray(z, dtype=np.float64),
                   at="node", units="m", clobber=True)
    return grid
