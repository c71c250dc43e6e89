"""EISPH throughput: particle-steps/s for 2D and 3D dam breaks at 1 and 2 threads.

    NUMBA_NUM_THREADS=2 .venv/bin/python benchmarks/bench_nearshore.py [--quick]

Each case runs in a fresh subprocess with NUMBA_NUM_THREADS set, compiles (excluded from the
timing), then times ``steps`` steps.  Reports particle-steps/s (all particles, walls
included, and fluid only), bytes per particle (particle arrays + solver work arrays + search
grid + neighbour list, at the in-use count), steps and wall time per simulated second, and
the flop count per particle-step (``flop_count``) against the 2-core peak (``peak_flops``).
The 2D case is the issue's peer case: column 1 m x 2 m in a 4 m tank, dx = 0.02 m.
"3d" runs with EISPHParams.neighbour_list=False (every pass searches the cells), "3d+list" with
the default (the list on: the density pass's list, read by the later passes and by the next
step's predictor, and the walls' sums over walls kept while the walls stay).
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import numpy as np
from numba import njit

from nearshore.neighbours import cell_row, cell_rows

CASES = {
    "2d": dict(dim=2, spacing=0.02, domain=([0, 0], [4.0, 2.5]), fluid=([0, 0], [1.0, 2.0])),
    "3d": dict(dim=3, spacing=0.04, domain=([0, 0, 0], [3.22, 1.0, 1.0]),
               fluid=([1.992, 0, 0], [3.22, 1.0, 0.55]), params={"neighbour_list": False}),
}
# the 3D case again with the neighbour list on (the default)
CASES["3d+list"] = dict(CASES["3d"], params={})


def make_solver(name):
    """(particles, EISPH solver) of case ``name`` at t = 0 (the benchmarks' one set-up)."""
    from nearshore.eisph import EISPH, EISPHParams
    from nearshore.setup import build_particles
    c = CASES[name]
    P = build_particles(c["dim"], c["spacing"], *c["domain"],
                        fluid=[{"min": c["fluid"][0], "max": c["fluid"][1]}], hydrostatic=False)
    return P, EISPH(P, EISPHParams(c["dim"], c["spacing"], **c.get("params", {})))


def run_case(name, steps):
    from nearshore.particles import FLUID
    P, s = make_solver(name)
    s.step()                       # compile (cached) and warm
    t_sim0 = s.time
    t0 = time.perf_counter()
    for _ in range(steps):
        s.step()
    wall = time.perf_counter() - t0
    sim = s.time - t_sim0
    n = P.n
    nf = int((P.kind[:n] == FLUID).sum())
    per_particle = s.bytes_per_particle()
    fl = flop_count(s)
    return {"case": name, "threads": int(os.environ.get("NUMBA_NUM_THREADS", "0")),
            "n": n, "n_fluid": nf, "steps": steps, "wall_s": wall,
            "particle_steps_per_s": n * steps / wall, "fluid_steps_per_s": nf * steps / wall,
            "bytes_per_particle": per_particle, "mean_dt": sim / steps,
            "steps_per_sim_s": steps / sim, "wall_per_sim_s": wall / sim,
            "flops_per_particle_step": fl["per_particle_step"], "flops_by_kernel": fl["by_kernel"],
            "neighbours_fluid": fl["neighbours_fluid"], "list_refilled": s.nlist.refilled,
            "gflops": fl["per_step"] * steps / wall / 1e9}


# ---------------------------------------------------------------------------------------
# flop count.  Per neighbour pair of each kernel (Wendland C2; add/sub/mul/div/sqrt = 1 flop,
# an FMA = 2; loop-invariant products hoisted), d = dim:
#   pair geometry  r_ij (d), r^2 (2d - 1), sqrt, q = r/h       3d + 1
#   (dW/dr)/r = -5 sigma/h^2 (1 - q/2)^3                        5      W (Wendland)  8
#   predict   geometry + F + V_j + A_ij (3 mul, add, div) + Morris d (sub + FMA)  6d + 12
#   density   geometry + W + m_j W                                                3d + 11
#   wall      geometry + g.r (2d-1) + dt + u*.n (3d-1) + n.r (2d-1) + W + sums   12d + 14
#   sweep     geometry + F + V_j F + A_ij (2 mul, add, div) + sums + div u* (3d+1) 6d + 16
#   correct   geometry + F + V_j F + p_j - p_i + gamma and grad p (2 x 2d)       7d + 10
#   sps       geometry + F + V_j F + d sub + d^2 FMA (optional)                   2d^2 + 4d + 8
#   rejected search candidate (distance test only: predict and density, and without the
#   neighbour list also wall, sweep and correct)                                  3d - 1
# Per-particle work outside the pair loops (~50-100 flops a kernel) is left out: < 1%.
# ---------------------------------------------------------------------------------------
def pair_flops(dim):
    d = dim
    return {"predict": 6 * d + 12, "density": 3 * d + 11, "wall_extrapolate": 12 * d + 14,
            "pressure_sweep": 6 * d + 16, "correct": 7 * d + 10, "sps": 2 * d * d + 4 * d + 8,
            "candidate": 3 * d - 1}


@njit(cache=True)
def _pair_counts(x, kind, n, dim, lo, inv_cs, nc, nr, cs, srt, r2max, cand, candf, nb, nbf):
    """Per particle i: search candidates (cells within nr), the non-wall ones, neighbours
    j != i within the support, and of them the non-wall ones."""
    for i in range(n):
        rows = cell_rows(x, i, dim, lo, inv_cs, nc, nr)
        a = b = f = af = 0
        for rz in range(rows[5]):
            for ry in range(rows[3]):
                k_lo, k_hi = cell_row(rz, ry, rows, cs, nc)
                for k in range(k_lo, k_hi):
                    j = srt[k]
                    a += 1
                    if kind[j] != 1:
                        af += 1
                    if j == i:
                        continue
                    r2 = 0.0
                    for d in range(dim):
                        t = x[i, d] - x[j, d]
                        r2 += t * t
                    if r2 < r2max:
                        b += 1
                        if kind[j] != 1:
                            f += 1
        cand[i], candf[i], nb[i], nbf[i] = a, af, b, f


def flop_count(solver) -> dict:
    """Flops of one step of ``solver`` at its current state (pair counts at r*, from the
    grid the last step built), per kernel and per particle-step: see ``pair_flops``."""
    from nearshore.particles import FLUID, WALL
    P, g, dim = solver.p, solver.grid, solver.prm.dim
    n = P.n
    cand, candf, nb, nbf = (np.zeros(n, dtype=np.int64) for _ in range(4))
    _pair_counts(solver.xs, P.kind, n, dim, g.lo, g.inv_cs, g.nc, solver.reach, g.cell_start,
                 g.sorted_idx, (2.0 * solver.h) ** 2, cand, candf, nb, nbf)
    kind = P.kind[:n]
    fl, wl = kind == FLUID, kind == WALL
    pf = pair_flops(dim)
    rej = cand - nb - 1             # rejected candidates (self excluded)
    by = {"predict": pf["predict"] * nb[fl].sum() + pf["candidate"] * rej[fl].sum(),
          "density": pf["density"] * (nb + 1).sum() + pf["candidate"] * rej.sum(),
          "wall_extrapolate x2": 2 * pf["wall_extrapolate"] * nbf[wl].sum(),
          "pressure_sweep": pf["pressure_sweep"] * nb[fl].sum(),
          "correct": pf["correct"] * nb[fl].sum()}
    if not solver.prm.use_neighbour_list:
        # the wall, sweep and corrector passes search too (a wall tests only fluid j)
        c = pf["candidate"]
        by["wall_extrapolate x2"] += 2 * c * (candf[wl] - nbf[wl]).sum()
        by["pressure_sweep"] += c * rej[fl].sum()
        by["correct"] += c * rej[fl].sum()
    if solver.prm.sps:
        by["sps"] = pf["sps"] * nb[fl].sum() + pf["candidate"] * rej[fl].sum()
    total = float(sum(by.values()))
    return {"per_step": total, "per_particle_step": total / n,
            "by_kernel": {k: float(v) / n for k, v in by.items()},
            "neighbours_fluid": float(nb[fl].mean()) if fl.any() else 0.0,
            "candidates_fluid": float(cand[fl].mean()) if fl.any() else 0.0}


def peak_flops(cores=2):
    """(peak with the widest FMA, scalar-FMA peak) in flop/s: cores x clock x FMA units (2
    assumed) x 2 flops x lanes (8 doubles for AVX-512, 4 for AVX2), from /proc/cpuinfo."""
    mhz, flags = 0.0, ""
    with open("/proc/cpuinfo") as f:
        for line in f:
            if line.startswith("cpu MHz") and not mhz:
                mhz = float(line.split(":")[1])
            elif line.startswith("flags") and not flags:
                flags = line
    lanes = 8 if "avx512f" in flags else 4 if "avx2" in flags else 2
    per_cycle = 2 * 2                          # two FMA units, 2 flops each
    hz = mhz * 1e6
    return cores * hz * per_cycle * lanes, cores * hz * per_cycle, mhz, lanes


def print_flops(rows):
    """The flop table: per particle-step by kernel, and the achieved rate against the peak."""
    peak, peak_scalar, mhz, lanes = peak_flops(2)
    print(f"flops per particle-step (Wendland C2, pair counts at the last step; "
          f"peak of 2 cores at {mhz:.0f} MHz: {peak / 1e9:.0f} GFLOP/s with {lanes}-wide FMA, "
          f"{peak_scalar / 1e9:.1f} scalar FMA)")
    for name in CASES:
        one = [r for r in rows if r["case"] == name and r["threads"] == 1]
        two = [r for r in rows if r["case"] == name and r["threads"] == 2]
        if not one:
            continue
        r = one[0]
        parts = ", ".join(f"{k} {v:.0f}" for k, v in r["flops_by_kernel"].items())
        print(f"{name}: {r['flops_per_particle_step']:.0f} flops/particle-step "
              f"({r['neighbours_fluid']:.1f} neighbours per fluid particle): {parts}")
        for q in one + two:
            print(f"{name} {q['threads']} thr: {q['gflops']:.2f} GFLOP/s = "
                  f"{100 * q['gflops'] * 1e9 / peak:.1f}% of the 2-core peak, "
                  f"{100 * q['gflops'] * 1e9 / peak_scalar:.0f}% of its scalar-FMA peak")


def main():
    if len(sys.argv) > 2 and sys.argv[1] == "--case":
        print(json.dumps(run_case(sys.argv[2], int(sys.argv[3]))))
        return
    quick = "--quick" in sys.argv
    rows = []
    for name, steps in (("2d", 60 if quick else 300), ("3d", 10 if quick else 40),
                        ("3d+list", 10 if quick else 40)):
        for threads in (1, 2):
            env = dict(os.environ, NUMBA_NUM_THREADS=str(threads))
            out = subprocess.run([sys.executable, __file__, "--case", name, str(steps)], env=env,
                                 capture_output=True, text=True, check=True)
            rows.append(json.loads(out.stdout.strip().splitlines()[-1]))
    print(f"{'case':7} {'thr':>3} {'N':>7} {'Nfluid':>7} {'p-steps/s':>10} {'fluid/s':>10} "
          f"{'B/part':>7} {'steps/sim-s':>11} {'wall/sim-s':>10}")
    for r in rows:
        print(f"{r['case']:7} {r['threads']:3d} {r['n']:7d} {r['n_fluid']:7d} "
              f"{r['particle_steps_per_s']:10.3g} {r['fluid_steps_per_s']:10.3g} "
              f"{r['bytes_per_particle']:7.0f} {r['steps_per_sim_s']:11.0f} {r['wall_per_sim_s']:10.1f}")
    for name in CASES:
        one = [r for r in rows if r["case"] == name and r["threads"] == 1][0]
        two = [r for r in rows if r["case"] == name and r["threads"] == 2][0]
        print(f"{name}: speed-up 1 -> 2 threads = "
              f"{two['particle_steps_per_s'] / one['particle_steps_per_s']:.2f}x")
    print_flops(rows)


if __name__ == "__main__":
    main()
