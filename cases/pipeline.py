"""The pipeline: run the stages a scene's plan asks for and write DESIGN.md §3's outputs.

    offshore (landlab grid, shallow water) ──> boundary.nc ──> nearshore (EISPH) ──> loads (FEM)

Every file is written atomically (to ``NAME.part``, then renamed), so a killed run never
leaves a half-written file that looks complete; summary.json is written last, and also when
a stage fails, with the failure recorded.

Under ``mpiexec -n N sojo run SCENE`` (N > 1) every rank runs this module: rank 0 alone
prepares the folder, writes summary.json, the report and the other serial outputs; all ranks
run the nearshore stage over the slice grid (one HDF5 file per rank and step under
particles/, one particles.xdmf). The offshore stage runs on rank 0 alone (the others wait
asleep, then read its boundary.nc as ``--from`` does); the inflow buffers run on every
rank over the particles it owns (coupling.inflow); the loads stage's wall pressures are
gathered on rank 0, which alone runs the FEM. A scene without a nearshore stage is
refused before anything runs (:func:`mpi_refusal`), as is a ``[nearshore.decomposition]``
whose nx * ny is not N. A rank that raises ends every rank (``MPI_Abort``,
:class:`nearshore.mpi.abort_on_error`).

``--restart`` (:func:`restart_refusal` says what can be resumed) continues the nearshore
stage from the checkpoint in the folder, on the rank count that wrote it; an offshore
stage is not run again (its outputs in the folder and its record in the checkpoint are
reused, :func:`cases.stage_offshore.resume_offshore_stage`); the loads stage, inundation.nc,
the report and summary.json are made after it as in any run.
"""
from __future__ import annotations

import json
import os
import pathlib
import platform
import time
from typing import Any

import numpy as np

from .jsonio import jsonable
from .planner import make_plan
from .scene import Scene
from .stage_context import StageContext


class OutputFolderError(FileExistsError):
    """An output folder that cannot take the run's files (the CLI exits with status 2)."""


def prepare_out(out: pathlib.Path, force: bool) -> None:
    """Make ``out`` ready for the run's files, or refuse it before anything runs: a file in
    its place (or above it), a non-empty folder without ``--force``, a folder this process
    cannot create or write into (tried for real: permissions, a read-only file system)."""
    if out.exists() and not out.is_dir():
        raise OutputFolderError(f"--out {out}: exists and is not a folder")
    if out.exists() and any(out.iterdir()) and not force:
        raise OutputFolderError(f"--out {out}: the folder is not empty; pass --force to write into it")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise OutputFolderError(f"--out {out}: cannot create the folder ({err.strerror or err})") from None
    probe = out / f".sojo_write_test_{os.getpid()}"
    try:
        probe.write_bytes(b"sojo")
        probe.unlink()
    except OSError as err:
        raise OutputFolderError(f"--out {out}: cannot write into the folder "
                                f"({err.strerror or err}); give a writable --out") from None


def write_json(path: pathlib.Path, data: dict) -> None:
    # the temporary name is the process's own: under MPI two ranks may write summary.json at
    # once (the failing rank, and another one ended by its MPI_Abort), and a shared ".part"
    # let one rank's rename take the other's half-written file (test_mpi_faults)
    part = path.with_name(f"{path.name}.{os.getpid()}.part")
    part.write_text(json.dumps(data, indent=2, default=jsonable) + "\n")
    os.replace(part, path)


def mpi_refusal(scene: Scene, plan, from_boundary, ranks: int) -> str | None:
    """Why this scene cannot run on ``ranks`` > 1 MPI ranks (None when it can).

    The nearshore stage is distributed over the slice grid (DESIGN.md §1.3); the offshore
    stage runs on rank 0 while the others wait, and they read its boundary.nc; the loads
    stage's wall pressures are recorded per rank and gathered on rank 0, which runs the
    FEM. What is left: a scene with no nearshore stage has nothing to distribute."""
    if ranks <= 1:
        return None
    why = []
    if not plan.runs("nearshore"):
        why.append("there is no nearshore stage to distribute (the offshore grid and the FEM "
                   "run on one process)")
    if not why:
        return None
    return (f"scene {scene.name!r} cannot run on {ranks} MPI ranks: " + "; ".join(why)
            + ". Run this one without mpiexec (or with -n 1).")


def launched_ranks() -> int:
    """The number of ranks the MPI launcher started this process among (1 without one):
    read from its environment, so a serial run never initialises MPI."""
    for key in ("PMI_SIZE", "OMPI_COMM_WORLD_SIZE", "PMIX_SIZE"):
        v = os.environ.get(key, "")
        if v.isdigit():
            return int(v)
    return 1


def world_comm():
    """``COMM_WORLD`` when ``mpiexec`` started more than one rank, else None (serial)."""
    if launched_ranks() <= 1:
        return None
    from nearshore import mpi as _mpi
    c = _mpi.comm()
    return c if c.size > 1 else None


def check_boundary_file(scene: Scene, path) -> None:
    """``--from boundary.nc``, checked before anything runs: a file that cannot be read
    (truncated, damaged, not a boundary series) or that does not fit the scene's hand-over
    (another line, too short a window, a dry line) is refused with a SceneError."""
    from coupling.boundary import BoundarySeries
    from coupling.handover import HandoverError, check_handover

    from .handover_site import handover_site
    from .validation import SceneError
    if scene.coupling is None or scene.nearshore is None:
        raise SceneError(f"--from {path}: the scene has no [coupling] to feed from a boundary "
                         "series")
    try:
        series = BoundarySeries.open(path)
        check_handover(handover_site(scene, bed=False), series)
    except (HandoverError, ValueError) as err:
        raise SceneError(f"--from {path}: {err}") from None


def checkpoint_files(out: pathlib.Path, ranks: int) -> list[pathlib.Path]:
    """The checkpoint files a run on ``ranks`` ranks writes in ``out`` (rank 0's first)."""
    if ranks == 1:
        return [out / "checkpoint.h5"]
    from nearshore.distributed import rank_path     # the names run_nearshore writes on N ranks
    return [rank_path(out / "checkpoint.h5", r) for r in range(ranks)]


def restart_refusal(scene: Scene, plan, out: pathlib.Path, ranks: int) -> str | None:
    """Why ``--restart`` cannot resume this scene from ``out`` (None: it can). It resumes the
    nearshore stage from the checkpoint a run with ``nearshore.checkpoint_every`` left there,
    on the rank count that wrote it (every rank's file of the same step); the coupling's
    inflow buffer, the expanding walls, the loads' wall-pressure record and front-flow
    maxima and the site's inundation maxima are in it. An offshore stage is not run again:
    its outputs in ``out`` are reused, so they must all be there, boundary.nc complete, for
    the scene that wrote them (:func:`cases.stage_offshore.reuse_refusal`). The loads stage
    runs after the nearshore one as in any run."""
    if not plan.runs("nearshore"):
        ran = [n for n in ("offshore", "loads") if plan.runs(n)]
        return (f"--restart: resumes the nearshore stage from its checkpoint; {scene.name} has "
                f"no nearshore stage (it runs {', '.join(ran) or 'nothing'}): run it again from "
                "the start")
    need = checkpoint_files(out, ranks)
    missing = [p.name for p in need if not p.is_file()]
    if missing:
        found = sorted(p.name for p in out.glob("checkpoint*.h5")) if out.is_dir() else []
        why = (f"--restart: {out} holds no checkpoint for {ranks} rank(s) (missing "
               f"{', '.join(missing[:3])}{'...' if len(missing) > 3 else ''}; found "
               f"{', '.join(found) or 'none'}): set nearshore.checkpoint_every (s) for a run to "
               "write them, and resume on the rank count that wrote them")
        if plan.runs("offshore") and scene.coupling is not None and not found \
                and not (out / "boundary.nc").is_file():
            why += ("; there is no boundary.nc either: the run stopped before its offshore stage "
                    "finished, so run it again from the start")
        return why
    from nearshore.checkpoint import read_header
    try:
        heads = [read_header(p) for p in need]
    except ValueError as err:
        return f"--restart: {err}"
    if len({(h["time"], h["step"]) for h in heads}) > 1:
        at = ", ".join(f"{p.name} step {h['step']} (t = {h['time']:.9g} s)"
                       for p, h in zip(need, heads))
        return (f"--restart: the per-rank checkpoints in {out} are not of one step ({at}): the run "
                "stopped while its ranks were writing them; run it again from the start")
    if plan.runs("offshore"):
        from .stage_offshore import reuse_refusal
        return reuse_refusal(scene, out, need[0])
    return None


def run_scene(scene: Scene, out: pathlib.Path, force: bool = False, progress: bool = True,
              from_boundary: str | None = None, comm=None, restart: bool = False) -> dict:
    """Run the scene's stages into ``out``; returns the summary (summary.json's content).

    MPI (``comm`` of N > 1 ranks; default :func:`world_comm`, the world communicator
    when ``mpiexec`` started N > 1 ranks, None otherwise): rank 0
    alone prepares the folder and writes the report, summary.json and the other serial
    outputs; every rank runs the nearshore stage on its piece of the slice grid (the
    scene's ``[nearshore.decomposition]``, default (N, 1)); rank 0 runs the offshore stage
    and the FEM. Scenes with no nearshore stage are refused (:func:`mpi_refusal`). With
    one rank nothing changes.

    ``restart``: resume the run whose checkpoint is in ``out`` (:func:`restart_refusal`
    says what can be), writing on into the same folder."""
    out = pathlib.Path(out)
    comm = world_comm() if comm is None else comm
    plan = make_plan(scene, from_boundary=bool(from_boundary))
    if from_boundary and plan.runs("nearshore"):
        check_boundary_file(scene, from_boundary)
    if restart:
        from .validation import SceneError
        why = restart_refusal(scene, plan, out, 1 if comm is None else comm.size)
        if why:
            raise SceneError(why)
        force = True            # the folder holds the run being resumed
    if comm is not None and comm.size > 1:
        from nearshore import mpi as _mpi
        from .validation import SceneError
        why = mpi_refusal(scene, plan, from_boundary, comm.size)
        if why:
            raise SceneError(why)
        from .stage_nearshore import mpi_layout
        mpi_layout(scene, comm.size)        # a decomposition that does not fit N is refused here too
        # rank 0 alone touches the folder; every rank learns whether it could
        err = None
        if comm.rank == 0:
            try:
                prepare_out(out, force)
            except OutputFolderError as e:
                err = str(e)
        err = comm.bcast(err, root=0)
        if err is not None:
            raise OutputFolderError(err)
        with _mpi.abort_on_error(comm):
            return _run_stages(scene, out, progress, from_boundary, plan, comm, restart)
    prepare_out(out, force)
    return _run_stages(scene, out, progress, from_boundary, plan, None, restart)


def _compile_first(scene, plan, stage: str, progress: bool, summary: dict) -> bool:
    """Before a stage whose numba kernels are not cached: say so (how many, about how long,
    once) and run it without a progress bar -- its first step holds the compilation, and
    a bar would read that as the step rate and predict hours. Returns the progress flag."""
    from .plan_time import compile_notice
    note = compile_notice(scene, plan, stage)
    if note is None:
        return progress
    summary.setdefault("compiled", {})[stage] = note
    if progress:
        import sys
        print(f"sojo: {note}", file=sys.stderr, flush=True)
    return False


def _room_warning(scene, plan, out) -> str | None:
    """The planner's disk-room warning for ``out`` (None when there is room)."""
    from .planner import disk_room, output_bytes
    return disk_room(out, sum(output_bytes(scene, plan).values()))[1]


def _run_stages(scene, out, progress, from_boundary, plan, comm, restart=False) -> dict:
    root = comm is None or comm.rank == 0
    summary: dict[str, Any] = {
        "scene": scene.name, "scene_file": str(scene.path) if scene.path else None,
        "duration": scene.duration, "outputs": list(scene.outputs), "stages": {},
        "effects": plan.effects_record(), "checks": {},
        "machine": {"python": platform.python_version(), "cpus": os.cpu_count(),
                    "numba_threads": _numba_threads(),
                    "omp_wait_policy": os.environ.get("OMP_WAIT_POLICY"),
                    "mpi_ranks": 1 if comm is None else comm.size},
    }
    warnings = [f"{name}: {st.warning}" for name, st in plan.stages.items() if st.warning]
    room = _room_warning(scene, plan, out) if root else None
    if room:
        import sys
        print(f"sojo: warning: {room}", file=sys.stderr)
        warnings.append(f"outputs: {room}")
    if warnings:
        summary["warnings"] = warnings
    if restart:
        from nearshore.checkpoint import read_header
        ck = checkpoint_files(out, 1 if comm is None else comm.size)[0]
        head = read_header(ck)
        summary["restart"] = {"checkpoint": ck.name, "time": head["time"], "step": head["step"]}
    for name, st in plan.stages.items():
        if not st.run:
            summary["stages"][name] = {"ran": False, "reason": st.reason,
                                       **({"estimated_saving_s": st.estimated_saving_s}
                                          if st.estimated_saving_s is not None else {})}
    t_all = time.perf_counter()
    context = StageContext(restart=bool(restart))
    stage = None            # the stage running now: the failed block names it
    try:
        if plan.runs("offshore"):
            stage = "offshore"
            from .stage_offshore import resume_offshore_stage, run_offshore_stage
            if root and restart:
                # not run again: its outputs in out are reused, its record is in the checkpoint
                summary["stages"]["offshore"] = resume_offshore_stage(
                    scene, out, context, summary, checkpoint_files(out, 1 if comm is None
                                                                   else comm.size)[0])
                summary["restart"]["offshore"] = ("not run again: its outputs in the folder "
                                                  "are those of the run that wrote the checkpoint")
            elif root:
                bar = _compile_first(scene, plan, "offshore", progress, summary)
                summary["stages"]["offshore"] = run_offshore_stage(scene, out, bar, context,
                                                                   summary)
            if comm is not None:
                _share_offshore(comm, context)
        if plan.runs("nearshore"):
            stage = "nearshore"
            from .stage_nearshore import run_nearshore_stage
            bar = _compile_first(scene, plan, "nearshore", progress and root, summary)
            summary["stages"]["nearshore"] = run_nearshore_stage(scene, out, bar, context,
                                                                 summary, from_boundary, comm=comm)
            solver = getattr(context.nearshore.result, "solver", None)
            if getattr(solver, "start_sweeps", 0):
                summary["stages"]["nearshore"]["start_sweeps"] = int(solver.start_sweeps)
        stage = "outputs"
        if "inundation" in scene.outputs and root and (plan.runs("offshore") or plan.runs("nearshore")):
            if context.offshore is not None or context.nearshore_inundation is not None:
                from .inundation import write_inundation
                write_inundation(scene, out, context)
            else:
                # --from boundary.nc: no offshore grid in this run to map the maxima on
                summary["outputs_skipped"] = {"inundation": "no offshore grid in this run "
                                              "(--from boundary.nc) and no nearshore map"}
        if plan.runs("loads"):
            stage = "loads"
            from .stage_loads import run_loads_stage
            summary["stages"]["loads"] = run_loads_stage(scene, out, context, summary, comm=comm)
        stage = "report"
        if "report" in scene.outputs and root:
            from .report import write_report
            write_report(scene, out, summary)
    except BaseException as err:
        summary["failed"] = failure_record(err, stage, comm)
        if stage == "offshore" and root:
            kept = keep_offshore_last_good(scene, out, err)
            if kept:
                summary["failed"]["last_good"] = kept
        for name, st in plan.stages.items():
            if st.run and name not in summary["stages"]:
                summary["stages"][name] = {"ran": False, "reason": f"not completed: "
                                           f"{type(err).__name__}: {err}"}
        summary["wall_s"] = time.perf_counter() - t_all
        summary["stages"] = _in_order(summary["stages"])
        # under MPI the failing rank writes it: its MPI_Abort (nearshore.mpi.abort_on_error)
        # ends rank 0 too, which then cannot
        write_json(out / "summary.json", summary)
        raise
    summary["wall_s"] = time.perf_counter() - t_all
    summary["stages"] = _in_order(summary["stages"])
    if root:
        write_json(out / "summary.json", summary)
    if comm is not None:
        # the others sleep while rank 0 runs the FEM and writes the report and summary.json
        from nearshore.mpi import idle_barrier
        idle_barrier(comm)
    return summary


def _in_order(stages: dict) -> dict:
    return {k: stages[k] for k in ("offshore", "nearshore", "loads") if k in stages}


_FAILURE_FIELDS = ("step", "time", "quantity", "value", "x", "y", "particle_id", "position")


def failure_record(err: BaseException, stage: str | None, comm=None) -> dict:
    """summary.json's ``failed`` block: which stage (and, under MPI, which rank) failed,
    the error, and -- for an instability -- where (x, y or particle id and position), when
    (step, time) and which quantity, as the solver's InstabilityError carries them."""
    rec: dict[str, Any] = {"stage": stage, "error": type(err).__name__, "message": str(err),
                           "failed_at_unix_s": time.time()}
    if comm is not None and comm.size > 1:
        rec["rank"], rec["ranks"] = int(comm.rank), int(comm.size)
    for key in _FAILURE_FIELDS:
        v = getattr(err, key, None)
        if v is None or callable(v):
            continue
        if isinstance(v, np.ndarray):
            v = v.tolist()
        elif isinstance(v, (np.floating, np.integer)):
            v = v.item()
        if isinstance(v, float) and not np.isfinite(v):
            v = str(v)          # JSON has no nan/inf
        rec[key] = v
    last = getattr(err, "last_good", None)
    if last:
        rec["last_good"] = str(last)
    return rec


def keep_offshore_last_good(scene: Scene, out: pathlib.Path, err) -> str | None:
    """An offshore instability keeps its last good state: offshore.nc with the snapshots
    taken before the failure (``InstabilityError.result``, offshore.driver), its maxima and
    arrival times so far. Returns what was written (None when there is nothing to keep)."""
    res = getattr(err, "result", None)
    if res is None or not len(res.times):
        return None
    from offshore.output import write_offshore
    write_offshore(out / "offshore.nc", res.x, res.y, res.times, res.eta_snapshots,
                   res.eta_max, res.arrival_time, res.z,
                   attrs={"scene": scene.name, "scheme": scene.offshore.scheme,
                          "dx": scene.offshore.dx, "completed": 0})
    return (f"offshore.nc: {len(res.times)} snapshot(s) up to t = {res.times[-1]:.6g} s, "
            f"maxima and arrival times to t = {res.t_end:.6g} s")


def _share_offshore(comm, context: StageContext) -> None:
    """MPI: rank 0 ran the offshore stage alone (one grid, seconds against the SPH's hours)
    and wrote its outputs and boundary.nc; the others waited here, asleep
    (:func:`nearshore.mpi.idle_barrier`: a spinning wait would take rank 0's core), and now
    read the boundary series from that file, as ``--from boundary.nc`` does. Should rank 0
    fail, its ``MPI_Abort`` ends the waiting ranks."""
    from nearshore.mpi import idle_barrier
    idle_barrier(comm)
    path = context.boundary_path if comm.rank == 0 else None
    path = comm.bcast(None if path is None else str(path), root=0)
    if comm.rank != 0 and path is not None:
        context.boundary_path = pathlib.Path(path)
    if comm.rank != 0:
        # the stage's record (kept in the checkpoints for --restart) is rank 0's
        from .stage_offshore import OffshoreRecord
        context.offshore_record = OffshoreRecord()


def _numba_threads() -> int:
    try:
        import numba
        return numba.get_num_threads()
    except Exception:       # numba missing is reported elsewhere; the summary stays writable
        return 1
