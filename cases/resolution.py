"""How far from converged a run is: what one run says of its own resolution, and what a
study of its scene measured.

One run cannot measure its own discretisation error. What it can say:
- water inside a building at its fullest over every saved time (as the report counts it:
  the fluid particles in the building's inner box, min + wall .. max - wall in plan, from its
  base up), as a volume V = N dp^dim and a mean depth d = V / A, A the floor the water can
  stand on: the inner box's plan area less its inner walls' (3D), or its inner length less
  theirs (2D);
- the particle layers across a depth, d / dp: the flow a building feels is resolved by
  d / dp particles from the floor up.

What a study measured: a bundled scene may ship ``<scene file stem>_study.csv`` beside its
scene file, the study.csv that ``sojo study SCENE --vary nearshore.spacing=...`` wrote (the
command is in the file's first line). The report then gives, for each quantity, its change
from this run's spacing to the finest studied one, |q - q_finest| / |q_finest|, and between
the two finest (how settled the finest itself is), with CONVERGED_WITHIN as the line.
"""
from __future__ import annotations

import csv
import pathlib

import numpy as np

#: the change between two spacings under which a quantity is called converged
CONVERGED_WITHIN = 0.05
SPACING_KEY = "nearshore.spacing"


def inner_box(b, dim: int) -> tuple[np.ndarray, np.ndarray]:
    """A building's inner box: its walls taken off in plan and under the roof; from its base
    up, since the ground is its floor."""
    lo, hi = np.array(b.min, float) + b.wall, np.array(b.max, float) - b.wall
    lo[-1] = b.min[-1]
    return lo[:dim], hi[:dim]


def floor_area(b, dim: int) -> float:
    """The floor inside a building the water can stand on: the inner box's plan area (3D;
    its length in 2D) less the plan area of its inner walls, clipped to the inner box."""
    lo, hi = inner_box(b, dim)
    lo, hi = lo[:dim - 1], hi[:dim - 1]
    area = float(np.prod(hi - lo))
    for w in b.inner_walls:
        wl = np.maximum(np.array(w["min"], float)[:dim - 1], lo)
        wh = np.minimum(np.array(w["max"], float)[:dim - 1], hi)
        area -= float(np.prod(np.clip(wh - wl, 0.0, None)))
    return area


def water_inside(scene, out: pathlib.Path) -> dict[str, dict]:
    """Per building of the scene's nearshore site, the fullest water inside over every saved
    time: {name: {"t", "particles", "volume", "depth_m"}} (estimates where a saved time is
    read subsampled: count read x stride). Empty without particle files."""
    from .snapshots import _particle_files, _read_particles
    near = scene.nearshore
    if near is None or not near.buildings:
        return {}
    groups = _particle_files(pathlib.Path(out))
    best = {}
    for paths in groups:
        frame = _read_particles(paths)
        dim = frame.position.shape[1]
        pos = frame.position[frame.kind == 0]
        for b in near.buildings:
            lo, hi = inner_box(b, dim)
            n = int(np.all((pos > lo) & (pos < hi), axis=1).sum()) * frame.stride
            area = floor_area(b, dim)
            volume = n * near.spacing ** dim
            if b.name not in best or n > best[b.name]["particles"]:
                best[b.name] = {"t": frame.time, "particles": n, "volume": volume,
                                "depth_m": volume / area if area > 0 else 0.0}
    return best


def study_file(scene) -> pathlib.Path | None:
    """The study shipped beside the scene file (``<stem>_study.csv``), if there is one."""
    if scene.path is None:
        return None
    p = pathlib.Path(scene.path).with_name(pathlib.Path(scene.path).stem + "_study.csv")
    return p if p.is_file() else None


def read_study(path: pathlib.Path) -> tuple[str, list[dict]]:
    """A study.csv: (its command line, rows of floats). Lines starting with '#' before the
    header are its comment (the command that made it)."""
    lines = pathlib.Path(path).read_text().splitlines()
    comment = " ".join(ln.lstrip("# ").strip() for ln in lines if ln.startswith("#"))
    body = [ln for ln in lines if not ln.startswith("#")]
    rows = []
    for r in csv.DictReader(body):
        row = {}
        for k, v in r.items():
            try:
                row[k] = float(v)
            except (TypeError, ValueError):
                row[k] = v
        rows.append(row)
    return comment, rows


def _quantity_names(rows: list[dict]) -> list[str]:
    skip = {SPACING_KEY, "wall_s", "steps", "work", "change_vs_finest"}
    return [k for k in rows[0] if k not in skip and isinstance(rows[0][k], float)]


def change(a: float, b: float) -> float:
    """|a - b| / |b| (0 when both are 0)."""
    if a == b:
        return 0.0
    return abs(a - b) / max(abs(b), 1e-12)


def convergence(rows: list[dict], spacing: float) -> list[dict]:
    """Per quantity of a spacing study: its value at ``spacing`` (the row with that spacing;
    None where the study has none), at the finest spacing and at the next-finest, the change
    from this spacing to the finest and between the two finest, and whether both are within
    CONVERGED_WITHIN; ``affected`` False where every row has the same value (the knob does
    not reach it; neither converged nor not)."""
    by = sorted((r for r in rows if isinstance(r.get(SPACING_KEY), float)),
                key=lambda r: r[SPACING_KEY])
    if not by:
        return []
    finest, second = by[0], (by[1] if len(by) > 1 else None)
    here = next((r for r in by if abs(r[SPACING_KEY] - spacing) <= 1e-9 * spacing), None)
    out = []
    for q in _quantity_names(by):
        c_here = None if here is None else change(here[q], finest[q])
        c_last = None if second is None else change(second[q], finest[q])
        known = [c for c in (c_here, c_last) if c is not None]
        # the same in every row: the knob does not reach it (an offshore gauge under a
        # nearshore spacing), which says nothing of convergence
        affected = len({r[q] for r in by}) > 1
        out.append({"quantity": q, "affected": affected, "here": None if here is None else here[q],
                    "finest": finest[q], "finest_spacing": finest[SPACING_KEY],
                    "second": None if second is None else second[q],
                    "second_spacing": None if second is None else second[SPACING_KEY],
                    "change_here": c_here, "change_last": c_last,
                    "converged": affected and bool(known) and c_last is not None and
                    max(known) <= CONVERGED_WITHIN})
    return out


def study_quantities(scene, run_dir: pathlib.Path) -> dict[str, float]:
    """What a spacing study reads off a run beside the probes and gauges: the mean depth of
    water inside each building at its fullest (``inside_<building>_m``) and, per loaded
    building, the size of the FEM's applied load (``fem_applied_<building>_N``, 0 when it
    was not loaded)."""
    import json
    q = {f"inside_{k}_m": v["depth_m"] for k, v in water_inside(scene, run_dir).items()}
    path = pathlib.Path(run_dir) / "summary.json"
    if path.exists():
        loads = json.loads(path.read_text()).get("stages", {}).get("loads", {}) or {}
        for name, b in (loads.get("buildings") or {}).items():
            q[f"fem_applied_{name}_N"] = float(np.linalg.norm(b.get("applied_n") or [0.0]))
    return q
