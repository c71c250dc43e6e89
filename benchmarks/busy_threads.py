"""Two threads against one on a shared machine, inside one process: EISPH steps at each
(threads, numba chunk size) setting, the settings alternated in rounds of 8 steps, while a
spinning process holds one core (``--quiet``: no spinner). Prints the median step time of each
setting and the 1-thread figure over it.

    python benchmarks/busy_threads.py 2d|3d [--quiet]

``2d``: the 2D column of bench_pipeline (1 m x 2 m, dp 0.02); ``3d``: its 3D dam break (dp 0.04).
Alternating inside one process takes the machine's drift out of the comparison, which
separate runs (bench_pipeline.py --busy) cannot.
"""
import os
import statistics
import subprocess
import sys
import time

import numba

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path[:0] = [os.path.join(HERE, os.pardir), HERE]

from bench_nearshore import make_solver  # noqa: E402  (the same 2D column and 3D dam break)

case = sys.argv[1] if len(sys.argv) > 1 else "2d"
busy = "--quiet" not in sys.argv
P, s = make_solver("3d+list" if case == "3d" else case)
s.step()
s.step()
spin = subprocess.Popen([sys.executable, "-c", "while True: pass"]) if busy else None
settings = [(1, 0), (2, 0), (2, 256), (2, 64), (2, 1024)]
res = {k: [] for k in settings}
try:
    for rnd in range(6):
        for th, ch in settings:
            numba.set_num_threads(th)
            numba.set_parallel_chunksize(ch)
            s.step()
            t = time.perf_counter()
            for _ in range(8):
                s.step()
            res[(th, ch)].append((time.perf_counter() - t) / 8)
finally:
    if spin:
        spin.kill()
base = statistics.median(res[(1, 0)])
for k, v in res.items():
    m = statistics.median(v)
    print(f"{case} busy={busy} threads {k[0]} chunk {k[1]:5d}: {m * 1e3:7.2f} ms/step  "
          f"1-thread/this {base / m:5.2f}  spread {min(v) * 1e3:.2f}-{max(v) * 1e3:.2f}")
