"""The plant's nearshore set-up on N ranks: particles on pieces, expanding walls, the inflow
buffer, the loads recorder and the site inundation, distribute and the first solver step;
per rank the peak RSS at the imports, at the end of set-up and after the step (issue 16: the
plant at 0.30 m on 4 ranks at under a third of the whole-set memory per rank).

    sojo run plant --out out_plant                     # once: its boundary.nc and start time
    NUMBA_NUM_THREADS=1 mpiexec -n 4 python benchmarks/plant_setup_memory.py --from out_plant

``--from`` is a finished plant run's folder: its boundary.nc feeds the inflow, its summary's
nearshore start time is where the stage begins (the run here takes one step past it).
"""
from __future__ import annotations

import argparse
import json
import os
import pathlib
import resource
import sys
import tempfile
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), os.pardir))


def rss_mb():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--from", dest="src", required=True, help="a finished plant run's folder")
    ap.add_argument("--scene", default="plant",
                    help="the scene file that made --from (default: the bundled plant)")
    ap.add_argument("--spacing", type=float, default=0.3)
    ap.add_argument("--out", default=None)
    ap.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                    help="more scene settings, as `sojo run --set` takes them (e.g. the "
                         "coupling.threshold --from ran with)")
    a = ap.parse_args(argv)
    from nearshore import mpi as _mpi
    import nearshore.model as model
    import cases.stage_nearshore as sn
    from cases.cli import _scene
    c = _mpi.comm()
    base = rss_mb()
    src = pathlib.Path(a.src)
    start = json.loads((src / "summary.json").read_text())["stages"]["nearshore"]["start_time"]
    scene = _scene(a.scene, [f"nearshore.spacing={a.spacing}", f"scene.duration={start + 1e-4}", *a.sets])
    out = pathlib.Path(a.out or tempfile.mkdtemp(prefix="plant_setup_"))
    out.mkdir(parents=True, exist_ok=True)
    marks = {}
    run = model.run_nearshore

    def timed(*args, **kw):          # set-up is everything before the run loop
        marks["setup_rss"], marks["setup_s"] = rss_mb(), time.perf_counter() - t0
        from nearshore.expanding import ExpandingWalls
        walls = [h for h in kw.get("on_step", ()) if isinstance(h, ExpandingWalls)]
        if walls:   # the candidates this rank holds and their arrays' bytes
            w = walls[0]
            marks["walls"] = w
            marks["held"] = w.candidates
            marks["held_mb"] = sum(a.nbytes for a in vars(w).values()
                                   if hasattr(a, "nbytes")) / 2 ** 20
        return run(*args, **kw)

    model.run_nearshore = timed
    summary = {"checks": {}, "stages": {}}
    t0 = time.perf_counter()
    from cases.stage_context import StageContext
    st = sn.run_nearshore_stage(scene, out, False, StageContext(), summary,
                                from_boundary=str(src / "boundary.nc"),
                                comm=c if c.size > 1 else None)
    rows = c.gather([c.rank, base, marks["setup_rss"], rss_mb(), marks["setup_s"],
                     marks.get("held", 0), marks.get("held_mb", 0.0),
                     getattr(marks.get("walls"), "cuts", 0)], root=0)
    if c.rank == 0:
        print(f"plant at {a.spacing} m on {c.size} rank(s): {st['particles_start']} particles, "
              f"{st['steps']} step(s), walls made {st.get('walls', {}).get('made')}")
        print(f"wall candidates on the site: {st.get('walls', {}).get('candidates')}")
        print("rank  imports_MB  setup_peak_MB  step_peak_MB  setup_above_MB  step_above_MB  "
              "setup_s  candidates_held  their_MB  cuts")
        for r, b, s, e, ts, held, hmb, cuts in rows:
            print(f"{r:4d} {b:11.1f} {s:14.1f} {e:13.1f} {s - b:15.1f} {e - b:14.1f} {ts:8.1f} "
                  f"{held:16,d} {hmb:9.1f} {cuts:5d}")


if __name__ == "__main__":
    main()
