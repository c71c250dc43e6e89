"""`sojo plan`'s time estimate against the measured wall time of `sojo run`, cold and warm.

    python benchmarks/bench_planner.py [SCENE ...] [--set KEY=VALUE ...] [--json FILE]

For each scene (bundled name or file; default: every bundled scene -- plant, dam_break_3d
and flood_building take many minutes each, cold) it runs ``sojo run`` twice in a fresh
numba cache (``NUMBA_CACHE_DIR`` = an empty temporary folder): the first run compiles
every kernel the scene needs ("cold", a fresh install), the second loads them ("warm").
Before each run it asks the planner (``cases.plan_time.time_estimate``) with the same cache
folder, so the planner sees the cache the run will see. It prints the planner's total and
its parts (start-up, kernels, stages), the measured wall and CPU time (user + sys of the
run's process) and their ratios, with the load average: on a shared machine the CPU time
is the better stand-in for what an idle machine's wall time would be.

The machine's state is measured beside each run (bench_startup.slowdown: the fv2
throughput now against its idle figure, by wall clock and by CPU time); the "idle" columns
divide the measured wall time by the wall-clock factor and the CPU time by the CPU factor,
two estimates of what an idle machine would take, to compare with the plan (the planner's
figures are an idle machine's).

Each run is a child process (``--probe``) that times every numba dispatcher's compile or
cache load (``Dispatcher.compile`` wrapped, nested calls booked to the innermost) and
writes them with the run's summary; ``--json`` keeps them, the figures behind
``cases/costs.py``'s ``KERNEL_COMPILE_S`` / ``KERNEL_LOAD_S`` and ``STAGE_KERNELS``.
"""
from __future__ import annotations

import argparse
import json
import os
import pathlib
import subprocess
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parent.parent


# -- the child: one timed `sojo run` ------------------------------------------------------
def probe(scene_arg: str, sets: list[str], out: str, report: str) -> None:
    t_start = time.perf_counter()
    cpu_start = time.process_time()
    sys.path.insert(0, str(ROOT))
    import numba.core.dispatcher as nd

    records, depth = [], [0]
    original = nd.Dispatcher.compile

    def timed(self, sig):
        # the project's kernels only, inclusive: what numba compiles inside one (its own
        # library overloads, the project's helpers) is part of that kernel's cost
        path = pathlib.Path(self.py_func.__code__.co_filename).resolve()
        mine = ROOT in path.parents
        if not mine or depth[0]:
            return original(self, sig)
        key = f"{path.relative_to(ROOT).as_posix()}:{self.py_func.__qualname__}"
        hits, before = sum(self._cache_hits.values()), len(self.overloads)
        depth[0] += 1
        t0, c0 = time.perf_counter(), time.process_time()
        try:
            return original(self, sig)
        finally:
            depth[0] -= 1
            if len(self.overloads) > before:
                loaded = sum(self._cache_hits.values()) > hits
                records.append({"kernel": key, "how": "load" if loaded else "compile",
                                "wall_s": time.perf_counter() - t0,
                                "cpu_s": time.process_time() - c0})

    nd.Dispatcher.compile = timed
    from cases import cli
    rc = None
    try:
        rc = cli.main(["run", scene_arg, *sum((["--set", s] for s in sets), []), "--out", out,
                       "--force", "--quiet"])
    finally:        # the kernels' timings are kept even when the run fails
        path = pathlib.Path(out) / "summary.json"
        summary = json.loads(path.read_text()) if path.exists() else {"stages": {}}
        pathlib.Path(report).write_text(json.dumps({
            "rc": rc, "wall_in_process_s": time.perf_counter() - t_start,
            "cpu_in_process_s": time.process_time() - cpu_start, "kernels": records,
            "stages": {k: v.get("wall_s") for k, v in summary["stages"].items() if v.get("ran")},
            "start_sweeps": summary["stages"].get("nearshore", {}).get("start_sweeps"),
            "failed": summary.get("failed")}))


# -- the parent: plan, run cold, plan, run warm --------------------------------------------
def _run(scene: str, sets: list[str], cache: str, out: str) -> dict:
    env = dict(os.environ, NUMBA_CACHE_DIR=cache, PYTHONPATH=str(ROOT))
    report = pathlib.Path(out).with_suffix(".json")
    t0 = time.perf_counter()
    before = os.times()
    p = subprocess.run([sys.executable, __file__, "--probe", scene, "--out", out, "--report",
                        str(report), *sum((["--set", s] for s in sets), [])],
                       env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    after = os.times()
    if p.returncode != 0:
        raise RuntimeError(f"{scene}: sojo run failed ({p.returncode}):\n{p.stderr[-3000:]}")
    r = json.loads(report.read_text())
    r["wall_s"] = wall
    r["cpu_s"] = (after.children_user - before.children_user
                  + after.children_system - before.children_system)
    return r


def _plan(scene: str, sets: list[str], cache: str) -> dict:
    code = ("import json, sys; from cases.cli import _scene; from cases.planner import make_plan; "
            "from cases.plan_time import time_estimate; s = _scene(sys.argv[1], sys.argv[2:]); "
            "print(json.dumps(time_estimate(s, make_plan(s))))")
    env = dict(os.environ, NUMBA_CACHE_DIR=cache, PYTHONPATH=str(ROOT))
    p = subprocess.run([sys.executable, "-c", code, scene, *sets], env=env,
                       capture_output=True, text=True, check=True)
    return json.loads(p.stdout)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("scenes", nargs="*")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--json", help="write every run's kernel timings and the table here")
    ap.add_argument("--probe", help=argparse.SUPPRESS)
    ap.add_argument("--out", help=argparse.SUPPRESS)
    ap.add_argument("--report", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.probe:
        probe(a.probe, a.set, a.out, a.report)
        return 0
    sys.path.insert(0, str(ROOT))
    from cases.bundled import bundled_scenes
    scenes = a.scenes or list(bundled_scenes())
    rows = []
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs at the start")
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from bench_startup import slowdown
    head = (f"{'scene':16s} {'cache':5s} {'planned_s':>9s} {'startup':>7s} {'kernels':>7s} "
            f"{'stages':>7s} {'wall_s':>8s} {'cpu_s':>8s} {'load':>5s} {'slow_w':>6s} "
            f"{'slow_c':>6s} {'idle_w/plan':>11s} {'idle_c/plan':>11s}")
    print(head, flush=True)
    for scene in scenes:
        with tempfile.TemporaryDirectory(prefix="sojo_numba_") as cache, \
                tempfile.TemporaryDirectory(prefix="sojo_out_") as outs:
            for k, state in enumerate(("cold", "warm")):
                est = _plan(scene, a.set, cache)
                sw, sc = slowdown(), slowdown(cpu=True)
                run = _run(scene, a.set, cache, str(pathlib.Path(outs) / f"run{k}"))
                load = os.getloadavg()[0]
                sw, sc = 0.5 * (sw + slowdown()), 0.5 * (sc + slowdown(cpu=True))
                row = {"scene": scene, "cache": state, "planned": est, "measured": run,
                       "load": load, "slowdown_wall": sw, "slowdown_cpu": sc}
                rows.append(row)
                tot = est["total_s"]
                print(f"{scene:16s} {state:5s} {tot:9.3g} {est['startup_s']:7.3g} "
                      f"{est['kernels_s']:7.3g} {est['stages_s'] + est['converged_start_s']:7.3g} "
                      f"{run['wall_s']:8.3g} {run['cpu_s']:8.3g} {load:5.1f} {sw:6.2f} {sc:6.2f} "
                      f"{run['wall_s'] / sw / tot:11.2f} {run['cpu_s'] / sc / tot:11.2f}",
                      flush=True)
                if est["cold"] != (state == "cold"):
                    print(f"  note: the planner took the cache for {'cold' if est['cold'] else 'warm'}")
    if a.json:
        pathlib.Path(a.json).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
