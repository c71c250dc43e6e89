"""CF-1.11 netCDF outputs of the offshore stage (DESIGN.md section 3) and a map of eta_max.

Files: ``offshore.nc`` (eta(time, y, x), eta_max(y, x), arrival_time(y, x), z(y, x)) and
``gauges.nc`` (eta(time, gauge), u, v, string coordinate gauge).  Data variables are
float32 with zlib compression; the coordinates x, y (m) and time (s) stay float64 so that
times and positions keep full precision.

Time units.  CF (section 4.4) wants a time coordinate in ``"<unit> since <epoch>"``, so
``time`` is written as ``"seconds since 1970-01-01 00:00:00"`` with the numbers still the
seconds since the start of the run (the first snapshot at 0): the epoch is nominal (no
calendar date is simulated) and is stated in the variable's ``comment``.  The epoch is the
Unix one so that a reader that decodes times keeps t = 0 at the numeric zero of
datetime64.  Plain ``xarray.open_dataset`` decodes the coordinate to datetime64
(1970-01-01T00:00:00 at the start); the seconds are ``xarray.open_dataset(path,
decode_times=False)["time"]`` or ``(ds.time - ds.time[0]) / numpy.timedelta64(1, "s")``.
Durations that are not coordinates (``arrival_time``) stay in ``"s"``.  The shared
attributes (:data:`TIME_ATTRS`, :data:`X_ATTRS`, :data:`Y_ATTRS`, :func:`cf_global_attrs`
with its ``history`` line) serve every netCDF writer of the project that may import
``offshore`` (coupling, cases).

Every file is written atomically: to ``path + ".part"`` in the same folder, then
``os.replace`` onto ``path``; a run killed mid-write leaves at most a ``.part`` file.
"""
from __future__ import annotations

import contextlib
import os
import pathlib

import numpy as np

__all__ = ["write_offshore", "write_gauges", "plot_eta_max", "atomic_path", "cf_global_attrs",
           "TIME_ATTRS", "TIME_UNITS", "X_ATTRS", "Y_ATTRS", "COORD_ENCODING"]

_ENC = {"dtype": "float32", "zlib": True, "complevel": 4}
#: the nominal epoch of every time coordinate sojo writes (module docstring)
TIME_EPOCH = "1970-01-01 00:00:00"
TIME_UNITS = f"seconds since {TIME_EPOCH}"
TIME_ATTRS = {"units": TIME_UNITS, "calendar": "standard", "units_metadata": "leap_seconds: none",
              "standard_name": "time", "axis": "T",
              "long_name": "time since the start of the simulation",
              "comment": f"t = 0 is the start of the simulation; the epoch {TIME_EPOCH} is "
                         "nominal (no calendar date is simulated), so the values are seconds "
                         "from the start (xarray: decode_times=False keeps them as numbers)"}
X_ATTRS = {"units": "m", "standard_name": "projection_x_coordinate", "axis": "X",
           "long_name": "x (east) in the scene's local Cartesian frame"}
Y_ATTRS = {"units": "m", "standard_name": "projection_y_coordinate", "axis": "Y",
           "long_name": "y (north) in the scene's local Cartesian frame"}
#: encoding of float coordinates: full precision and no _FillValue (CF 2.5.1: a coordinate
#: variable must not have one; xarray adds NaN as the fill value of floats by default)
COORD_ENCODING = {"dtype": "float64", "_FillValue": None}


def _version() -> str:
    try:
        from importlib.metadata import version
        return version("sojo")
    except Exception:        # running from a checkout that is not installed
        return "unknown version"


def cf_global_attrs(title: str, source: str, attrs=None) -> dict:
    """The global attributes of a sojo netCDF file: Conventions, title, source, institution,
    a ``history`` line (UTC time of writing, sojo's version) and ``attrs`` on top (values
    that are not numbers or strings are written as strings, booleans as 0/1)."""
    import datetime
    now = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")
    g = {"Conventions": "CF-1.11", "title": title, "source": source,
         "institution": "sojo (coupled multiscale tsunami toolkit)",
         "history": f"{now} written by sojo {_version()}"}
    for k, v in dict(attrs or {}).items():
        # netCDF attributes must be numbers, strings or arrays of them
        g[str(k)] = v if isinstance(v, (int, float, str, np.ndarray, list, tuple)) else str(v)
        if isinstance(v, bool):
            g[str(k)] = int(v)
    return g


@contextlib.contextmanager
def atomic_path(path):
    """Yield ``path + '.part'``; on success move it onto ``path``, on failure remove it."""
    path = pathlib.Path(path)
    part = path.with_name(path.name + ".part")
    try:
        yield part
        os.replace(part, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            part.unlink()
        raise


def _global_attrs(attrs, title):
    return cf_global_attrs(title, "sojo offshore shallow-water model", attrs)


def _write(ds, path):
    enc = {name: dict(_ENC) for name in ds.data_vars}
    for c in ds.coords:
        if ds[c].dtype.kind == "f":
            enc[c] = dict(COORD_ENCODING)
    with atomic_path(path) as part:
        ds.to_netcdf(part, engine="netcdf4", format="NETCDF4", encoding=enc)
    return pathlib.Path(path)


def write_offshore(path, x, y, times, eta_snapshots, eta_max, arrival_time, z, attrs=None):
    """Write offshore.nc; eta_snapshots (nt, ny, nx), the rest (ny, nx); NaN arrival = never reached."""
    import xarray as xr

    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    times = np.asarray(times, dtype=float)
    eta = np.asarray(eta_snapshots, dtype=float)
    shape2 = (y.size, x.size)
    if eta.shape != (times.size,) + shape2:
        raise ValueError(f"eta_snapshots has shape {eta.shape}; must be (time, y, x) = {(times.size,) + shape2}")
    for name, a in (("eta_max", eta_max), ("arrival_time", arrival_time), ("z", z)):
        if np.shape(a) != shape2:
            raise ValueError(f"{name} has shape {np.shape(a)}; must be (y, x) = {shape2}")
    ds = xr.Dataset(
        {
            "eta": (("time", "y", "x"), eta, {
                "units": "m", "standard_name": "sea_surface_height_above_mean_sea_level",
                "long_name": "water-surface elevation (bed elevation where dry)"}),
            "eta_max": (("y", "x"), np.asarray(eta_max, dtype=float), {
                "units": "m", "standard_name": "sea_surface_height_above_mean_sea_level",
                "cell_methods": "time: maximum", "long_name": "maximum water-surface elevation"}),
            "arrival_time": (("y", "x"), np.asarray(arrival_time, dtype=float), {
                "units": "s", "long_name": "first time |eta| exceeded the arrival threshold "
                                           "(NaN: never reached)"}),
            "z": (("y", "x"), np.asarray(z, dtype=float), {
                "units": "m", "standard_name": "height_above_mean_sea_level", "positive": "up",
                "long_name": "bed elevation (still water at 0)"}),
        },
        coords={"time": ("time", times, TIME_ATTRS), "x": ("x", x, X_ATTRS),
                "y": ("y", y, Y_ATTRS)},
        attrs=_global_attrs(attrs, "sojo offshore water levels"),
    )
    return _write(ds, path)


def write_gauges(path, names, times, eta, u, v, attrs=None, xs=None, ys=None):
    """Write gauges.nc: eta, u, v (time, gauge) with a string coordinate gauge (and x, y if given)."""
    import xarray as xr

    names = np.asarray([str(n) for n in names], dtype=object)
    times = np.asarray(times, dtype=float)
    want = (times.size, names.size)
    data = {}
    meta = {
        "eta": {"units": "m", "standard_name": "sea_surface_height_above_mean_sea_level",
                "long_name": "water-surface elevation at the gauge"},
        "u": {"units": "m s-1", "standard_name": "sea_water_x_velocity",
              "long_name": "depth-averaged velocity, east"},
        "v": {"units": "m s-1", "standard_name": "sea_water_y_velocity",
              "long_name": "depth-averaged velocity, north"},
    }
    for name, a in (("eta", eta), ("u", u), ("v", v)):
        a = np.asarray(a, dtype=float).reshape(want) if np.size(a) == np.prod(want) else np.asarray(a)
        if a.shape != want:
            raise ValueError(f"{name} has shape {a.shape}; must be (time, gauge) = {want}")
        data[name] = (("time", "gauge"), a, meta[name])
    coords = {"time": ("time", times, TIME_ATTRS),
              "gauge": ("gauge", names, {"long_name": "gauge name", "cf_role": "timeseries_id"})}
    if xs is not None and ys is not None:
        coords["x"] = ("gauge", np.asarray(xs, dtype=float),
                       {k: v for k, v in X_ATTRS.items() if k != "axis"})
        coords["y"] = ("gauge", np.asarray(ys, dtype=float),
                       {k: v for k, v in Y_ATTRS.items() if k != "axis"})
    ds = xr.Dataset(data, coords=coords,
                    attrs=_global_attrs(attrs, "sojo offshore gauges") | {"featureType": "timeSeries"})
    return _write(ds, path)


def _uniform(v: np.ndarray) -> bool:
    """Whether coordinates v (at least 2, increasing) are equally spaced."""
    d = np.diff(v)
    return v.size >= 2 and bool(np.all(d > 0)) and bool(np.ptp(d) <= 1e-9 * abs(d[0]))


def plot_eta_max(path_png, x, y, eta_max, z, extra_lines=()):
    """PNG map of eta_max with the coastline (z = 0 contour), written atomically.

    extra_lines: iterable of (xs, ys) or (xs, ys, label) polylines drawn on top (e.g. the
    coupling line).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    em = np.ma.masked_invalid(np.asarray(eta_max, dtype=float))
    z = np.asarray(z, dtype=float)
    span = (x[-1] - x[0], y[-1] - y[0])
    aspect = min(max(span[1] / span[0], 0.15), 3.0) if span[0] > 0 else 1.0
    fig, ax = plt.subplots(figsize=(8.0, 1.2 + 6.0 * aspect), dpi=110)
    try:
        vmax = float(np.nanmax(np.abs(em))) if em.count() else 1.0
        colours = dict(cmap="RdBu_r", vmin=-vmax or -1.0, vmax=vmax or 1.0)
        if _uniform(x) and _uniform(y):
            # a raster image: Agg draws pcolormesh's 10^6 quads one by one (0.55-0.7 s of a
            # 1000 x 1000 map against 0.22 s)
            hx, hy = (x[-1] - x[0]) / (2 * (x.size - 1)), (y[-1] - y[0]) / (2 * (y.size - 1))
            pm = ax.imshow(em, origin="lower", interpolation="nearest", aspect="auto",
                           extent=(x[0] - hx, x[-1] + hx, y[0] - hy, y[-1] + hy), **colours)
        else:
            pm = ax.pcolormesh(x, y, em, shading="nearest", **colours)
        fig.colorbar(pm, ax=ax, label="eta_max (m)")
        if z.min() < 0 < z.max():
            ax.contour(x, y, z, levels=[0.0], colors="k", linewidths=1.0)
        labelled = False
        for line in extra_lines:
            xs, ys, *rest = line
            ax.plot(xs, ys, "g-", lw=1.5, label=rest[0] if rest else None)
            labelled |= bool(rest)
        if labelled:
            ax.legend(loc="best")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_title("maximum water-surface elevation; black: coastline z = 0")
        ax.set_aspect("equal" if 0.15 < span[1] / max(span[0], 1e-30) < 3.0 else "auto")
        with atomic_path(path_png) as part:
            fig.savefig(part, format="png")
    finally:
        plt.close(fig)
    return pathlib.Path(path_png)
