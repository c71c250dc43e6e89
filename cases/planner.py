"""The planner: which stages and physical effects a scene needs, and what they will cost.

It works back from what the scene asks for (`scene.outputs`, a `[loads]` section) to the
stages that produce it, so a scene never pays for a stage it did not ask for; every choice
carries the criterion that decided it. Cost estimates use the throughput measured by the
benchmarks (`cases/costs.py`), not guesses.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

from offshore.cfl import stable_dt, uses_y

from . import costs
from .plan_effects import (EFFECT_FIGURES, Effect, max_depth, offshore_effects, offshore_terms,
                           source_amplitude, source_depth)
from .plan_nests import LevelEstimate, nest_estimates
from .scene import Scene

G = 9.81
OFFSHORE_OUTPUTS = {"snapshots", "maxima", "gauges", "boundary", "inundation", "report"}
NEARSHORE_OUTPUTS = {"particles", "probes", "inundation", "loads", "report"}


@dataclass(frozen=True)
class OffshoreEstimate:
    """The offshore stage's size and cost: ``cells`` (over every level), its CFL step ``dt``
    (s) and ``steps`` (the base grid's), ``memory_mb``, ``estimated_wall_s``, and with nests
    each level's figures (``levels``, cases.plan_nests)."""
    cells: int
    shape: tuple[int, int]
    dt: float
    steps: int
    memory_mb: float
    estimated_wall_s: float
    levels: tuple[LevelEstimate, ...] = ()


@dataclass(frozen=True)
class NearshoreEstimate:
    """The nearshore stage's size and cost: its particles at the start (fluid and wall;
    ``counted_at_spacing``: the coarser spacing a large site was counted at, None when counted
    at its own), the window it runs (from ``estimated_start_s``, the wave's arrival at the
    coupling line, to scene.duration), its step ``dt`` and ``steps``, memory and wall time on
    one rank, and the ranks that bring it under an hour."""
    particles: int
    fluid_particles: int
    wall_particles: int
    counted_at_spacing: float | None
    window_s: float
    estimated_start_s: float
    dt: float
    steps: int
    memory_mb: float
    estimated_wall_s: float
    ranks_for_1h: int
    memory_mb_per_rank: float


@dataclass(frozen=True)
class LoadsEstimate:
    """The loads stage's wall time (loads_estimate)."""
    estimated_wall_s: float


@dataclass(frozen=True)
class StagePlan:
    """One stage's decision: whether it ``run``s and the ``reason`` (the criterion that
    decided it); for a stage that runs, its ``estimate``; for one that does not, the
    ``estimated_saving_s`` of not running it, where the scene could have run it; a
    ``warning`` on what may stop it later."""
    run: bool
    reason: str
    estimate: OffshoreEstimate | NearshoreEstimate | LoadsEstimate | None = None
    estimated_saving_s: float | None = None
    warning: str | None = None

    @property
    def estimated_wall_s(self) -> float:
        return self.estimate.estimated_wall_s if self.run and self.estimate is not None else 0.0


# the estimate figures `sojo plan` prints under a stage, in this order
STAGE_FIGURES = ("cells", "particles", "estimated_start_s", "window_s", "steps", "dt",
                 "memory_mb", "estimated_wall_s", "ranks_for_1h", "memory_mb_per_rank")


@dataclass(frozen=True)
class Plan:
    """What a run of a scene does: each stage's decision (``offshore``, ``nearshore``,
    ``loads``) and each offshore effect's (``effects``, cases.plan_effects)."""
    offshore: StagePlan
    nearshore: StagePlan
    loads: StagePlan
    effects: dict[str, Effect] = field(default_factory=dict)

    @property
    def stages(self) -> dict[str, StagePlan]:
        """The stages by name, in the order they run."""
        return {"offshore": self.offshore, "nearshore": self.nearshore, "loads": self.loads}

    def runs(self, stage: str) -> bool:
        return self.stages[stage].run

    def effects_record(self) -> dict[str, dict]:
        """The effects as summary.json writes them."""
        return {name: ef.as_dict() for name, ef in self.effects.items()}

    def lines(self) -> list[str]:
        out = ["stages:"]
        for name, st in self.stages.items():
            mark = "run " if st.run else "skip"
            out.append(f"  [{mark}] {name:10s} {st.reason}")
            est = st.estimate
            for key in STAGE_FIGURES:
                if hasattr(est, key):
                    out.append(_figure(key, getattr(est, key)))
            for lv in getattr(est, "levels", ()):
                out.append(f"           level {lv.name:9s} dx {lv.dx:.4g} m, {lv.cells} "
                           f"cells, {lv.steps_per_parent_step} step(s) per parent step, "
                           f"{lv.steps} steps, {lv.memory_mb:.3g} MB, "
                           f"~{lv.estimated_wall_s:.3g} s")
            if st.warning:
                out.append(f"           warning: {st.warning}")
        out.append("effects:")
        for name, ef in self.effects.items():
            out.append(f"  [{'on ' if ef.on else 'off'}] {name:13s} {ef.reason}")
            if ef.criterion is not None:
                out.append(f"           criterion         {ef.criterion}")
            for key in EFFECT_FIGURES:
                if getattr(ef, key) is not None:
                    out.append(_figure(key, getattr(ef, key)))
        return out


def _figure(key: str, v) -> str:
    return f"           {key:17s} {v:.4g}" if isinstance(v, float) else f"           {key:17s} {v}"


def _updates(scene: Scene) -> tuple[int, int, float]:
    """(cells, time steps, dt) of the offshore run at the planner's CFL step dt."""
    off = scene.offshore
    depth = max_depth(scene)
    a = source_amplitude(scene)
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


def offshore_estimate(scene: Scene) -> OffshoreEstimate:
    return _offshore_sized(scene, offshore_terms(scene))[0]


def _offshore_sized(scene: Scene, terms: dict) -> tuple[OffshoreEstimate, str | None]:
    """The offshore estimate for the solver's ``terms`` (offshore_terms), and the warning on
    where a nest's edge lies badly (None when none does or there are no nests)."""
    off = scene.offshore
    cells, steps, dt = _updates(scene)
    per_update = _seconds_per_update(off.scheme, terms)
    est = OffshoreEstimate(cells=cells, shape=tuple(off.shape), dt=dt, steps=steps,
                           memory_mb=cells * costs.OFFSHORE_BYTES_PER_CELL / 1e6,
                           estimated_wall_s=cells * steps * per_update)
    if not off.nests:
        return est, None
    levels, warnings = nest_estimates(scene, dt, steps, source_amplitude(scene), per_update)
    return replace(est, cells=sum(lv.cells for lv in levels),
                   memory_mb=sum(lv.memory_mb for lv in levels),
                   estimated_wall_s=sum(lv.estimated_wall_s for lv in levels),
                   levels=levels), "; ".join(warnings) or None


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
        d = source_depth(scene)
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


def nearshore_estimate(scene: Scene) -> NearshoreEstimate:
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
    return NearshoreEstimate(
        particles=int(n), fluid_particles=int(n_fluid), wall_particles=int(n_wall),
        counted_at_spacing=counted_at, window_s=window, estimated_start_s=start, dt=dt,
        steps=steps, memory_mb=n * costs.RUN_BYTES_PER_PARTICLE / 1e6, estimated_wall_s=wall,
        ranks_for_1h=ranks, memory_mb_per_rank=n * costs.RUN_BYTES_PER_PARTICLE / 1e6 / ranks)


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
    if plan.runs("offshore"):
        cells, steps = plan.offshore.estimate.cells, plan.offshore.estimate.steps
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
        st, near = plan.nearshore.estimate, scene.nearshore
        n = st.particles
        if "particles" in want:
            per = sum(_FIELD_BYTES[f] * (near.dimension if f in _VECTORS else 1)
                      for f in near.fields)
            out["particles/"] = _snapshots(st.window_s, near.snapshot_every) * n * per
        if near.probes and "probes" in want:
            out["probes.nc"] = st.steps * len(near.probes) * 2 * 8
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
    """What a run of ``scene`` does (``from_boundary``: the nearshore stage is fed from a
    saved boundary.nc): each stage's decision and estimate, and the offshore effects."""
    want = set(scene.outputs)
    near_wanted = bool(scene.nearshore) and bool(want & NEARSHORE_OUTPUTS)
    coupled = scene.coupling is not None and near_wanted
    off, effects = _offshore_stage(scene, want, coupled, from_boundary)
    near = _nearshore_stage(scene, want, near_wanted, coupled)
    return Plan(off, near, _loads_stage(scene, want, near.run), effects)


def _offshore_stage(scene: Scene, want: set, coupled: bool,
                    from_boundary: bool) -> tuple[StagePlan, dict]:
    """The offshore stage's decision, and its effects' (none where it does not run)."""
    if scene.offshore is None:
        return StagePlan(False, "the scene has no [offshore] section"), {}
    if from_boundary and coupled:
        return StagePlan(False, "--from: the nearshore stage is fed from a saved boundary.nc"), {}
    if not (want & OFFSHORE_OUTPUTS) and not coupled:
        return StagePlan(False, f"no requested output needs it (outputs = {sorted(want)})",
                         estimated_saving_s=offshore_estimate(scene).estimated_wall_s), {}
    why = sorted(want & OFFSHORE_OUTPUTS) + (["the coupling to nearshore"] if coupled else [])
    terms = offshore_terms(scene)          # read once: it samples the whole bed
    est, warning = _offshore_sized(scene, terms)
    # the base grid's updates: the effects are the base grid's terms
    effects = offshore_effects(scene, scene.offshore.cells, est.steps, terms)
    return StagePlan(True, "needed for " + ", ".join(why), est, warning=warning), effects


def _nearshore_stage(scene: Scene, want: set, wanted: bool, coupled: bool) -> StagePlan:
    if scene.nearshore is None:
        return StagePlan(False, "the scene has no [nearshore] section")
    if not wanted:
        return StagePlan(False, f"no requested output needs it (outputs = {sorted(want)})",
                         estimated_saving_s=nearshore_estimate(scene).estimated_wall_s)
    why = sorted(want & NEARSHORE_OUTPUTS)
    src = " fed through [coupling]" if coupled else " from its own initial water blocks"
    est, warning = nearshore_estimate(scene), None
    if coupled and scene.offshore is not None:
        from .coast import coast_warning
        warning = "; ".join(w for w in (coast_warning(scene),
                                        handover_warning(scene, est.estimated_start_s)) if w)
    return StagePlan(True, "needed for " + ", ".join(why) + src, est, warning=warning or None)


def _loads_stage(scene: Scene, want: set, nearshore_runs: bool) -> StagePlan:
    if scene.loads is None:
        return StagePlan(False, "the scene has no [loads] section")
    if "loads" not in want:
        return StagePlan(False, "'loads' is not among scene.outputs",
                         estimated_saving_s=loads_estimate(scene))
    if not nearshore_runs:
        return StagePlan(False, "the nearshore stage does not run")
    thin = [f"{b.name} ({b.wall / scene.nearshore.spacing:.2g} spacings)"
            for b in scene.nearshore.buildings
            if b.name in scene.loads.buildings and b.wall < 2 * scene.nearshore.spacing]
    # a wall one particle thick has one pressure for both sides: its particles are tagged
    # outer or inner by position alone, so the per-face split is not physical
    warning = ("walls thinner than 2 particle spacings: " + ", ".join(thin) + "; the split of "
               "the wall pressure into outer and inner faces is not resolved (refine "
               "nearshore.spacing)") if thin else None
    return StagePlan(True, "[loads] names " + ", ".join(scene.loads.buildings),
                     LoadsEstimate(loads_estimate(scene)), warning=warning)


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
