"""The loads stage: wall pressures of the SPH run become quasi-static loads on each building
face, and scikit-fem computes the building's response (DESIGN.md §3: loads.nc, structure.vtu).

Definitions used (and written into loads.nc's attributes):
- force history of a face: F(t) = sum over the face's wall particles of p_j A_j (the force
  probes of nearshore.probes, sampled every step);
- quasi-static load of a face: the maximum of F(t) after the running-median filter of
  coupling.loads.quasi_static_load, which removes every spike shorter than
  `loads.spike_duration` (s), over the times whose filter window lies inside the record;
  the raw peak is kept beside it;
- which force: `loads.face_force` = "wall" (default: probes.nc `force`, the wall particles'
  sum p+ A) or "fluid" (`force_fluid`, the fluid's pair forces on the face's wall
  particles); loads.nc's attribute `face_force` names it;
- the load given to the FEM model, at t* (when the building's filtered total load
  sum_faces |F| peaks): on each face its filtered force F(t*), spread over the face as its
  wall particles' pressures averaged over the filter window around t* are (a particle
  wetted now and then has a zero median but a mean that says where the load acts); so the
  FEM's applied load is the sum of the quasi-static face forces at t*, and the structure
  sees one consistent, quasi-static snapshot. A building whose faces carry no quasi-static
  load gets no FEM response and the summary says why;
- FEMA P-646 estimates from the SPH run's own depth and velocity in front of the building
  (the band one building-width long and 3 spacings deep on its seaward, +x side).
"""
from __future__ import annotations

import pathlib
import sys
import time

import numpy as np

from .load_recorders import FrontFlowMonitor, WallPressureRecorder
from .scene import Scene
from .stage_context import StageContext


def load_hooks(scene: Scene, particles, comm=None, path=None) -> tuple[list, list[dict]]:
    """The callbacks and extra force probes the nearshore stage needs for the loads stage
    (``comm``: ``particles`` is this rank's piece; ``path``: the wall pressures' stream,
    ``WallPressureRecorder``)."""
    names = list(scene.loads.buildings)
    rec = WallPressureRecorder(particles, names, every=1, comm=comm, path=path)
    mon = FrontFlowMonitor(scene, names)
    probes = [{"name": f["name"], "kind": "force", "building": f["building"], "face": f["name"]}
              for f in particles.faces if f["building"] in names and f["side"] != "inner_wall"]
    return [rec, mon], probes


_SIDE_AXIS = {"west": (0, -1.0), "east": (0, 1.0), "south": (1, -1.0), "north": (1, 1.0),
              "roof": (2, 1.0)}


def mesh_face_of(sph_face: str) -> str | None:
    """The FEM mesh boundary (coupling.structure_mesh.building_mesh) of an SPH face
    "B1.east.outer" -> "east", "B1.east.inner" -> "east_inner", "B1.roof.inner" ->
    "roof_inner"; None for a face the mesh has not (an inner wall's)."""
    parts = sph_face.split(".")
    if len(parts) < 3 or parts[-2] not in _SIDE_AXIS:
        return None
    side, half = parts[-2], parts[-1]
    return side if half == "outer" else f"{side}_inner"


def face_normal(sph_face: str) -> np.ndarray:
    """Unit normal of an SPH face, out of the wall into the water that loads it."""
    side, half = sph_face.split(".")[-2:]
    axis, sign = _SIDE_AXIS[side]
    n = np.zeros(3)
    n[axis] = sign if half == "outer" else -sign
    return n


def face_pressures(building, rec: WallPressureRecorder, shape, faces_table, targets: dict,
                   mesh, order: int) -> tuple[dict, dict]:
    """The FEM's pressure on each mesh face: the face's quasi-static force at t* spread by the
    particles' filtered pressure distribution,

        p_k(x) = F_k(t*) s_k(x) / int_k s_k dA,

    s_k the inverse-distance interpolation of the window-mean p+ of face k's wall particles
    (coupling.loads.particle_pressure), the integral on the FEM's own facet quadrature (so
    int_k p_k dA = F_k(t*) to round-off); a uniform F_k / A_k where s_k vanishes on the mesh.
    targets: {SPH face name: F_k(t*)}. Returns ({mesh face: p_k}, {mesh face: how})."""
    from coupling.loads import particle_pressure
    from coupling.structure import face_loads

    spacing = rec_spacing(rec)
    fns, how = {}, {}
    for name, F in targets.items():
        mf = mesh_face_of(name)
        if mf is None or F == 0.0 or mf not in (mesh.boundaries or {}):
            continue
        ids = [i for i, f in enumerate(faces_table) if f["name"] == name]
        sel = np.isin(rec.face, ids)
        s_fn = None
        if sel.any() and np.any(shape[sel] > 0):
            s_fn = particle_pressure(rec.position[sel], shape[sel], k=4, max_distance=3 * spacing)
            integral = face_loads(mesh, s_fn, [mf], intorder=2 * order + 1)[mf]["force"]
            if not integral > 0:
                s_fn = None
        if s_fn is None:
            area = face_loads(mesh, lambda x, y, z: np.ones(np.shape(x)), [mf],
                              intorder=2 * order + 1)[mf]["area"]
            if not area > 0:
                continue
            fns[mf] = (lambda x, y, z, q=F / area: np.full(np.shape(x), q))
            how[mf] = "uniform (no particle pressure on the face over the window)"
        else:
            fns[mf] = (lambda x, y, z, f=s_fn, c=F / integral: c * f(x, y, z))
            how[mf] = "particle distribution"
    return fns, how


def _no_load_reason(bname, faces, idx, peak, qs, mon, spike) -> str:
    reached = [faces[k] for k in idx if peak[k] > 0]
    if reached:
        top = max(idx, key=lambda k: peak[k])
        return (f"reached by the water (raw peak {peak[top]:.4g} N on {faces[top]}) but its "
                f"quasi-static load is zero: every wet spell on its faces is shorter than "
                f"spike_duration = {spike:g} s; no structural response computed")
    if mon.h_max.get(bname, 0.0) > 0:
        return (f"water in front of it (h_max = {mon.h_max[bname]:.3g} m) but no force on its "
                "faces; no structural response computed")
    return "not reached by the water; no structural response computed"


def rec_spacing(rec: WallPressureRecorder) -> float:
    pts = rec.position
    if len(pts) < 2:
        return 1.0
    from scipy.spatial import cKDTree
    d, _ = cKDTree(pts).query(pts[: min(len(pts), 200)], k=2)
    return float(np.median(d[:, 1]))


#: loads.face_force -> the probes.nc series the loads are made of
FACE_FORCES = {"wall": ("force", "the wall particles' pressures, sum p+ A over the face's wet "
                        "layer (probes.nc force)"),
               "fluid": ("force_fluid", "the fluid's pair forces on the face's wall particles "
                         "(probes.nc force_fluid)")}


def run_loads_stage(scene: Scene, out: pathlib.Path, context: StageContext, summary: dict,
                    comm=None) -> dict:
    """The loads stage. With ``comm`` of N > 1 ranks every rank calls it: rank 0 finds each
    building's t* from the force probes (global already: reduced every step), and the
    wall pressures of the window around it are read back from every rank's stream and
    summed on rank 0 (:meth:`WallPressureRecorder.window_mean`), which alone runs the FEM
    and writes loads.nc and structure.vtu. The others return a stub.

    Per building: t* = argmax_t sum_faces |M[F_face](t)| (M the running median); the FEM
    is loaded on each face with M[F_face](t*) spread by the particles' window-mean pressure
    (:func:`face_pressures`), so its applied load is -sum_faces M[F_face](t*) n_face (the
    summary's ``applied_error`` says how well). A building whose faces carry no
    quasi-static load gets no FEM solve: the summary says why (``loaded`` false,
    ``reason``), loads.nc holds NaN for its response."""
    t0 = time.perf_counter()
    near_ctx = context.nearshore
    rec, mon = near_ctx.load_hooks
    distributed = comm is not None and comm.size > 1
    if distributed and comm.rank != 0:
        for window in comm.bcast(None, root=0):
            rec.window_mean(*window, comm=comm)
        rec.close()
        return {"ran": True, "rank": comm.rank, "note": "FEM on rank 0"}
    try:
        st = _loads_on_rank0(scene, out, near_ctx, rec, mon, comm if distributed else None, t0)
    finally:
        rec.close()
    for b in st["buildings"].values():
        if b.get("warning"):
            print(f"sojo: warning: {b['warning']}", file=sys.stderr)
            summary.setdefault("warnings", []).append(f"loads: {b['warning']}")
    return st


def _t_star(bname, faces, filtered, times, spike_duration) -> dict:
    """A building's t* = argmax_t sum_faces |M[F_face](t)|, its faces' filtered forces
    there, the filter's window and whether any face the FEM mesh has carries a load."""
    idx = [k for k, f in enumerate(faces) if f.startswith(bname + ".")]
    total = np.zeros_like(times)
    for k in idx:
        total += np.abs(filtered[faces[k]]["filtered"])
    it = int(np.argmax(total)) if len(times) else 0
    targets = {faces[k]: float(filtered[faces[k]]["filtered"][it]) for k in idx}
    window = filtered[faces[idx[0]]]["window_s"] if idx else spike_duration
    # the filter holds the last full window's value to the record's end, so a total still
    # rising when the record ends peaks (first) at the last full window
    last_full = filtered[faces[idx[0]]]["last_full_t"] if idx else np.inf   # one time axis
    rising = bool(len(times) > 1 and total[it] > 0 and total[it] > total[:it].max(initial=0.0)
                  and times[it] >= last_full - 1e-9 * max(1.0, abs(last_full)))
    return {"idx": idx, "t_star": float(times[it]) if len(times) else 0.0, "targets": targets,
            "window": window, "rising": rising,
            "loaded": any(F != 0.0 for f, F in targets.items() if mesh_face_of(f) is not None)}


def _loads_on_rank0(scene, out, near_ctx, rec, mon, comm, t0):
    from coupling.loads import fema_p646_estimates, quasi_static_load, write_loads
    from coupling.structure import building_mesh_from_scene, building_response

    loads = scene.loads
    res = near_ctx.result
    probes = res.probes
    ds = probes.to_dataset()
    faces = [f for f in ds["face"].values.tolist()]
    times = ds["time"].values.astype(float)
    which = getattr(loads, "face_force", "wall")
    var, described = FACE_FORCES[which]
    force = ds[var].values                         # (time, face)
    force_wall = ds["force"].values
    force_fluid = ds["force_fluid"].values if "force_fluid" in ds else np.full_like(force_wall, np.nan)
    qs, peak = [], []
    filtered = {}
    for k, f in enumerate(faces):
        r = quasi_static_load(times, force[:, k], loads.spike_duration)
        qs.append(r["quasi_static"])
        peak.append(r["raw_peak"])
        filtered[f] = r
    buildings = {b.name: b for b in scene.nearshore.buildings}
    at = {bname: _t_star(bname, faces, filtered, times, loads.spike_duration)
          for bname in loads.buildings}
    # the loaded buildings' windows around t*: read back from the streams (every rank's,
    # summed here) before any FEM is run
    windows = [(v["t_star"], 0.5 * v["window"]) for v in at.values() if v["loaded"]]
    if comm is not None:
        comm.bcast(windows, root=0)
    means = [rec.window_mean(t_star, half, comm=comm) for t_star, half in windows]
    shapes = dict(zip([bname for bname, v in at.items() if v["loaded"]], means))
    disp_max, vm_max, reactions, per_building, areas = [], [], [], {}, {}
    at_t_star = np.full(len(faces), np.nan)
    for bname in loads.buildings:
        b = buildings[bname]
        idx, t_star, targets, loaded = (at[bname][k] for k in ("idx", "t_star", "targets",
                                                               "loaded"))
        for k in idx:
            at_t_star[k] = targets[faces[k]]
        expected = -sum((F * face_normal(f) for f, F in targets.items()
                         if mesh_face_of(f) is not None), np.zeros(3))
        entry = {"t_star": t_star, "face_force": var,
                 "face_force_at_t_star_n": targets,
                 "face_force_sum_n": expected.tolist(),
                 "h_max_front_m": mon.h_max[bname], "hu2_max_front_m3s2": mon.hu2_max[bname],
                 "quasi_static_force_n": {faces[k]: qs[k] for k in idx},
                 "raw_peak_force_n": {faces[k]: peak[k] for k in idx}}
        if at[bname]["rising"]:
            entry["warning"] = (f"the filtered load on {bname} is largest in the record's last "
                                f"full filter window (t* = {t_star:.4g} s, the record ends at "
                                f"{times[-1]:.4g} s): it was still rising, and the peak may "
                                "come later; run longer (scene.duration)")
        width = b.max[1] - b.min[1]
        entry["fema_p646"] = fema_p646_estimates(mon.h_max[bname], mon.hu2_max[bname], width,
                                                 Cd=loads.Cd)
        mesh = building_mesh_from_scene(b.as_dict(), size=loads.mesh_size, order=loads.order)
        for k in idx:
            mf = mesh_face_of(faces[k])
            if mf in (mesh.boundaries or {}):
                from coupling.structure import face_loads
                areas[faces[k]] = face_loads(mesh, lambda x, y, z: np.ones(np.shape(x)), [mf],
                                             intorder=2 * loads.order + 1)[mf]["area"]
        if not loaded:
            entry.update(loaded=False, reason=_no_load_reason(bname, faces, idx, peak, qs, mon,
                                                              loads.spike_duration),
                         displacement_max_m=None, von_mises_max_pa=None, reaction_n=None,
                         applied_n=[0.0, 0.0, 0.0])
            per_building[bname] = entry
            disp_max.append(np.nan)
            vm_max.append(np.nan)
            reactions.append(np.full(3, np.nan))
            continue
        fns, how = face_pressures(b, rec, np.asarray(shapes[bname], float), res.particles.faces,
                                  targets, mesh, loads.order)
        result, face_fem = building_response(
            b.as_dict(), {"E": loads.E, "nu": loads.nu}, fns, size=loads.mesh_size,
            order=loads.order, vtu=out / "structure.vtu" if bname == loads.buildings[0] else
            out / f"structure_{bname}.vtu", png=out / f"structure_{bname}.png")
        applied = np.asarray(result.applied, float)
        scale = max(float(np.linalg.norm(expected)), 1e-300)
        disp_max.append(result.displacement_max)
        vm_max.append(result.von_mises_max)
        reactions.append(np.asarray(result.reactions_total, float).reshape(-1)[:3])
        entry.update(loaded=True, displacement_max_m=result.displacement_max,
                     von_mises_max_pa=result.von_mises_max, dofs=result.dofs,
                     reaction_n=reactions[-1].tolist(), applied_n=applied.tolist(),
                     applied_error=float(np.linalg.norm(applied - expected) / scale),
                     fem_face_force_n={mf: v["force"] for mf, v in face_fem.items()},
                     load_spread=how,
                     unloaded_mesh_faces=sorted(set(mesh.boundaries or {}) - set(fns) - {"base"}))
        per_building[bname] = entry
    # face-mean pressure = F / A, A the face's area in the FEM mesh (openings excluded)
    area = np.array([areas.get(f, np.nan) for f in faces])
    write_loads(out / "loads.nc", faces, times, force, force / area, np.array(qs), np.array(peak),
        np.array(disp_max), np.array(vm_max), np.array(reactions),
        attrs={"scene": scene.name, "quasi_static_definition":
               f"max of the running-median-filtered force history, spikes shorter than "
               f"{loads.spike_duration} s removed", "buildings": ",".join(loads.buildings),
               "face_force": var, "face_force_definition": described,
               "fem_load": "each face's running-median force at the building's t*, spread by "
                           "its wall particles' window-mean pressure"},
        force_wall=force_wall, force_fluid=force_fluid, load_at_t_star=at_t_star)
    return {"ran": True, "wall_s": time.perf_counter() - t0, "steps": 1,
            "buildings": per_building, "order": loads.order, "face_force": var,
            "spike_duration_s": loads.spike_duration}
