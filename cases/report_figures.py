"""The report's figures and tables (cases.report assembles them into report.md and report.html):
each maker reads back what the run wrote (offshore.nc, gauges.nc, boundary.nc, inundation.nc,
particles/step_*.h5, probes.nc, loads.nc, structure_*.png, summary.json) and returns its
figures and tables, or nothing when its source file is not there. The quantities derived
here are listed in cases.report's docstring."""
from __future__ import annotations

import io
import pathlib
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

DPI = 90                    # small figures keep the HTML a few MB at most
MAX_POINTS = 50_000         # particles drawn per panel
SNAPSHOTS = 4               # time slices of the particle snapshots
MAX_EMBED_WIDTH = 1000      # px: larger stage PNGs are scaled down before embedding


@dataclass
class Figure:
    key: str
    title: str
    caption: str
    png: bytes


@dataclass
class Table:
    title: str
    columns: list[str]
    rows: list[list]
    status_column: int | None = None      # a PASS/FAIL column gets coloured in the HTML


def _fmt(v) -> str:
    if v is None:
        return "–"
    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else "no"
    if isinstance(v, (int, np.integer)):
        return f"{int(v):,}"
    if isinstance(v, (float, np.floating)):
        v = float(v)
        if not np.isfinite(v):
            return str(v)
        return f"{v:.4g}"
    if isinstance(v, (list, tuple)):
        return ", ".join(_fmt(x) for x in v[:6]) + (" …" if len(v) > 6 else "")
    if isinstance(v, Mapping):
        return ", ".join(f"{k}: {_fmt(x)}" for k, x in list(v.items())[:6])
    return str(v)


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _png(fig) -> bytes:
    from matplotlib.ticker import MaxNLocator
    buf = io.BytesIO()
    try:
        for ax in fig.axes:
            if ax.get_label() != "<colorbar>" and ax.get_xscale() == "linear":
                ax.xaxis.set_major_locator(MaxNLocator(7))
                try:        # "+5.6e-1" offsets make levels unreadable; show the values
                    ax.ticklabel_format(axis="y", useOffset=False)
                except AttributeError:
                    pass
        fig.savefig(buf, format="png", dpi=DPI)
    finally:
        _plt().close(fig)
    return buf.getvalue()


def _open(path: pathlib.Path):
    import xarray as xr
    # time is "seconds since" a nominal epoch (offshore.output): read the seconds, not dates
    return xr.open_dataset(path, engine="netcdf4", decode_times=False)


def _is_strip(x, y) -> bool:
    """A channel a few cells wide: a profile along x says more than a map."""
    return min(len(x), len(y)) <= 5


def _extent(x, y):
    dx = (x[-1] - x[0]) / max(len(x) - 1, 1) if len(x) > 1 else 1.0
    dy = (y[-1] - y[0]) / max(len(y) - 1, 1) if len(y) > 1 else 1.0
    return [x[0] - dx / 2, x[-1] + dx / 2, y[0] - dy / 2, y[-1] + dy / 2]


def _label_map_axes(ax, ex) -> None:
    """x/y labels in m, or in km (ticks divided by 1000) for maps wider than 20 km."""
    if max(ex[1] - ex[0], ex[3] - ex[2]) <= 20e3:
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        return
    from matplotlib.ticker import FuncFormatter
    km = FuncFormatter(lambda v, _: f"{v / 1000:g}")
    ax.xaxis.set_major_formatter(km)
    ax.yaxis.set_major_formatter(km)
    ax.set_xlabel("x (km)")
    ax.set_ylabel("y (km)")


def _map_size(ex, width=8.5):
    ratio = (ex[3] - ex[2]) / max(ex[1] - ex[0], 1e-30)
    return (width, float(np.clip(width * ratio * 0.85 + 0.8, 2.5, 7.0))), 0.15 < ratio < 6.0


def _near_to_off(scene, pts):
    """Nearshore (x, y) to offshore coordinates: x_off = origin + R(theta) x_near."""
    c = scene.coupling
    if c is None:
        return pts
    th = np.radians(c.rotation)
    R = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    return np.asarray(pts, float) @ R.T + np.asarray(c.origin, float)


def _building_outlines(scene, frame: str = "near"):
    """Closed plan (x, y) polygons of the buildings; 'off' puts them in offshore coordinates."""
    near = scene.nearshore
    if near is None:
        return []
    out = []
    for b in near.buildings:
        (x0, y0), (x1, y1) = b.min[:2], b.max[:2]
        poly = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1], [x0, y0]], float)
        out.append((b.name, _near_to_off(scene, poly) if frame == "off" else poly))
    return out


# -- figures ----------------------------------------------------------------------------------
def _fig_eta_max(scene, out, summary):
    p = out / "offshore.nc"
    if not p.exists():
        return []
    plt = _plt()
    with _open(p) as ds:
        x, y = ds["x"].values, ds["y"].values
        em, z = ds["eta_max"].values.astype(float), ds["z"].values.astype(float)
    gx = gy = names = None
    if (out / "gauges.nc").exists():
        with _open(out / "gauges.nc") as g:
            if "x" in g.coords and "y" in g.coords:
                gx, gy, names = g["x"].values, g["y"].values, [str(n) for n in g["gauge"].values]
    line = np.asarray(scene.coupling.points, float) if scene.coupling is not None else None
    if _is_strip(x, y):
        j = len(y) // 2
        fig, ax = plt.subplots(figsize=(9.5, 3.2))
        ax.fill_between(x, np.minimum(z[j], 0) * 0 + z[j].min(), z[j], color="0.8", label="bed z")
        ax.plot(x, em[j], "b-", lw=1.2, label="eta_max")
        ax.axhline(0, color="k", lw=0.5)
        if line is not None:
            ax.axvline(line[0, 0], color="g", lw=1.5, label="coupling line")
        top = np.nanmax(em[j]) if np.isfinite(em[j]).any() else 1.0
        ax.set_ylim(max(z[j].min(), -4 * abs(top)), 1.6 * abs(top))
        ax.set_xlabel("x (m)")
        ax.set_ylabel("elevation (m)")
        ax.legend(fontsize=8, loc="upper right")
        kind = f"along the channel (row y = {y[j]:.3g} m)"
    else:
        ex = _extent(x, y)
        size, equal = _map_size(ex)
        fig, ax = plt.subplots(figsize=size)
        m = np.ma.masked_invalid(em)
        vmax = float(np.nanmax(np.abs(em))) if m.count() else 1.0
        im = ax.imshow(m, origin="lower", extent=ex, cmap="RdBu_r", vmin=-vmax, vmax=vmax,
                       interpolation="nearest", aspect="equal" if equal else "auto")
        fig.colorbar(im, ax=ax, label="eta_max (m)", shrink=0.9)
        if z.min() < 0 < z.max():
            ax.contour(x, y, z, levels=[0.0], colors="k", linewidths=0.8)
        if line is not None:
            ax.plot(line[:, 0], line[:, 1], "g-", lw=2, label="coupling line")
        for lv in ((summary.get("stages") or {}).get("offshore") or {}).get("levels", [])[1:]:
            a, b, c, d = lv["extent"]                    # a nest's cells, face to face
            ax.plot([a, b, b, a, a], [c, c, d, d, c], "m--", lw=1.0)
            ax.annotate(f"{lv['name']} ({lv['dx']:.3g} m)", (a, d), fontsize=7, color="m",
                        xytext=(2, 2), textcoords="offset points")
        if gx is not None:
            ax.plot(gx, gy, "k^", ms=5, label="gauges")
            for xi, yi, n in zip(gx, gy, names):
                ax.annotate(n, (xi, yi), fontsize=7, xytext=(3, 3), textcoords="offset points")
        if line is not None or gx is not None:
            ax.legend(fontsize=8, loc="upper left")
        _label_map_axes(ax, ex)
        kind = "map; black: coastline z = 0"
    ax.set_title("maximum water-surface elevation eta_max")
    fig.tight_layout()
    nested = bool(((summary.get("stages") or {}).get("offshore") or {}).get("levels"))
    return [Figure("eta_max", "Maximum water level offshore",
                   f"offshore.nc eta_max, {kind}"
                   + ("; green: the coupling line" if line is not None else "")
                   + ("; magenta dashed: the nested grids (each in offshore_<name>.nc)"
                      if nested and not _is_strip(x, y) else "") + ".", _png(fig))]


def _fig_gauges(scene, out, summary):
    p = out / "gauges.nc"
    if not p.exists():
        return []
    plt = _plt()
    with _open(p) as ds:
        t, eta = ds["time"].values.astype(float), ds["eta"].values
        names = [str(n) for n in ds["gauge"].values]
        u = ds["u"].values if "u" in ds else None
    rows = 2 if u is not None else 1
    fig, axes = plt.subplots(rows, 1, figsize=(9.5, 2.3 * rows + 0.5), sharex=True, squeeze=False)
    for k, n in enumerate(names):
        axes[0, 0].plot(t, eta[:, k], lw=1, label=n)
        if u is not None:
            axes[1, 0].plot(t, u[:, k], lw=1)
    axes[0, 0].set_ylabel("eta (m)")
    axes[0, 0].legend(fontsize=8, ncol=min(len(names), 4))
    if u is not None:
        axes[1, 0].set_ylabel("u (m/s)")
    axes[-1, 0].set_xlabel("time (s)")
    for a in axes[:, 0]:
        a.grid(alpha=0.3)
    fig.tight_layout()
    return [Figure("gauges", "Gauge series", f"gauges.nc: water level (and x-velocity) at "
                   f"{len(names)} gauge(s).", _png(fig))]


def _fig_boundary(scene, out, summary):
    p = out / "boundary.nc"
    if not p.exists():
        return []
    plt = _plt()
    with _open(p) as ds:
        t, h, u = ds["time"].values.astype(float), ds["h"].values, ds["u"].values
        xs, ys = ds["x"].values, ds["y"].values
    npt = h.shape[1]
    picks = sorted(set(np.round(np.linspace(0.1, 0.9, 4) * (npt - 1)).astype(int).tolist()))
    fig, axes = plt.subplots(2, 1, figsize=(9.5, 4.6), sharex=True)
    for k in picks:
        lab = f"point {k}: ({xs[k]:.4g}, {ys[k]:.4g}) m"
        axes[0].plot(t, h[:, k], lw=1, label=lab)
        axes[1].plot(t, u[:, k], lw=1)
    axes[0].set_ylabel("h (m)")
    axes[1].set_ylabel("u (m/s)")
    axes[1].set_xlabel("time (s)")
    axes[0].legend(fontsize=7)
    for a in axes:
        a.grid(alpha=0.3)
    fig.tight_layout()
    return [Figure("boundary", "Boundary series on the coupling line",
                   f"boundary.nc: depth h and velocity u at {len(picks)} of the {npt} points "
                   "along the coupling line.", _png(fig))]


def _fig_inundation(scene, out, summary):
    p = out / "inundation.nc"
    if not p.exists():
        return []
    plt = _plt()
    with _open(p) as ds:
        x, y = ds["x"].values, ds["y"].values
        d = ds["max_depth"].values.astype(float)
        z = ds["z"].values.astype(float) if "z" in ds else None
        site = None
        if "site_max_depth" in ds:
            site = (ds["x_site"].values, ds["y_site"].values,
                    ds["site_max_depth"].values.astype(float), ds["site_z"].values.astype(float))
    figs = [] if site is None else _fig_site_inundation(scene, *site)
    land = np.isfinite(d)
    if not land.any():
        return [Table("Inundation", ["note"], [["inundation.nc has no land cell (all NaN)"]])]
    if _is_strip(x, y):
        j = len(y) // 2
        cols = np.flatnonzero(land[j])
        fig, ax = plt.subplots(figsize=(9.5, 2.8))
        ax.plot(x[cols], d[j, cols], "b.-", ms=3)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("max depth (m)")
        ax.grid(alpha=0.3)
        kind = f"profile on land along row y = {y[j]:.3g} m"
    else:
        iy, ix = np.nonzero(land)
        sx, sy = slice(ix.min(), ix.max() + 1), slice(iy.min(), iy.max() + 1)
        xs, ys, dd = x[sx], y[sy], d[sy, sx]
        ex = _extent(xs, ys)
        size, equal = _map_size(ex)
        fig, ax = plt.subplots(figsize=size)
        frame = "off" if "offshore" in (summary.get("stages") or {}) and \
            summary["stages"]["offshore"].get("ran") else "near"
        outlines = _building_outlines(scene, frame)
        _depth_map(fig, ax, xs, ys, dd, None if z is None else z[sy, sx], outlines, ex, equal, 6)
        kind = ("map of the land cells (sea masked, tan: dry land); grey: bed contours"
                + ("; red: buildings" if outlines else ""))
    wet = np.nansum(d > 0)
    ax.set_title("maximum flow depth on land")
    fig.tight_layout()
    return figs + [Figure("inundation", "Inundation depth", f"inundation.nc max_depth, {kind}. "
                          f"{int(wet)} of {int(land.sum())} land cells were flooded, deepest "
                          f"{np.nanmax(d):.3g} m.", _png(fig))]


def _depth_map(fig, ax, x, y, d, z, outlines, ex, equal, levels, sea=None):
    """A max-depth map: wet cells in blues over tan dry land (``sea`` cells grey), ground
    contours, building outlines in red."""
    aspect = "equal" if equal else "auto"
    if sea is not None:
        from matplotlib.colors import ListedColormap
        ax.imshow(np.ma.masked_invalid(np.where(sea, 1.0, np.nan)), origin="lower", extent=ex,
                  cmap=ListedColormap(["#c9d3d9"]), interpolation="nearest", aspect=aspect)
    vmax = float(np.nanmax(d)) or 1.0
    im = ax.imshow(np.ma.masked_invalid(np.where(d > 0, d, np.nan)), origin="lower", extent=ex,
                   cmap="Blues", vmin=0, vmax=vmax, interpolation="nearest", aspect=aspect)
    ax.set_facecolor("#f1ead8")
    fig.colorbar(im, ax=ax, label="max depth (m)", shrink=0.9)
    if z is not None and z.max() > z.min():
        ax.contour(x, y, z, levels=levels, colors="0.4", linewidths=0.4)
    for name, poly in outlines:
        ax.plot(poly[:, 0], poly[:, 1], "r-", lw=1)
        ax.annotate(name, poly[2], fontsize=7, color="r")
    ax.set_xlim(ex[0], ex[1])
    ax.set_ylim(ex[2], ex[3])
    _label_map_axes(ax, ex)


def _fig_site_inundation(scene, x, y, d, z):
    """The nearshore model's map of the site (inundation.nc site_max_depth), buildings drawn."""
    plt = _plt()
    land = np.isfinite(d)
    if not land.any():
        return [Table("Inundation of the site", ["note"], [["the site raster has no land cell"]])]
    ex = _extent(x, y)
    size, equal = _map_size(ex)
    fig, ax = plt.subplots(figsize=size)
    _depth_map(fig, ax, x, y, d, z, _building_outlines(scene, "near"), ex, equal, 8, sea=~land)
    ax.set_title("maximum flow depth on the site (nearshore model)")
    fig.tight_layout()
    wet = int(np.nansum(d > 0))
    return [Figure("site_inundation", "Inundation of the site",
                   f"inundation.nc site_max_depth: the nearshore model's maxima on cells of "
                   f"{x[1] - x[0] if len(x) > 1 else 0:.3g} m (grey: sea, tan: dry land; lines: "
                   f"ground contours; red: buildings), nearshore frame. {wet} of "
                   f"{int(land.sum())} land cells were flooded, deepest {np.nanmax(d):.3g} m.",
                   _png(fig))]
