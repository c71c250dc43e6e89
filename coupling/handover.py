"""The hand-over from the offshore model to the nearshore one: frame, checks, inflow buffer.

Frame.  The nearshore frame is tied to the offshore one by an origin and a rotation theta
(degrees, counter-clockwise, ``coupling.origin``/``coupling.rotation``):
    x_off = origin + R(theta) x_near,   R = [[cos, -sin], [sin, cos]],
in plan; a 2D (x-z) nearshore model is the vertical plane y_near = 0. Velocities turn
with R as well: u_near = R^T u_off. Heights are the same in both frames (z = 0 is still
water in both).

The hand-over reads no scene: its inputs are a :class:`coupling.site.HandoverSite` (the
line and frame, the nearshore face, the offshore grid's extent and cell, the window's end;
``cases.handover_site`` builds it from a scene) and a boundary series.
``make_inflow(site, particles, params, boundary_path)`` opens the boundary
series, checks the hand-over (``check_handover``), finds the start time -- the first series time at which
|eta| on the nearshore's part of the line exceeds ``coupling.threshold`` (one sample
earlier, so the buffer starts from the still water the nearshore model starts with) --
and builds the ``InflowBuffer`` at the nearshore +x face (``nearshore.open`` must hold
"east"). It returns ``(inflow, start_time, books)``; ``books()`` gives summary.json's
``coupling`` block:
    volume_through_line  = int_t0^t1 int_line -h u_n ds dt   (offshore series, m^3;
                           in 2D the slice stands for the whole line: its length is the width)
    volume_in/out_through_line  the shoreward / seaward parts of it
    volume_entered/left  = mass created/removed by the buffer / rho0 (x width in 2D)
    balance_error        = (entered - left - through) / |through|   (net)
    entered_error        = (entered - in) / in,  left_error = (left - out) / out
    volume_lost          = mass of the particles that leaked below the domain's floor / rho0
                           (``InflowBuffer`` step 5: a solver defect, not an outflow)
    buffer_mass_start    = the buffer particles' mass at the start (the still water in the
                           strip); the nearshore stage adds ``buffer_mass_end`` (measured at
                           the end): mass_created - mass_removed balance the fluid + buffer
                           mass, not the fluid's alone (``cases.stage_nearshore.coupled_mass_error``).

MPI: in a distributed nearshore run every rank calls ``make_inflow`` on the full particle
set (the same buffer everywhere, before the set is scattered), or, where each rank built
only its piece (``comm``: collective), on its piece, the set-up's sums gathered in the
whole set's order so the buffer is the same; every rank reads the same series
(rank 0's boundary.nc); the buffer then runs on every rank over the particles it owns
(``coupling.inflow``), and ``books()`` is collective (the buffer's books summed over the
ranks): every rank calls it.

Refusals (``HandoverError``, a ValueError whose message names the key, the value and
what is allowed), before anything runs:
* the line is not on the nearshore model's seaward (+x) face, or outside the offshore grid;
* the frame puts a corner of the nearshore domain off the offshore grid;
* the series does not cover [start_time, scene.duration], or the line is dry there;
* the spacing is too coarse: fewer than MIN_LAYERS = 4 particles over the largest depth
  on the line (the wave's crest). Why 4: EISPH's Wendland support is 2h = 2.8 spacings (h = 1.4 dx), so
  a particle is an interior one (its pressure solved, not set to 0 as free surface) only
  with at least 3 layers above it; with fewer than 4 layers no particle of the column
  carries a solved pressure and the hydrostatic balance is lost.
"""
from __future__ import annotations

import math
import pathlib

import numpy as np

from .boundary import BoundarySeries
from .inflow import InflowBuffer
from .site import HandoverSite, NearshoreFace

MIN_LAYERS = 4
BUFFER_LAYERS = 4


class HandoverError(ValueError):
    """A hand-over that cannot run; ``key`` is the scene key at fault."""

    def __init__(self, key, value, allowed):
        self.key = key
        super().__init__(f"[coupling] {key} = {value!r}: {allowed}")


def project_on_line(xs, ys, s, px, py):
    """Arc length s and distance of the nearest points of the polyline (xs, ys, s) to p."""
    px, py = np.atleast_1d(px).astype(float), np.atleast_1d(py).astype(float)
    best_s = np.zeros(px.size)
    best_d = np.full(px.size, np.inf)
    for k in range(len(xs) - 1):
        ax, ay, bx, by = xs[k], ys[k], xs[k + 1], ys[k + 1]
        L2 = (bx - ax) ** 2 + (by - ay) ** 2
        w = np.clip(((px - ax) * (bx - ax) + (py - ay) * (by - ay)) / max(L2, 1e-300), 0, 1)
        d = np.hypot(px - (ax + w * (bx - ax)), py - (ay + w * (by - ay)))
        better = d < best_d
        best_d[better] = d[better]
        best_s[better] = (s[k] + w * (s[k + 1] - s[k]))[better]
    return best_s, best_d


def face_columns(near, spacing):
    """Lateral coordinates of the buffer's columns: [0] in 2D, bin centres in y in 3D."""
    if near.dimension == 2:
        return np.zeros(1)
    lo, hi = near.domain_min[1], near.domain_max[1]
    return lo + (np.arange(int(round((hi - lo) / spacing))) + 0.5) * spacing


def check_geometry(site: HandoverSite, spacing: float | None = None) -> dict:
    """The hand-over's geometry, which needs no series (``cases.scene`` checks it when a
    scene is read): the nearshore domain on the offshore grid, the line inside the grid and
    on the nearshore +x face, that face open. Raises HandoverError; returns the frame, the
    face columns (``y``, and ``face`` in offshore coordinates), the line's points and arc
    lengths and the distance allowed between line and face (``gap``)."""
    c, near = site.line, site.near
    dx = float(spacing or near.spacing)
    frame = c.frame
    x0, x1, y0, y1 = site.offshore_extent
    # the nearshore domain on the offshore grid
    lo, hi = near.domain_min, near.domain_max
    if near.dimension == 2:
        corners = np.array([[lo[0], 0.0], [hi[0], 0.0]])
    else:
        corners = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])
    cw = frame.to_offshore(corners)
    tol = 1e-9 * max(1.0, abs(x1), abs(y1))
    bad = (cw[:, 0] < x0 - tol) | (cw[:, 0] > x1 + tol) | (cw[:, 1] < y0 - tol) | (cw[:, 1] > y1 + tol)
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise HandoverError("origin", list(c.origin),
                            f"with rotation = {c.rotation:g} deg the nearshore domain corner "
                            f"{corners[k].tolist()} lands at {cw[k].round(6).tolist()} in offshore "
                            f"coordinates, off the offshore grid [{x0:g}, {x1:g}] x [{y0:g}, {y1:g}]; "
                            "the whole nearshore domain must lie on the grid")
    pts = np.asarray(c.points, dtype=float)
    if np.any((pts[:, 0] < x0) | (pts[:, 0] > x1) | (pts[:, 1] < y0) | (pts[:, 1] > y1)):
        raise HandoverError("line", pts.tolist(), "the coupling line must lie inside the offshore grid")
    if "east" not in tuple(near.open):
        raise HandoverError("line", pts.tolist(), "the inflow enters through the nearshore +x face: "
                            "nearshore.open must include 'east' (it is "
                            f"{list(near.open)})")
    # the line on the nearshore's seaward face
    ycol = face_columns(near, dx)
    face = frame.to_offshore(np.stack([np.full(ycol.size, hi[0]), ycol], axis=1))
    s_pts = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])
    _, dist = project_on_line(pts[:, 0], pts[:, 1], s_pts, face[:, 0], face[:, 1])
    gap = max(dx, site.offshore_dx)
    if np.max(dist) > gap:
        line_near = frame.to_nearshore(pts)
        raise HandoverError("line", pts.tolist(),
                            f"must lie on the nearshore model's seaward face x = {hi[0]:g} "
                            f"(nearshore frame); it lies at nearshore x = "
                            f"{np.round(line_near[:, 0], 6).tolist()}, up to {np.max(dist):.3g} m "
                            f"from the face (allowed: {gap:g} m, one spacing or offshore cell)")
    return {"frame": frame, "y": ycol, "face": face, "points": pts, "s_points": s_pts, "gap": gap}


def check_handover(site: HandoverSite, series: BoundarySeries, spacing: float | None = None) -> dict:
    """Refuse a bad hand-over (HandoverError); returns the geometry it found:
    frame, column s, start_time, width."""
    c, near, end = site.line, site.near, site.end_time
    dx = float(spacing or near.spacing)
    lo, hi = near.domain_min, near.domain_max
    geo = check_geometry(site, dx)
    frame, ycol, face, pts, s_pts, gap = (geo[k] for k in ("frame", "y", "face", "points",
                                                           "s_points", "gap"))
    xs = np.asarray(series.xs if series.xs is not None else pts[:, 0], float)
    ys = np.asarray(series.ys if series.ys is not None else pts[:, 1], float)
    _, off_line = project_on_line(pts[:, 0], pts[:, 1], s_pts, xs, ys)
    if np.max(off_line) > gap:
        raise HandoverError("line", pts.tolist(), f"the boundary series was sampled on another line "
                            f"(its points lie up to {np.max(off_line):.3g} m from this one): "
                            "give the boundary.nc this scene's offshore stage wrote")
    s_col, _ = project_on_line(xs, ys, series.s, face[:, 0], face[:, 1])
    # the series at the columns: start time, coverage, wet, crest depth
    eta = series.eta if series.eta is not None else series.h - series.h[:1]
    eta_c = np.stack([np.interp(s_col, series.s, row) for row in eta])
    h_c = np.stack([np.interp(s_col, series.s, row) for row in series.h])
    above = np.flatnonzero(np.any(np.abs(eta_c) > c.threshold, axis=1))
    if above.size == 0:
        raise HandoverError("threshold", c.threshold,
                            f"|eta| on the line never exceeds it over the series "
                            f"(max |eta| = {np.abs(eta_c).max():.3g} m): the wave never reaches "
                            "the nearshore model; lower the threshold or lengthen scene.duration")
    k = int(above[0])
    start = float(series.times[max(k - 1, 0)])
    if not start < end:
        raise HandoverError("threshold", c.threshold, f"the wave reaches the line at t = {start:g} s, "
                            f"not before scene.duration = {end:g} s")
    if not series.covers(start, end):
        raise HandoverError("line", "boundary series",
                            f"covers t = {series.times[0]:g} .. {series.times[-1]:g} s, not the "
                            f"nearshore window {start:g} .. {end:g} s (scene.duration)")
    if np.any(h_c[max(k - 1, 0)] <= 0):
        raise HandoverError("line", pts.tolist(), "is dry where it meets the nearshore model at the "
                            "wave's arrival: put it offshore of the shoreline")
    win = (series.times >= start - 1e-12) & (series.times <= end + 1e-9)
    crest = float(h_c[win].max())
    if crest < MIN_LAYERS * dx:
        raise HandoverError("nearshore.spacing", dx,
                            f"gives {crest / dx:.2f} particles over the largest depth on the line "
                            f"(h = {crest:.4g} m at the crest); at least {MIN_LAYERS} are needed "
                            f"(spacing <= {crest / MIN_LAYERS:.4g} m)")
    width = float(series.s[-1] - series.s[0]) if near.dimension == 2 else float(hi[1] - lo[1])
    return {"frame": frame, "s": s_col, "y": ycol, "start_time": start, "width": width,
            "crest_depth": crest}


def _bed(near: NearshoreFace, particles, dx, comm=None):
    """Bed elevation function of plan coordinates for the buffer (``comm``: the set is
    built piece by piece, the floor's top is the max over the ranks, collective)."""
    if near.bed is not None:
        return near.bed
    # otherwise (a flat floor): the top of the floor's wall particles in the outermost
    # columns (+ dx/2), away from the side walls, which rise to the domain's top
    n = particles.n
    pos = particles.position[:n]
    wall = (particles.kind[:n] == 1) & (pos[:, 0] > near.domain_max[0] - 2 * dx) & \
        (pos[:, 0] < near.domain_max[0])
    for d in range(1, near.dimension - 1):
        wall &= (pos[:, d] > near.domain_min[d]) & (pos[:, d] < near.domain_max[d])
    top = float(pos[wall, -1].max()) if wall.any() else -math.inf
    if comm is not None and comm.size > 1:
        from nearshore.mpi import allreduce_max
        top = float(allreduce_max(top, comm))
    top = top + 0.5 * dx if top > -math.inf else near.domain_min[-1]
    return lambda xy, b=top: np.full(np.asarray(xy).shape[0], b)


def volume_through(series, s_col, t0, t1, width, part="net"):
    """Volume (m^3) through the nearshore's part of the line, t0..t1 (2D: the unit
    discharge at the section times ``width``; 3D: integrated over the columns' s).
    part = "net" (shoreward minus seaward), "in" (shoreward only) or "out" (seaward only)."""
    if part not in ("net", "in", "out"):
        raise ValueError(f"part={part!r} is not allowed: 'net', 'in' or 'out'")
    times = series.times
    m = (times > t0) & (times < t1)
    t = np.concatenate([[t0], times[m], [t1]])
    q = []
    for tk in t:
        h, u, _ = series.at(tk, s_col)
        q.append(-(h * u))                     # shoreward (towards -x offshore) unit discharge
    q = np.asarray(q)
    if part == "in":
        q = np.maximum(q, 0.0)
    elif part == "out":
        q = np.maximum(-q, 0.0)
    per_t = q[:, 0] * width if s_col.size == 1 else q.sum(axis=1) * (width / s_col.size)
    return float(np.trapezoid(per_t, t))


def make_inflow(site: HandoverSite, particles, params, boundary_path,
                reflection="characteristic", comm=None):
    """(inflow callback, start_time, books()) for the nearshore run of ``site``, fed by the
    series in ``boundary_path`` (a boundary.nc). ``comm``: ``particles`` is this rank's piece
    of a set built piece by piece (collective; the buffer's set-up sums are gathered in the
    whole set's order, ``InflowBuffer``)."""
    path = boundary_path
    if path is None:
        raise HandoverError("line", "boundary series",
                            "no boundary series: run the offshore stage or pass --from boundary.nc")
    series = BoundarySeries.open(pathlib.Path(path))
    near = site.near
    dx = float(params.spacing)
    geo = check_handover(site, series, dx)
    frame, s_col, start = geo["frame"], geo["s"], geo["start_time"]

    def series_fn(t, y):
        h, u, v = series.at(t, s_col)
        un, vn = frame.velocity_to_nearshore(u, v)
        return h, un, vn

    width = geo["width"]
    buf = InflowBuffer(particles, near.domain_max[0], width if near.dimension == 2 else
                       (near.domain_min[1], near.domain_max[1]), dx, series_fn,
                       rho0=params.rho0, layers=BUFFER_LAYERS, profile=site.line.profile,
                       bed=_bed(near, particles, dx, comm), z_min=near.domain_min[-1],
                       start_time=start, reflection=reflection, g=params.g,
                       rows_follow_bed=near.bed_follows, setup_comm=comm)

    def books():
        t1 = buf.t_prev
        run = t1 > start
        through = volume_through(series, s_col, start, t1, width) if run else 0.0
        v_in = volume_through(series, s_col, start, t1, width, "in") if run else 0.0
        v_out = volume_through(series, s_col, start, t1, width, "out") if run else 0.0
        b = buf.books()
        net = b["volume_entered"] - b["volume_left"]
        out = {"volume_through_line": through, "volume_in_through_line": v_in,
               "volume_out_through_line": v_out, "volume_entered": b["volume_entered"],
               "volume_left": b["volume_left"], "volume_net": net,
               "balance_error": (net - through) / abs(through) if through else math.nan,
               "entered_error": (b["volume_entered"] - v_in) / v_in if v_in else math.nan,
               "left_error": (b["volume_left"] - v_out) / v_out if v_out else math.nan,
               "start_time": start, "end_time": t1, "width_m": width,
               "crest_depth_m": geo["crest_depth"], "reflection": reflection,
               "boundary": str(path), **{k: b[k] for k in b if k.startswith("particles_")},
               "mass_created": b["mass_created"], "mass_removed": b["mass_removed"],
               "mass_lost": b["mass_lost"], "volume_lost": b["volume_lost"],
               "buffer_mass_start": b["buffer_mass_start"]}
        return out

    return buf, start, books
