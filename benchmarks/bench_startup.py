"""Start-up of small runs: `sojo plan dam_break_1d` and a warm `sojo run dam_break_1d`.

    python benchmarks/bench_startup.py [--repeat 5] [--scene dam_break_1d]

Targets (issue 17, this project's 2-core machine when quiet): plan <= 1.5 s, warm run
<= 3 s. Each command runs ``--repeat`` times as a fresh process (after one untimed run
that fills the numba cache); the table gives the median and best wall time, the median
CPU time (user + sys of the child) and the load average meanwhile. What the commands
import comes from ``python -X importtime`` (the heaviest top-level modules, cumulative).

The machine's state is measured, not assumed: before and after, the fv2 scheme's
throughput on a 600 x 600 grid (one thread, best of 3 x 3 steps) against the idle figure
in cases/costs.py gives how many times slower compute runs now ("slowdown"); the last
column divides the median wall time by it, an idle-machine estimate to read with care
(imports are file and interpreter work, not the numba kernels the factor times).
"""
from __future__ import annotations

import argparse
import os
import pathlib
import statistics
import subprocess
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parent.parent


def slowdown(cpu: bool = False) -> float:
    """Idle fv2 cell-updates/s (cases/costs.py) over the rate measured now, by the wall
    clock (or, ``cpu``, by the process's CPU time: how much more CPU time a piece of work
    takes now, with the caches and cores shared)."""
    code = """
import time, numpy as np, numba
numba.set_num_threads(1)
from offshore.bathymetry import make_grid
from offshore.shallow_water import ShallowWater
n = 600
g = make_grid((0.0, n - 1.0, 0.0, n - 1.0), 1.0, {"profile": "flat", "depth": 50.0})
x, y = g.x_of_node, g.y_of_node
g.add_field("surface_water__depth", 50.0 + np.exp(-((x - n / 2) ** 2 + (y - n / 2) ** 2) / 400.0),
            at="node", clobber=True)
sw = ShallowWater(g, scheme="fv2")
dt = sw.calc_time_step(); sw.run_one_step(dt)
best, best_cpu = 1e9, 1e9
for _ in range(3):
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(3):
        sw.run_one_step(sw.calc_time_step())
    best = min(best, time.perf_counter() - t0)
    best_cpu = min(best_cpu, time.process_time() - c0)
print(n * n * 3 / best, n * n * 3 / best_cpu)
"""
    env = dict(os.environ, PYTHONPATH=str(ROOT), NUMBA_NUM_THREADS="1")
    p = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                       check=True)
    sys.path.insert(0, str(ROOT))
    from cases import costs
    wall_rate, cpu_rate = (float(v) for v in p.stdout.split()[-2:])
    return costs.OFFSHORE_CELL_UPDATES_PER_S["fv2"] / (cpu_rate if cpu else wall_rate)


def timed(cmd: list[str], env: dict) -> tuple[float, float]:
    """(wall, cpu) seconds of one child process."""
    before = os.times()
    t0 = time.perf_counter()
    subprocess.run(cmd, env=env, capture_output=True, check=True)
    wall = time.perf_counter() - t0
    after = os.times()
    return wall, (after.children_user - before.children_user
                  + after.children_system - before.children_system)


def heaviest_imports(cmd: list[str], env: dict, top: int = 8) -> list[tuple[str, float]]:
    """Top-level modules by cumulative import time (python -X importtime)."""
    p = subprocess.run([sys.executable, "-X", "importtime", *cmd[1:]], env=env,
                       capture_output=True, text=True)
    rows = []
    for line in p.stderr.splitlines():
        if not line.startswith("import time:") or "|" not in line:
            continue
        _, cum, name = line.split("|")
        depth = len(name) - len(name.lstrip(" "))       # " " + two spaces a nesting level
        if depth <= 3 and cum.strip().isdigit():
            rows.append((name.strip(), int(cum) / 1e6))
    rows.sort(key=lambda r: -r[1])
    return rows[:top]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--scene", default="dam_break_1d")
    a = ap.parse_args(argv)
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    with tempfile.TemporaryDirectory(prefix="sojo_bench_") as tmp:
        out = str(pathlib.Path(tmp) / "out")
        commands = {
            f"sojo plan {a.scene}": [sys.executable, "-m", "cases.cli", "plan", a.scene],
            f"sojo run {a.scene} (warm)": [sys.executable, "-m", "cases.cli", "run", a.scene,
                                         "--out", out, "--force", "--quiet"],
        }
        target = {f"sojo plan {a.scene}": 1.5, f"sojo run {a.scene} (warm)": 3.0}
        subprocess.run(commands[f"sojo run {a.scene} (warm)"], env=env, capture_output=True,
                       check=True)                       # fills the numba cache
        s0, load0 = slowdown(), os.getloadavg()[0]
        print(f"load average {load0:.2f} on {os.cpu_count()} CPUs; compute runs {s0:.2g}x "
              "slower than the idle reference (fv2 throughput, cases/costs.py)")
        results = {}
        for name, cmd in commands.items():
            runs = [timed(cmd, env) for _ in range(a.repeat)]
            results[name] = runs
        s1, load1 = slowdown(), os.getloadavg()[0]
        factor = 0.5 * (s0 + s1)
        print(f"after: load average {load1:.2f}; slowdown {s1:.2g}x\n")
        print(f"{'command':34s} {'median_s':>8s} {'best_s':>7s} {'cpu_s':>6s} {'target_s':>8s} "
              f"{'median/slowdown':>15s}")
        for name, runs in results.items():
            walls = [w for w, _ in runs]
            cpus = [c for _, c in runs]
            med = statistics.median(walls)
            print(f"{name:34s} {med:8.3g} {min(walls):7.3g} {statistics.median(cpus):6.3g} "
                  f"{target[name]:8.3g} {med / factor:15.3g}")
        for name, cmd in commands.items():
            print(f"\nheaviest imports of `{name}` (cumulative s, -X importtime):")
            for mod, s in heaviest_imports(cmd, env):
                print(f"  {mod:32s} {s:6.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
