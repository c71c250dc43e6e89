"""The offshore stage of the pipeline: grid, source, shallow-water run, netCDF outputs, checks."""
from __future__ import annotations

import json
import pathlib
import time

import numpy as np

from .jsonio import jsonable
from .plan_nests import level_beds
from .plan_effects import offshore_terms
from .planner import make_plan
from .scene import Scene
from .stage_context import MaximaMap, StageContext

# the run-up is the highest eta = h + z reached by a cell deeper than this fraction of the
# offshore depth: thinner films are below what a run-up gauge registers, and how far they
# reach depends on the grid
RUNUP_WET = 1e-3


# sources given by a formula of position, evaluated on each nest's own nodes; the others
# (an Okada dislocation behind the Kajiura filter, a file, a solitary wave whose crest may lie
# outside the nest) are carried onto a nest from its parent (offshore.nest_build.prolong_surface)
LOCAL_SOURCES = ("gaussian", "dam_break", "none")


def _build_nested(scene: Scene, grid, beds, x, y, init, kw):
    """The NestedShallowWater of a scene with nests (offshore.nesting): beds moved by the
    source's dz (bilinear from the parent), local sources evaluated on each nest."""
    from offshore.nest_build import bilinear, build_nested, ghost_centres
    from offshore.sources import initial_condition

    off = scene.offshore
    src = off.source
    G = 2
    dz = [np.broadcast_to(np.asarray(init[3], float), (beds[0][0].ny, beds[0][0].nx))]
    bed_fns, state_fns = {}, {}
    for k, (g, _, zpad) in enumerate(beds):
        if k == 0:
            continue
        p = beds[g.parent][0]
        X, Y = ghost_centres(g)
        dzp = bilinear(p.x, p.y, dz[g.parent], X, Y)
        dz.append(dzp[G:-G, G:-G])
        zk = zpad + dzp
        bed_fns[k] = (lambda XX, YY, zk=zk: zk)
        if src.kind in LOCAL_SOURCES:
            def state(xs, ys, z, g=g):
                if src.kind == "none":
                    return np.maximum(-z, 0.0), 0.0, 0.0
                st = initial_condition(src.as_dict(), xs, ys, z.copy(),
                                       base_dir=str(scene.base_dir))
                return np.maximum(np.asarray(st.eta) - z, 0.0), st.u, st.v
            state_fns[k] = state
    return build_nested(grid, list(off.levels), bed_fns=bed_fns, state_fns=state_fns,
                        boundaries=kw.pop("boundaries"), **kw)


def build_offshore(scene: Scene):
    """The grid with its bed and initial water, and the solver, ready to run (with
    ``[[offshore.nests]]``: an ``offshore.nesting.NestedShallowWater`` over the base grid)."""
    from offshore.shallow_water import ShallowWater
    from offshore.sources import initial_condition

    off = scene.offshore
    if off.nests:
        grid, beds = level_beds(scene)
    else:
        from offshore.bathymetry import make_grid
        grid, beds = make_grid(off.extent, off.dx, off.bathymetry.as_dict(),
                               base_dir=str(scene.base_dir)), None
    ny, nx = grid.shape
    x = grid.x_of_node.reshape(ny, nx)[0].copy()
    y = grid.y_of_node.reshape(ny, nx)[:, 0].copy()
    z = grid.at_node["topographic__elevation"]
    src = off.source
    if src.kind == "none":
        eta, u, v, dz = np.maximum(z, 0.0).reshape(ny, nx), 0.0, 0.0, 0.0
    else:
        init = initial_condition(src.as_dict(), x, y, z.reshape(ny, nx).copy(),
                                 base_dir=str(scene.base_dir))
        eta, u, v, dz = init.eta, init.u, init.v, init.dz
    z += np.asarray(dz, dtype=float).reshape(-1) if np.ndim(dz) else dz
    depth = np.maximum(np.asarray(eta).reshape(-1) - z, 0.0)
    grid.add_field("surface_water__depth", depth, at="node", clobber=True)
    grid.add_field("surface_water__x_velocity", np.broadcast_to(u, (ny, nx)).reshape(-1).copy(),
                   at="node", clobber=True)
    grid.add_field("surface_water__y_velocity", np.broadcast_to(v, (ny, nx)).reshape(-1).copy(),
                   at="node", clobber=True)
    # the terms the planner's criteria ask for (cases.plan_effects.offshore_terms)
    terms = offshore_terms(scene)
    kw = {"scheme": off.scheme, "manning_n": off.manning_n, "boundaries": dict(off.boundaries),
          "coriolis_f": terms["coriolis_f"], "nonlinear_depth": terms["nonlinear_depth"],
          "friction_depth": terms["friction_depth"], "dispersion": terms["dispersion"]}
    if off.cfl:
        kw["cfl"] = off.cfl
    if off.nests:
        sw = _build_nested(scene, grid, beds, x, y, (eta, u, v, dz), kw)
        return sw, x, y
    sw = ShallowWater(grid, **kw)
    return sw, x, y


def run_offshore_stage(scene: Scene, out: pathlib.Path, progress: bool, context: StageContext,
                       summary: dict) -> dict:
    from offshore.driver import run_offshore
    from offshore.gauges import Gauges
    from offshore.output import plot_eta_max, write_gauges, write_offshore

    off = scene.offshore
    t0 = time.perf_counter()
    checks_before = set(summary.get("checks", {}))
    written = []            # the files this stage writes in out (for a later --restart)
    sw, x, y = build_offshore(scene)
    ny, nx = sw.grid.shape
    nested = getattr(sw, "levels", None) is not None
    if off.gauges and nested:
        from offshore.nest_gauges import LevelGauges
        gauges = LevelGauges([g.name for g in off.gauges], [g.x for g in off.gauges],
                             [g.y for g in off.gauges], sw)
    else:
        gauges = (Gauges([g.name for g in off.gauges], [g.x for g in off.gauges],
                         [g.y for g in off.gauges], x, y) if off.gauges else None)
    depth = off.bathymetry.get("depth")
    runup_depth = RUNUP_WET * depth if scene.reference == "synolakis" else None
    hooks = []
    # the line is sampled only for someone who reads it: boundary.nc asked for, or SPH fed by it
    sample_line = scene.coupling is not None and ("boundary" in scene.outputs
                                                  or make_plan(scene).runs("nearshore"))
    if sample_line:
        from coupling.boundary import BoundarySampler

        from .handover_site import handover_line
        sampler = BoundarySampler.from_line(handover_line(scene), off.dx, x, y,
                                            hierarchy=sw if nested else None)
        hooks.append(sampler)
        context.boundary_sampler = sampler
    setup_s = time.perf_counter() - t0
    result = run_offshore(sw, scene.duration, snapshot_every=off.snapshot_every, gauges=gauges,
                          on_step=hooks, progress=progress,
                          arrival_threshold=off.arrival_threshold,
                          maxima="inundation" in scene.outputs, runup_depth=runup_depth)
    z = result.z
    attrs = {"scene": scene.name, "scheme": off.scheme, "dx": off.dx}
    if {"snapshots", "maxima"} & set(scene.outputs) or "report" in scene.outputs:
        write_offshore(out / "offshore.nc", x, y, result.times, result.eta_snapshots,
                       result.eta_max, result.arrival_time, z, attrs=attrs)
        written += ["offshore.nc", "eta_max.png"]
        lines = []
        if scene.coupling is not None:
            pts = np.array(scene.coupling.points)
            lines = [(pts[:, 0], pts[:, 1], "coupling line")]
        for lr in result.nests:
            lines.append(_box(lr.x, lr.y, lr.dx, f"nest {lr.name}"))
        plot_eta_max(out / "eta_max.png", x, y, result.eta_max, z, extra_lines=lines)
        for lr in result.nests:
            # each nest in the form of offshore.nc, at the same snapshot times
            write_offshore(out / f"offshore_{lr.name}.nc", lr.x, lr.y, result.times,
                           lr.eta_snapshots, lr.eta_max, lr.arrival_time, lr.z,
                           attrs=dict(attrs, dx=lr.dx, level=lr.name))
            written.append(f"offshore_{lr.name}.nc")
    if gauges is not None and "gauges" in scene.outputs:
        write_gauges(out / "gauges.nc", gauges.names, gauges.times, gauges.eta, gauges.u, gauges.v,
                     attrs=attrs, xs=gauges.xs, ys=gauges.ys)
        written.append("gauges.nc")
    if sample_line:
        context.boundary_path = context.boundary_sampler.write(out / "boundary.nc")
        written.append("boundary.nc")
    # the maxima of depth and speed are kept only for inundation.nc
    context.offshore = MaximaMap(x, y, z.reshape(ny, nx), result.max_depth, result.max_speed)
    st = result.summary()
    st.update({"ran": True, "setup_s": setup_s, "wall_s": time.perf_counter() - t0,
               "scheme": off.scheme, "cells": int(nx * ny), "shape": [ny, nx],
               "cell_updates_per_s": nx * ny * result.steps / max(result.wall_s, 1e-12)})
    if nested:
        st.update(_level_books(sw, result, gauges))
    # what actually ran, next to the planner's estimate in the effects block
    effects = summary.setdefault("effects", {})
    st["coriolis_f"] = sw.coriolis_f
    st["nonlinear_faces"] = sw.nonlinear_face_fraction()
    if "nonlinearity" in effects:
        effects["nonlinearity"]["faces_nonlinear"] = st["nonlinear_faces"]
    if "coriolis" in effects:
        effects["coriolis"]["coriolis_f_run"] = sw.coriolis_f
    st["dispersion"] = sw.dispersive
    if "dispersion" in effects:
        effects["dispersion"]["ran"] = sw.dispersive
    check = offshore_check(scene, sw, result, x, y)
    if check:
        summary["checks"][check["name"]] = check
    o = context.offshore
    context.offshore_record = OffshoreRecord.of_stage(
        scene, st, {k: v for k, v in summary.get("checks", {}).items() if k not in checks_before},
        effects, written, {k: getattr(o, k) for k in ("x", "y", "z", "max_depth", "max_speed")})
    return st


def _box(x, y, dx, label):
    """A nest's cell outline, for the eta_max map."""
    a, b, c, d = x[0] - dx / 2, x[-1] + dx / 2, y[0] - dx / 2, y[-1] + dx / 2
    return (np.array([a, b, b, a, a]), np.array([c, c, d, d, c]), label)


def _level_books(sw, result, gauges) -> dict:
    """summary.json's nested-grid figures: per level its size, steps, dt range, wall time,
    throughput, eta_max and arrival range; the cells over all levels; which level each gauge
    and the coupling line read."""
    levels = sw.level_summary()
    fields = {lr.name: lr for lr in result.nests}
    for lv in levels:
        lr = fields.get(lv["name"])
        em, at = (result.eta_max, result.arrival_time) if lr is None else \
            (lr.eta_max, lr.arrival_time)
        lv["eta_max_m"] = float(np.nanmax(em)) if np.isfinite(em).any() else None
        lv["first_arrival_s"] = float(np.nanmin(at)) if np.isfinite(at).any() else None
        lv["output"] = "offshore.nc" if lr is None else f"offshore_{lv['name']}.nc"
    out = {"levels": levels, "cells_all_levels": int(sum(lv["cells"] for lv in levels)),
           "cell_updates_all_levels": int(sum(lv["cells"] * lv["steps"] for lv in levels))}
    if gauges is not None and hasattr(gauges, "level_names"):
        out["gauge_levels"] = dict(zip(gauges.names, gauges.level_names))
    return out


def offshore_check(scene: Scene, sw, result, x, y) -> dict | None:
    """The scene's reference check (its `scene.reference`), measured on this run."""
    from offshore import analytic

    ref = scene.reference
    ny, nx = sw.grid.shape
    h = sw.grid.at_node["surface_water__depth"].reshape(ny, nx)
    if ref in ("stoker", "ritter"):
        src = scene.offshore.source
        hr = src["h_right"]
        if hr > 0:
            exact, _ = analytic.stoker(x, scene.duration, src["h_left"], hr, src["x0"])
        else:
            exact, _ = analytic.ritter(x, scene.duration, src["h_left"], src["x0"])
        row = h[ny // 2]
        err = float(np.abs(row - exact).sum() / np.abs(exact).sum())
        return {"name": f"{ref}_dam_break", "quantity": "L1 relative error of depth at t_end",
                "reference": "Stoker (1957) / Ritter (1892) exact solution", "error": err,
                "tolerance": 0.01 if scene.offshore.dx > 0.2 else 0.0012,
                "passed": err <= (0.01 if scene.offshore.dx > 0.2 else 0.0012)}
    if ref == "synolakis":
        b = scene.offshore.bathymetry
        d, beta_slope = b["depth"], b["slope"]
        H = scene.offshore.source["height"]
        law = d * analytic.synolakis_runup(H / d, 1.0 / beta_slope)
        runup = result.runup  # on every level (run_offshore's runup_depth), the finest holds the tip
        err = abs(runup - law) / law
        return {"name": "synolakis_runup", "quantity": "relative error of maximum run-up",
                "reference": "Synolakis (1987) R/d = 2.831 sqrt(cot beta) (H/d)^(5/4)",
                "measured": runup, "expected": law, "error": err, "tolerance": 0.02,
                "passed": err <= 0.02}
    return None


# ------------------------------------------------------------------ --restart of a coupled run
def offshore_fingerprint(scene: Scene) -> dict:
    """The scene keys the offshore stage's outputs depend on: a restart reuses those outputs
    only for the scene that wrote them (the same [offshore], [coupling], duration, outputs
    and reference)."""
    from .scene import _thaw
    raw = _thaw(scene.raw) if scene.raw else {}
    return json.loads(json.dumps({
        "scene.duration": scene.duration, "scene.outputs": list(scene.outputs),
        "scene.reference": scene.reference, "[offshore]": raw.get("offshore"),
        "[coupling]": raw.get("coupling")}, sort_keys=True, default=str))


class OffshoreRecord:
    """What a finished offshore stage hands to the stages after it, kept in the nearshore
    stage's checkpoint (its stateful part ``offshore_stage``) so that ``sojo run --restart``
    resumes a coupled run without running the offshore stage again: the stage's summary
    block, the checks and effects it wrote into summary.json, the files it wrote in --out
    (offshore.nc, gauges.nc, boundary.nc, ...: reused as they are), the scene keys they
    depend on (:func:`offshore_fingerprint`) and the grid with the maxima of depth and speed
    (what inundation.nc is drawn on). Under MPI the offshore stage runs on rank 0, whose
    record this is; the other ranks carry an empty one."""

    def __init__(self, text: str = "{}", grid: dict | None = None):
        self.text = text            # JSON, fixed when the stage ends
        self.grid = dict(grid or {})

    @classmethod
    def of_stage(cls, scene, stage: dict, checks: dict, effects: dict, files, grid: dict):
        text = json.dumps({"stage": stage, "checks": checks, "effects": effects,
                           "files": list(files), "fingerprint": offshore_fingerprint(scene)},
                          default=jsonable)
        return cls(text, {k: np.asarray(v) for k, v in grid.items() if v is not None})

    @property
    def data(self) -> dict:
        return json.loads(self.text)

    @property
    def empty(self) -> bool:
        return "stage" not in self.data

    def state(self) -> dict:
        return {"summary": self.text, "grid": {k: np.asarray(v) for k, v in self.grid.items()}}

    def load_state(self, d) -> None:
        self.text = str(d["summary"])
        self.grid = {k: np.asarray(v) for k, v in dict(d.get("grid") or {}).items()}


def reuse_refusal(scene: Scene, out: pathlib.Path, checkpoint: pathlib.Path) -> str | None:
    """Why ``--restart`` cannot reuse the offshore stage's outputs in ``out`` for this scene
    (None: it can): the checkpoint (rank 0's) must hold the stage's record, for the same
    offshore keys, and every file the stage wrote must be there, boundary.nc complete and
    fitting the hand-over. The offshore stage is not run again on a restart."""
    from nearshore.checkpoint import read_extra
    again = "run the scene again from the start (without --restart)"
    st = read_extra(checkpoint, "offshore_stage")
    rec = OffshoreRecord()
    if st is not None:
        rec.load_state(st)
    if rec.empty:
        return (f"--restart: the checkpoint {checkpoint.name} in {out} holds no record of the "
                "offshore stage (written by a run without one, or by a sojo that did not keep "
                f"it there), so the offshore outputs in {out} cannot be reused; {again}")
    data = rec.data
    now, then = offshore_fingerprint(scene), data["fingerprint"]
    changed = [k for k in sorted(set(now) | set(then)) if now.get(k) != then.get(k)]
    if changed:
        return (f"--restart: this scene's {', '.join(changed)} are not those of the run whose "
                f"offshore outputs are in {out} ({changed[0]}: {then.get(changed[0])!r} then, "
                f"{now.get(changed[0])!r} now); the offshore stage is not run again on a "
                f"restart, so resume with the scene that wrote the checkpoint, or {again}")
    missing = [f for f in data["files"] if not (out / f).is_file()]
    if missing:
        return (f"--restart: {out} lacks the offshore stage's outputs {', '.join(missing)} "
                f"(the offshore stage is not run again on a restart: it reuses the files the "
                f"run that wrote the checkpoint left there); {again}")
    if "boundary.nc" in data["files"]:
        from coupling.boundary import BoundarySeries
        from coupling.handover import HandoverError, check_handover

        from .handover_site import handover_site
        try:
            check_handover(handover_site(scene, bed=False), BoundarySeries.open(out / "boundary.nc"))
        except (HandoverError, ValueError, OSError) as err:
            return (f"--restart: {out / 'boundary.nc'} is not the complete hand-over series "
                    f"the checkpoint was fed from ({err}); {again}")
    return None


def resume_offshore_stage(scene: Scene, out: pathlib.Path, context: StageContext, summary: dict,
                          checkpoint: pathlib.Path) -> dict:
    """``--restart``: the offshore stage is not run again. Its record in the nearshore
    checkpoint (:class:`OffshoreRecord`) gives back the stage's summary block, checks and
    effects, and the grid and maxima inundation.nc needs; its files in ``out`` are left as
    the run that wrote them left them, and the nearshore stage reads boundary.nc from there
    (as ``--from`` does). Returns the stage's summary block."""
    from nearshore.checkpoint import read_extra
    rec = OffshoreRecord()
    rec.load_state(read_extra(checkpoint, "offshore_stage"))
    data = rec.data
    if "boundary.nc" in data["files"]:
        context.boundary_path = out / "boundary.nc"
    summary.setdefault("checks", {}).update(data["checks"])
    effects = summary.setdefault("effects", {})
    effects.update(data["effects"])
    g = rec.grid
    if "z" in g:
        context.offshore = MaximaMap(g["x"], g["y"], g["z"], g.get("max_depth"),
                                     g.get("max_speed"))
    context.offshore_record = rec
    return data["stage"]
