"""Checks of the offshore -> nearshore hand-over (DESIGN.md §4, issue 5).

Each ``*_check`` runs one configuration and returns measured numbers; each ``validate_*``
runs it at full resolution and returns {name, error, tolerance, passed, wall_s, ...} for
``sojo validate``. The tests in ``tests/coupling/`` call the same checks, coarser.

* ``steady_inflow_check``: supercritical uniform inflow (h, u) = (0.05 m, -1 m/s),
  Fr = 1.43, into a flat frictionless 2D channel that ends in a free overfall (water
  falling off the brink is taken out below the floor). For supercritical inflow both h
  and u are the sea's to impose, and a uniform stream is the exact steady solution, so the
  discharge through a cross-section must equal h u; the inlet depth must follow a ramp
  h(t) of the series, delayed by the travel time from the face, to within the lattice's
  resolution (half a spacing). Books: fluid + buffer mass - M0 = created - removed - sunk.
* ``withdrawal_check``: a leading depression: the sea at the face falls from 0.06 m to dry
  while flowing seaward; the water on a 1:5 beach drains out through the face. No
  particle is made, the buffer ends empty, the mass removed is the mass lost.
* ``reflection_check``: the nearshore side starts 0.01 m above the series' still level in
  a closed flat channel (the case of a wave coming back from the beach). A face that lets
  it out (``characteristic``) drains the excess in about 2 L / c (linear theory: exactly
  then); a face imposing (h, u) as given (``none``) holds it all.
* ``restart_check``: an inflow run split by a checkpoint/restart equals the unbroken run.

The bundled coupled_beach scene end to end (``coupled_beach_check`` and its ``sojo validate``
rows) is ``cases.checks.coupled_beach``.
"""
from __future__ import annotations

import math
import pathlib
import tempfile
import time

import numpy as np

from coupling.inflow import InflowBuffer

G = 9.81


def _params(dx, **kw):
    from nearshore.eisph import EISPHParams
    return EISPHParams(dim=2, spacing=dx, **kw)


class _Section:
    """on_step: net number of fluid particles crossing x = xc towards -x, a sink below
    z_sink, the depth at x_probe (particle volume over a 4-spacing bin / its width) and the
    fluid + buffer mass."""

    def __init__(self, P, dx, xc, x_probe, z_sink=None, bed=0.0):
        self.dx, self.xc, self.xp, self.z_sink, self.bed = dx, xc, x_probe, z_sink, bed
        self.x_prev = np.full(1 << 16, np.nan)
        self.x_prev[P.id[: P.n]] = P.position[: P.n, 0]
        self.count = 0
        self.sunk = 0.0
        self.t, self.crossed, self.depth, self.mass = [], [], [], []

    def __call__(self, t, P, solver=None):
        n = P.n
        k = P.kind[:n]
        if self.z_sink is not None:
            m = (k != 1) & (P.position[:n, -1] < self.z_sink)
            if m.any():
                self.sunk += float(P.mass[:n][m].sum())
                P.remove(m)
                n = P.n
                k = P.kind[:n]
        ids, x = P.id[:n], P.position[:n, 0]
        if ids.max() >= self.x_prev.size:
            self.x_prev = np.concatenate([self.x_prev, np.full(ids.max() + 1, np.nan)])
        xp = self.x_prev[ids]
        f = k == 0
        self.count += int(np.count_nonzero(f & (xp > self.xc) & (x <= self.xc))) - \
            int(np.count_nonzero(f & (xp <= self.xc) & (x > self.xc)))
        self.x_prev[ids] = x
        # depth = volume / width over 4 rows: smooth, and exact on the lattice
        sel = (k != 1) & (x >= self.xp - 2.0 * self.dx) & (x < self.xp + 2.0 * self.dx) & \
            (P.position[:n, -1] > self.bed)
        self.t.append(t)
        self.crossed.append(self.count)
        self.depth.append(np.count_nonzero(sel) * self.dx / 4.0)
        self.mass.append(float(P.mass[:n][k != 1].sum()))


def steady_inflow_check(spacing=0.005, h0=0.05, u0=-1.0, dh=0.01, t_steady=0.4, t_ramp=0.3,
                        duration=1.0, reflection="characteristic"):
    """Supercritical uniform inflow into a flat channel with a free overfall (see module)."""
    from nearshore.model import run_nearshore
    from nearshore.setup import build_particles

    dx = spacing
    L, xb = 0.4, 0.1
    P = build_particles(2, dx, [0.0, -0.06], [L, 2.4 * h0], fluid=[{"min": [xb, 0.0], "max": [L, h0]}],
                        obstacles=[{"min": [xb, -0.2], "max": [L + 0.2, 0.0]}], open=("top", "east"))
    P.velocity[: P.n][P.kind[: P.n] == 0] = (u0, 0.0)      # start from the uniform stream

    def h_of(t):
        return h0 + dh * min(max((t - t_steady) / t_ramp, 0.0), 1.0)

    buf = InflowBuffer(P, L, 1.0, dx, lambda t, y: (h_of(t), u0, 0.0), 1000.0, bed=0.0,
                       z_min=-0.06, reflection=reflection)
    xc = 0.25
    x_probe = buf.x_in - 2.0 * dx
    sec = _Section(P, dx, xc, x_probe, z_sink=-0.03)
    m0 = float(P.mass[: P.n][P.kind[: P.n] != 1].sum())
    tic = time.perf_counter()
    res = run_nearshore(P, _params(dx), duration, on_step=[buf, sec], progress=False)
    wall = time.perf_counter() - tic
    t = np.array(sec.t)
    vol = np.array(sec.crossed) * dx * dx
    spin = (L - xc) / abs(u0)                           # travel time face -> section
    i0, i1 = np.searchsorted(t, spin + 0.05), np.searchsorted(t, t_steady) - 1
    q = (vol[i1] - vol[i0]) / (t[i1] - t[i0])
    q_exp = h0 * abs(u0)
    lag = (L - x_probe) / abs(u0)
    m = t > lag + 0.02
    expect = np.array([h_of(tk - lag) for tk in t[m]])
    # a 5-step running median: the bin's row count flickers on the step where a row sits
    # exactly on its edge
    dep = np.array(sec.depth)
    dep = np.median(np.stack([np.roll(dep, k) for k in range(-2, 3)]), axis=0)
    depth_err = float(np.max(np.abs(dep[m] - expect)[2:-2]))
    mass = np.array(sec.mass)
    books = buf.books()
    book_err = abs((mass[-1] - m0) - (books["mass_created"] - books["mass_removed"]
                                      - books["mass_lost"] - sec.sunk))
    return {"discharge": float(q), "discharge_expected": q_exp,
            "discharge_error": abs(q - q_exp) / q_exp,
            "depth_error_m": depth_err, "depth_tolerance_m": 0.5 * dx,
            "books_error_kg": float(book_err), "mass_created": books["mass_created"],
            "steps": res.steps, "wall_s": wall}


def withdrawal_check(spacing=0.005, duration=1.5, u_out=0.5, h_face=0.06, t_dry=0.3,
                     reflection="characteristic"):
    """A leading depression drains a 1:5 beach out through the face (see module)."""
    from nearshore.model import run_nearshore
    from nearshore.setup import build_particles
    from nearshore.walls import terrain_height

    dx = spacing
    terr = {"slope": 0.2, "shore_x": 0.0}
    L = h_face / 0.2
    P = build_particles(2, dx, [-0.05, -h_face - 0.04], [L, 0.05], terrain=terr,
                        open=("top", "east"), still_water_level=0.0)
    n0 = int(np.count_nonzero(P.kind[: P.n] == 0))
    m0 = float(P.mass[: P.n][P.kind[: P.n] != 1].sum())
    id0 = P.next_id

    def series(t, y):
        return h_face * max(1.0 - t / t_dry, 0.0), u_out, 0.0

    buf = InflowBuffer(P, L, 1.0, dx, series, 1000.0, bed=terrain_height(terr, 2),
                       z_min=-h_face - 0.04, reflection=reflection)
    tic = time.perf_counter()
    res = run_nearshore(P, _params(dx), duration, on_step=[buf], progress=False)
    wall = time.perf_counter() - tic
    Q = res.particles
    k = Q.kind[: Q.n]
    m1 = float(Q.mass[: Q.n][k != 1].sum())
    return {"particles_made": int(Q.next_id - id0), "mass_created": buf.mass_created,
            "buffer_left": int(np.count_nonzero(k == 2)),
            "fluid_left_fraction": float(np.count_nonzero(k == 0)) / n0,
            "books_error_kg": abs((m0 - m1) - buf.mass_removed - buf.mass_lost),
            "mass_removed": buf.mass_removed, "particles_lost": buf.lost,
            "steps": res.steps, "wall_s": wall}


def reflection_check(spacing=0.005, reflection="characteristic", L=0.5, h0=0.05, dh=0.01,
                     periods=1.1):
    """Excess water (over the series' level) left after periods x 2L/c (see module)."""
    from nearshore.model import run_nearshore
    from nearshore.setup import build_particles

    dx = spacing
    P = build_particles(2, dx, [0.0, 0.0], [L, 2 * (h0 + dh)],
                        fluid=[{"min": [0.0, 0.0], "max": [L, h0 + dh]}], open=("top", "east"))
    buf = InflowBuffer(P, L, 1.0, dx, lambda t, y: (h0, 0.0, 0.0), 1000.0, bed=0.0, z_min=0.0,
                       reflection=reflection)
    v0 = np.count_nonzero(P.kind[: P.n] != 1) * dx * dx
    T = periods * 2 * L / math.sqrt(G * h0)
    tic = time.perf_counter()
    res = run_nearshore(P, _params(dx), T, on_step=[buf], progress=False)
    Q = res.particles
    v1 = np.count_nonzero(Q.kind[: Q.n] != 1) * dx * dx
    excess0 = v0 - h0 * L
    return {"excess_left": float((v1 - h0 * L) / excess0), "time": T,
            "wall_s": time.perf_counter() - tic, "steps": res.steps}


def still_sea_check(spacing=0.01, duration=2.0, slope=0.050378, length=2.2, settle=0.5,
                    face=None):
    """A still sea against a characteristic face on a sloping beach (the coupled_beach
    geometry: 1:19.85, 0.1 m deep at the face, terrain-following bed): the series says h =
    the face's still depth, u = 0, and the face should carry nothing. Returns the time-mean
    and rms of u_b after ``settle`` s (the lattice's initial surface, a sawtooth of +-dx/2
    where the column's particle count steps, relaxes in ~0.3 s) and the particles made
    minus removed. Before the strip's depth was carried to the face (see the module): mean
    u_b -9.2e-3 m/s, two rows drawn in over 1.5 s at dx = 0.01 m."""
    from nearshore.eisph import EISPH
    from nearshore.setup import build_particles
    from nearshore.walls import terrain_height

    dx = spacing
    terr = {"slope": slope, "shore_x": 0.0}
    face = 0.1 / slope if face is None else float(face)
    lo, hi = [face - length, -0.13], [face, 0.06]
    P = build_particles(2, dx, lo, hi, terrain=terr, open=("top", "east"), still_water_level=0.0,
                        terrain_walls="following")
    bed = terrain_height(terr, 2)
    h_face = -float(bed(np.array([[face - 0.5 * dx]]))[0])
    buf = InflowBuffer(P, face, 1.0, dx, lambda t, y: (h_face, 0.0, 0.0), bed=bed, z_min=lo[1],
                       rows_follow_bed=True)
    s = EISPH(P, _params(dx, wall_function=False))     # the scene's frictionless bed
    ub = []
    tic = time.perf_counter()
    while s.time < duration:
        s.step()
        buf(s.time, P, s)
        if s.time > settle:
            ub.append(float(buf.ub[0]))
    ub = np.asarray(ub)
    return {"mean_ub": float(ub.mean()), "rms_ub": float(np.sqrt(np.mean(ub * ub))),
            "c": math.sqrt(G * h_face), "h_face": h_face,
            "particles_net": buf.created - buf.removed, "steps": s.step_count,
            "wall_s": time.perf_counter() - tic}


def restart_check(spacing=0.01, steps=120, reflection="characteristic"):
    """Subcritical inflow into a closed channel, run straight and split by a restart;
    returns the largest differences (0 when bit-identical) and the buffers' states."""
    from nearshore.model import run_nearshore
    from nearshore.setup import build_particles

    dx = spacing
    L, h0 = 0.5, 0.08

    def build():
        P = build_particles(2, dx, [0.0, 0.0], [L, 0.25], fluid=[{"min": [0, 0], "max": [L, h0]}],
                            open=("top", "east"))
        buf = InflowBuffer(P, L, 1.0, dx, lambda t, y: (h0 + 0.02 * min(t / 0.3, 1.0), -0.3, 0.0),
                           1000.0, bed=0.0, z_min=0.0, reflection=reflection)
        return P, buf

    prm = _params(dx)
    P, buf = build()
    whole = run_nearshore(P, prm, 1e3, max_steps=steps, on_step=[buf], stateful={"inflow": buf},
                          progress=False)
    with tempfile.TemporaryDirectory() as tmp:
        P1, b1 = build()
        run_nearshore(P1, prm, 1e3, max_steps=steps // 2, out_dir=tmp, checkpoint_every=steps // 2,
                      on_step=[b1], stateful={"inflow": b1}, progress=False)
        P2, b2 = build()                              # fresh objects, as after a crash
        rest = run_nearshore(P2, prm, 1e3, max_steps=steps - steps // 2, out_dir=tmp,
                             restart=pathlib.Path(tmp) / "checkpoint.h5", on_step=[b2],
                             stateful={"inflow": b2}, progress=False)
    out = {"steps": steps, "particles": int(whole.particles.n), "created": buf.created,
           "same_count": whole.particles.n == rest.particles.n, "same_time": whole.time == rest.time}
    same = out["same_count"] and out["same_time"]
    for name in ("position", "velocity", "pressure", "kind", "id"):
        x, y = whole.particles.view(name), rest.particles.view(name)
        d = float(np.max(np.abs(x.astype(float) - y.astype(float)))) if x.shape == y.shape else math.inf
        out[f"max_abs_diff_{name}"] = d
        same &= bool(x.shape == y.shape and np.array_equal(x, y))
    sa, sb = buf.state(), b2.state()
    out["same_buffer_state"] = all(np.array_equal(np.asarray(sa[k]), np.asarray(sb[k]),
                                                  equal_nan=np.asarray(sa[k]).dtype.kind == "f")
                                   for k in sa)
    out["passed"] = bool(same and out["same_buffer_state"])
    return out


# -- sojo validate ----------------------------------------------------------------------
def _row(name, error, tol, wall, **extra):
    return {"name": name, "error": float(error), "tolerance": tol, "passed": bool(error <= tol),
            "wall_s": float(wall), **extra}


def validate_steady_inflow(spacing=0.0025):
    r = steady_inflow_check(spacing=spacing, duration=1.0)
    ok_depth = r["depth_error_m"] <= r["depth_tolerance_m"]
    row = _row("coupling_steady_inflow_discharge", r["discharge_error"], 0.02, r["wall_s"], **r)
    row["passed"] = bool(row["passed"] and ok_depth and r["books_error_kg"] <= 1e-9 * r["mass_created"])
    return row


def validate_withdrawal(spacing=0.0025):
    r = withdrawal_check(spacing=spacing)
    err = r["fluid_left_fraction"]
    row = _row("coupling_withdrawal_empties_buffer", err, 0.01, r["wall_s"], **r)
    row["passed"] = bool(row["passed"] and r["particles_made"] == 0 and r["buffer_left"] == 0
                         and r["books_error_kg"] <= 1e-9 * max(r["mass_removed"], 1.0))
    return row


def validate_reflection(spacing=0.0025):
    a = reflection_check(spacing=spacing, reflection="characteristic")
    b = reflection_check(spacing=spacing, reflection="none")
    row = _row("coupling_reflected_wave_leaves", abs(a["excess_left"]), 0.25,
               a["wall_s"] + b["wall_s"], excess_left_characteristic=a["excess_left"],
               excess_left_imposed=b["excess_left"])
    row["passed"] = bool(row["passed"] and b["excess_left"] > 0.9)
    return row


def validate_still_sea(spacing=0.005):
    """A still sea against the face on coupled_beach's slope: |mean u_b| / sqrt(g h) < 5e-3."""
    r = still_sea_check(spacing=spacing)
    return _row("coupling_still_sea", abs(r["mean_ub"]) / r["c"], 5e-3, r["wall_s"], **r)


def validate_restart():
    tic = time.perf_counter()
    r = restart_check(spacing=0.005, steps=400)
    return {"name": "coupling_restart_bitwise", "error": max(r[k] for k in r if k.startswith("max_abs")),
            "tolerance": 0.0, "passed": r["passed"], "wall_s": time.perf_counter() - tic, **r}
