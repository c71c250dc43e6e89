"""The coastal boundary: h, u, v (and eta) sampled along the coupling line at every offshore
step, written to boundary.nc, and read back as a series interpolated in time and along the line.

The line is a polyline in offshore coordinates (x = const, y = const, or given points),
sampled at points spaced about one offshore cell apart along its arc length s. Values at a
point are bilinear in the offshore grid (offshore.gauges.Gauges holds the weights). The
nearshore frame is tied to the offshore one by an origin and a rotation theta (degrees,
counter-clockwise): x_off = origin + R(theta) x_near.
"""
from __future__ import annotations

import math
import pathlib

import numpy as np

from offshore.gauges import Gauges


def line_points(points, spacing: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points along the polyline `points` about `spacing` apart: (x, y, s)."""
    pts = np.asarray(points, dtype=float)
    seg = np.hypot(*np.diff(pts, axis=0).T)
    s_nodes = np.concatenate([[0.0], np.cumsum(seg)])
    n = max(int(math.ceil(s_nodes[-1] / spacing)) + 1, 2)
    s = np.linspace(0.0, s_nodes[-1], n)
    return np.interp(s, s_nodes, pts[:, 0]), np.interp(s, s_nodes, pts[:, 1]), s


class BoundarySampler:
    """on_step callback of the offshore run: records h, u, v, eta along the line each step.

    On nested grids (``hierarchy``: an ``offshore.nesting.NestedShallowWater``) each point
    reads the finest level whose nodes surround it (``offshore.nesting.finest_level``): the
    line sees the coast of the finest grid over it."""

    def __init__(self, xs, ys, s, x, y, attrs=None, hierarchy=None):
        self.xs, self.ys, self.s = np.asarray(xs), np.asarray(ys), np.asarray(s)
        self.hierarchy = hierarchy
        n = len(self.xs)
        if hierarchy is None:
            self.level = np.zeros(n, dtype=int)
            grids = {0: (x, y)}
        else:
            from offshore.nesting import finest_level
            self.level = finest_level(hierarchy.levels, self.xs, self.ys)
            grids = {int(k): (hierarchy.levels[int(k)].geometry.x,
                              hierarchy.levels[int(k)].geometry.y)
                     for k in np.unique(self.level)}
        # Gauges interpolates any three fields with fixed bilinear weights: reuse it per level
        self._groups = []
        for k, (gx, gy) in grids.items():
            idx = np.flatnonzero(self.level == k)
            self._groups.append((k, idx, Gauges([f"p{i}" for i in idx], self.xs[idx],
                                                self.ys[idx], gx, gy)))
        self._n = 0
        self._t = np.empty(256)
        self._data = np.empty((4, 256, n))
        self.attrs = dict(attrs or {})

    @classmethod
    def from_line(cls, line, offshore_dx, x, y, hierarchy=None):
        """The coupling line (a :class:`coupling.site.HandoverLine`), sampled ``line.samples``
        points along it, or about one cell of the finest level over it apart (one offshore
        cell ``offshore_dx`` without nests)."""
        c = line
        dx = offshore_dx
        if hierarchy is not None:
            from offshore.nesting import finest_level
            pts = np.asarray(c.points, float)
            probe = line_points(pts, min(lv.geometry.dx for lv in hierarchy.levels))
            lev = finest_level(hierarchy.levels, probe[0], probe[1])
            dx = min(hierarchy.levels[int(k)].geometry.dx for k in np.unique(lev))
        spacing = dx if not c.samples else None
        if c.samples:
            pts = np.asarray(c.points)
            length = float(np.hypot(*np.diff(pts, axis=0).T).sum())
            spacing = length / max(c.samples - 1, 1)
        xs, ys, s = line_points(c.points, spacing)
        attrs = {"origin_x": c.origin[0], "origin_y": c.origin[1], "rotation_deg": c.rotation,
                 "line_axis": c.axis}
        out = cls(xs, ys, s, x, y, attrs=attrs, hierarchy=hierarchy)
        if hierarchy is not None:
            names = [hierarchy.levels[int(k)].name for k in out.level]
            out.attrs["levels_read"] = ", ".join(
                f"{nm} ({names.count(nm)} points)" for nm in dict.fromkeys(names))
        return out

    def _grow(self):
        cap = 2 * self._t.size
        self._t = np.concatenate([self._t, np.empty(cap - self._t.size)])
        grown = np.empty((4, cap, self._data.shape[2]))
        grown[:, : self._n] = self._data[:, : self._n]
        self._data = grown

    def record(self, t: float, h, u, v, eta) -> None:
        """A sample of single-grid fields (flat or (ny, nx)) at time t."""
        self.record_levels(t, {0: (h, u, v, eta)})

    def record_levels(self, t: float, fields) -> None:
        """A sample at time t from ``fields[level] = (h, u, v, eta)``."""
        if self._n == self._t.size:
            self._grow()
        self._t[self._n] = t
        for k, idx, gauges in self._groups:
            h, u, v, eta = fields[k]
            self._data[:3, self._n, idx] = gauges.sample(h, u, v)
            self._data[3, self._n, idx] = gauges.sample(eta, eta, eta)[0]
        self._n += 1

    def __call__(self, t, sw):
        if self.hierarchy is None:
            f = sw.grid.at_node
            self.record(t, f["surface_water__depth"], f["surface_water__x_velocity"],
                        f["surface_water__y_velocity"], f["water_surface__elevation"])
            return
        fields = {}
        for k, _, _ in self._groups:
            f = self.hierarchy.levels[k].sw.grid.at_node
            fields[k] = (f["surface_water__depth"], f["surface_water__x_velocity"],
                         f["surface_water__y_velocity"], f["water_surface__elevation"])
        self.record_levels(t, fields)

    @property
    def times(self):
        return self._t[: self._n]

    def write(self, path: pathlib.Path) -> pathlib.Path:
        d = self._data[:, : self._n]
        return write_boundary(path, self.times, d[0], d[1], d[2], d[3], self.xs, self.ys,
                              self.s, self.attrs)


def write_boundary(path, times, h, u, v, eta, xs, ys, s, attrs=None) -> pathlib.Path:
    import xarray as xr

    from offshore.output import COORD_ENCODING, TIME_ATTRS, atomic_path, cf_global_attrs
    ds = xr.Dataset(
        {"h": (("time", "point"), np.asarray(h, dtype=np.float64),
               {"units": "m", "long_name": "water depth on the coupling line",
                "standard_name": "sea_floor_depth_below_sea_surface"}),
         "u": (("time", "point"), np.asarray(u, dtype=np.float64),
               {"units": "m s-1", "standard_name": "sea_water_x_velocity"}),
         "v": (("time", "point"), np.asarray(v, dtype=np.float64),
               {"units": "m s-1", "standard_name": "sea_water_y_velocity"}),
         "eta": (("time", "point"), np.asarray(eta, dtype=np.float64),
                 {"units": "m", "standard_name": "sea_surface_height_above_mean_sea_level"}),
         "x": (("point",), np.asarray(xs, dtype=float),
               {"units": "m", "standard_name": "projection_x_coordinate",
                "long_name": "x (east) of the point in the offshore grid's frame"}),
         "y": (("point",), np.asarray(ys, dtype=float),
               {"units": "m", "standard_name": "projection_y_coordinate",
                "long_name": "y (north) of the point in the offshore grid's frame"}),
         "s": (("point",), np.asarray(s, dtype=float),
               {"units": "m", "long_name": "arc length along the coupling line"})},
        coords={"time": ("time", np.asarray(times, dtype=float), TIME_ATTRS)},
        attrs=cf_global_attrs("sojo coupling boundary series",
                              "sojo offshore shallow-water model, sampled on the coupling line",
                              attrs))
    path = pathlib.Path(path)
    with atomic_path(path) as part:
        ds.to_netcdf(part, engine="netcdf4", encoding={"time": dict(COORD_ENCODING)})
    return path


def _check_series(name: str, data: dict, dims: dict) -> None:
    """The shapes and values a boundary series must have (BoundarySeries.open)."""
    t = data["time"]
    if t.ndim != 1 or t.size < 2:
        raise ValueError(f"{name}: time has {t.size} value(s); a series needs at least 2")
    if not np.all(np.diff(t) > 0):
        k = int(np.flatnonzero(np.diff(t) <= 0)[0])
        raise ValueError(f"{name}: time must increase; it goes {t[k]:g} -> {t[k + 1]:g} s at "
                         f"index {k}")
    npt = data["x"].size
    for v in ("x", "y", "s"):
        if v in data and dims[v] != ("point",):
            raise ValueError(f"{name}: '{v}' has dimensions {dims[v]}; must be (point,)")
        if v in data and data[v].size != npt:
            raise ValueError(f"{name}: '{v}' has {data[v].size} points, x has {npt}")
    for v in ("h", "u", "v", "eta"):
        if v not in data:
            continue
        if dims[v] != ("time", "point") or data[v].shape != (t.size, npt):
            raise ValueError(f"{name}: '{v}' has dimensions {dims[v]} and shape "
                             f"{data[v].shape}; must be (time, point) = ({t.size}, {npt})")
    for v, a in data.items():
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{name}: '{v}' holds {int((~np.isfinite(a)).sum())} NaN or "
                             "infinite values")
    if np.any(data["h"] < 0):
        raise ValueError(f"{name}: 'h' (water depth) is negative at "
                         f"{int((data['h'] < 0).sum())} value(s), down to {data['h'].min():.4g} m")


class BoundarySeries:
    """boundary.nc read back: h, u, v at (t, s), linear in time and along the line."""

    def __init__(self, times, s, h, u, v, eta=None, xs=None, ys=None, attrs=None):
        self.times, self.s = np.asarray(times, float), np.asarray(s, float)
        self.h, self.u, self.v = (np.asarray(a, float) for a in (h, u, v))
        self.eta = None if eta is None else np.asarray(eta, float)
        self.xs, self.ys = xs, ys
        self.attrs = dict(attrs or {})

    @classmethod
    def open(cls, path):
        """Read boundary.nc; a file that is not one -- unreadable, truncated, a variable
        missing or of the wrong shape, times not increasing, values not finite -- is refused
        with a ValueError that says what is wrong."""
        import xarray as xr
        path = pathlib.Path(path)
        if not path.is_file():
            raise ValueError(f"boundary series {path} does not exist")
        if path.stat().st_size == 0:
            raise ValueError(f"boundary series {path}: the file is empty (0 bytes)")
        try:
            # decode_times=False: time is read as the seconds it holds ("seconds since" a
            # nominal epoch, offshore.output), not as datetime64
            ds = xr.open_dataset(path, decode_times=False)
        except (OSError, ValueError, RuntimeError) as err:
            raise ValueError(f"boundary series {path}: cannot be read as netCDF "
                             f"({type(err).__name__}: {str(err)[:120]}); the file is truncated, "
                             "damaged or not a netCDF file") from None
        with ds:
            for v in ("h", "u", "v", "x", "y"):
                if v not in ds:
                    raise ValueError(f"{path.name}: variable '{v}' is missing; a boundary series "
                                     "needs h, u, v (time, point) and x, y (point)")
            try:
                data = {v: np.asarray(ds[v].values, float) for v in
                        ("h", "u", "v", "eta", "x", "y", "s") if v in ds}
                data["time"] = np.asarray(ds["time"].values, float)
                dims = {v: ds[v].dims for v in data if v != "time"}
                attrs = dict(ds.attrs)
            except (OSError, RuntimeError, ValueError, TypeError, KeyError) as err:
                raise ValueError(f"boundary series {path}: its data cannot be read "
                                 f"({type(err).__name__}: {str(err)[:200]}); the file is "
                                 "truncated or damaged") from None
        _check_series(path.name, data, dims)
        s = data["s"] if "s" in data else np.concatenate(
            [[0.0], np.cumsum(np.hypot(np.diff(data["x"]), np.diff(data["y"])))])
        return cls(data["time"], s, data["h"], data["u"], data["v"], data.get("eta"),
                   data["x"], data["y"], attrs)

    def covers(self, t0: float, t1: float) -> bool:
        return self.times[0] <= t0 + 1e-12 and self.times[-1] >= t1 - 1e-9

    def at(self, t: float, s) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """h, u, v at time t and arc lengths s (clamped to the series' ends)."""
        k = int(np.clip(np.searchsorted(self.times, t) - 1, 0, len(self.times) - 2))
        w = (t - self.times[k]) / max(self.times[k + 1] - self.times[k], 1e-300)
        w = min(max(w, 0.0), 1.0)
        out = []
        for a in (self.h, self.u, self.v):
            row = (1 - w) * a[k] + w * a[k + 1]
            out.append(np.interp(s, self.s, row))
        return tuple(out)

    def volume_through(self, t0: float, t1: float, width_of_point=None) -> float:
        """Volume (m^3) that crossed the line towards -x (shoreward) between t0 and t1:
        -int int h u_n ds dt with trapezoids, u_n the component along +x of the line normal."""
        m = (self.times >= t0 - 1e-12) & (self.times <= t1 + 1e-12)
        t = self.times[m]
        q = -(self.h[m] * self.u[m])                       # shoreward unit discharge, m^2/s
        per_t = np.trapezoid(q, self.s, axis=1) if len(self.s) > 1 else q[:, 0] * (width_of_point or 1.0)
        return float(np.trapezoid(per_t, t))
