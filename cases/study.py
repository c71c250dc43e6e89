"""`sojo study`: the same scene along resolution knobs, against wall time, as study.csv and
study.png. Users see what accuracy costs.

A scene with a `[scene] reference` is studied by its check's error against that reference
(log-log error against wall time). A scene without one (the plant: no exact answer exists) is
studied by what an engineer reads off it: the inundation depth at each named water-level probe
(maximum water level minus the ground there), the peak force on each force probe, the
maximum water level at each offshore gauge and (cases.resolution.study_quantities) the mean
depth of water inside each building at its fullest and the FEM's applied load. Each is
compared with the most expensive run (`change_vs_finest` = the largest |q - q_finest| /
|q_finest| over the quantities): the convergence a user sees as the knobs are refined.
"""
from __future__ import annotations

import csv
import itertools
import os
import pathlib
import time

from .pipeline import prepare_out, run_scene
from .scene import Scene
from .validation import SceneError


def run_study(scene: Scene, varies: list[tuple[str, list]], out: pathlib.Path,
              force: bool = False, progress: bool = False) -> list[dict]:
    by_reference = scene.reference != "none"
    for key, values in varies:
        if not values:
            raise SceneError(f"--vary {key}: give at least one value")
    # check every variant before running any (a bad value fails up front)
    combos = list(itertools.product(*[[(k, v) for v in vals] for k, vals in varies]))
    variants = [(dict(c), scene.with_values(**dict(c))) for c in combos]
    prepare_out(out, force)
    warm_up(variants, out)
    rows = []
    for i, (values, sc) in enumerate(variants):
        run_dir = out / f"run_{i:02d}"
        t0 = time.perf_counter()
        summary = run_scene(sc, run_dir, force=True, progress=progress)
        wall = time.perf_counter() - t0
        ran = [s for s in summary["stages"].values() if s["ran"]]
        steps = sum(s.get("steps", 0) for s in ran)
        work = sum(s.get("cells", 0) * s.get("steps", 0) + s.get("particle_steps", 0) for s in ran)
        head = ", ".join(f"{k} = {v}" for k, v in values.items())
        checks = list(summary.get("checks", {}).values())
        if by_reference and not checks and i == 0:
            # a reference no run checks itself (kleefsman: the measured series are not
            # shipped; `sojo validate dam_break_3d` holds its bounds): what an engineer reads
            # off the run instead, as for a scene without a reference
            print(f"sojo study: a run of {scene.name!r} makes no check against "
                  f"reference = {scene.reference!r}; the study compares its probes instead",
                  flush=True)
            by_reference = False
        if by_reference:
            if not checks:
                raise SceneError(f"scene {scene.name!r}: the run produced no reference check "
                                 f"for reference = {scene.reference!r}")
            c = checks[0]
            rows.append({**values, "error": c["error"], "wall_s": wall, "steps": steps,
                         "check": c["name"]})
            print(f"{head}: error {c['error']:.4g}, wall {wall:.3g} s", flush=True)
        else:
            q = scene_quantities(sc, run_dir)
            if not q:
                raise SceneError(f"scene {scene.name!r} has no reference and no named probes or "
                                 "gauges to compare; add [scene] reference or probes/gauges")
            rows.append({**values, "wall_s": wall, "steps": steps, "work": work, **q})
            print(f"{head}: wall {wall:.3g} s, " + ", ".join(f"{k} {v:.4g}" for k, v in q.items()),
                  flush=True)
    keys = [k for k, _ in varies]
    if not by_reference:
        add_change_vs_finest(rows, keys)
        write_table(out / "study.csv", rows)
        plot_quantities(out / "study.png", rows, keys, scene.name)
        return rows
    write_table(out / "study.csv", rows)
    plot_study(out / "study.png", rows, keys, scene.name)
    return rows


WARM_UP_LIMIT_S = 60.0


def warm_up(variants, out: pathlib.Path) -> None:
    """Run the cheapest variant (by the planner's estimate) once, untimed, so numba's first-call
    compile and cache loading (seconds, once the cache=True kernels are compiled) stay out of
    every row's wall time. Skipped when even the cheapest run is estimated above
    WARM_UP_LIMIT_S: there the first call's seconds are below the timing noise."""
    import shutil
    from .planner import make_plan
    def estimate(sc):
        return sum(st.estimated_wall_s for st in make_plan(sc).stages.values())
    cheapest = min((sc for _, sc in variants), key=estimate)
    if estimate(cheapest) > WARM_UP_LIMIT_S:
        return
    run_scene(cheapest, out / "warm_up", force=True, progress=False)
    shutil.rmtree(out / "warm_up", ignore_errors=True)


def scene_quantities(scene: Scene, run_dir: pathlib.Path) -> dict[str, float]:
    """Named engineering quantities of one run: inundation depth (m) at each water-level probe
    = max over t of the water level - ground z there (0 when it stayed dry), peak pressure
    (Pa) at each pressure probe, peak force (N) on each force probe (probes.nc); maximum eta
    (m) at each offshore gauge (gauges.nc); the mean depth (m) of water inside each building
    at its fullest and the FEM's applied load (N) per loaded building (summary.json)."""
    import numpy as np
    import xarray as xr
    q: dict[str, float] = {}
    probes = run_dir / "probes.nc"
    if probes.exists() and scene.nearshore is not None:
        ground = ground_height(scene)
        with xr.open_dataset(probes) as ds:
            for k, name in enumerate(ds["probe"].values.tolist()):
                if str(ds["probe_kind"].values[k]) == "pressure":
                    p = ds["pressure"].values[:, k].astype(float)
                    q[f"pressure_{name}_Pa"] = float(np.nanmax(p)) if np.isfinite(p).any() else 0.0
                if str(ds["probe_kind"].values[k]) != "water_level":
                    continue
                level = ds["water_level"].values[:, k].astype(float)
                xy = ds["probe_position"].values[k, :scene.nearshore.dimension - 1].astype(float)
                z = float(ground(xy[None, :])[0])
                top = np.nanmax(level) if np.isfinite(level).any() else z
                q[f"depth_{name}_m"] = max(float(top) - z, 0.0)
            for f, name in enumerate(ds["face"].values.tolist()):
                if "." in name:        # the per-face series behind [loads], not a named probe
                    continue
                q[f"force_{name}_N"] = float(np.nanmax(ds["force"].values[:, f]))
    gauges = run_dir / "gauges.nc"
    if gauges.exists():
        with xr.open_dataset(gauges) as ds:
            for k, name in enumerate(ds["gauge"].values.tolist()):
                q[f"eta_max_{name}_m"] = float(np.nanmax(ds["eta"].values[:, k]))
    from .resolution import study_quantities
    q.update(study_quantities(scene, run_dir))
    return q


def ground_height(scene: Scene):
    """z_ground(xy) of the nearshore site: its terrain, else the domain's floor."""
    from nearshore.walls import terrain_height
    from .site import site_terrain
    near = scene.nearshore
    terrain = site_terrain(near)
    if terrain is None:
        floor = near.domain_min[-1]
        return lambda xy: [floor] * len(xy)
    return terrain_height(terrain, near.dimension)


def add_change_vs_finest(rows: list[dict], keys: list[str]) -> None:
    """change_vs_finest: the largest relative difference of a row's quantities from those of
    the run with the most work (cell-updates + particle-steps), which stands in for the
    converged answer."""
    finest = max(rows, key=lambda r: r["work"])
    names = [k for k in finest if k not in keys and k not in ("wall_s", "steps", "work")]
    for r in rows:
        rel = [abs(r[n] - finest[n]) / max(abs(finest[n]), 1e-12) for n in names]
        r["change_vs_finest"] = max(rel) if rel else 0.0


def plot_quantities(path: pathlib.Path, rows: list[dict], keys: list[str], title: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    names = [k for k in rows[0] if k not in keys and k not in ("wall_s", "steps", "work",
                                                               "change_vs_finest")][:6]
    ncol = min(3, len(names))
    nrow = -(-len(names) // ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.2 * ncol, 3.4 * nrow), squeeze=False)
    order = sorted(range(len(rows)), key=lambda i: rows[i]["wall_s"])
    for ax, name in zip(axes.flat, names):
        xs = [rows[i]["wall_s"] for i in order]
        ax.semilogx(xs, [rows[i][name] for i in order], "o-")
        for i in order:
            ax.annotate(", ".join(f"{k.split('.')[-1]}={rows[i][k]}" for k in keys),
                        (rows[i]["wall_s"], rows[i][name]), textcoords="offset points",
                        xytext=(3, 3), fontsize=7)
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("wall time (s)")
        ax.grid(True, which="both", alpha=0.3)
    for ax in list(axes.flat)[len(names):]:
        ax.axis("off")
    fig.suptitle(f"sojo study: {title} (quantities against wall time)")
    fig.tight_layout()
    part = path.with_name(path.name + ".part.png")
    fig.savefig(part, dpi=110)
    plt.close(fig)
    os.replace(part, path)


def write_table(path: pathlib.Path, rows: list[dict]) -> None:
    part = path.with_name(path.name + ".part")
    with open(part, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    os.replace(part, path)


def plot_study(path: pathlib.Path, rows: list[dict], keys: list[str], title: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6, 4.5))
    xs = [r["wall_s"] for r in rows]
    ys = [max(r["error"], 1e-16) for r in rows]
    ax.loglog(xs, ys, "o-")
    for r, x, y in zip(rows, xs, ys):
        ax.annotate(", ".join(f"{k.split('.')[-1]}={r[k]}" for k in keys), (x, y),
                    textcoords="offset points", xytext=(4, 4), fontsize=8)
    ax.set_xlabel("wall time (s)")
    ax.set_ylabel(f"error ({rows[0]['check']})")
    ax.set_title(f"sojo study: {title}")
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    part = path.with_name(path.name + ".part.png")
    fig.savefig(part, dpi=110)
    plt.close(fig)
    os.replace(part, path)


def run_fem_study(varies: list[str], out: pathlib.Path, force: bool = False) -> list[dict]:
    """`sojo study fem --vary order=1,2 --vary size=0.25,0.125,...`: the scikit-fem building
    model's cantilever strip against beam theory q L^4 / (8 E I), error against wall time
    over element order and mesh size (size as a fraction of the strip's height)."""
    from cases.checks.fem import fem_study, plot_fem_study
    knobs = {"order": [1, 2], "size": [1 / 4, 1 / 8, 1 / 16]}
    for v in varies:
        key, _, values = v.partition("=")
        if key not in knobs:
            raise SceneError(f"--vary {key}: the fem study varies 'order' (1, 2) and 'size' "
                             "(element size / strip height)")
        try:
            knobs[key] = [float(x) for x in values.split(",") if x]
        except ValueError:
            raise SceneError(f"--vary {v!r}: values must be numbers") from None
    if any(o not in (1, 2) for o in knobs["order"]):
        raise SceneError(f"--vary order={knobs['order']}: allowed 1, 2")
    if any(not 0 < s <= 1 for s in knobs["size"]):
        raise SceneError(f"--vary size={knobs['size']}: must be in (0, 1]")
    prepare_out(out, force)
    rows = fem_study(orders=[int(o) for o in knobs["order"]], sizes=knobs["size"])
    for r in rows:
        print(f"order {r['order']}, size {r['size']:g}: {r['dofs']} dofs, error "
              f"{100 * r['error']:+.3g} %, wall {r['wall_s']:.3g} s", flush=True)
    write_table(out / "study.csv", rows)
    plot_fem_study(rows, out / "study.png")
    return rows
