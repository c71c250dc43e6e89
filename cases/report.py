"""The run report: report.md and a self-contained report.html for one output folder.

Everything is read back from the files of DESIGN.md section 3 (offshore.nc, gauges.nc,
boundary.nc, inundation.nc, particles/step_*.h5, probes.nc, loads.nc, structure_*.png) and
from the run's summary, so the report shows what the run wrote, not what it meant to write.
A figure appears only when its source file exists.

report.html carries every figure as a base64 PNG data URI with inline CSS and no external
resource, so the one file can be mailed or archived. An inline script writes
``data-loaded="N/M"`` on <body> once the page has loaded (N of M images decoded with a
non-zero natural width) and ``data-natural-widths`` (each image's decoded width, px): the
browser test reads them from the dumped DOM. report.md links the
same figures as PNG files in ``report_figures/``. Every file is written to ``NAME.part``
first and then renamed, like the pipeline's other outputs.

Quantities derived here (not in the files):
- water inside a building: the fluid particles whose position lies inside the building's
  inner box (min + wall, max - wall in plan and below the roof, from its base up: the ground
  is its floor); volume V = N dp^dim (m^3 in 3D, m^2 per metre in 2D);
- resolution and convergence (cases.resolution): the fullest mean depth of water inside
  each building and the flow depth in front of each loaded one, in particle spacings; with a
  spacing study shipped beside the scene file (``<stem>_study.csv``) each quantity's change
  from this run's spacing to the finest studied and between the two finest;
- growth exponent of the time per step: the slope b of the least-squares fit
  log t_step = a + b log N over the steps (b < 1: time grows more slowly than the count).
"""
from __future__ import annotations

import base64
import datetime
import html
import io
import os
import pathlib
import re
from collections.abc import Mapping, MutableMapping
from dataclasses import dataclass, field

import numpy as np

DPI = 90                    # small figures keep the HTML a few MB at most
MAX_POINTS = 50_000         # particles drawn per panel
SNAPSHOTS = 4               # time slices of the particle snapshots
from . import snapshots as _snapshots
from .snapshots import _Frame, _particle_files, _read_particles, _read_stride  # noqa: F401
MAX_EMBED_WIDTH = 1000      # px: larger stage PNGs are scaled down before embedding
FIGURE_DIR = "report_figures"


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


@dataclass
class Section:
    title: str
    items: list = field(default_factory=list)


# -- entry point ------------------------------------------------------------------------------
def write_report(scene, out_dir, summary: Mapping) -> tuple[pathlib.Path, pathlib.Path]:
    """Write ``report.md`` and ``report.html`` into ``out_dir``; returns their paths.

    scene: the run's :class:`cases.scene.Scene`; summary: the summary dict the pipeline builds
    (the body of summary.json). Figures that fail to draw are listed in a "Warnings" section
    instead of stopping the run, which has already produced its outputs; a mutable summary
    gets a ``report`` block (file names, figure count, HTML size, warnings).
    """
    out = pathlib.Path(out_dir)
    if not out.is_dir():
        raise ValueError(f"out_dir={str(out)!r}: must be an existing folder "
                         "(a run's output folder)")
    if not isinstance(summary, Mapping):
        raise ValueError(f"summary={type(summary).__name__}: must be a mapping (the body of "
                         "summary.json)")
    sections = [Section("Run", _header_tables(scene, summary))]
    warnings: list[str] = []
    for title, maker in _MAKERS:
        try:
            items = maker(scene, out, summary)
        except Exception as err:        # a broken figure must not hide the others
            warnings.append(f"{title}: could not be drawn ({type(err).__name__}: {err})")
            continue
        if items:
            sections.append(Section(title, items))
    if warnings:                                   # right under the header, where they are seen
        table = Table("Warnings", ["message"], [[w] for w in warnings])
        sections.insert(1, Section("Warnings", [table]))
    figs = [it for s in sections for it in s.items if isinstance(it, Figure)]
    fig_dir = out / FIGURE_DIR
    if figs:
        fig_dir.mkdir(exist_ok=True)
        for f in figs:
            _atomic_write(fig_dir / f"{f.key}.png", f.png)
    title = f"sojo run report: {scene.name}"
    md_path, html_path = out / "report.md", out / "report.html"
    _atomic_write(md_path, _render_md(title, scene, sections).encode())
    _atomic_write(html_path, _render_html(title, scene, sections).encode())
    if isinstance(summary, MutableMapping):       # summary.json is written after the report
        summary["report"] = {"md": md_path.name, "html": html_path.name, "figures": len(figs),
                             "html_bytes": html_path.stat().st_size, "warnings": warnings}
    return md_path, html_path


def _atomic_write(path: pathlib.Path, data: bytes) -> None:
    part = path.with_name(path.name + ".part")
    part.write_bytes(data)
    os.replace(part, path)


# -- header -----------------------------------------------------------------------------------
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


def _header_tables(scene, summary: Mapping) -> list:
    items = []
    stages = summary.get("stages", {}) or {}
    run_rows = [["scene", scene.name], ["description", scene.description or "–"],
                ["scene file", summary.get("scene_file") or "–"],
                ["duration (s)", _fmt(scene.duration)], ["outputs", ", ".join(scene.outputs)],
                ["report written", datetime.datetime.now().isoformat(timespec="seconds")]]
    if "wall_s" in summary:
        run_rows.append(["total wall time (s)", _fmt(summary["wall_s"])])
    m = summary.get("machine")
    if isinstance(m, Mapping):
        run_rows.append(["machine", _fmt(m)])
    if "failed" in summary:
        run_rows.append(["FAILED", _fmt(summary["failed"])])
    items.append(Table("Scene", ["", ""], run_rows))

    rows = []
    order = [k for k in ("offshore", "nearshore", "loads") if k in stages]
    for name, st in ((k, stages[k]) for k in order + [k for k in stages if k not in order]):
        ran = bool(st.get("ran"))
        dt = (f"{_fmt(st['dt_min'])} – {_fmt(st['dt_max'])}" if "dt_min" in st and "dt_max" in st
              else "–")
        parts = st.get("particles_max")
        if parts is None and "particles_start" in st:
            parts = st["particles_start"]
        reason = st.get("reason", "")
        if not ran and "estimated_saving_s" in st:
            reason += f" (saves ~{_fmt(st['estimated_saving_s'])} s)"
        rows.append([name, "ran" if ran else "skipped", reason or "–", _fmt(st.get("wall_s")),
                     _fmt(st.get("cells")), _fmt(parts), _fmt(st.get("steps")), dt,
                     _fmt(st.get("mass_error"))])
    items.append(Table("Stages", ["stage", "status", "reason", "wall (s)", "cells",
                                  "particles (max)", "steps", "dt range (s)", "mass error"], rows))

    levels = (stages.get("offshore") or {}).get("levels")
    if levels:                                      # nested offshore grids, base first
        items.append(Table("Offshore levels (nested grids, two-way)",
                           ["level", "parent", "ratio", "dx (m)", "cells", "steps",
                            "dt range (s)", "wall (s)", "cell-updates/s", "eta_max (m)",
                            "file"],
                           [[lv["name"], lv.get("parent") or "–", _fmt(lv.get("ratio")),
                             _fmt(lv.get("dx")), _fmt(lv.get("cells")), _fmt(lv.get("steps")),
                             f"{_fmt(lv.get('dt_min'))} – {_fmt(lv.get('dt_max'))}",
                             _fmt(lv.get("wall_s")), _fmt(lv.get("cell_updates_per_s")),
                             _fmt(lv.get("eta_max_m")), lv.get("output", "–")]
                            for lv in levels]))
    eff = summary.get("effects", {}) or {}
    if eff:
        items.append(Table("Effects", ["effect", "on", "reason"],
                           [[k, "on" if e.get("on") else "off", e.get("reason", "–")]
                            for k, e in eff.items()]))
    coup = summary.get("coupling")
    if isinstance(coup, Mapping) and coup:
        first = [k for k in coup if k.startswith("volume")]
        keys = first + [k for k in coup if k not in first]
        items.append(Table("Coupling (hand-over books)", ["quantity", "value"],
                           [[k.replace("_", " "), _fmt(coup[k])] for k in keys]))
    checks = summary.get("checks", {}) or {}
    if checks:
        rows = []
        for name, c in checks.items():
            err, tol = c.get("error"), c.get("tolerance")
            passed = c.get("passed")
            if passed is None and err is not None and tol is not None:
                passed = err <= tol
            rows.append([name, c.get("quantity", "–"), c.get("reference", "–"), _fmt(err),
                         _fmt(tol), "PASS" if passed else "FAIL"])
        items.append(Table("Reference checks", ["check", "quantity", "reference", "error",
                                                "tolerance", "result"], rows, status_column=5))
    return items


# -- figure helpers ---------------------------------------------------------------------------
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


def _subsample_note(frames) -> str:
    """Caption sentence naming the frames read subsampled, empty when all were read whole."""
    cut = [f for f in frames if f.stride > 1]
    if not cut:
        return ""
    each = ", ".join(f"1 in {f.stride} of {f.total:,} at t = {f.time:.4g} s" for f in cut)
    return (f" Subsampled on reading (at most {_snapshots.READ_CAP:,} particles per saved time): {each}; "
            "particle counts and volumes there are estimates (count read × stride).")


def _rect(ax, lo, hi, style, lw):
    (x0, y0), (x1, y1) = lo[:2], hi[:2]
    ax.plot([x0, x1, x1, x0, x0], [y0, y0, y1, y1, y0], style, lw=lw, zorder=3)


def _draw_building(ax, b, dim: int) -> None:
    """Outer and inner wall faces and inner walls in red, openings (doors) in cyan, in the
    view's two coordinates: plan (x, y) in 3D, side (x, z) in 2D."""
    w = b.wall
    _rect(ax, b.min, b.max, "r-", 1.2)
    _rect(ax, [v + w for v in b.min], [v - w for v in b.max], "r-", 0.7)
    for iw in b.inner_walls:
        _rect(ax, iw["min"], iw["max"], "r-", 0.7)
    up = 1 if dim == 2 else None                  # 2D: the second coordinate is z
    for o in b.openings:
        f, lo, hi = o["face"], o["min"], o["max"]
        if f in ("west", "east"):
            x = b.min[0] if f == "west" else b.max[0]
            ax.plot([x, x], [lo[1], hi[1]], "c-", lw=3, zorder=4)
        elif f in ("south", "north") and up is None:
            y = b.min[1] if f == "south" else b.max[1]
            ax.plot([lo[0], hi[0]], [y, y], "c-", lw=3, zorder=4)
        elif f == "roof" and up is not None:
            ax.plot([lo[0], hi[0]], [b.max[1]] * 2, "c-", lw=3, zorder=4)


def _fig_snapshots(scene, out, summary):
    from .resolution import inner_box
    groups = _particle_files(out)
    near = scene.nearshore
    if not groups or near is None:
        return []
    plt = _plt()
    picks = sorted(set(np.round(np.linspace(0, len(groups) - 1, min(SNAPSHOTS, len(groups))))
                       .astype(int).tolist()))
    frames = [_read_particles(groups[k]) for k in picks]
    dim = frames[0].position.shape[1]
    lo, hi = np.array(near.domain_min, float), np.array(near.domain_max, float)
    ax_x, ax_y = (0, 1)            # plan view x-y in 3D, side view x-z in 2D (points are [x, z])
    pad0 = 4 * near.spacing                       # the walls lie just outside the domain
    view = [lo[0] - pad0, hi[0] + pad0, lo[1] - pad0, hi[1] + pad0]
    if dim == 3 and near.buildings:
        bl = np.min([b.min[:2] for b in near.buildings], axis=0)
        bh = np.max([b.max[:2] for b in near.buildings], axis=0)
        pad = np.maximum(0.4 * (bh - bl), 6 * near.spacing)
        view = [max(bl[0] - pad[0], lo[0]), min(bh[0] + pad[0], hi[0]),
                max(bl[1] - pad[1], lo[1]), min(bh[1] + pad[1], hi[1])]
    rng = np.random.default_rng(0)
    speeds = [np.linalg.norm(f.velocity[f.kind == 0], axis=1) for f in frames]
    allsp = np.concatenate(speeds) if speeds else np.zeros(1)
    vmax = float(np.percentile(allsp, 99)) if allsp.size else 1.0
    ratio = (view[3] - view[2]) / max(view[1] - view[0], 1e-30)
    flat = ratio < 0.2                  # a long, shallow slice: one wide column, stretched
    ncol = 2 if len(frames) > 1 and not flat else 1
    nrow = int(np.ceil(len(frames) / ncol))
    if flat:
        pw, ph = 9.6, 1.7
    else:
        ph = float(np.clip(4.4 * ratio, 1.6, 5.0))
        pw = float(np.clip(ph / ratio + 0.8, 2.8, 4.8))   # tall views need narrower panels
    stretch = ((ph - 0.4) / (pw - 0.9)) / ratio       # vertical exaggeration of a flat view
    fig, axes = plt.subplots(nrow, ncol, figsize=(pw * ncol + 1.2, ph * nrow + 0.9),
                             squeeze=False, sharex=True, sharey=True)
    sc = None
    rows = []
    for i, (frame, sp) in enumerate(zip(frames, speeds)):
        ax = axes[i // ncol, i % ncol]
        t, pos, kind, stride = frame.time, frame.position, frame.kind, frame.stride
        fluid = kind == 0
        pf = pos[fluid]
        inview = ((pf[:, ax_x] >= view[0]) & (pf[:, ax_x] <= view[1]) &
                  (pf[:, ax_y] >= view[2]) & (pf[:, ax_y] <= view[3]))
        idx = np.flatnonzero(inview)
        if idx.size > MAX_POINTS:
            idx = np.sort(rng.choice(idx, MAX_POINTS, replace=False))
        # a marker about one particle spacing across (points^2)
        pts_per_m = min((pw - 0.9) * 72 / (view[1] - view[0]),
                        (ph - 0.4) * 72 / (view[3] - view[2]))
        size = float(np.clip((0.9 * near.spacing * pts_per_m) ** 2, 0.05, 40.0))
        if dim == 3:
            idx = idx[np.argsort(pf[idx, 2])]        # the top of the water column drawn last
        else:
            walls = np.flatnonzero(kind == 1)
            if walls.size > MAX_POINTS // 2:
                walls = rng.choice(walls, MAX_POINTS // 2, replace=False)
            ax.scatter(pos[walls, 0], pos[walls, 1], s=size, c="0.6", lw=0)
        sc = ax.scatter(pf[idx, ax_x], pf[idx, ax_y], c=sp[idx], s=size, lw=0, cmap="viridis",
                        vmin=0, vmax=vmax or 1.0)
        for olo, ohi in near.obstacles:
            (x0, y0), (x1, y1) = olo[:2], ohi[:2]
            ax.plot([x0, x1, x1, x0, x0], [y0, y0, y1, y1, y0], "k-", lw=0.8)
        for b in near.buildings:
            _draw_building(ax, b, dim)
            inner_lo, inner_hi = inner_box(b, dim)
            inside = np.all((pos[fluid] > inner_lo) & (pos[fluid] < inner_hi), axis=1)
            n_in = int(inside.sum()) * stride
            rows.append([b.name, _fmt(t), _fmt(n_in), _fmt(n_in * near.spacing ** dim)])
        about = "≈" if stride > 1 else ""
        ax.set_title(f"t = {t:.4g} s  ({about}{int(fluid.sum()) * stride:,} fluid)", fontsize=9)
        ax.set_xlim(view[0], view[1])
        ax.set_ylim(view[2], view[3])
        ax.set_aspect(stretch if flat else "equal")
    for j in range(len(frames), nrow * ncol):
        axes[j // ncol, j % ncol].axis("off")
    for a in axes[-1]:
        a.set_xlabel("x (m)")
    for a in axes[:, 0]:
        a.set_ylabel("y (m)" if dim == 3 else "z (m)")
    fig.tight_layout(rect=(0, 0, 0.9, 1))
    cax = fig.add_axes((0.91, 0.15, 0.018, 0.7), label="<colorbar>")
    fig.colorbar(sc, cax=cax, label="speed (m/s)")
    if flat:
        view_kind_extra = f", vertical exaggeration x{stretch:.1f}"
    else:
        view_kind_extra = ""
    view_kind = ("plan view (x-y)" + (" near the buildings" if near.buildings else "") +
                 ", fluid particles coloured by speed, the highest drawn on top" if dim == 3 else
                 "side view (x-z), fluid coloured by speed, wall particles grey") + view_kind_extra
    items = [Figure("snapshots", "Water inside the buildings" if near.buildings else
                    "Particle snapshots", f"particles/step_*.h5 at {len(frames)} "
                    f"of {len(groups)} saved times: {view_kind}"
                    + ("; red: building walls (outer and inner faces, inner walls), cyan: openings"
                       if near.buildings else "")
                    + ("; black: obstacles" if near.obstacles else "")
                    + f". At most {MAX_POINTS:,} particles per panel." + _subsample_note(frames),
                    _png(fig))]
    if rows:
        rows.sort(key=lambda r: r[0])             # stable: per building, in time order
        unit = "m³" if dim == 3 else "m² per m width"
        estimated = " (estimated from a subsample)" if any(f.stride > 1 for f in frames) else ""
        items.append(Table("Water inside buildings" + estimated,
                           ["building", "t (s)", "fluid particles", f"volume ({unit})"], rows))
    return items


def _fig_forces(scene, out, summary):
    p = out / "probes.nc"
    if not p.exists():
        return []
    with _open(p) as ds:
        if "force" not in ds or ds.sizes.get("face", 0) == 0:
            return []
        t = ds["time"].values.astype(float)
        F = ds["force"].values.astype(float)
        faces = [str(f) for f in ds["face"].values]
        unit = ds["force"].attrs.get("units", "N")
    qs, peak = {}, {}
    if (out / "loads.nc").exists():
        with _open(out / "loads.nc") as L:
            for k, f in enumerate(str(f) for f in L["face"].values):
                qs[f], peak[f] = float(L["quasi_static"].values[k]), float(L["raw_peak"].values[k])
    plt = _plt()
    by_building: dict[str, list[int]] = {}
    for k, f in enumerate(faces):
        by_building.setdefault(f.split(".")[0], []).append(k)
    n = len(by_building)
    fig, axes = plt.subplots(n, 1, figsize=(10.0, 2.9 * n + 0.4), squeeze=False)
    quiet = 0
    for ax, (b, ks) in zip(axes[:, 0], by_building.items()):
        colors = plt.get_cmap("tab10" if len(ks) <= 10 else "tab20")
        c = 0
        for k in ks:
            if not np.any(np.nan_to_num(F[:, k])):
                quiet += 1
                continue
            col = colors(c % colors.N)
            c += 1
            ax.plot(t, F[:, k], lw=0.9, color=col, label=faces[k][len(b) + 1:] or faces[k])
            if faces[k] in qs:
                ax.axhline(qs[faces[k]], color=col, ls="--", lw=0.9)
                ax.axhline(peak[faces[k]], color=col, ls=":", lw=0.9)
        ax.set_title(f"{b}", fontsize=9)
        ax.set_ylabel(f"force ({unit})")
        ax.grid(alpha=0.3)
        if c:
            ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5))
    axes[-1, 0].set_xlabel("time (s)")
    fig.tight_layout()
    cap = (f"probes.nc force(time, face), one panel per building; dashed: quasi-static load, "
           f"dotted: raw peak (loads.nc)." + (f" {quiet} face(s) never loaded are not drawn."
                                              if quiet else ""))
    return [Figure("forces", "Force histories per wall", cap, _png(fig))]


def _fig_probes(scene, out, summary):
    p = out / "probes.nc"
    if not p.exists():
        return []
    with _open(p) as ds:
        if ds.sizes.get("probe", 0) == 0:
            return []
        t = ds["time"].values.astype(float)
        names = [str(n) for n in ds["probe"].values]
        P, W = ds["pressure"].values.astype(float), ds["water_level"].values.astype(float)
    use_p = [k for k in range(len(names)) if np.isfinite(P[:, k]).any()]
    use_w = [k for k in range(len(names)) if np.isfinite(W[:, k]).any() and k not in use_p]
    panels = [(use_p, P, "pressure (Pa)"), (use_w, W, "water level (m)")]
    panels = [pn for pn in panels if pn[0]]
    if not panels:
        return []
    plt = _plt()
    fig, axes = plt.subplots(len(panels), 1, figsize=(9.5, 2.5 * len(panels) + 0.4),
                             sharex=True, squeeze=False)
    for ax, (ks, A, lab) in zip(axes[:, 0], panels):
        for k in ks:
            ax.plot(t, A[:, k], lw=0.9, label=names[k])
        ax.set_ylabel(lab)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    axes[-1, 0].set_xlabel("time (s)")
    fig.tight_layout()
    return [Figure("probes", "Probe series", "probes.nc: pressure and water-level probes of "
                   "the scene.", _png(fig))]


def _embed_png(path: pathlib.Path) -> bytes:
    """The PNG's bytes, scaled down to MAX_EMBED_WIDTH px wide when larger."""
    data = path.read_bytes()
    from PIL import Image
    with Image.open(io.BytesIO(data)) as im:
        im.load()
        if im.width <= MAX_EMBED_WIDTH:
            return data
        h = int(round(im.height * MAX_EMBED_WIDTH / im.width))
        buf = io.BytesIO()
        im.resize((MAX_EMBED_WIDTH, h), Image.LANCZOS).save(buf, format="PNG", optimize=True)
        return buf.getvalue()


def _fig_structure(scene, out, summary):
    items = []
    for p in sorted(out.glob("structure_*.png")):
        items.append(Figure(p.stem, f"Deformed building {p.stem[len('structure_'):]}",
                            f"{p.name} from the loads stage: the deformed building coloured "
                            "by von Mises stress.", _embed_png(p)))
    loads = (summary.get("stages") or {}).get("loads") or {}
    rows = [[b, _fmt(d.get("t_star")), _fmt(d.get("displacement_max_m")),
             _fmt(d.get("von_mises_max_pa")), _fmt(d.get("reaction_n")),
             # a building reached but not loaded says so rather than show a zero response
             d.get("reason") if d.get("loaded") is False else _fmt(d.get("applied_n"))]
            for b, d in (loads.get("buildings") or {}).items()]
    if rows:
        items.append(Table("Structural response",
                           ["building", "t* (s)", "max displacement (m)", "max von Mises (Pa)",
                            "base reaction (N)", "applied load (N)"], rows))
    return items


def _fig_time_per_step(scene, out, summary):
    st = (summary.get("stages") or {}).get("nearshore") or {}
    tps, npart = st.get("time_per_step"), st.get("particles")
    if not tps or not npart:
        return []
    t, N = np.asarray(tps, float), np.asarray(npart, float)
    n = min(len(t), len(N))
    t, N = t[:n], N[:n]
    ok = (t > 0) & (N > 0)
    # steps far above the median (numba compilation, a checkpoint write) are not the trend
    spike = ok & (t > 10 * np.median(t[ok])) if ok.any() else ok
    ok &= ~spike
    top = 1.15 * float(np.percentile(t[ok], 99.5)) * 1e3 if ok.any() else None
    grows = ok.sum() >= 2 and np.ptp(N[ok]) > 0.01 * np.mean(N[ok])
    # an exponent fitted over less than a factor 1.5 in N is noise, not a trend
    fit = grows and N[ok].max() >= 1.5 * N[ok].min()
    plt = _plt()
    fig, axes = plt.subplots(1, 2 if grows else 1, figsize=(10.5 if grows else 7.5, 3.6),
                             squeeze=False)
    cap = "summary.json nearshore time_per_step and particles."
    if grows:
        ax = axes[0, 0]
        ax.scatter(N[ok], t[ok] * 1e3, s=3, alpha=0.3, lw=0, label="steps")
        edges = np.linspace(N[ok].min(), N[ok].max(), 21)
        which = np.clip(np.digitize(N[ok], edges) - 1, 0, 19)
        med = [(np.median(N[ok][which == k]), np.median(t[ok][which == k]))
               for k in range(20) if np.any(which == k)]
        ax.plot(*np.array(med).T * [[1.0], [1e3]], "ko-", ms=3, lw=1, label="median per N bin")
        ns = np.linspace(N[ok].min(), N[ok].max(), 50)
        if fit:
            b, a = np.polyfit(np.log(N[ok]), np.log(t[ok]), 1)
            ax.plot(ns, np.exp(a) * ns ** b * 1e3, "r-", lw=1.2, label=f"fit t ~ N^{b:.2f}")
            c = np.median(t[ok] / N[ok])
            ax.plot(ns, c * ns * 1e3, "k--", lw=0.8, label="t ∝ N")
            cap += f" Least-squares growth exponent b = {b:.3f} (log t = a + b log N)."
        else:
            cap += (f" N spans only {N[ok].min():,.0f} to {N[ok].max():,.0f} (less than a factor "
                    "1.5): no growth exponent is fitted.")
        ax.legend(fontsize=8)
        ax.set_xlabel("particles N")
        ax.set_ylabel("wall time per step (ms)")
        ax.set_ylim(0, top)
        ax.grid(alpha=0.3)
    else:
        cap += f" The particle count stayed at {int(np.median(N)):,}."
    if spike.any():
        cap += (f" {int(spike.sum())} step(s) above 10x the median time are left out (fit, "
                "medians) and clipped in the plot.")
    ax2 = axes[0, -1]
    ax2.plot(np.arange(n), N, "b-", lw=1)
    ax2.set_xlabel("step")
    ax2.set_ylabel("particles N", color="b")
    ax3 = ax2.twinx()
    ax3.plot(np.arange(n), t * 1e3, "r-", lw=0.5, alpha=0.7)
    ax3.set_ylabel("time per step (ms)", color="r")
    if top:
        ax3.set_ylim(0, top)
    fig.tight_layout()
    return [Figure("time_per_step", "Time per step against particle count", cap, _png(fig))]


def _fig_other(scene, out, summary):
    """PNGs the stages wrote that the figures above do not redraw (e.g. front.png)."""
    skip = {"eta_max.png"}
    return [Figure(f"stage_{p.stem}", p.name, f"{p.name}, written by the run.", _embed_png(p))
            for p in sorted(out.glob("*.png"))
            if p.name not in skip and not p.name.startswith("structure_")]


def _resolution(scene, out, summary):
    """What this run says of its own resolution and, where the scene ships a spacing study
    (cases.resolution), how far its figures are from the finest studied spacing."""
    from . import resolution as R
    near = scene.nearshore
    if near is None:
        return []
    dp = near.spacing
    inside = R.water_inside(scene, out)
    rows = [["particle spacing dp (m)", _fmt(dp)]]
    nst = (summary.get("stages") or {}).get("nearshore") or {}
    if "dt_min" in nst:
        rows.append(["time step (s)", f"{_fmt(nst['dt_min'])} – {_fmt(nst.get('dt_max'))}"])
    for name, v in inside.items():
        rows.append([f"water inside {name} at its fullest (t = {_fmt(v['t'])} s)",
                     f"mean depth {_fmt(v['depth_m'])} m = {_fmt(v['depth_m'] / dp)} dp "
                     f"({_fmt(v['volume'])} m³)" if near.dimension == 3 else
                     f"mean depth {_fmt(v['depth_m'])} m = {_fmt(v['depth_m'] / dp)} dp"])
    lb = ((summary.get("stages") or {}).get("loads") or {}).get("buildings") or {}
    for name, b in lb.items():
        h = b.get("h_max_front_m")
        if h:
            rows.append([f"flow depth in front of {name} at most", f"{_fmt(h)} m = "
                         f"{_fmt(h / dp)} dp"])
    items = [Table("This run's resolution", ["", ""], rows)]
    path = R.study_file(scene)
    if path is None:
        items.append(Table("How far from converged", [""], [[
            f"One run cannot measure its own error, and no study ships with this scene. "
            f"`sojo study {scene.name} --vary {R.SPACING_KEY}={dp:g},{0.8 * dp:.3g},"
            f"{0.65 * dp:.3g}` measures how its figures move with the spacing."]]))
        return items
    how, study = R.read_study(path)
    conv = R.convergence(study, dp)
    if not conv:
        return items
    studied = {c["quantity"]: c["here"] for c in conv if c["here"] is not None}
    finest = conv[0]["finest_spacing"]
    qrows = []
    for c in conv:
        qrows.append([c["quantity"], _fmt(c["here"]), _fmt(c["finest"]),
                      "–" if c["change_here"] is None else f"{100 * c['change_here']:.3g} %",
                      "–" if c["change_last"] is None else f"{100 * c['change_last']:.3g} %",
                      "converged" if c["converged"] else
                      "not converged" if c["affected"] else "the same at every spacing"])
    spacings = ", ".join(_fmt(r[R.SPACING_KEY]) for r in study)
    items.append(Table(f"How far from converged: the scene's spacing study ({path.name}: "
                       f"{how or 'sojo study'}; spacings {spacings} m)",
                       ["quantity", f"at dp = {_fmt(dp)}" + ("" if studied else " (not studied)"),
                        f"at the finest, {_fmt(finest)}", "change to the finest",
                        "change between the two finest",
                        f"within {100 * R.CONVERGED_WITHIN:g} %"], qrows))
    ok = [c for c in conv if c["converged"]]
    moved = [c for c in conv if c["affected"]]
    mine = {f"inside_{k}_m": v["depth_m"] for k, v in inside.items()}
    pairs = [(k, v, studied[k]) for k, v in mine.items() if k in studied]
    same = [f"{k}: this run {_fmt(v)}, the study {_fmt(w)}" for k, v, w in pairs]
    agree = all(abs(v - w) <= 1e-6 * max(abs(w), 1e-12) for _, v, w in pairs)
    verdict = (f"{len(ok)} of the {len(moved)} quantities the spacing moves are within "
               f"{100 * R.CONVERGED_WITHIN:g} % both from this spacing to the finest and "
               f"between the two finest studied; the others are not converged at "
               f"dp = {_fmt(dp)} m" + (f" ({len(conv) - len(moved)} more are the same at every "
                                        "spacing)." if len(moved) < len(conv) else "."))
    if same:
        verdict += " The study's row at this spacing against this run (" + "; ".join(same) + \
            ("): the same run." if agree else "): they differ, so the study was made with other "
             "settings than this run's and does not describe it.")
    items.append(Table("Verdict", [""], [[verdict]]))
    return items


_MAKERS = [
    ("Offshore: maximum water level", _fig_eta_max),
    ("Offshore: gauges", _fig_gauges),
    ("Coupling: boundary series", _fig_boundary),
    ("Inundation of the site", _fig_inundation),
    ("Nearshore particles", _fig_snapshots),
    ("Loads: force histories", _fig_forces),
    ("Nearshore probes", _fig_probes),
    ("Structure", _fig_structure),
    ("Resolution and convergence", _resolution),
    ("Performance", _fig_time_per_step),
    ("Other figures", _fig_other),
]


# -- rendering --------------------------------------------------------------------------------
def _md_table(t: Table) -> str:
    def cell(v):
        return str(v).replace("|", "\\|").replace("\n", " ")
    head = t.columns if any(t.columns) else [""] * max(len(t.columns), 1)
    lines = ["| " + " | ".join(cell(c) for c in head) + " |",
             "|" + "|".join("---" for _ in head) + "|"]
    lines += ["| " + " | ".join(cell(v) for v in r) + " |" for r in t.rows]
    return f"**{t.title}**\n\n" + "\n".join(lines) + "\n"


def _render_md(title, scene, sections) -> str:
    parts = [f"# {title}\n"]
    if scene.description:
        parts.append(f"{scene.description}\n")
    for s in sections:
        parts.append(f"## {s.title}\n")
        for it in s.items:
            if isinstance(it, Table):
                parts.append(_md_table(it))
            else:
                parts.append(f"![{it.title}]({FIGURE_DIR}/{it.key}.png)\n\n*{it.caption}*\n")
    return "\n".join(parts)


_CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",Helvetica,Arial,sans-serif;margin:0 auto;
max-width:1060px;padding:12px 24px 40px;color:#1d2330;background:#fff;line-height:1.4}
h1{font-size:1.6em;border-bottom:3px solid #1f5f99;padding-bottom:4px}
h2{font-size:1.25em;margin-top:1.8em;color:#1f5f99;border-bottom:1px solid #d0d7e2}
h3{font-size:1em;margin:1.1em 0 .3em}
table{border-collapse:collapse;margin:.3em 0 1em;font-size:.86em}
th,td{border:1px solid #ccd3dd;padding:3px 8px;text-align:left;vertical-align:top}
th{background:#eef2f7}
tr:nth-child(even) td{background:#fafbfd}
td.pass{color:#0a7a2f;font-weight:bold}td.fail{color:#b3141b;font-weight:bold}
figure{margin:.6em 0 1.4em}figure img{max-width:100%;height:auto;border:1px solid #e3e7ee}
figcaption{font-size:.85em;color:#505a6b;margin-top:.2em}
nav{font-size:.85em;margin:.5em 0 1em}nav a{margin-right:1em;color:#1f5f99}
"""

_SCRIPT = """
window.addEventListener("load", function () {
  var im = document.images, ok = 0, w = [];
  for (var i = 0; i < im.length; i++) {
    if (im[i].complete && im[i].naturalWidth > 0) ok++;
    w.push(im[i].naturalWidth);
  }
  document.body.setAttribute("data-loaded", ok + "/" + im.length);
  document.body.setAttribute("data-natural-widths", w.join(","));
});
"""


def _html_table(t: Table) -> str:
    e = html.escape
    out = [f"<h3>{e(t.title)}</h3><table>"]
    if any(t.columns):
        out.append("<tr>" + "".join(f"<th>{e(str(c))}</th>" for c in t.columns) + "</tr>")
    for r in t.rows:
        cells = []
        for k, v in enumerate(r):
            cls = ""
            if k == t.status_column:
                cls = ' class="pass"' if v == "PASS" else ' class="fail"'
            cells.append(f"<td{cls}>{e(str(v))}</td>")
        out.append("<tr>" + "".join(cells) + "</tr>")
    out.append("</table>")
    return "".join(out)


def _render_html(title, scene, sections) -> str:
    e = html.escape
    body = [f"<h1>{e(title)}</h1>"]
    if scene.description:
        body.append(f"<p>{e(scene.description)}</p>")
    body.append("<nav>" + "".join(f'<a href="#s{i}">{e(s.title)}</a>'
                                  for i, s in enumerate(sections)) + "</nav>")
    for i, s in enumerate(sections):
        body.append(f'<h2 id="s{i}">{e(s.title)}</h2>')
        for it in s.items:
            if isinstance(it, Table):
                body.append(_html_table(it))
            else:
                b64 = base64.b64encode(it.png).decode("ascii")
                body.append(f'<figure><h3>{e(it.title)}</h3><img alt="{e(it.title)}" '
                            f'src="data:image/png;base64,{b64}"><figcaption>{e(it.caption)}'
                            "</figcaption></figure>")
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<meta name=\"viewport\" content=\"width=device-width\"><title>{e(title)}</title>"
            f"<style>{_CSS}</style><script>{_SCRIPT}</script></head>\n<body>\n"
            + "\n".join(body) + "\n</body></html>\n")
