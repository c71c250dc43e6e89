"""What a user's run gets: each scene through ``sojo run`` beside the bare kernels.

    python benchmarks/bench_pipeline.py [--cases fv2 linear nonlinear eisph2d eisph3d]
                                        [--threads 1 2] [--busy] [--duration-scale 1.0]

For each case and thread count (NUMBA_NUM_THREADS, each in a fresh process; numba's cache warmed
by one run first, so compilation is out of every figure):

- ``kernel``: the bare solver (offshore: ``ShallowWater.run_one_step`` on the same grid at a
  fixed dt, best of 3 x 10 steps, ``bench_offshore.throughput``; nearshore: ``EISPH.step`` on
  the scene's own particles over the same simulated time, after the first step, which holds
  the start's pressure solve);
- ``run loop``: the stage's own figure in summary.json (offshore ``cell_updates_per_s``: the
  run loop with its per-step watch, gauges, hooks; nearshore ``particle_steps_per_s``);
- ``sojo run``: the same work over the whole command's wall time (start-up, set-up, the start
  of the nearshore model, outputs and the report: what the user waits for);
- ratio = kernel / run loop, the issue's "within 1.3x".

Offshore cases: the issue's hump, a Gaussian 1 m high and 500 m wide on a flat 50 m bed, 1000 x
1000 cells of 10 m, walls, 300 s (x ``--duration-scale``), outputs = ["maxima"]; ``linear`` runs
without dispersion.  Nearshore: ``eisph2d`` the 2D column 1 m x 2 m in a 4 m tank, dp = 0.02
(DualSPHysics' case; 0.3 s), ``eisph3d`` the 3D dam break of bench_nearshore (dp = 0.04, 0.1 s);
for these the seconds of wall per simulated second are printed too (start included).
``--busy``: a process spinning on one core meanwhile (a shared machine).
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

HERE = pathlib.Path(__file__).resolve().parent
ROOT = HERE.parent

HUMP = """[scene]
name = "hump_{scheme}"
description = "Gaussian hump on a flat 50 m bed, 1000 x 1000 cells (benchmarks/bench_pipeline.py)"
duration = {duration}
outputs = ["maxima"]

[offshore]
grid = {{ dx = 10.0, extent = [0.0, 9990.0, 0.0, 9990.0] }}
bathymetry = {{ profile = "flat", depth = 50.0 }}
source = {{ type = "gaussian", amplitude = 1.0, x0 = 5000.0, y0 = 5000.0, radius = 500.0 }}
scheme = "{scheme}"
{extra}boundaries = {{ west = "wall", east = "wall", south = "wall", north = "wall" }}
"""

NEAR = """[scene]
name = "{name}"
description = "{what} (benchmarks/bench_pipeline.py)"
duration = {duration}
outputs = ["particles"]

[nearshore]
dimension = {dim}
spacing = {spacing}
domain = {{ min = {lo}, max = {hi} }}
fluid = [ {{ min = {flo}, max = {fhi} }} ]
"""

CASES = {
    "fv2": ("offshore", dict(scheme="fv2", extra="", duration=300.0)),
    "linear": ("offshore", dict(scheme="linear", extra="dispersion = false\n", duration=300.0)),
    "nonlinear": ("offshore", dict(scheme="nonlinear", extra="", duration=300.0)),
    "eisph2d": ("nearshore", dict(name="column2d", what="2D column 1 m x 2 m, 4 m tank, dp 0.02",
                                  duration=0.3, dim=2, spacing=0.02, lo=[0.0, 0.0],
                                  hi=[4.0, 2.5], flo=[0.0, 0.0], fhi=[1.0, 2.0], kernel="2d")),
    "eisph3d": ("nearshore", dict(name="dambreak3d", what="3D dam break, dp 0.04", duration=0.1,
                                  dim=3, spacing=0.04, lo=[0.0, 0.0, 0.0], hi=[3.22, 1.0, 1.0],
                                  flo=[1.992, 0.0, 0.0], fhi=[3.22, 1.0, 0.55], kernel="3d")),
}


def scene_text(name, scale):
    stage, c = CASES[name]
    c = dict(c, duration=c["duration"] * scale)
    return HUMP.format(**c) if stage == "offshore" else NEAR.format(**c)


def _env(threads):
    env = dict(os.environ, NUMBA_NUM_THREADS=str(threads))
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), str(HERE), env.get("PYTHONPATH", "")])
    return env


def run_cli(scene, out, threads):
    """``sojo run`` in a fresh process; (wall seconds of the command, summary.json)."""
    cmd = [sys.executable, "-m", "cases.cli", "run", str(scene), "--out", str(out), "--force",
           "--quiet"]
    t0 = time.perf_counter()
    r = subprocess.run(cmd, env=_env(threads), capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{r.stdout}\n{r.stderr}")
    return wall, json.loads((out / "summary.json").read_text())


# the bare EISPH steps of the same scene over the same simulated time, after its first step
# (which holds the start's pressure solve and, cold, the compilation)
NEAR_KERNEL = """
import time
from cases.scene import load_scene
from cases.stage_nearshore import particle_setup
from nearshore.eisph import EISPH
sc = load_scene(%r)
P, prm = particle_setup(sc)
s = EISPH(P, prm)
s.step()
work, t0 = 0, time.perf_counter()
while s.time < sc.duration:
    s.step()
    work += P.n
print(work / (time.perf_counter() - t0))
"""


def kernel(name, threads, scene):
    """The bare kernel's throughput (cell-updates/s or particle-steps/s) in a fresh process:
    offshore on the hump's grid at a fixed dt, nearshore the scene's own particles."""
    stage, c = CASES[name]
    if stage == "offshore":
        code = ("import bench_offshore as b; print(b.throughput(%r, 1000, 10, %d, repeat=3))"
                % (c["scheme"], threads))
    else:
        code = NEAR_KERNEL % (str(scene),)
    r = subprocess.run([sys.executable, "-c", code], env=_env(threads), capture_output=True,
                       text=True)
    if r.returncode != 0:
        raise RuntimeError(f"kernel {name}: {r.stderr}")
    return float(r.stdout.strip().splitlines()[-1])


def measure(name, threads, tmp, scale):
    stage, c = CASES[name]
    scene = tmp / f"{name}.toml"
    scene.write_text(scene_text(name, scale))
    out = tmp / f"out_{name}"
    run_cli(scene, out, threads)                 # warm numba's cache (compile out of figures)
    wall, summ = run_cli(scene, out, threads)
    st = summ["stages"][stage]
    if stage == "offshore":
        work = st["cells"] * st["steps"]
        loop = st["cell_updates_per_s"]
    else:
        work = st["particle_steps"]
        loop = st["particle_steps_per_s"]
    k = kernel(name, threads, scene)
    row = {"case": name, "threads": threads, "kernel": k, "run_loop": loop,
           "sojo_run": work / wall, "ratio": k / loop, "command_wall_s": wall,
           "stage_wall_s": st["wall_s"], "steps": st["steps"],
           "unit": "cell-updates/s" if stage == "offshore" else "particle-steps/s"}
    if stage == "nearshore":
        row["wall_per_sim_s"] = st["wall_s"] / summ["duration"]
        row["command_wall_per_sim_s"] = wall / summ["duration"]
    return row


def _fmt(v, unit):
    return f"{v / 1e6:.1f} M" if unit == "cell-updates/s" else f"{v:.3g}"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", nargs="+", default=list(CASES), choices=list(CASES))
    ap.add_argument("--threads", nargs="+", type=int, default=[1, 2])
    ap.add_argument("--busy", action="store_true", help="spin a process on one core meanwhile")
    ap.add_argument("--duration-scale", type=float, default=1.0,
                    help="scale every case's simulated time (a quick look: 0.1)")
    ap.add_argument("--json", type=pathlib.Path, help="also write the rows here")
    a = ap.parse_args(argv)
    busy = None
    if a.busy:
        busy = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    rows = []
    try:
        with tempfile.TemporaryDirectory() as d:
            for name in a.cases:
                for th in a.threads:
                    r = measure(name, th, pathlib.Path(d), a.duration_scale)
                    rows.append(r)
                    extra = ""
                    if "wall_per_sim_s" in r:
                        extra = (f"  stage {r['wall_per_sim_s']:.2f} s, command "
                                 f"{r['command_wall_per_sim_s']:.2f} s of wall per simulated s")
                    print(f"{name:10s} {th} thr  kernel {_fmt(r['kernel'], r['unit']):>9s}  "
                          f"run loop {_fmt(r['run_loop'], r['unit']):>9s}  sojo run "
                          f"{_fmt(r['sojo_run'], r['unit']):>9s} {r['unit']}  kernel/loop "
                          f"{r['ratio']:.2f}  ({r['steps']} steps, command "
                          f"{r['command_wall_s']:.1f} s){extra}", flush=True)
    finally:
        if busy is not None:
            busy.kill()
    by = {(r["case"], r["threads"]): r for r in rows}
    for name in a.cases:
        if (name, 1) in by and (name, 2) in by:
            print(f"{name}: 2 threads / 1 thread, run loop "
                  f"{by[name, 2]['run_loop'] / by[name, 1]['run_loop']:.2f}x"
                  + (" (one core busy)" if a.busy else ""))
    if a.json:
        a.json.write_text(json.dumps(rows, indent=1))
    return rows


if __name__ == "__main__":
    main()
