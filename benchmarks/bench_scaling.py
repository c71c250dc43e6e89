"""Slice-grid scaling: strong scaling 1 -> 2 ranks, and time per step against a growing count.

    .venv/bin/python benchmarks/bench_scaling.py [--quick] [--out DIR] [--strong-only | --inflow-only]
    .venv/bin/python benchmarks/bench_scaling.py --front [--still] [--modes time:cpu,time:model] [--out DIR]

1. Strong scaling on a 3D dam break (column a x 2a x 2a in a 4a x 2a x 3a tank, a / dx = 30:
   about 240 k particles, walls included): the same steps on 1 and on 2 ranks
   (decomposition (2, 1), time balancing every steps/6 steps), NUMBA_NUM_THREADS=1 per
   rank; parallel efficiency E = T1 / (2 T2) from the median wall time per step over the
   second half of the steps (after the balancer's first rounds). Also the work efficiency
   from CPU time per step without the halo's collectives (slowest rank), which an
   oversubscribed machine distorts less than wall time.
2. The seed's figure: time per step against the total particle count while inflow makes
   the count grow linearly. Inflow is emulated at the west face: a lattice plane of fluid
   particles moving at u_in enters whenever the last plane has moved one spacing (constant
   rate u_in / dx planes per second); each rank adds the particles of the plane it owns
   (the ghosts are dropped first and the halo rebuilds). Run on 2 and 4 ranks (4 share
   the machine's 2 cores) with ``balance="time"`` and ``balance="off"``; the plot goes to DIR/scaling_inflow.png and the
   numbers to DIR/scaling.json.

3. ``--front [--still] [--dim 3 --ratio 10 --steps 300 --every 20 --ranks 2 --modes M,...]``:
   the balancer on a moving front. The dam break (column a x 2a x 2a at the west wall of a
   4a x 2a x 3a tank) on 2 ranks, once per mode ``BALANCE:CLOCK[:DAMPING[:LEAD]][:PLACEMENT]`` (default
   off:cpu, count:cpu, time:wall, time:cpu, time:model); per balancing round it prints the
   imbalance max(T)/mean(T) - 1 of the step kernels' CPU time, their wall time, the work
   (per-particle costs fitted to all rounds' CPU times, :func:`nearshore.balance_round.fit_step_costs`)
   and the particle count. ``--still`` puts a layer at rest over the whole floor instead:
   every cut is balanced, so what the clocks show there is their noise floor. Numbers go to
   DIR/balance_front.json.

Each run is a fresh ``mpiexec`` of this file in worker mode, which prints one JSON line.
The machine may be shared: times are what this run saw, not a clean-room figure.
"""
from __future__ import annotations

import json
import os
import pathlib
import subprocess
import sys
import time

import numpy as np

HERE = pathlib.Path(__file__).resolve()
WARMUP = 3       # steps left out of the timings (numba compiles what is not cached)


def _dam_break_3d(ratio):
    from nearshore.setup import build_particles
    a = 0.1
    dx = a / ratio
    P = build_particles(3, dx, [0, 0, 0], [4 * a, 2 * a, 3 * a],
                        fluid=[{"min": [0, 0, 0], "max": [a, 2 * a, 2 * a]}])
    return P, dx


def worker_strong(ratio, steps):
    from nearshore import mpi
    from nearshore.eisph import EISPHParams
    from nearshore.model import run_nearshore
    c = mpi.comm()
    P, dx = _dam_break_3d(ratio)
    n = P.n
    cpu = []
    last = {"cpu": time.process_time(), "sync": 0.0}

    def clock(t, parts, solver):
        # CPU time of the step without the halo's collectives (where MPICH polls): the work a
        # rank does, which oversubscribing the cores does not inflate as much as wall time
        now = time.process_time()
        sync = solver.halo.sync_cpu if solver.halo is not None else 0.0
        cpu.append((now - last["cpu"]) - (sync - last["sync"]))
        last["cpu"], last["sync"] = now, sync

    with mpi.abort_on_error(c):
        t0 = time.perf_counter()
        last["cpu"] = time.process_time()
        res = run_nearshore(P, EISPHParams(dim=3, spacing=dx), 1e3, max_steps=steps, progress=False,
                            comm=c, decomposition=(c.size, 1), balance="time",
                            balance_every=max(1, steps // 6), on_step=[clock])
        wall = time.perf_counter() - t0
    # measured over the second half: the time balancer has had its rounds by then (the
    # count split of the initial grid gives one rank the column and the other mostly walls)
    cpu = np.asarray(cpu[steps // 2:])
    cpu_step = float(np.median(cpu))
    if c.size > 1:
        cpu_step = mpi.allreduce_max(cpu_step, c)
    tps = np.asarray(res.time_per_step)
    out = {"ranks": c.size, "n": n, "steps": res.steps, "wall_s": wall, "imbalance": list(res.imbalance),
           "median_step_s": float(np.median(tps[steps // 2:])),
           "time_per_step": tps.tolist(), "median_cpu_step_s": cpu_step}
    if c.size > 1:
        # compute per step without the time in the halo's collectives, slowest rank: what the
        # step would take with the ranks on cores of their own and free communication
        load = np.asarray(res.load_per_step)
        out["median_compute_s"] = mpi.allreduce_max(float(np.median(load[steps // 2:])), c)
        out["ghosts"] = int(mpi.allreduce_sum(float(res.halo.n_ghost), c))
        out["rebuilds"] = res.halo.rebuilds
    if c.rank == 0:
        print("RESULT " + json.dumps(out), flush=True)


class Inflow:
    """Adds a lattice plane of fluid at x = x_in moving at u_in whenever the last one has moved dx."""

    def __init__(self, comm, grid, dx, y_max, depth, u_in, x_in):
        ny, nz = int(round(y_max / dx)), int(round(depth / dx))
        yy, zz = np.meshgrid((np.arange(ny) + 0.5) * dx, (np.arange(nz) + 0.5) * dx, indexing="ij")
        self.plane = np.c_[np.full(yy.size, x_in), yy.ravel(), zz.ravel()]
        self.comm, self.grid, self.dx, self.u = comm, grid, dx, u_in
        self.travel = 0.0
        self.added = 0

    def __call__(self, t, P, solver):
        self.travel += self.u * solver.last_dt
        if self.travel < self.dx:
            return
        self.travel -= self.dx
        pts = self.plane
        if self.comm.size > 1:
            pts = pts[self.grid.owner(pts) == self.comm.rank]
            P.drop_ghosts()        # the halo rebuilds before the next step
        # ids: the run loop renumbers what a step made so they are unique over the ranks
        if pts.shape[0]:
            P.add(pts, velocity=np.array([self.u, 0.0, 0.0]), kind=0, mass=P.rho0 * self.dx ** 3)
        self.added += pts.shape[0]


def worker_inflow(ratio, steps, balance):
    from nearshore import mpi
    from nearshore import distributed as dist
    from nearshore.eisph import EISPHParams
    from nearshore.setup import build_particles
    c = mpi.comm()
    a = 0.1
    dx = a / ratio
    L, W, H, depth = 8 * a, 2 * a, 2 * a, 1.0 * a
    P = build_particles(3, dx, [0, 0, 0], [L, W, H], fluid=[{"min": [a, 0, 0], "max": [L, W, 0.3 * a]}])
    prm = EISPHParams(dim=3, spacing=dx, dt_max=2e-3)
    inflow = {}

    def cb(t, parts, solver):
        if "f" not in inflow:
            inflow["f"] = Inflow(c, solver.halo.grid if solver.halo else None, dx, W, depth, 1.0, 0.5 * dx)
        inflow["f"](t, parts, solver)

    from nearshore.model import run_nearshore
    with mpi.abort_on_error(c):
        res = run_nearshore(P, prm, 1e3, max_steps=steps, progress=False, comm=c,
                            decomposition=(c.size, 1), balance=balance, balance_every=20, on_step=[cb])
        g = dist.global_counts(c, res.particles) if c.size > 1 else {"n": res.particles.n}
    out = {"ranks": c.size, "balance": balance, "steps": res.steps, "n_end": g["n"],
           "time_per_step": np.asarray(res.time_per_step).tolist(),
           "particles": np.asarray(res.particles_per_step).tolist(), "imbalance": list(res.imbalance)}
    if c.size > 1:
        # what the balancer was given (the model clock's T_r) beside the measured CPU time
        out["imbalance_model"] = [float(np.max(m) / np.mean(m) - 1) for m in np.asarray(res.round_model)]
        out["round_cpu"] = np.asarray(res.round_cpu).tolist()
        out["round_model"] = np.asarray(res.round_model).tolist()
    if c.rank == 0:
        print("RESULT " + json.dumps(out), flush=True)


def worker_front(dim, ratio, steps, balance, clock, every, damping=0.0, lead=0.0, placement="map"):
    """The dam break (column a x 2a [x 2a] at the west wall of a 4a x 3a [x 2a] tank) on the
    ranks: per balancing round every rank's kernel time by both clocks and its count."""
    from nearshore import mpi
    from nearshore import balance as bal
    from nearshore.eisph import EISPHParams
    from nearshore.model import run_nearshore
    from nearshore.setup import build_particles
    c = mpi.comm()
    a = 0.1
    dx = a / ratio
    if dim == 2:
        P = build_particles(2, dx, [0, 0], [4 * a, 3 * a], fluid=[{"min": [0, 0], "max": [a, 2 * a]}])
    elif STILL:
        # the noise floor: a layer at rest over the whole floor, every cut gives the same load
        P = build_particles(3, dx, [0, 0, 0], [4 * a, 2 * a, 3 * a],
                            fluid=[{"min": [0, 0, 0], "max": [4 * a, 2 * a, 0.5 * a]}])
    else:
        P = build_particles(3, dx, [0, 0, 0], [4 * a, 2 * a, 3 * a],
                            fluid=[{"min": [0, 0, 0], "max": [a, 2 * a, 2 * a]}])
    n = P.n
    opts = {}
    if balance == "time" and damping > 0:
        opts["damping"] = damping
    if balance == "time" and lead > 0:
        opts["lead"] = lead
    if balance == "time" and placement != "map":
        opts["placement"] = placement
    with mpi.abort_on_error(c):
        res = run_nearshore(P, EISPHParams(dim=dim, spacing=dx), 1e3, max_steps=steps, progress=False,
                            comm=c, decomposition=(c.size, 1), balance=balance, balance_every=every,
                            balance_clock=clock, balancer_options=opts)
    imb = lambda rows: [bal.imbalance(r) for r in rows]
    from nearshore.balance_round import fit_step_costs
    # the work imbalance: per-piece times from per-particle costs (fluid, wall, ghost) fitted
    # to every round's measured CPU times of this run, noise-free where the clocks are not
    feats = np.asarray(res.round_feats)
    costs = fit_step_costs(feats, res.round_cpu)
    model = feats @ costs
    out = {"ranks": c.size, "n": n, "dim": dim, "balance": balance, "clock": clock, "every": every,
           "options": opts,
           "time": res.time, "imbalance_cpu": imb(res.round_cpu), "imbalance_work": imb(model),
           "costs_fluid_wall_ghost": costs.tolist(), "fit_rel_rms": _ratio_misfit(model, res.round_cpu),
           "imbalance_wall": imb(res.round_wall), "imbalance_count": imb(res.round_counts),
           "round_times": res.round_times.tolist(), "round_counts": res.round_counts.tolist(),
           "round_cpu": res.round_cpu.tolist(), "round_feats": res.round_feats.tolist(),
           "median_step_s": float(np.median(np.asarray(res.time_per_step)[steps // 2:]))}
    if c.rank == 0:
        print("RESULT " + json.dumps(out), flush=True)


def _ratio_misfit(model, measured):
    """rms of (T_model,r / mean T_model) / (T_r / mean T) - 1 over ranks and rounds: how well
    the cost model gives each round's split (the machine's drift between rounds left out)."""
    m, t = np.asarray(model, float), np.asarray(measured, float)
    rel = (m / m.mean(axis=1, keepdims=True)) / (t / t.mean(axis=1, keepdims=True)) - 1
    return float(np.sqrt(np.mean(rel ** 2)))


def _front(argv):
    """Moving-front balancing: the imbalance history of a real dam break with each option."""
    dim = int(argv[argv.index("--dim") + 1]) if "--dim" in argv else 3
    ratio = int(argv[argv.index("--ratio") + 1]) if "--ratio" in argv else 12
    steps = int(argv[argv.index("--steps") + 1]) if "--steps" in argv else 400
    ranks = int(argv[argv.index("--ranks") + 1]) if "--ranks" in argv else 2
    every = int(argv[argv.index("--every") + 1]) if "--every" in argv else 20
    damping = float(argv[argv.index("--damping") + 1]) if "--damping" in argv else 0.0
    runs = []
    # BALANCE:CLOCK[:DAMPING[:LEAD]][:PLACEMENT] (PLACEMENT: map or secant, model clock)
    modes = argv[argv.index("--modes") + 1].split(",") if "--modes" in argv else \
        ["off:cpu", "count:cpu", "time:wall", "time:cpu", "time:model"]
    for mode in modes:
        parts = mode.split(":")
        placement = parts.pop() if parts[-1] in ("map", "secant") else "map"
        parts += [str(damping), "0"][len(parts) - 2:]
        balance, clock = parts[0], parts[1]
        d_, lead = float(parts[2] or damping), float(parts[3] or 0.0)
        r = _launch(ranks, "--worker-front", dim, ratio, steps, balance, clock, every, d_, lead,
                    placement)
        runs.append(r)
        warm = len(r["imbalance_cpu"]) // 4
        tail = lambda v: (float(np.mean(v[warm:])), float(np.max(v[warm:]))) if v else (np.nan, np.nan)
        print(f"{dim}D dam break n = {r['n']}, {ranks} ranks, balance={balance} on the {clock} clock "
              f"{r['options'] or ''}, "
              f"t_end = {r['time']:.3f} s, median {1e3 * r['median_step_s']:.1f} ms/step", flush=True)
        print(f"  per-particle costs fitted to the measured CPU times (fluid, wall, ghost): "
              + ", ".join(f"{1e6 * c:.2f}" for c in r["costs_fluid_wall_ghost"])
              + f" us/step; rms misfit of the per-rank split {100 * r['fit_rel_rms']:.1f} %", flush=True)
        for key in ("imbalance_cpu", "imbalance_wall", "imbalance_work", "imbalance_count"):
            m, x = tail(r[key])
            print(f"  {key:16s} after round {warm}: mean {100 * m:5.1f} %, max {100 * x:5.1f} %  | "
                  + " ".join(f"{100 * v:.0f}" for v in r[key]), flush=True)
    return runs


STILL = os.environ.get("SOJO_BENCH_STILL") == "1"


def _launch(ranks, *args, timeout=1800):
    env = dict(os.environ, NUMBA_NUM_THREADS="1", OMP_NUM_THREADS="1")
    mpiexec = str(pathlib.Path(sys.executable).parent / "mpiexec")
    cmd = [mpiexec, "-n", str(ranks), sys.executable, str(HERE)] + [str(a) for a in args]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env)
    lines = [ln for ln in p.stdout.splitlines() if ln.startswith("RESULT ")]
    if p.returncode != 0 or not lines:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{p.stdout[-2000:]}\n{p.stderr[-4000:]}")
    return json.loads(lines[0][7:])


def _plot(runs, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(10, 4))
    for r in runs:
        # the first steps compile whatever numba kernels are not cached yet: left out
        n = np.asarray(r["particles"], float)[WARMUP:]
        t = np.asarray(r["time_per_step"], float)[WARMUP:]
        k = max(1, len(t) // 40)             # block means: the per-step times are noisy
        m = len(t) // k * k
        ax.plot(n[:m].reshape(-1, k).mean(1), 1e3 * t[:m].reshape(-1, k).mean(1), "o-", ms=3,
                label=f"{r['ranks']} ranks, balance={r['balance']}")
        bx.plot(np.arange(1, len(r["imbalance"]) + 1), r["imbalance"], "o-", ms=3,
                label=f"{r['ranks']} ranks, balance={r['balance']}")
    bx.set_xlabel("balancing round (every 20 steps)")
    bx.set_ylabel("imbalance max(T)/mean(T) - 1")
    bx.grid(True, alpha=0.3)
    bx.legend()
    ax.set_xlabel("total particles")
    ax.set_ylabel("wall time per step (ms)")
    ax.set_title("EISPH on the slice grid, inflow at the west face\n(4 ranks share 2 cores)",
                 fontsize=10)
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main():
    argv = sys.argv[1:]
    if argv and argv[0] == "--worker-strong":
        return worker_strong(int(argv[1]), int(argv[2]))
    if argv and argv[0] == "--worker-front":
        return worker_front(int(argv[1]), int(argv[2]), int(argv[3]), argv[4], argv[5], int(argv[6]),
                            float(argv[7]), float(argv[8]), argv[9] if len(argv) > 9 else "map")
    if "--still" in argv:       # the same rounds on a layer at rest: the clocks' noise floor
        os.environ["SOJO_BENCH_STILL"] = "1"
    if "--front" in argv:
        runs = _front(argv)
        out = pathlib.Path(argv[argv.index("--out") + 1]) if "--out" in argv else pathlib.Path("bench_out")
        out.mkdir(parents=True, exist_ok=True)
        (out / "balance_front.json").write_text(json.dumps(runs, indent=1))
        return
    if argv and argv[0] == "--worker-inflow":
        return worker_inflow(int(argv[1]), int(argv[2]), argv[3])
    quick = "--quick" in argv
    out = pathlib.Path(argv[argv.index("--out") + 1]) if "--out" in argv else pathlib.Path("bench_out")
    out.mkdir(parents=True, exist_ok=True)
    ratio, steps = (30, 12) if quick else (30, 24)
    if "--inflow-only" in argv:
        strong = None
    else:
        strong = _strong(ratio, steps)
    if "--strong-only" in argv:
        (out / "scaling_strong.json").write_text(json.dumps(strong, indent=1))
        return
    _inflow(quick, out, strong)


def _strong(ratio, steps):
    r1 = _launch(1, "--worker-strong", ratio, steps)
    r2 = _launch(2, "--worker-strong", ratio, steps)
    eff = r1["median_step_s"] / (2 * r2["median_step_s"])
    strong = {"n": r1["n"], "steps": steps, "T1_s": r1["median_step_s"], "T2_s": r2["median_step_s"],
              "efficiency": eff, "T2_compute_s": r2.get("median_compute_s"),
              "compute_efficiency": r1["median_step_s"] / (2 * r2["median_compute_s"]),
              "cpu1_s": r1["median_cpu_step_s"], "cpu2_s": r2["median_cpu_step_s"],
              "cpu_efficiency": r1["median_cpu_step_s"] / (2 * r2["median_cpu_step_s"]),
              "load_average": os.getloadavg()[0], "ghosts_2ranks": r2.get("ghosts"), "rebuilds_2ranks": r2.get("rebuilds")}
    print(f"strong scaling, 3D dam break n = {r1['n']}: T1 = {r1['median_step_s']:.3f} s/step, "
          f"T2 = {r2['median_step_s']:.3f} s/step, efficiency T1/(2 T2) = {eff:.2f}; slowest rank's "
          f"compute (no halo time) {r2['median_compute_s']:.3f} s/step -> {strong['compute_efficiency']:.2f}; "
          f"load average {strong['load_average']:.1f} on {os.cpu_count()} cores; CPU time per step "
          f"(no halo) 1 rank {strong['cpu1_s']:.3f} s, slowest of 2 {strong['cpu2_s']:.3f} s -> work "
          f"efficiency {strong['cpu_efficiency']:.2f}", flush=True)
    return strong


def _inflow(quick, out, strong):
    iratio, isteps = (10, 300) if quick else (12, 600)
    # 4 ranks share this machine's 2 cores: their times show the balance, not a speed-up
    runs = [_launch(k, "--worker-inflow", iratio, isteps, b) for k in (2, 4) for b in ("time", "off")]
    for r in runs:
        t = np.asarray(r["time_per_step"])[WARMUP:]
        n = np.asarray(r["particles"])[WARMUP:]
        print(f"inflow, {r['ranks']} ranks, balance={r['balance']}: n {n[0]} -> {n[-1]}, time/step "
              f"{1e3 * t[:20].mean():.1f} -> {1e3 * t[-20:].mean():.1f} ms, imbalance last "
              f"{r['imbalance'][-3:] if r['imbalance'] else []}", flush=True)
        print("  imbalance per round (measured CPU) " + " ".join(f"{100 * v:.0f}" for v in r["imbalance"]))
        if r.get("imbalance_model"):
            print("  imbalance per round (modelled)     " + " ".join(f"{100 * v:.0f}" for v in r["imbalance_model"]))
    _plot(runs, out / "scaling_inflow.png")
    (out / "scaling.json").write_text(json.dumps({"strong": strong, "inflow": runs}, indent=1))
    print(f"wrote {out / 'scaling_inflow.png'} and {out / 'scaling.json'}")


if __name__ == "__main__":
    main()
