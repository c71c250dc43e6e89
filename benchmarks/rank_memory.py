"""Peak RSS per rank of `mpiexec -n N sojo run` on a 3D still-water tank (issue 16: each rank
builds and holds only its piece), against the same run of a tiny tank (the imports and
kernels), on 1, 2 and 4 ranks.

    python benchmarks/rank_memory.py                  # spacing 0.012: 577 k particles, 3 steps
    python benchmarks/rank_memory.py --spacing 0.03 --ranks 1 2

Each rank prints its own ``ru_maxrss`` at exit (``--rss-child``, the wrapper this script runs
under mpiexec). Columns: particles per rank, peak RSS per rank, RSS above the tiny run's
(the import baseline), the largest rank's figure over the one-rank figure (issue 16's target:
<= 0.40 on 4 ranks), rank 0 over the largest other (<= 1.3). One thread per rank; N ranks may
share fewer cores (memory is what this measures).

    python benchmarks/rank_memory.py --scene dam_break_3d --set nearshore.spacing=0.02

runs a scene (bundled name or file) for ``--steps`` of the planner's time steps instead
(outputs probes only) and sets the planner's piece of each rank (``cases.scaling.rank_plan``:
particles owned at the start, peak RSS) beside what each rank owned at the end and its peak
RSS (issue 16: particles within 10 %, memory within 30 %).
"""
from __future__ import annotations

import argparse
import os
import pathlib
import re
import subprocess
import sys
import tempfile

TANK = """[scene]
name = "tank_rss"
description = "still water tank for the memory check"
duration = {duration}
outputs = ["probes"]

[nearshore]
dimension = 3
spacing = {spacing}
domain = {{ min = [0.0, 0.0, -0.4], max = [{length}, 1.0, 0.2] }}
"""


def _child(argv):
    import atexit
    import resource

    def report():
        try:
            from mpi4py import MPI
            rank = MPI.COMM_WORLD.rank
        except Exception:
            rank = 0
        mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
        owned = _owned.get("n", -1)
        print(f"RSS rank={rank} maxrss_mb={mb:.1f} owned={owned}", file=sys.stderr, flush=True)

    _owned = {}
    atexit.register(report)
    import nearshore.model as M
    run_n = M.run_nearshore

    def run_nearshore(*a, **k):
        res = run_n(*a, **k)
        _owned["n"] = int(res.particles.n_owned)
        return res

    M.run_nearshore = run_nearshore
    from cases.cli import main
    sys.exit(main(argv))


def _mpiexec():
    here = pathlib.Path(sys.executable).parent / "mpiexec"
    return str(here) if here.exists() else "mpiexec"


def _run(scene, ranks, out, sets=()):
    env = dict(os.environ, NUMBA_NUM_THREADS="1", OMP_NUM_THREADS="1")
    cmd = [_mpiexec(), "-n", str(ranks), sys.executable, os.path.abspath(__file__), "--rss-child",
           "run", str(scene), "--out", str(out), "--quiet", "--force",
           *sum((["--set", v] for v in sets), [])]
    p = subprocess.run(cmd, capture_output=True, text=True, env=env)
    rows = sorted((int(r), float(m), int(o)) for r, m, o in
                  re.findall(r"RSS rank=(\d+) maxrss_mb=([\d.]+) owned=(-?\d+)", p.stderr))
    if p.returncode != 0 or len(rows) != ranks:
        raise SystemExit(f"{' '.join(cmd)} failed:\n{p.stdout[-2000:]}\n{p.stderr[-2000:]}")
    return rows


def main(argv=None):
    if argv is None and len(sys.argv) > 1 and sys.argv[1] == "--rss-child":
        return _child(sys.argv[2:])
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spacing", type=float, default=0.012)
    ap.add_argument("--ranks", type=int, nargs="+", default=[1, 2, 4])
    ap.add_argument("--steps", type=int, default=3)
    ap.add_argument("--scene", help="a scene against the planner's pieces instead of the tank")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    a = ap.parse_args(argv)
    if a.scene:
        return scene_against_plan(a.scene, a.set, a.ranks, a.steps)
    tmp = pathlib.Path(tempfile.mkdtemp(prefix="rank_memory_"))
    # dt ~ 0.1 h / sqrt(g H): the duration of a few steps at each spacing
    dt = 0.1 * 1.4 * a.spacing / (9.81 * 0.6) ** 0.5
    big, tiny = tmp / "tank.toml", tmp / "tiny.toml"
    big.write_text(TANK.format(duration=a.steps * dt, spacing=a.spacing, length=2.0))
    tiny.write_text(TANK.format(duration=a.steps * 0.1 * 1.4 * 0.06 / (9.81 * 0.6) ** 0.5,
                                spacing=0.06, length=0.5))
    print(f"{'ranks':>5} {'particles per rank':>34} {'peak RSS MB per rank':>34} "
          f"{'above imports MB':>28} {'max / 1 rank':>12} {'rank 0 / others':>15}")
    one = None
    for n in a.ranks:
        base = max(m for _, m, _ in _run(tiny, n, tmp / f"tiny_{n}"))
        rows = _run(big, n, tmp / f"tank_{n}")
        above = [m - base for _, m, _ in rows]
        if one is None and n == 1:
            one = above[0]
        ratio = max(above) / one if one else float("nan")
        r0 = above[0] / max(above[1:]) if n > 1 else 1.0
        print(f"{n:5d} {str([o for *_, o in rows]):>34} {str([m for _, m, _ in rows]):>34} "
              f"{str([round(x, 1) for x in above]):>28} {ratio:12.2f} {r0:15.2f}  "
              f"(imports {base:.0f} MB)", flush=True)


def scene_against_plan(name, sets, ranks, steps):
    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent))
    from cases.cli import _scene
    from cases.planner import nearshore_estimate
    from cases.scaling import rank_plan
    scene = _scene(name, sets)
    dt = nearshore_estimate(scene).dt
    sets = [*sets, f"scene.duration={steps * dt!r}", 'scene.outputs=["probes"]']
    scene = _scene(name, sets)
    tmp = pathlib.Path(tempfile.mkdtemp(prefix="rank_memory_"))
    print(f"{scene.name} {' '.join(sets)}: {steps} steps of {dt:.3g} s, one thread a rank")
    print(f"{'ranks':>5} {'owned: plan (max)':>18} {'run (max)':>10} {'ratio':>6} "
          f"{'RSS MB: plan (max)':>19} {'run (max)':>10} {'ratio':>6}  run per rank")
    for n in ranks:
        plan = rank_plan(scene, n)
        rows = _run(name, n, tmp / f"run_{n}", sets)
        owned = [o for *_, o in rows]
        rss = [m for _, m, _ in rows]
        po, pm = float(plan["owned"].max()), float(plan["memory_mb"].max())
        print(f"{n:5d} {po:18,.0f} {max(owned):10,d} {max(owned) / po:6.2f} {pm:19,.0f} "
              f"{max(rss):10,.0f} {max(rss) / pm:6.2f}  owned {owned}, RSS {rss}", flush=True)


if __name__ == "__main__":
    main()
