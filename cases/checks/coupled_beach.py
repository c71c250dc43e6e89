"""Check of the bundled coupled_beach scene end to end: offshore -> boundary.nc -> SPH
(DESIGN.md §4, issue 5).

``coupled_beach_check`` runs it and returns measured numbers; each
``validate_coupled_beach_*`` reads that run (once per process) and returns {name, error,
tolerance, passed, wall_s, ...} for ``sojo validate``. The tests in
``tests/coupling/test_coupled_beach.py`` call the same check, coarser. The hand-over face's
own checks (inflow, withdrawal, reflection, still sea, restart) are ``cases.checks.coupling``.

The check compares the volume through the line (offshore) against the volume entered (SPH),
and the maximum run-up against the offshore-only run-up measured like for like (the furthest
point the water reached at least one particle spacing deep: the thinnest water SPH holds),
and, reported beside it, against the thin-film offshore run-up and Synolakis' law, which
count a film down to 0.5 mm and lie out of reach at dx = 0.01 m (``coupled_beach_check``
docstring).
"""
from __future__ import annotations

import math
import pathlib
import tempfile
import time

import numpy as np

from .coupling import _row


class RunupTracker:
    """on_step: the highest bed elevation reached by water, z_b(x) at the most landward
    fluid particle lying within 2 spacings of the bed (spray excluded).

    What depth this sees: a particle stands for a square of water dx on a side, so the
    thinnest water an SPH model holds is one layer, depth ~dx; the tip particle is where
    the water is about one spacing deep. Measured on coupled_beach (dx = 0.01 m): the tip's
    track x(t) follows the offshore model's h = dx contour to within 0.05 m all the way up
    (t = 10.5 .. 12 s: -0.385/-0.40, -0.70/-0.65, -0.93/-0.90, -1.08/-1.00 m), not its
    shoreline (h = 1e-3 d: -0.55, -1.0, -1.35, -1.70 m). So the like-for-like offshore
    run-up counts cells deeper than one spacing (``offshore_runup(..., spacing)``). One
    particle's reach is noisy, though: 0.0553 m on the committed solver, 0.0641 m on a
    work-in-progress one; the check uses ``DepthTracker`` (0.0534 m on both)."""

    def __init__(self, bed, dx):
        self.bed, self.dx = bed, dx
        self.runup = -math.inf
        self.t_max = None

    def __call__(self, t, P, solver=None):
        n = P.n
        f = P.kind[:n] == 0
        pos = P.position[:n][f]
        if not pos.size:
            return
        zb = self.bed(pos[:, :-1])
        near = pos[:, -1] - zb < 2.0 * self.dx
        if near.any():
            r = float(zb[near].max())
            if r > self.runup:
                self.runup, self.t_max = r, t


class DepthTracker:
    """on_step: the maximum over time of the SPH water depth along x, measured as the
    offshore model measures it: the fluid volume over a bin of width ``bins`` spacings
    divided by the bin's width, h(x) = N dx^2 / (b dx) in 2D. ``runup(depth)`` is then the
    same run-up as ``offshore_runup``: the highest bed elevation (at a bin's centre) where
    h exceeded ``depth`` -- like for like with the offshore grid, unlike the single tip
    particle of RunupTracker."""

    def __init__(self, bed, dx, x_min, x_max, bins=4):
        self.dx, self.bw = dx, bins * dx
        self.x0 = x_min
        self.nb = int(math.ceil((x_max - x_min) / self.bw))
        xc = x_min + (np.arange(self.nb) + 0.5) * self.bw
        self.zb = np.asarray(bed(xc[:, None]), dtype=float)
        self.max_depth = np.zeros(self.nb)

    def __call__(self, t, P, solver=None):
        n = P.n
        x = P.position[:n, 0][P.kind[:n] == 0]
        k = np.clip(((x - self.x0) / self.bw).astype(np.int64), 0, self.nb - 1)
        h = np.bincount(k, minlength=self.nb) * (self.dx * self.dx / self.bw)
        np.maximum(self.max_depth, h, out=self.max_depth)

    def runup(self, depth):
        return offshore_runup(self.max_depth, self.zb, depth)


def offshore_runup(max_depth, z, depth):
    """Run-up of the offshore model: the highest bed elevation z of a cell whose maximum
    depth over the run exceeded ``depth`` (the same definition as ``RunupTracker``: the
    elevation of the furthest point the water reached, at least ``depth`` deep)."""
    return float(np.max(np.where(np.asarray(max_depth) > depth, np.asarray(z), -np.inf)))


# depth thresholds (m) of the offshore run-up curve R(delta) reported by the check
RUNUP_DEPTHS = (5e-4, 1e-3, 2.5e-3, 5e-3, 1e-2, 2e-2)


def coupled_beach_check(scene=None, out=None, progress=False, reflection="characteristic",
                        spacing=None):
    """Offshore -> boundary.nc -> 2D EISPH on the bundled coupled_beach scene.

    SPH run-up ``runup_sph``: ``DepthTracker`` at depth dx (the bed elevation of the
    furthest 4-spacing bin whose water, volume / width, was ever one spacing deep); the
    single tip particle (``RunupTracker``) is reported as ``runup_sph_tip``: one particle's
    reach moves with the solver's details more than the binned depth does (a lone particle
    that the walls pushed up the slope read 0.151 m where the film behind it reached
    0.096 m, ``nearshore.pressure.floor_wall``; the binned depth read 0.0811 and 0.0801 m).
    Run-up, three references:
      ``runup_offshore_like``  the offshore-only run-up counted where the water was deeper
                               than one particle spacing (like for like, see RunupTracker):
                               the check's criterion, ``runup_error_vs_offshore``;
      ``runup_offshore``       the offshore-only run-up of the thin film (deeper than
                               RUNUP_WET d = 0.5 mm, the Synolakis check's definition);
      ``runup_law``            Synolakis (1987) R = 2.831 sqrt(cot beta) (H/d)^(5/4) d, the
                               run-up of the h -> 0 shoreline. Its SPH counterpart is the
                               shoreline of the particles, the landward-most fluid particle
                               on the bed (``runup_sph_tip``, ``runup_tip_error_vs_law``);
                               the binned depth >= dx stops where the film is one particle
                               deep (``runup_error_vs_law``, reported).
    The offshore curve ``runup_offshore_vs_depth`` R(delta) shows how much of the run-up is a
    film thinner than a particle (R(1 cm) = 0.50 R(0.5 mm))."""
    from cases.bundled import resolve
    from cases.scene import load_scene
    from cases.stage_nearshore import particle_setup
    from cases.stage_offshore import RUNUP_WET, build_offshore
    from nearshore.model import run_nearshore
    from nearshore.walls import terrain_height
    from offshore.driver import run_offshore

    from coupling.boundary import BoundarySampler
    from coupling.handover import make_inflow

    from ..handover_site import handover_line, handover_site

    scene = scene or load_scene(resolve("coupled_beach"))
    if spacing is not None:
        scene = scene.with_values(**{"nearshore.spacing": float(spacing)})
    tmp = None
    if out is None:
        tmp = tempfile.TemporaryDirectory()
        out = tmp.name
    out = pathlib.Path(out)
    tic = time.perf_counter()
    sw, x, y = build_offshore(scene)
    sampler = BoundarySampler.from_line(handover_line(scene), scene.offshore.dx, x, y)
    ny, nx = sw.grid.shape
    maxd = np.zeros(nx * ny)

    def track(t, s):
        np.maximum(maxd, s.grid.at_node["surface_water__depth"], out=maxd)

    run_offshore(sw, scene.duration, on_step=[sampler, track], progress=progress)
    path = sampler.write(out / "boundary.nc")
    z = sw.grid.at_node["topographic__elevation"]
    off = scene.offshore
    d, H, slope = off.bathymetry["depth"], off.source["height"], off.bathymetry["slope"]
    near = scene.nearshore
    dx = float(near.spacing)
    runup_off = offshore_runup(maxd, z, RUNUP_WET * d)
    runup_like = offshore_runup(maxd, z, dx)
    curve = {f"{delta:g}": offshore_runup(maxd, z, delta) for delta in RUNUP_DEPTHS}
    wall_off = time.perf_counter() - tic

    particles, params = particle_setup(scene)
    inflow, start, books = make_inflow(handover_site(scene), particles, params, path,
                                       reflection=reflection)
    bed = terrain_height(dict(near.terrain), 2)
    tracker = RunupTracker(bed, dx)
    depth = DepthTracker(bed, dx, near.domain_min[0], near.domain_max[0])
    res = run_nearshore(particles, params, scene.duration - start, on_step=[inflow, tracker, depth],
                        stateful={"inflow": inflow}, start_time=start, progress=progress)
    b = books()
    law = 2.831 * math.sqrt(1.0 / slope) * (H / d) ** 1.25 * d
    result = {k: b[k] for k in ("volume_through_line", "volume_in_through_line",
                                "volume_out_through_line", "volume_entered", "volume_left",
                                "volume_lost", "particles_lost", "balance_error",
                                "entered_error", "left_error")}
    r = depth.runup(dx)
    result.update({"spacing": dx, "runup_sph": r, "runup_sph_depth": dx,
                   "runup_sph_2dx": depth.runup(2 * dx),
                   "runup_offshore_2dx": offshore_runup(maxd, z, 2 * dx),
                   "runup_sph_tip": tracker.runup, "runup_sph_tip_time": tracker.t_max,
                   "runup_offshore_like": runup_like, "runup_offshore_like_depth": dx,
                   "runup_offshore": runup_off, "runup_offshore_depth": RUNUP_WET * d,
                   "runup_law": law, "runup_offshore_vs_depth": curve,
                   "runup_error_vs_offshore": abs(r - runup_like) / runup_like,
                   "runup_error_vs_offshore_film": abs(r - runup_off) / runup_off,
                   "runup_error_vs_law": abs(r - law) / law,
                   "runup_tip_error_vs_law": abs(tracker.runup - law) / law,
                   "runup_tip_error_vs_offshore": abs(tracker.runup - runup_like) / runup_like,
                   "start_time": start, "steps": res.steps, "particles_max": res.particles_max,
                   "wall_offshore_s": wall_off, "wall_s": time.perf_counter() - tic})
    if tmp is not None:
        tmp.cleanup()
    return result


# -- sojo validate ----------------------------------------------------------------------
_BEACH = {}


def _beach(reflection="characteristic"):
    """coupled_beach_check once per process (both validate rows below read it)."""
    if reflection not in _BEACH:
        _BEACH[reflection] = coupled_beach_check(reflection=reflection)
    return _BEACH[reflection]


def validate_coupled_beach_balance(reflection="characteristic"):
    """End to end: the volume that crossed the line shoreward in the offshore model = the
    volume that entered the SPH model (created), within 2%; the seaward and net parts are
    reported alongside (``left_error``, ``balance_error``)."""
    r = _beach(reflection)
    return _row("coupled_beach_water_balance", abs(r["entered_error"]), 0.02, r["wall_s"], **r)


def validate_coupled_beach_runup(reflection="characteristic"):
    """SPH run-up within 10% of the offshore-only run-up, like for like: both the highest
    bed elevation the water reached at least one particle spacing deep, depth measured as
    volume over width on ~0.05 m bins in both."""
    r = _beach(reflection)
    return _row("coupled_beach_runup", r["runup_error_vs_offshore"], 0.10, r["wall_s"], **r)


def validate_coupled_beach_runup_law(reflection="characteristic"):
    """SPH run-up within 10% of Synolakis' law, shoreline to shoreline: the law is the reach
    of the h -> 0 shoreline, the SPH's is its landward-most fluid particle on the bed
    (``RunupTracker``). Measured on the bundled scene (dx = 0.005, terrain-following bed, no
    bed stress, inviscid like the law): -3.6 % (0.1088 m against 0.1128 m); -5.0 % at dx =
    0.01 m. With water's nu = 1e-6 the no-slip bed's laminar shear on a film one particle
    deep, ~nu u / dx^2, holds it back: -19.1 / -16.6 / -15.2 % at dx = 0.01 / 0.005 /
    0.0025 m. The +5.0 % measured before 2026-12-24 came from a lone particle the walls
    pushed up the slope (``nearshore.pressure.floor_wall``)."""
    r = _beach(reflection)
    return _row("coupled_beach_runup_law", r["runup_tip_error_vs_law"], 0.10, r["wall_s"], **r)
