"""The wall time ``sojo plan`` gives a run (start-up, numba kernels, the stages' stepping, the
converged start, the figures), the parts of the code a run goes through, and the notice a run
prints before a stage whose kernels compile. Every figure is an idle machine's (costs.py)."""
from __future__ import annotations


from . import costs
from .kernel_cache import kernel_is_cached
from .plan_effects import offshore_terms
from .planner import nearshore_estimate
from .scene import Scene


def scene_parts(scene: Scene, plan) -> list[str]:
    """The parts of the code a run of this plan goes through, as costs.py's tables name them
    (their imports and their numba kernels)."""
    parts = ["base"]
    if plan.runs("offshore"):
        off = scene.offshore
        parts += ["offshore", f"offshore:{off.scheme}"]
        if off.gauges and "gauges" in scene.outputs:
            parts.append("gauges")
        if off.source.kind == "okada":
            parts.append("okada")
        terms = offshore_terms(scene)
        if terms["dispersion"]:
            parts.append("dispersion")
        if terms["coriolis_f"] != 0.0:
            parts.append(f"coriolis:{off.scheme}")
        if scene.coupling is not None:
            parts.append("coupling:sampler")
    if plan.runs("nearshore"):
        near = scene.nearshore
        parts += ["nearshore", f"nearshore:{near.dimension}d"]
        if near.walls == "expanding":
            parts.append("nearshore:expanding")
        if near.probes or (scene.loads is not None and plan.runs("loads")):
            parts.append("nearshore:probes")
        if any(q.kind == "force" for q in near.probes) or plan.runs("loads"):
            parts.append("nearshore:force")
        if scene.coupling is not None:
            parts.append("coupling:inflow")
        if "inundation" in scene.outputs and near.dimension == 3 and scene.offshore is not None:
            parts.append("nearshore:site_inundation")
    if plan.runs("loads"):
        parts.append("loads")
    return parts


def converged_start_estimate(scene: Scene, ranks: int = 1) -> dict:
    """The converged start of a nearshore stage with fluid blocks (EISPHParams.start_pressure
    = "converged": the first step's pressure brought to the incompressible one at t = 0+):
    its method, sweeps and seconds.

    It is a linear solve of the sweep's own equations (nearshore.ppe; on N ranks rank 0
    solves the gathered system), about costs.START_SOLVE_S_PER_UNKNOWN a fluid or wall
    particle, and two sweeps that confirm it, each about costs.START_SWEEP_S_PER_PARTICLE a
    particle (shared by the ranks)."""
    near = scene.nearshore
    if near is None or not near.fluid:
        return {"method": None, "sweeps": 0, "unknowns": 0, "seconds": 0.0}
    n = nearshore_estimate(scene).particles
    sweep_s = n * costs.START_SWEEP_S_PER_PARTICLE[near.dimension]
    return {"method": "linear solve", "sweeps": 2, "unknowns": n,
            "seconds": n * costs.START_SOLVE_S_PER_UNKNOWN[near.dimension] + 2 * sweep_s / ranks}


def time_estimate(scene: Scene, plan) -> dict:
    """The wall time a `sojo run` of this plan takes, start to end (what `sojo plan` says):
    start-up (imports of the parts it runs), numba kernels (loaded from the cache, or
    compiled when the cache is cold: ``cold`` lists them), the stages' stepping
    (measured throughput), the converged start and the figures it draws. Every figure is
    an idle machine's (costs.py); a busy machine takes longer."""
    parts = scene_parts(scene, plan)
    kernels = list(dict.fromkeys(k for p in parts for k in costs.STAGE_KERNELS.get(p, ())))
    cold = [k for k in kernels if not kernel_is_cached(k)]
    warm = len(kernels) - len(cold)
    compile_s = sum(costs.KERNEL_COMPILE_S.get(k, costs.KERNEL_COMPILE_DEFAULT_S) for k in cold)
    load_s = (costs.KERNEL_FIRST_LOAD_S if warm else 0.0) + warm * costs.KERNEL_LOAD_S
    startup = sum(costs.IMPORT_S.get(p, 0.0) for p in parts)
    if "offshore" in parts and "nearshore" in parts:
        startup -= costs.IMPORT_SHARED_S
    stages = {name: st.estimated_wall_s for name, st in plan.stages.items() if st.run}
    start = converged_start_estimate(scene) if plan.runs("nearshore") else {
        "method": None, "sweeps": 0, "unknowns": 0, "seconds": 0.0}
    figures = figure_count(scene, plan) * costs.FIGURE_S
    total = startup + compile_s + load_s + sum(stages.values()) + start["seconds"] + figures
    return {"total_s": total, "startup_s": startup, "kernels_s": compile_s + load_s,
            "compile_s": compile_s, "load_s": load_s, "stages_s": sum(stages.values()),
            "stage_s": stages, "converged_start_s": start["seconds"],
            "converged_start_sweeps": start["sweeps"],
            "converged_start_method": start["method"],
            "converged_start_unknowns": start["unknowns"], "figures_s": figures,
            "cold": bool(cold), "kernels": len(kernels), "cold_kernels": cold, "parts": parts}


def figure_count(scene: Scene, plan) -> int:
    """PNG figures the run draws (eta_max.png, front.png, structure_<b>.png, the report's)."""
    n = 0
    if plan.runs("offshore") and ({"snapshots", "maxima", "report"} & set(scene.outputs)):
        n += 1
    if plan.runs("nearshore") and scene.reference == "martin_moyce":
        n += 1
    if plan.runs("loads"):
        n += len(scene.loads.buildings)
    if "report" in scene.outputs:
        n += 4
    return n


def _stage_of(part: str) -> str | None:
    if part in ("gauges", "okada", "dispersion", "coupling:sampler") or \
            part.startswith(("offshore", "coriolis")):
        return "offshore"
    if part == "coupling:inflow" or part.startswith("nearshore"):
        return "nearshore"
    return "loads" if part == "loads" else None


def compile_notice(scene: Scene, plan, stage: str) -> str | None:
    """What a run says before a stage whose numba kernels are not cached yet (a fresh
    install, an edited module): how many compile, about how long, that it happens once.
    None when every kernel of the stage loads from the cache."""
    kernels = [k for p in scene_parts(scene, plan) if _stage_of(p) == stage
               for k in costs.STAGE_KERNELS.get(p, ())]
    cold = [k for k in dict.fromkeys(kernels) if not kernel_is_cached(k)]
    if not cold:
        return None
    secs = sum(costs.KERNEL_COMPILE_S.get(k, costs.KERNEL_COMPILE_DEFAULT_S) for k in cold)
    return (f"compiling the {stage} stage's numba kernels ({len(cold)} of them, about "
            f"{_duration(secs)} on an idle 2-core machine); this happens once: later runs load "
            "them from the cache in seconds. No progress bar meanwhile.")


def _duration(s: float) -> str:
    return f"{s:.0f} s" if s < 120 else f"{s / 60:.0f} min"
