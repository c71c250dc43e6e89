"""The planner: which stages and physical effects a scene needs, and what they will cost.

It works back from what the scene asks for (`scene.outputs`, a `[loads]` section) to the
stages that produce it, so a scene never pays for a stage it did not ask for; every choice
carries the criterion that decided it. Cost estimates use the throughput measured by the
benchmarks (`cases/costs.py`), not guesses.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from offshore.cfl import stable_dt, uses_y

from . import costs
from .scene import Scene

G = 9.81
OFFSHORE_OUTPUTS = {"snapshots", "maxima", "gauges", "boundary", "inundation", "report"}
NEARSHORE_OUTPUTS = {"particles", "probes", "inundation", "loads", "report"}


@dataclass
class Plan:
    stages: dict = field(default_factory=dict)      # name -> {"run": bool, "reason": str, ...}
    effects: dict = field(default_factory=dict)     # name -> {"on": bool, "reason": str}

    def runs(self, stage: str) -> bool:
        return self.stages.get(stage, {}).get("run", False)

    def lines(self) -> list[str]:
        out = ["stages:"]
        for name, st in self.stages.items():
            mark = "run " if st["run"] else "skip"
            out.append(f"  [{mark}] {name:10s} {st['reason']}")
            for key in ("cells", "particles", "estimated_start_s", "window_s", "steps", "dt",
                        "memory_mb", "estimated_wall_s", "ranks_for_1h", "memory_mb_per_rank"):
                if key in st:
                    v = st[key]
                    out.append(f"           {key:17s} {v:.4g}" if isinstance(v, float)
                               else f"           {key:17s} {v}")
            for lv in st.get("levels", ()):
                out.append(f"           level {lv['name']:9s} dx {lv['dx']:.4g} m, {lv['cells']} "
                           f"cells, {lv['steps_per_parent_step']} step(s) per parent step, "
                           f"{lv['steps']} steps, {lv['memory_mb']:.3g} MB, "
                           f"~{lv['estimated_wall_s']:.3g} s")
            if "warning" in st:
                out.append(f"           warning: {st['warning']}")
        out.append("effects:")
        for name, ef in self.effects.items():
            out.append(f"  [{'on ' if ef['on'] else 'off'}] {name:13s} {ef['reason']}")
            if "criterion" in ef:
                out.append(f"           criterion         {ef['criterion']}")
            for key in EFFECT_FIGURES:
                if key in ef:
                    v = ef[key]
                    out.append(f"           {key:17s} {v:.4g}" if isinstance(v, float)
                               else f"           {key:17s} {v}")
        return out


EFFECT_FIGURES = ("threshold_depth_m", "fraction_cells", "leapfrog_fraction_cells",
                  "rossby_radius_m", "domain_over_rossby", "coriolis_f", "estimated_saving_s",
                  "estimated_cost_s")


def _max_depth(scene: Scene) -> float:
    b = scene.offshore.bathymetry
    if b.kind == "file":
        import xarray as xr
        with xr.open_dataset(b["file"]) as ds:
            return max(float(-ds[b["variable"]].min()), 0.0)
    src = scene.offshore.source
    if src.kind == "dam_break":
        return max(src["h_left"], src["h_right"], b.get("depth") or b.get("h0") or 0.0)
    return float(b.get("depth") or b.get("h0") or 1.0)


def _amplitude(scene: Scene) -> float:
    s = scene.offshore.source
    if s.kind == "solitary":
        return s["height"]
    if s.kind == "gaussian":
        return abs(s["amplitude"])
    if s.kind == "dam_break":
        return abs(s["h_left"] - s["h_right"])
    if s.kind == "okada":
        return max(f["slip"] for f in s["faults"]) * 0.5   # uplift is at most ~slip/2 for a thrust
    return float("nan")


def _source_width(scene: Scene) -> float:
    s = scene.offshore.source
    if s.kind == "okada":
        return min(min(f["width"], f["length"]) for f in s["faults"])
    if s.kind == "gaussian":
        return 2 * s["radius"]
    if s.kind == "solitary":
        d = _max_depth(scene)
        return 2 * math.pi / math.sqrt(3 * s["height"] / (4 * d ** 3))   # 2 pi / k
    return float("inf")


def _updates(scene: Scene) -> tuple[int, int, float]:
    """(cells, time steps, dt) of the offshore run at the planner's CFL step dt."""
    off = scene.offshore
    depth = _max_depth(scene)
    a = _amplitude(scene)
    speed = math.sqrt(G * (depth + (a if math.isfinite(a) else 0))) + (
        math.sqrt(G * depth) if off.source.kind == "dam_break" else 0.0)
    # the scheme's own rule (offshore.cfl: fv2 sums the x and y rates, leapfrog adds them in
    # quadrature), not cfl dx / c: that gave the fv2 hump half its steps
    ny = off.shape[0]
    dt = stable_dt(off.scheme, max(speed, 1e-9), off.dx, off.dx,
                   uses_y(ny, dict(off.boundaries)), off.cfl or None)
    # the run loop cuts dt to land on every snapshot (offshore.driver)
    steps = max(math.ceil(scene.duration / dt), _snapshots(scene.duration, off.snapshot_every) - 1)
    return off.cells, steps, dt


def offshore_estimate(scene: Scene) -> dict:
    off = scene.offshore
    cells, steps, dt = _updates(scene)
    terms = offshore_terms(scene)
    est = {"cells": cells, "shape": list(off.shape), "dt": dt, "steps": steps, "memory_mb": cells * costs.OFFSHORE_BYTES_PER_CELL / 1e6,
           "estimated_wall_s": cells * steps * _seconds_per_update(off.scheme, terms)}
    if off.nests:       # nested grids: every level sized (cases.plan_nests)
        from .plan_nests import nest_estimates
        n = nest_estimates(scene, est, _amplitude(scene), _seconds_per_update(off.scheme, terms))
        est.update(cells=n["cells"], memory_mb=n["memory_mb"],
                   estimated_wall_s=n["estimated_wall_s"], levels=n["levels"])
        if n["warnings"]:
            est["warning"] = "; ".join(n["warnings"])
    return est


def _seconds_per_update(scheme: str, terms: dict) -> float:
    """Wall seconds per cell update (costs.py's measured rates): the nonlinear scheme's linear
    faces at the masked rate, plus the Coriolis and friction work where they run."""
    rate = costs.OFFSHORE_CELL_UPDATES_PER_S[scheme]
    base = 1.0 / rate
    if scheme == "nonlinear":
        phi = terms["nonlinear_fraction"]
        base = phi / rate + (1.0 - phi) / costs.OFFSHORE_MASKED_LINEAR_CELL_UPDATES_PER_S
    extra = 0.0
    if terms.get("dispersion"):
        base += costs.OFFSHORE_DISPERSION_S_PER_CELL[terms["dispersion_kind"]]
    if terms["coriolis_f"] != 0.0:
        extra += costs.OFFSHORE_CORIOLIS_OVERHEAD[scheme]
    if terms["friction_fraction"] > 0.0:
        extra += costs.OFFSHORE_FRICTION_OVERHEAD[scheme] * terms["friction_fraction"]
    return base * (1.0 + extra)


def _source_x(scene: Scene) -> float | None:
    s = scene.offshore.source
    if s.kind == "okada":
        # a buried dislocation lifts the surface about one source depth beyond its edge
        return min(f["x"] - max(f["depth"], 0.0) for f in s["faults"])
    if s.kind in ("gaussian", "solitary", "dam_break"):
        return s["x0"] - _lead(scene)
    return None


def _lead(scene: Scene) -> float:
    """How far ahead of its centre the source's surface already exceeds the coupling
    threshold: the nearshore stage starts when that front, not the crest, reaches the line.
    Solitary: H sech^2(k s) = thr at s = acosh(sqrt(H/thr)) / k, k = sqrt(3H/(4 d^3));
    Gaussian: A exp(-s^2/R^2) = thr at s = R sqrt(ln(A/thr))."""
    s, c = scene.offshore.source, scene.coupling
    thr = c.threshold if c is not None else scene.offshore.arrival_threshold
    if s.kind == "solitary" and s["height"] > thr:
        d = _source_depth(scene)
        return math.acosh(math.sqrt(s["height"] / thr)) / math.sqrt(3 * s["height"] / (4 * d ** 3))
    if s.kind == "gaussian" and abs(s["amplitude"]) > thr:
        return s["radius"] * math.sqrt(math.log(abs(s["amplitude"]) / thr))
    return 0.0


def arrival_estimate(scene: Scene) -> float:
    """Long-wave travel time from the source to the coupling line, int dx / sqrt(g h) along
    the line's mid y (0 when it cannot be estimated: the SPH window is then the whole run)."""
    c = scene.coupling
    x_src = _source_x(scene)
    if c is None or c.axis != "x" or x_src is None:
        return 0.0
    import numpy as np
    x_line = c.points[0][0]
    y_mid = 0.5 * (c.points[0][1] + c.points[1][1])
    xs = np.linspace(x_line, x_src, 400)
    b = scene.offshore.bathymetry
    if b.kind == "file":
        import xarray as xr
        with xr.open_dataset(b["file"]) as ds:
            z = ds[b["variable"]].interp(x=xs, y=y_mid).values
    else:
        from offshore.bathymetry import bed_elevation
        z = bed_elevation(b.kind, dict(b.params), xs, np.full_like(xs, y_mid))
    h = np.maximum(-np.asarray(z, float), 0.1)
    return float(np.trapezoid(1.0 / np.sqrt(G * h), xs)) if x_src > x_line else 0.0


_FACES = {2: ("west", "east", "bottom", "top"),
          3: ("west", "east", "south", "north", "bottom", "top")}


def _face_area(ext, dim, face) -> float:
    """The area of a face of the box of extents ``ext`` (a length in 2D, per unit width)."""
    if dim == 2:
        return ext[-1] if face in ("west", "east") else ext[0]
    across = {"west": (1, 2), "east": (1, 2), "south": (0, 2), "north": (0, 2),
              "bottom": (0, 1), "top": (0, 1)}[face]
    return ext[across[0]] * ext[across[1]]


def _plain_box(near) -> bool:
    """Water blocks in a bare box (no terrain, obstacles or buildings): counted from volumes
    and faces. Anything else is counted on the builder's particles (cases.counts)."""
    return bool(near.fluid) and not (near.terrain or near.obstacles or near.buildings)


def nearshore_estimate(scene: Scene) -> dict:
    near = scene.nearshore
    dim, dp = near.dimension, near.spacing
    ext = [b - a for a, b in zip(near.domain_min, near.domain_max)]
    if _plain_box(near):
        n_fluid = sum(math.prod(b - a for a, b in zip(lo, hi)) for lo, hi in near.fluid) / dp ** dim
        # wall: the domain's closed faces, WALL_LAYERS particles deep (an open face has
        # none; counting the open top planned dam_break_2d at 1079 walls against 728 built)
        area = sum(_face_area(ext, dim, f) for f in _FACES[dim] if f not in near.open)
        n_wall = costs.WALL_LAYERS * area / dp ** (dim - 1)
        counted_at = None
    else:
        # still water over terrain (coupled scenes), obstacles, buildings: the run's builder,
        # at the scene's spacing or, for a large site, a coarser one scaled back (fluid by
        # f^dim, walls by f^(dim-1)). The box below z = 0 with walls on its whole outline
        # planned coupled_beach at 32,348 particles against the 7,050 built (the beach fills
        # most of that box). Every wall the builder makes is counted: with expanding walls the
        # run starts with those near the water and makes the rest as it comes. The inflow's
        # water is not added (one count serves time, memory and disk): coupled_beach's run
        # held 5,216 at the start, made 3,019 of the 3,020 walls, 7,807 on the mean step and
        # 9,053 at most
        from .counts import built_counts
        c = built_counts(scene)
        n_fluid, n_wall, counted_at = c["fluid"], c["wall"], c["spacing"]
    height = max((hi[-1] - lo[-1]) for lo, hi in near.fluid) if near.fluid else ext[-1] / 2
    umax = 2 * math.sqrt(G * height)             # Ritter's front speed bounds a dam-break surge
    h = costs.SMOOTHING_FACTOR * dp
    dt = near.dt or min(costs.NEARSHORE_CFL * h / umax, costs.NEARSHORE_DT_PRESSURE_FACTOR * dp /
                        math.sqrt(G * height))
    start = arrival_estimate(scene) if scene.coupling is not None else 0.0
    window = max(scene.duration - start, 0.0)
    steps = math.ceil(window / dt)
    n = n_fluid + n_wall
    rate = costs.NEARSHORE_PARTICLE_STEPS_PER_S[dim]
    wall = n * steps / rate
    # ranks that bring the stage under an hour, one thread each, at the parallel efficiency
    # measured 1 -> 2 ranks (bench_scaling.py); more ranks lose more, so this is a lower bound
    ranks = max(1, math.ceil(wall / (costs.RANK_TARGET_WALL_S * costs.NEARSHORE_PARALLEL_EFFICIENCY)))
    return {"particles": int(n), "fluid_particles": int(n_fluid), "wall_particles": int(n_wall),
            "counted_at_spacing": counted_at, "window_s": window, "estimated_start_s": start,
            "dt": dt, "steps": steps, "memory_mb": n * costs.RUN_BYTES_PER_PARTICLE / 1e6,
            "estimated_wall_s": wall, "ranks_for_1h": ranks,
            "memory_mb_per_rank": n * costs.RUN_BYTES_PER_PARTICLE / 1e6 / ranks}


_FIELD_BYTES = {"position": 4, "velocity": 4, "pressure": 4, "density": 4, "mass": 4,
                "kind": 1, "id": 8, "rank": 4, "load_pressure": 4}       # nearshore.output: float32, kind int8, id int64
_VECTORS = ("position", "velocity")


def _snapshots(window: float, every: float | None) -> int:
    """Snapshots taken over a window: t = start, every `every` s, and t = end (as the run
    loops count them: offshore.driver._snapshot_times)."""
    if not every:
        return 2
    k = math.floor(window / every + 1e-9)
    return k + 1 + (window - k * every > 1e-9 * max(window, 1.0))


def output_bytes(scene: Scene, plan: "Plan") -> dict:
    """Bytes each planned output takes on disk (upper bounds, cases/costs.py), by file."""
    want, out = set(scene.outputs), {}
    off = plan.stages.get("offshore", {})
    if plan.runs("offshore"):
        cells, steps = off["cells"], off["steps"]
        if {"snapshots", "maxima", "report"} & want:
            n = _snapshots(scene.duration, scene.offshore.snapshot_every)
            out["offshore.nc"] = cells * (n * costs.OFFSHORE_SNAPSHOT_BYTES_PER_CELL
                                          + costs.OFFSHORE_MAP_BYTES_PER_CELL)
            out["eta_max.png"] = costs.PNG_BYTES
        if "gauges" in want and scene.offshore.gauges:
            out["gauges.nc"] = steps * len(scene.offshore.gauges) * costs.GAUGE_BYTES_PER_STEP
        if scene.coupling is not None and ("boundary" in want or plan.runs("nearshore")):
            pts = scene.coupling.points
            length = sum(math.dist(a, b) for a, b in zip(pts, pts[1:]))
            points = scene.coupling.samples or math.ceil(length / scene.offshore.dx) + 1
            out["boundary.nc"] = steps * points * costs.BOUNDARY_BYTES_PER_STEP_POINT
        if "inundation" in want:
            out["inundation.nc"] = cells * costs.INUNDATION_BYTES_PER_CELL
    if plan.runs("nearshore"):
        st, near = plan.stages["nearshore"], scene.nearshore
        n = st["particles"]
        if "particles" in want:
            per = sum(_FIELD_BYTES[f] * (near.dimension if f in _VECTORS else 1)
                      for f in near.fields)
            out["particles/"] = _snapshots(st["window_s"], near.snapshot_every) * n * per
        if near.probes and "probes" in want:
            out["probes.nc"] = st["steps"] * len(near.probes) * 2 * 8
        out["checkpoint_last_good.h5 (if it fails)"] = n * costs.CHECKPOINT_BYTES_PER_PARTICLE
    if plan.runs("loads"):
        out["loads.nc, structure_*.vtu"] = (costs.FEM_OUTPUT_BYTES_PER_BUILDING
                                            * len(scene.loads.buildings))
    return out


def disk_room(out_dir, need: float) -> tuple[float, str | None]:
    """Free bytes where ``out_dir`` is (or would be made), and a warning when fewer than
    ``need``. The nearest existing folder on the path is asked (the output folder may not
    exist yet)."""
    import pathlib
    import shutil
    p = pathlib.Path(out_dir).absolute()
    while not p.exists() and p != p.parent:
        p = p.parent
    free = float(shutil.disk_usage(p).free)
    if free < need:
        return free, (f"the disk at {p} has {free / 1e6:.4g} MB free; the planned outputs need "
                      f"about {need / 1e6:.4g} MB (cases/planner.output_bytes): free room or "
                      "give another --out")
    return free, None


def handover_warning(scene: Scene, arrival: float) -> str | None:
    """What may stop the hand-over once the offshore stage has run, said before it runs: the
    wave estimated to reach the line after scene.duration (arrival_estimate), and a still
    depth on the line under MIN_LAYERS particle spacings (coupling.handover refuses a crest
    below that). Both depend on the offshore answer, so they are warnings, not refusals."""
    import numpy as np

    from coupling.handover import MIN_LAYERS, check_geometry
    from offshore.bathymetry import bed_at

    from .handover_site import handover_site
    out = []
    if arrival >= scene.duration:
        out.append(f"the wave is estimated to reach the coupling line at t = {arrival:.3g} s "
                   f"(long-wave travel time), not before scene.duration = {scene.duration:g} s: "
                   "the nearshore stage would not start")
    face = check_geometry(handover_site(scene, bed=False))["face"]
    still = float(np.min(-bed_at(scene.offshore.bathymetry.as_dict(), face[:, 0], face[:, 1],
                                 base_dir=str(scene.base_dir))))
    dx = scene.nearshore.spacing
    if still < MIN_LAYERS * dx:
        out.append(f"the still depth on the line is {still:.3g} m = {still / dx:.2g} particle "
                   f"spacings; the hand-over needs the wave's crest there to reach "
                   f"{MIN_LAYERS} spacings ({MIN_LAYERS * dx:.3g} m), else it is refused after "
                   "the offshore stage")
    return "; ".join(out) or None


def make_plan(scene: Scene, from_boundary: bool = False) -> Plan:
    p = Plan()
    want = set(scene.outputs)
    near_wanted = bool(scene.nearshore) and bool(want & NEARSHORE_OUTPUTS)
    coupled = scene.coupling is not None and near_wanted

    # offshore
    if scene.offshore is None:
        p.stages["offshore"] = {"run": False, "reason": "the scene has no [offshore] section"}
    elif from_boundary and coupled:
        p.stages["offshore"] = {"run": False, "reason": "--from: the nearshore stage is fed from a "
                                "saved boundary.nc"}
    elif not (want & OFFSHORE_OUTPUTS) and not coupled:
        p.stages["offshore"] = {"run": False, "reason": "no requested output needs it (outputs = "
                                f"{sorted(want)})", "estimated_saving_s":
                                offshore_estimate(scene)["estimated_wall_s"]}
    else:
        why = sorted(want & OFFSHORE_OUTPUTS) + (["the coupling to nearshore"] if coupled else [])
        p.stages["offshore"] = {"run": True, "reason": "needed for " + ", ".join(why),
                                **offshore_estimate(scene)}

    # nearshore
    if scene.nearshore is None:
        p.stages["nearshore"] = {"run": False, "reason": "the scene has no [nearshore] section"}
    elif not near_wanted:
        p.stages["nearshore"] = {"run": False, "reason": "no requested output needs it (outputs = "
                                 f"{sorted(want)})", "estimated_saving_s":
                                 nearshore_estimate(scene)["estimated_wall_s"]}
    else:
        why = sorted(want & NEARSHORE_OUTPUTS)
        src = " fed through [coupling]" if coupled else " from its own initial water blocks"
        p.stages["nearshore"] = {"run": True, "reason": "needed for " + ", ".join(why) + src,
                                 **nearshore_estimate(scene)}
        if coupled and scene.offshore is not None:
            from .coast import coast_warning
            warns = [w for w in (coast_warning(scene), handover_warning(scene,
                     p.stages["nearshore"]["estimated_start_s"])) if w]
            if warns:
                p.stages["nearshore"]["warning"] = "; ".join(warns)

    # loads
    if scene.loads is None:
        p.stages["loads"] = {"run": False, "reason": "the scene has no [loads] section"}
    elif "loads" not in want:
        p.stages["loads"] = {"run": False, "reason": "'loads' is not among scene.outputs",
                             "estimated_saving_s": loads_estimate(scene)}
    elif not p.runs("nearshore"):
        p.stages["loads"] = {"run": False, "reason": "the nearshore stage does not run"}
    else:
        p.stages["loads"] = {"run": True, "reason": "[loads] names " + ", ".join(scene.loads.buildings),
                             "estimated_wall_s": loads_estimate(scene)}
        thin = [f"{b.name} ({b.wall / scene.nearshore.spacing:.2g} spacings)"
                for b in scene.nearshore.buildings
                if b.name in scene.loads.buildings and b.wall < 2 * scene.nearshore.spacing]
        if thin:
            # a wall one particle thick has one pressure for both sides: its particles are
            # tagged outer or inner by position alone, so the per-face split is not physical
            p.stages["loads"]["warning"] = (
                "walls thinner than 2 particle spacings: " + ", ".join(thin) + "; the split of "
                "the wall pressure into outer and inner faces is not resolved (refine "
                "nearshore.spacing)")

    if p.runs("offshore"):
        p.effects.update(offshore_effects(scene))
    return p


def _source_point(scene: Scene) -> tuple[float, float] | None:
    s, (_, _, y0, y1) = scene.offshore.source, scene.offshore.extent
    if s.kind == "okada":
        f = max(s["faults"], key=lambda f: f["slip"])
        return f["x"], f["y"]
    if s.kind == "gaussian":
        return s["x0"], s["y0"]
    if s.kind == "solitary":
        return s["x0"], 0.5 * (y0 + y1)
    return None


def _source_depth(scene: Scene) -> float:
    """Still depth h0 under the source (the deepest water when the source has no one point)."""
    pt = _source_point(scene)
    if pt is not None:
        from offshore.bathymetry import bed_at
        z = bed_at(scene.offshore.bathymetry.as_dict(), [pt[0]], [pt[1]],
                   base_dir=str(scene.base_dir))
        if -z[0] > 0:
            return float(-z[0])
    return _max_depth(scene)


def _still_depths(scene: Scene, max_points: int = 250_000):
    """Still depths max(0, -z) on the grid's nodes, every s-th node in x and y so that at most
    ``max_points`` are read (the fractions of cells below are those of this sample)."""
    import numpy as np

    from offshore.bathymetry import bed_at
    off = scene.offshore
    ny, nx = off.shape
    step = max(1, math.ceil(math.sqrt(ny * nx / max_points)))
    x0, _, y0, _ = off.extent
    xs = x0 + off.dx * np.arange(0, nx, step)
    ys = y0 + off.dx * np.arange(0, ny, step)
    X, Y = np.meshgrid(xs, ys)
    z = bed_at(off.bathymetry.as_dict(), X.ravel(), Y.ravel(), base_dir=str(scene.base_dir))
    return np.maximum(-z, 0.0)


def _depth_setting(value, auto: float) -> float:
    if value == "auto":
        return auto
    return math.inf if value == "everywhere" else float(value)


def offshore_terms(scene: Scene) -> dict:
    """Which terms the offshore solver runs, and where (criteria: ``offshore.effects``).

    Returns the solver's switches, ``coriolis_f`` (s^-1, 0 = off), ``nonlinear_depth`` h_nl and
    ``friction_depth`` h_f (m, inf = everywhere; applied by the ``nonlinear`` scheme only), and
    the figures behind them: source amplitude a0, its still depth h0, wavenumber k0 = 2 pi /
    (source length scale), the auto thresholds, the fractions of cells under each (land
    included), the Rossby radius."""
    from offshore import effects as fx

    off = scene.offshore
    depth, a0, width = _max_depth(scene), _amplitude(scene), _source_width(scene)
    h0 = _source_depth(scene)
    k0 = 2 * math.pi / width if math.isfinite(width) and width > 0 else float("nan")
    # fractions over all cells: land cells count as nonlinear (their faces run the wet/dry rule)
    d = _still_depths(scene)

    f = fx.coriolis_parameter(off.latitude)
    x0, x1, y0, y1 = off.extent
    size = max(x1 - x0, y1 - y0)
    rossby = fx.rossby_radius(max(depth, 1e-9), f)
    ratio_c = size / rossby
    cor_on = ratio_c > fx.EPS_CORIOLIS if off.coriolis == "auto" else bool(off.coriolis)

    h_nl_auto = fx.nonlinear_depth(a0, h0)
    h_nl = _depth_setting(off.nonlinear_depth, h_nl_auto)
    h_f_auto = fx.friction_depth(a0, h0, k0, off.manning_n)
    h_f = _depth_setting(off.friction_depth, h_f_auto) if off.manning_n > 0 else 0.0
    # what the leapfrog would run nonlinear (fv2, linear: reported, not applied)
    leap_nl = float((d <= h_nl).mean())
    regions = off.scheme == "nonlinear"
    nl_frac = {"linear": 0.0, "fv2": 1.0}.get(off.scheme, leap_nl)
    fr_frac = (float((d < h_f).mean()) if regions else 1.0) if off.manning_n > 0 else 0.0
    # dispersion: the long-wave phase-speed error at the source's length scale
    from offshore.effects import dispersion_matters
    measurable = math.isfinite(width) and width > 0 and depth > 0
    kh = 2 * math.pi * depth / width if measurable else 0.0
    disp_matters, disp_err = dispersion_matters(depth, width) if measurable else (False, 0.0)
    disp_on = ((disp_matters and off.scheme != "fv2") if off.dispersion == "auto"
               else bool(off.dispersion))
    ny, nx = off.shape
    return {"dispersion": disp_on, "dispersion_error": disp_err, "kh": kh,
            "dispersion_matters": disp_matters, "dispersion_kind": "1d" if ny <= 2 else "2d",
            "coriolis_f": f if cor_on else 0.0, "coriolis_on": cor_on, "latitude": off.latitude,
            "f_at_latitude": f, "rossby_radius_m": rossby, "domain_m": size,
            "domain_over_rossby": ratio_c,
            "nonlinear_depth": h_nl if regions else math.inf,
            "friction_depth": (h_f if regions else math.inf) if off.manning_n > 0 else math.inf,
            "h_nl": h_nl, "h_nl_auto": h_nl_auto, "h_f": h_f, "h_f_auto": h_f_auto,
            "a0": a0, "h0": h0, "k0": k0, "nonlinear_fraction": nl_frac,
            "leapfrog_nonlinear_fraction": leap_nl, "friction_fraction": fr_frac}


def _m(v: float) -> str:
    return "everywhere (inf)" if v == math.inf else f"{v:.3g} m"


def offshore_effects(scene: Scene) -> dict:
    off = scene.offshore
    depth, a, width = _max_depth(scene), _amplitude(scene), _source_width(scene)
    t = offshore_terms(scene)
    cells, steps, _ = _updates(scene)
    rate = costs.OFFSHORE_CELL_UPDATES_PER_S[off.scheme]
    wall = cells * steps / rate            # the scheme with every term everywhere
    eff = {}
    ratio = a / depth if depth > 0 else float("inf")
    nl_crit = (f"a(h)/h > 0.01 with Green's law a(h) = a0 (h0/h)^(1/4), a0 = {a:.3g} m at "
               f"h0 = {t['h0']:.3g} m: h < h_nl = (100 a0 h0^(1/4))^(4/5) = {_m(t['h_nl_auto'])}")
    if off.scheme == "linear":
        eff["nonlinearity"] = {"on": False, "reason": f"scheme = linear (a/h = {ratio:.3g}; the "
                               "linear long-wave equations are accurate for a/h << 0.1)"}
    elif off.scheme == "fv2":
        eff["nonlinearity"] = {"on": True, "reason": f"scheme = fv2: every cell (a conservative "
                               f"Riemann solver has no linear region); a/h = {ratio:.3g}; the "
                               f"nonlinear leapfrog would run nonlinear in "
                               f"{100 * t['leapfrog_nonlinear_fraction']:.3g}% of the cells",
                               "fraction_cells": 1.0,
                               "leapfrog_fraction_cells": t["leapfrog_nonlinear_fraction"]}
    else:
        phi = t["nonlinear_fraction"]
        saved = cells * steps * (1 - phi) * (
            1 / rate - 1 / costs.OFFSHORE_MASKED_LINEAR_CELL_UPDATES_PER_S)
        setting = ("auto" if off.nonlinear_depth == "auto" else
                   f"nonlinear_depth = {off.nonlinear_depth}")
        eff["nonlinearity"] = {"on": phi > 0, "reason": f"scheme = nonlinear, {setting}: "
                               f"nonlinear terms in {100 * phi:.3g}% of the cells (still "
                               f"depth <= {_m(t['h_nl'])}), linear long-wave update deeper",
                               "threshold_depth_m": t["h_nl"], "fraction_cells": phi,
                               "estimated_saving_s": saved}
    if math.isfinite(t["h_nl_auto"]) or off.scheme != "linear":
        eff["nonlinearity"]["criterion"] = nl_crit

    fr_over = costs.OFFSHORE_FRICTION_OVERHEAD[off.scheme]
    if off.manning_n <= 0:
        eff["friction"] = {"on": False, "reason": "manning_n = 0", "estimated_saving_s":
                           wall * fr_over}
    else:
        phi = t["friction_fraction"]
        crit = (f"g n^2 a(h) c / (w h^(7/3)) > 0.01 (Manning against the inertia, w = k0 "
                f"sqrt(g h0) kept, k0 = {t['k0']:.3g} 1/m from the source's length scale): h < "
                f"h_f = (g n^2 a0 / (0.01 k0 h0^(1/4)))^(12/25) = {_m(t['h_f_auto'])}")
        if off.scheme == "nonlinear":
            eff["friction"] = {"on": phi > 0, "reason": f"manning_n = {off.manning_n:g}, in "
                               f"{100 * phi:.3g}% of the cells (still depth < "
                               f"{_m(t['h_f'])})", "threshold_depth_m": t["h_f"],
                               "fraction_cells": phi,
                               "estimated_saving_s": wall * fr_over * (1 - phi)}
        else:
            eff["friction"] = {"on": True, "reason": f"manning_n = {off.manning_n:g}, every "
                               f"cell (scheme = {off.scheme} has no friction regions)",
                               "fraction_cells": 1.0}
        eff["friction"]["criterion"] = crit
    if off.source.kind == "okada":
        on = off.source["kajiura"]
        eff["kajiura_filter"] = {"on": on, "reason": ("kajiura = true" if on else "kajiura = false")
                                 + f"; source width / depth = {width / max(depth, 1e-9):.3g} "
                                 "(the filter matters below ~10)"}
        eff["horizontal_uplift"] = {"on": off.source["horizontal"],
                                    "reason": f"horizontal = {str(off.source['horizontal']).lower()} "
                                    "(Tanioka & Satake: u_h . grad H)"}
    lat = f"{abs(off.latitude):g} {'N' if off.latitude >= 0 else 'S'}"
    ratio_c, rossby = t["domain_over_rossby"], t["rossby_radius_m"]
    crit = (f"L / R > 0.1, R = sqrt(g H)/|f|, f = 2 Omega sin(latitude): L = "
            f"{t['domain_m'] / 1e3:.3g} km, R = {rossby / 1e3:.3g} km at {lat} "
            f"(H = {depth:.3g} m): L/R = {ratio_c:.2g}")
    c_over = costs.OFFSHORE_CORIOLIS_OVERHEAD[off.scheme]
    why = ("coriolis = auto: " + ("L/R > 0.1, rotation matters" if ratio_c > 0.1 else
                                  "L/R <= 0.1, negligible") if off.coriolis == "auto"
           else f"coriolis = {str(off.coriolis).lower()}")
    eff["coriolis"] = {"on": t["coriolis_on"], "reason": why, "criterion": crit,
                       "coriolis_f": t["coriolis_f"], "latitude": off.latitude,
                       "rossby_radius_m": rossby, "domain_over_rossby": ratio_c}
    if t["coriolis_on"]:
        eff["coriolis"]["estimated_cost_s"] = wall * c_over
    else:
        eff["coriolis"]["estimated_saving_s"] = wall * c_over
    kh, err = t["kh"], t["dispersion_error"]
    d_cost = cells * steps * costs.OFFSHORE_DISPERSION_S_PER_CELL[t["dispersion_kind"]]
    crit = (f"1 - sqrt(tanh(kH)/kH) >= 2% (Airy's phase speed against the long-wave sqrt(gH)): "
            f"kH = {kh:.3g} for the source's length scale at H = {depth:.3g} m, error "
            f"{100 * err:.2g}%")
    if t["dispersion"]:
        why = ("dispersion = auto: the long-wave error >= 2%" if off.dispersion == "auto"
               else "dispersion = true") + " (linear Boussinesq, offshore.dispersion)"
        eff["dispersion"] = {"on": True, "reason": why, "criterion": crit,
                             "estimated_cost_s": d_cost}
    elif t["dispersion_matters"] and off.scheme == "fv2":
        eff["dispersion"] = {"on": False, "reason": "scheme = fv2 has no dispersive form, but the "
                             f"long-wave phase speed is {100 * err:.2g}% off (>= 2%): scheme = "
                             "'nonlinear' with dispersion = true would add it; treat arrival "
                             "times with care", "criterion": crit, "estimated_cost_s": d_cost}
    else:
        why = ("dispersion = auto: the long-wave error < 2%, negligible"
               if off.dispersion == "auto" else "dispersion = false")
        eff["dispersion"] = {"on": False, "reason": why, "criterion": crit,
                             "estimated_saving_s": d_cost}
    return eff


# -- the real time: start-up, numba kernels, the stages ---------------------------------
def loads_estimate(scene: Scene) -> float:
    """Seconds of the loads stage: per loaded building, the FEM at the plant's measured time
    scaled by its dofs (3 x the order-2 hexahedra's nodes: vertices, edges, faces, cells of
    the mesh coupling.structure makes, as the scene check made it) to FEM_DOFS_EXPONENT."""
    from coupling.structure import building_mesh_from_scene
    total = 0.0
    for b in scene.nearshore.buildings:
        if b.name not in scene.loads.buildings:
            continue
        m = building_mesh_from_scene(b.as_dict(), size=scene.loads.mesh_size, order=scene.loads.order)
        nodes = m.nvertices + (m.nedges + m.nfacets + m.nelements if scene.loads.order == 2 else 0)
        total += costs.FEM_WALL_S_PER_BUILDING * (3 * nodes / costs.FEM_REFERENCE_DOFS) \
            ** costs.FEM_DOFS_EXPONENT
    return total
