"""The planner: which stages and physical effects a scene needs, and what they will cost.

It works back from what the scene asks for (`scene.outputs`, a `[loads]` section) to the
stages that produce it, so a scene never pays for a stage it did not ask for; every choice
carries the criterion that decided it. Cost estimates use the throughput measured by the
benchmarks (`cases/costs.py`), not guesses.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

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
            if "warning" in st:
                out.append(f"           warning: {st['warning']}")
        out.append("effects:")
        for name, ef in self.effects.items():
            out.append(f"  [{'on ' if ef['on'] else 'off'}] {name:13s} {ef['reason']}")
        return out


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


def offshore_estimate(scene: Scene) -> dict:
    off = scene.offshore
    depth = _max_depth(scene)
    a = _amplitude(scene)
    speed = math.sqrt(G * (depth + (a if math.isfinite(a) else 0))) + (
        math.sqrt(G * depth) if off.source.kind == "dam_break" else 0.0)
    cfl = off.cfl or costs.DEFAULT_CFL[off.scheme]
    dt = cfl * off.dx / max(speed, 1e-9)
    steps = math.ceil(scene.duration / dt)
    cells = off.cells
    rate = costs.OFFSHORE_CELL_UPDATES_PER_S[off.scheme]
    return {"cells": cells, "shape": list(off.shape), "dt": dt, "steps": steps,
            "memory_mb": cells * costs.OFFSHORE_BYTES_PER_CELL / 1e6,
            "estimated_wall_s": cells * steps / rate}


def _source_x(scene: Scene) -> float | None:
    s = scene.offshore.source
    if s.kind == "okada":
        # a buried dislocation lifts the surface about one source depth beyond its edge
        return min(f["x"] - max(f["depth"], 0.0) for f in s["faults"])
    if s.kind in ("gaussian", "solitary", "dam_break"):
        return s["x0"]
    return None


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


def nearshore_estimate(scene: Scene) -> dict:
    near = scene.nearshore
    dim, dp = near.dimension, near.spacing
    if near.fluid:
        fluid = sum(math.prod(b - a for a, b in zip(lo, hi)) for lo, hi in near.fluid)
    else:
        # coupled scenes start with still water up to z = 0 over the terrain: about half the box
        lo, hi = near.domain_min, near.domain_max
        fluid = near.volume * max(min(-lo[-1] / (hi[-1] - lo[-1]), 1.0), 0.0)
    n_fluid = fluid / dp ** dim
    # wall: the domain's closed faces (plus buildings), LAYERS particles deep
    ext = [b - a for a, b in zip(near.domain_min, near.domain_max)]
    area = 2 * (ext[0] + ext[-1]) if dim == 2 else 2 * (ext[0] * ext[1] + ext[0] * ext[2] + ext[1] * ext[2])
    for b in near.buildings:
        be = [h - l for l, h in zip(b.min, b.max)]
        area += 2 * (be[0] + be[-1]) if dim == 2 else 2 * (be[0] * be[1] + be[0] * be[2] + be[1] * be[2])
    n_wall = costs.WALL_LAYERS * area / dp ** (dim - 1)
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
            "window_s": window, "estimated_start_s": start,
            "dt": dt, "steps": steps, "memory_mb": n * costs.NEARSHORE_BYTES_PER_PARTICLE / 1e6,
            "estimated_wall_s": wall, "ranks_for_1h": ranks,
            "memory_mb_per_rank": n * costs.NEARSHORE_BYTES_PER_PARTICLE / 1e6 / ranks}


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

    # loads
    if scene.loads is None:
        p.stages["loads"] = {"run": False, "reason": "the scene has no [loads] section"}
    elif "loads" not in want:
        p.stages["loads"] = {"run": False, "reason": "'loads' is not among scene.outputs",
                             "estimated_saving_s": costs.FEM_WALL_S_PER_BUILDING
                             * len(scene.loads.buildings)}
    elif not p.runs("nearshore"):
        p.stages["loads"] = {"run": False, "reason": "the nearshore stage does not run"}
    else:
        p.stages["loads"] = {"run": True, "reason": "[loads] names " + ", ".join(scene.loads.buildings)}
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


def offshore_effects(scene: Scene) -> dict:
    off = scene.offshore
    depth, a, width = _max_depth(scene), _amplitude(scene), _source_width(scene)
    eff = {}
    ratio = a / depth if depth > 0 else float("inf")
    if off.scheme == "linear":
        eff["nonlinearity"] = {"on": False, "reason": f"scheme = linear (a/h = {ratio:.3g}; the "
                               "linear long-wave equations are accurate for a/h << 0.1)"}
    else:
        eff["nonlinearity"] = {"on": True, "reason": f"scheme = {off.scheme}; a/h = {ratio:.3g} "
                               + ("(> 0.01: nonlinear terms matter)" if ratio > 0.01
                                  else "(<= 0.01: 'linear' would do offshore)")}
    eff["friction"] = ({"on": True, "reason": f"manning_n = {off.manning_n:g}"} if off.manning_n > 0
                       else {"on": False, "reason": "manning_n = 0"})
    if off.source.kind == "okada":
        on = off.source["kajiura"]
        eff["kajiura_filter"] = {"on": on, "reason": ("kajiura = true" if on else "kajiura = false")
                                 + f"; source width / depth = {width / max(depth, 1e-9):.3g} "
                                 "(the filter matters below ~10)"}
        eff["horizontal_uplift"] = {"on": off.source["horizontal"],
                                    "reason": f"horizontal = {str(off.source['horizontal']).lower()} "
                                    "(Tanioka & Satake: u_h . grad H)"}
    x0, x1, y0, y1 = off.extent
    size = max(x1 - x0, y1 - y0)
    f = 2 * 7.292e-5 * math.sin(math.radians(38.0))
    rossby = math.sqrt(G * max(depth, 1e-9)) / f
    eff["coriolis"] = {"on": False, "reason": f"not built; domain L = {size / 1e3:.3g} km, Rossby "
                       f"radius sqrt(gH)/f = {rossby / 1e3:.3g} km at 38 N: L/R = {size / rossby:.2g} "
                       + ("(<= 0.1: negligible)" if size / rossby <= 0.1 else
                          "(> 0.1: Coriolis would matter; treat results with care)")}
    kh = 2 * math.pi * depth / width if math.isfinite(width) and width > 0 else 0.0
    err = 1 - math.sqrt(math.tanh(kh) / kh) if kh > 0 else 0.0
    eff["dispersion"] = {"on": False, "reason": f"not built; kH = {kh:.3g} for the source's "
                         f"length scale, long-wave phase-speed error {100 * err:.2g}% "
                         + ("(< 2%: negligible)" if err < 0.02 else
                            "(>= 2%: dispersion would matter; treat results with care)")}
    return eff
