"""The seed's full-scale case sized, set up piece by piece and balanced (issue 16, "a scene at
the seed's size"): benchmarks/seed_site.toml, 537 m x 326 m at 0.30 m particles, against the
seed's 53 M particles (28.5 M water + 23.7 M wall), ~100 M with inflow, on 100 domains.

    python benchmarks/seed_site.py [--dir DIR] [--ranks 100] [--pieces 0,33,66,99] [--jobs 2]
                                   [--frame-spacing 1.2] [--no-offshore] [--no-front] [--front-only]
    python benchmarks/seed_site.py --dem-only DIR     # DIR/seed_site.nc + DIR/seed_site.toml only

DIR (default a new temporary folder) receives the site DEM (seed_site.nc, written on first
use by :func:`write_dem`: cases/scenes/plant_dems.py's bed), a copy of seed_site.toml that
reads it, the offshore stage's boundary.nc and the column counts; `sojo plan DIR/seed_site.toml`
then plans the scene. 9-11 minutes measured on the 2-core machine while another study ran
on it (load 3-6; 529 and 663 s); pass 1 of the 0.30 m lattice over all 100 slabs is most of
it (one slab: 2.3 s on a quiet core, 4-14 s there). It prints, in order:

A. The planner (cases.planner.make_plan / nearshore_estimate): particles at the start,
   fluid and wall, memory, ranks for an hour, against the seed; and an ESTIMATE of the
   particles with inflow: the start's particles plus the volume the offshore stage's series
   carries shoreward through the coupling line over the SPH window (coupling.handover.
   volume_through, "in" and "net", over the line's 326 m) divided by dx^3. An estimate: it
   keeps every particle that came in ("in") or nets out what the series carries back
   ("net"); the SPH site reflects part of the wave, which the series does not see (the
   plant's run let in 23 % less than crossed the line, README). --no-offshore skips it.
B. cases.scaling.rank_plan(scene, RANKS): the planned particles (owned, ghosts) and peak
   RSS per rank: largest, mean, rank 0 (built coarser and scaled back, count-weighted grid).
C. The real set-up of pieces of the RANKS (nearshore.setup.build_particles_on_ranks, through
   cases.stage_nearshore.particle_setup as `mpiexec -n 100 sojo run` calls it), here:
   1. pass 1 (column counts) of EVERY slab, each in its own stand-in rank: the 0.30 m
      lattice's exact fluid and wall counts, per-slab time and the pass's peak RSS (the
      slabs run in --jobs worker processes, one slab at a time: a worker's peak is its
      largest slab's);
   2. from those counts the first slice grid (the function's own arithmetic, repeated here)
      gives every rank's exact particle count and sleeve;
   3. the chosen pieces (default: rank 0, the last rank, and the largest and the smallest
      piece by capacity, owned + sleeve: they bracket every rank's arrays), each in a
      fresh process with a stand-in communicator of size RANKS (:class:`PieceComm`): the
      rank's own pass 1, the grid, its own slab's particles with their ids (pass 3, real),
      and what the other slabs would send it, which the stand-in CANNOT make without
      building their slabs: it fills the receive buffers with zeros of the exact count,
      dtype and size (so the arrays, and the memory they take, are the rank's; their
      contents are not). Measured: peak RSS (VmHWM, see :func:`rss_mb`) and set-up time
      per piece, against the plan; then extrapolated to every rank: the peak interpolated
      in the rank's capacity (exact) between the measured pieces, with an upper bound (the
      largest measured lattice part plus the rank's own arrays), the time from each slab's
      measured pass 1. MPI's own buffers and the collectives' time are not in it; nor is
      the rest of the run's set-up (expanding walls, inflow buffer, loads recorder) or the
      first step.
D. The balancer on the scene's moving front, RANKS pieces, nearshore.balance_sim with the
   measured step costs (nearshore.distributed.PRIOR_STEP_COSTS: fluid 11.1, wall 0.62,
   ghost 5.07 us per particle-step, fitted on the 3D dam break; a free-surface particle at
   its support's fill; the message latency is CostModel's placeholder): the flooded site
   is built once at --frame-spacing (walls, and water up to +3 m, 1 m over the platform,
   inside the buildings too), and each round's frame is the still water (z < 0) plus that
   flood east of the front x_f, scaled back to 0.30 m as rank_plan scales (fluid x f^3,
   walls x f^2), each coarse particle's plan position spread over its cell. The front
   moves u dt_round per round: u = 2 sqrt(g 1 m) (Ritter's dry-bed front for the 1 m
   layer), dt_round = the scene's balance_every steps of the planner's dt. Rounds run in
   windows of 10 consecutive rounds from x_f = 90 (the wave enters at the line), 0 (the
   seawall), -89 (1/3 of the site), -150 (the platform's end) and -200 (the flood's
   limit, where the bed reaches +3 m). Per round: the modelled time imbalance
   max(T)/mean(T) - 1 of the pieces on that round's frame, with the bounds the balancer
   placed on the previous round's: "map" on the compute's cost map alone; "map+ghosts"
   with each particle's cost as a ghost within the halo beyond a cut (the run loop's
   cost map since issue 16's ghost item); "...+lead" places on the frame half a window
   ahead, as the run's map predicts its particles (map_lead = 0.5), so "map+ghosts+lead"
   is what the run loop does; "off" keeps the first grid (walls weighed as the run's first
   grid weighs them). The model is both the truth and the balancer's input here, so this
   measures the placement, the ghosts and its lag behind the front, not the clocks'
   noise. --front-only runs this section alone (a minute).

Every figure is labelled: planned (the planner's), measured (timed or counted here),
exact (counted on the scene's lattice), stand-in or estimated.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import pathlib
import resource
import subprocess
import sys
import tempfile
import time

HERE = pathlib.Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT))

SCENE_TOML = HERE / "seed_site.toml"
DEM_NAME = "seed_site.nc"
# the seed (the paper this project follows): particles at the start, with inflow, domains
SEED = {"water": 28.5e6, "wall": 23.7e6, "total": 53e6, "with_inflow": 100e6, "domains": 100,
        "nodes": 50}
FLOOD_LEVEL = 3.0          # m: the moving front's water surface, 1 m over the +2 m platform
WINDOW_FRONTS = (90.0, 0.0, -89.0, -150.0, -200.0)
WINDOW_ROUNDS = 10


# --------------------------------------------------------------------------- the scene
def write_dem(folder) -> pathlib.Path:
    """``folder/seed_site.nc``: cases/scenes/plant_dems.py's bed (seawall included) on 0.5 m
    in x over [-460, 100] (every knee of the bed lies on it, so the builder's linear
    interpolation is exact) and 20 m in y over [-200, 200] (the bed does not depend on y).
    Written once; an existing file is kept."""
    import numpy as np
    from cases.scenes.plant_dems import write
    folder = pathlib.Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / DEM_NAME
    if not path.exists():
        tmp = folder / (DEM_NAME + ".part")
        write(tmp, np.arange(-460.0, 100.001, 0.5), np.arange(-200.0, 200.001, 20.0), seawall=True)
        os.replace(tmp, path)
    return path


def scene_file(folder) -> pathlib.Path:
    """``folder/seed_site.toml``: benchmarks/seed_site.toml with its offshore DEM's path made
    absolute, beside ``folder/seed_site.nc`` (written if missing)."""
    folder = pathlib.Path(folder)
    write_dem(folder)
    text = SCENE_TOML.read_text()
    bathy = (ROOT / "cases" / "scenes" / "plant_bathymetry.nc").resolve()
    old = 'file = "../cases/scenes/plant_bathymetry.nc"'
    if old not in text:
        raise RuntimeError(f"{SCENE_TOML}: its bathymetry line changed; expected {old!r}")
    path = folder / SCENE_TOML.name
    text = text.replace(old, f'file = "{bathy}"')
    if not path.exists() or path.read_text() != text:     # workers read it concurrently
        tmp = folder / (SCENE_TOML.name + f".{os.getpid()}.part")
        tmp.write_text(text)
        os.replace(tmp, path)
    return path


def load(folder, sets=()):
    """The seed site's Scene (``--set KEY=VALUE`` overrides as `sojo` takes them)."""
    from cases.cli import _scene
    return _scene(str(scene_file(folder)), list(sets))


def rss_mb() -> float:
    """This process's peak resident set (MB): VmHWM of /proc/self/status, the high-water mark
    of its own address space. ``getrusage``'s ru_maxrss is the same figure for a process
    started from a small one, but a child exec'd from this (large) benchmark process starts
    with the parent's peak in it (Linux keeps the pre-exec address space's high-water mark
    in ru_maxrss), which would hide a piece's own peak; :func:`maxrss_mb` gives it too."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return maxrss_mb()


def maxrss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _m(v) -> str:
    return f"{v / 1e6:.2f} M"


def _row(cells, widths, text_last=False):
    last = len(cells) - 1
    return "  " + " | ".join(str(c).ljust(w) if i == 0 or (text_last and i == last)
                             else str(c).rjust(w) for i, (c, w) in enumerate(zip(cells, widths))
                             ).rstrip()


def _table(header, rows, text_last=False):
    widths = [max(len(str(r[i])) for r in [header] + rows) for i in range(len(header))]
    print(_row(header, widths, text_last))
    print("  " + "-+-".join("-" * w for w in widths))
    for r in rows:
        print(_row(r, widths, text_last))


# --------------------------------------------------------------------------- stand-in ranks
class _Pass1Done(Exception):
    pass


class CountsComm:
    """A stand-in rank of ``size`` that runs build_particles_on_ranks's pass 1 only: its
    ``Allreduce`` (the column counts' allreduce_sum) keeps this rank's share and stops."""

    def __init__(self, size, rank):
        self.size, self.rank = int(size), int(rank)
        self.share = None

    def Allreduce(self, send, recv, op=None):
        self.share = send
        raise _Pass1Done


class PieceComm:
    """A stand-in rank ``rank`` of ``size`` for build_particles_on_ranks (which calls, through
    nearshore.mpi.allreduce_sum and nearshore.exchange.migrate, Allreduce once, Alltoall
    once and Alltoallv once per field):

    - ``Allreduce``: the sum over all ranks is the column counts of every slab, made by
      pass 1 of every slab beforehand (``counts_path``, float64, C order); read straight
      into the receive buffer; this rank's own share must equal it on its slab.
    - ``Alltoall`` (migrate's counts): what every rank sends this one, from those counts and
      the first grid (``matrix[s, r]``, particles of slab s in rank r's piece); this rank's
      own send counts must equal its row.
    - ``Alltoallv``: the particles the other slabs send cannot be had without building
      their slabs: the receive buffer is filled with zeros (touched, so its memory counts).
    Records when each is called (seconds since ``t0``) and the peak RSS then."""

    def __init__(self, size, rank, counts_path, matrix, slab, t0):
        self.size, self.rank = int(size), int(rank)
        self.counts_path, self.matrix, self.slab, self.t0 = counts_path, matrix, slab, t0
        self.marks = {}
        self.checks = {}

    def Allreduce(self, send, recv, op=None):
        import numpy as np
        self.marks["pass1_s"], self.marks["pass1_rss"] = time.perf_counter() - self.t0, rss_mb()
        with open(self.counts_path, "rb") as f:
            n = f.readinto(memoryview(recv).cast("B"))
        if n != recv.nbytes:
            raise RuntimeError(f"{self.counts_path}: {n} bytes, the counts need {recv.nbytes}")
        a, b = self.slab
        self.checks["own_slab_counts_equal"] = bool(np.array_equal(send[:, a:b], recv[:, a:b]))

    def Alltoall(self, send, recv):
        import numpy as np
        self.marks["pass3_s"], self.marks["pass3_rss"] = time.perf_counter() - self.t0, rss_mb()
        row = self.matrix[self.rank].astype(np.int64).copy()
        row[self.rank] = 0
        self.checks["send_counts_equal"] = bool(np.array_equal(np.asarray(send), row))
        col = self.matrix[:, self.rank].astype(np.int64).copy()
        col[self.rank] = 0
        np.asarray(recv)[...] = col

    def Alltoallv(self, send, recv):
        buf = recv[0]
        if buf.size:
            buf[...] = 0


# --------------------------------------------------------------------------- workers
def worker_pass1(folder, ranks, layout, slabs, out, sets=()):
    """Pass 1 of the slabs ``slabs`` (each as stand-in rank s of ``ranks``), one at a time;
    writes their column counts (int32) and per-slab seconds and peak RSS to ``out`` (npz)."""
    import numpy as np
    from cases.stage_nearshore import particle_setup
    scene = load(folder, sets)
    base = rss_mb()
    parts, secs, peaks, lo = [], [], [], None
    from nearshore.setup import _split
    for s in slabs:
        c = CountsComm(ranks, s)
        t = time.perf_counter()
        try:
            particle_setup(scene, comm=c, decomposition=layout)
        except _Pass1Done:
            pass
        secs.append(time.perf_counter() - t)
        peaks.append(rss_mb())
        nxl = c.share.shape[1]
        a, b = _split(nxl, ranks, s)
        lo = a if lo is None else lo
        parts.append(np.rint(c.share[:, a:b]).astype(np.int32))
        c.share = None
    np.savez(out, counts=np.concatenate(parts, axis=1), start=lo, seconds=np.array(secs),
             peak_mb=np.array(peaks), base_mb=base, slabs=np.array(slabs))


def worker_piece(folder, ranks, layout, rank, sets=()):
    """One rank's set-up in this process; prints one RESULT json line."""
    import numpy as np
    import nearshore.distributed  # noqa: F401  the imports and kernels a rank has loaded
    import nearshore.eisph  # noqa: F401
    import nearshore.exchange  # noqa: F401
    from cases.stage_nearshore import particle_setup
    from nearshore.particles import WALL
    from nearshore.setup import _split
    folder = pathlib.Path(folder)
    scene = load(folder, sets)
    meta = np.load(folder / "grid.npz")
    nxl = int(meta["nxl"])
    base = rss_mb()
    t0 = time.perf_counter()
    c = PieceComm(ranks, rank, folder / "counts.bin", meta["matrix"], _split(nxl, ranks, rank), t0)
    P, _ = particle_setup(scene, comm=c, decomposition=layout)
    total = time.perf_counter() - t0
    peak = rss_mb()
    g = P.piece_grid
    n = P.n
    out = {"rank": rank, "base_mb": base, "peak_mb": peak, "ru_maxrss_mb": maxrss_mb(), "pass1_rss_mb": c.marks["pass1_rss"],
           "pass3_rss_mb": c.marks["pass3_rss"], "pass1_s": c.marks["pass1_s"],
           "pass3_s": c.marks["pass3_s"], "setup_s": total, "n": int(n),
           "walls": int(np.count_nonzero(P.kind[:n] == WALL)), "capacity": int(P.capacity),
           "grid_equal": bool(np.array_equal(g.x_bounds, meta["x_bounds"])
                              and np.array_equal(g.y_bounds, meta["y_bounds"])),
           **c.checks}
    print("RESULT " + json.dumps(out), flush=True)


def _run(args, timeout=900):
    env = dict(os.environ, NUMBA_NUM_THREADS="1", OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    return subprocess.Popen([sys.executable, str(pathlib.Path(__file__).resolve())]
                            + [str(a) for a in args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)


def _wait(p, what):
    out, err = p.communicate(timeout=1800)
    if p.returncode != 0:
        raise RuntimeError(f"{what} failed ({p.returncode}):\n{out[-2000:]}\n{err[-4000:]}")
    return out


# --------------------------------------------------------------------------- A. the planner
def section_planner(scene, folder, offshore=True):
    from cases import costs
    from cases.planner import make_plan
    plan = make_plan(scene)
    st = plan.nearshore.estimate
    near = scene.nearshore
    dp = near.spacing
    print(f"\nA. The planner (cases.planner.make_plan): {near.domain_max[0] - near.domain_min[0]:g} m "
          f"x {near.domain_max[1] - near.domain_min[1]:g} m x "
          f"{near.domain_max[2] - near.domain_min[2]:g} m at {dp:g} m (counted on the builder's "
          f"particles at {st.counted_at_spacing:.3g} m, scaled back)")
    rows = [["fluid at the start", _m(st.fluid_particles), _m(SEED["water"]), "planned"],
            ["wall", _m(st.wall_particles), _m(SEED["wall"]), "planned"],
            ["total at the start", _m(st.particles), _m(SEED["total"]), "planned"],
            ["memory, whole set", f"{st.memory_mb:,.0f} MB", "",
             f"planned ({st.memory_mb * 1e6 / st.particles:.0f} B a particle)"],
            ["ranks for an hour", st.ranks_for_1h, f"{SEED['domains']} domains / {SEED['nodes']} nodes",
             "planned"],
            ["memory per rank at ranks_for_1h", f"{st.memory_mb_per_rank:,.1f} MB", "", "planned"],
            ["SPH window, dt, steps", f"{st.window_s:.1f} s, {st.dt:.3g} s, {st.steps:,}", "",
             f"planned (start ~{st.estimated_start_s:.0f} s)"],
            ["stage wall time, one core", f"{st.estimated_wall_s:.3g} s", "", "planned"]]
    res = {"plan": st, "inflow": None}
    if offshore:
        inf = inflow_estimate(scene, folder)
        res["inflow"] = inf
        for part in ("in", "net"):
            n = st.particles + inf[part] / dp ** 3
            rows.append([f"total with inflow ({part})", _m(n), "~" + _m(SEED["with_inflow"]),
                         f"estimated: + {inf[part]:,.0f} m3 / dx^3"])
        # the planner's hour, with the window the offshore stage gave (its threshold time)
        steps = math.ceil((scene.duration - inf["start"]) / st.dt)
        wall = st.particles * steps / costs.NEARSHORE_PARTICLE_STEPS_PER_S[3]
        ranks = math.ceil(wall / (costs.RANK_TARGET_WALL_S * costs.NEARSHORE_PARALLEL_EFFICIENCY))
        rows.append(["ranks for an hour, measured start", ranks, "",
                     f"planned, window {scene.duration - inf['start']:.1f} s from the offshore "
                     "stage's threshold time (start particles)"])
    _table(["figure", "this scene", "the seed", "what it is"], rows, text_last=True)
    if offshore:
        inf = res["inflow"]
        ran = (f"ran in {inf['offshore_s']:.0f} s" if inf["ran"] else
               "was reused from the work folder's offshore/boundary.nc")
        print(f"  inflow: the offshore stage {ran}; the series at x = 90 "
              f"crosses the threshold at {inf['start']:.1f} s (the planner guessed "
              f"{st.estimated_start_s:.0f} s); over {inf['start']:.1f}-{inf['end']:.0f} s it "
              f"carries {inf['in']:,.0f} m3 shoreward and {inf['out']:,.0f} m3 back over the line's "
              f"{inf['width']:.0f} m ({inf['in'] / inf['width']:.0f} m3 per metre of coast in). "
              f"An estimate: the particles that come in and stay; the SPH site reflects part of "
              f"the wave at the seawall, which the series does not see.")
    return res


def inflow_estimate(scene, folder):
    """Volume the offshore series carries through the coupling line over the SPH window."""
    from cases.pipeline import run_scene
    from cases.handover_site import handover_site
    from coupling.boundary import BoundarySeries
    from coupling.handover import check_handover, volume_through
    out = pathlib.Path(folder) / "offshore"
    t = time.perf_counter()
    ran = not (out / "boundary.nc").exists()
    if ran:
        run_scene(scene.with_values(**{"scene.outputs": ["boundary"]}), out, progress=False,
                  force=True)
    secs = time.perf_counter() - t
    series = BoundarySeries.open(out / "boundary.nc")
    geo = check_handover(handover_site(scene), series)
    s, w, t0, t1 = geo["s"], geo["width"], geo["start_time"], scene.duration
    return {"in": volume_through(series, s, t0, t1, w, "in"),
            "out": volume_through(series, s, t0, t1, w, "out"),
            "net": volume_through(series, s, t0, t1, w, "net"),
            "start": t0, "end": t1, "width": w, "offshore_s": secs, "ran": ran}


# --------------------------------------------------------------------------- B. rank_plan
def section_rank_plan(scene, ranks):
    from cases.scaling import rank_plan
    t = time.perf_counter()
    r = rank_plan(scene, ranks)
    secs = time.perf_counter() - t
    owned, ghosts, mem = r["owned"], r["ghosts"], r["memory_mb"]
    nx, ny = r["layout"]
    print(f"\nB. cases.scaling.rank_plan(scene, {ranks}) ({secs:.0f} s): {nx} x {ny} pieces on "
          f"rank_plan's first grid, built at {r['built_at']:.3g} m and scaled back (fluid x "
          f"{r['scales'][0]:.3g}, walls x {r['scales'][1]:.3g}); peak RSS by rank_plan's memory "
          "model (the imports + bytes per owned and ghost particle: the run's, not the "
          "set-up's)")
    big = int(owned.argmax())
    rows = [["largest", f"{owned.max():,.0f} (rank {big})", f"{ghosts.max():,.0f}", f"{mem.max():,.0f}"],
            ["mean", f"{owned.mean():,.0f}", f"{ghosts.mean():,.0f}", f"{mem.mean():,.0f}"],
            ["rank 0", f"{owned[0]:,.0f}", f"{ghosts[0]:,.0f}", f"{mem[0]:,.0f}"]]
    _table(["planned per rank", "owned", "ghosts", "peak RSS (MB)"], rows)
    return r


# --------------------------------------------------------------------------- C. pieces
def section_pieces(scene, folder, ranks, layout, pieces, jobs, planned, sets=()):
    import numpy as np
    from cases.stage_nearshore import _params
    from nearshore.distributed import WALL_COST_WEIGHT, headroom, sleeve_count
    from nearshore.setup import _split
    from nearshore.slicegrid import SliceGrid
    from nearshore.walls import Lattice, layers_for
    folder = pathlib.Path(folder)
    near = scene.nearshore
    dim, dp = near.dimension, near.spacing
    layers = layers_for(1.4)
    full = Lattice(dim, dp, near.domain_min, near.domain_max, layers=layers,
                   index_box=[(0, 1)] * dim)
    axes, shape = full.full_axes, full.full_shape
    nxl, nyl = shape[0], shape[1]
    print(f"\nC. The set-up of pieces of {ranks} ({layout[0]} x {layout[1]}) at {dp:g} m: lattice "
          f"{shape[0]} x {shape[1]} x {shape[2]} = {math.prod(shape) / 1e6:.0f} M points, "
          f"slabs of {nxl // ranks}-{-(-nxl // ranks)} x indices")
    # 1. pass 1 of every slab, in `jobs` workers
    t = time.perf_counter()
    chunks = [list(range(ranks))[k::jobs] for k in range(jobs)]
    procs = [(_run(["--worker-pass1", folder, ranks, layout[0], layout[1],
                    ",".join(map(str, ch)), folder / f"pass1_{k}.npz", json.dumps(list(sets))]), k)
             for k, ch in enumerate(chunks) if ch]
    for p, k in procs:
        _wait(p, f"pass 1 worker {k}")
    wall1 = time.perf_counter() - t
    counts = np.zeros((2, nxl, nyl), dtype=np.float64)
    secs = np.zeros(ranks)
    peak1, base1 = [], []
    for _, k in procs:
        d = np.load(folder / f"pass1_{k}.npz")
        col = 0
        for s in d["slabs"]:
            a, b = _split(nxl, ranks, int(s))
            counts[:, a:b] = d["counts"][:, col:col + b - a]
            col += b - a
        secs[d["slabs"]] = d["seconds"]
        peak1.append(float(d["peak_mb"].max()))
        base1.append(float(d["base_mb"]))
    counts.tofile(folder / "counts.bin")
    n_fluid, n_wall = counts[0].sum(), counts[1].sum()
    print(f"  1. pass 1 of all {ranks} slabs in {jobs} processes: {wall1:.0f} s wall; per slab "
          f"{secs.min():.1f}-{secs.max():.1f} s (mean {secs.mean():.1f} s; measured, {jobs} at a "
          f"time on the 2 cores); peak RSS {max(peak1):.0f} MB ({max(peak1) - min(base1):.0f} MB "
          f"above the {min(base1):.0f} MB of imports and scene)")
    plan = planned["plan"]
    _table(["particles at the start", "exact (lattice)", "planned", "planned / exact", "seed"],
           [["fluid", _m(n_fluid), _m(plan.fluid_particles),
             f"{plan['fluid_particles'] / n_fluid:.2f}", _m(SEED["water"])],
            ["wall", _m(n_wall), _m(plan.wall_particles),
             f"{plan['wall_particles'] / n_wall:.2f}", _m(SEED["wall"])],
            ["total", _m(n_fluid + n_wall), _m(plan.particles),
             f"{plan['particles'] / (n_fluid + n_wall):.2f}", _m(SEED["total"])]])
    # 2. the first grid (build_particles_on_ranks's pass 2, the same arithmetic) and every
    # rank's exact count
    params = _params(near)
    halo = 2.0 * params.h + float(params.spacing)
    flat = counts.reshape(2, -1)
    cx = np.repeat(axes[0], nyl)
    cy = np.tile(axes[1], nxl)
    load_w = flat[0] + WALL_COST_WEIGHT * flat[1]
    has = (flat[0] + flat[1]) > 0
    pts = np.stack([cx, cy, np.zeros_like(cx)], axis=1)
    grid = SliceGrid.initial(layout[0], layout[1], pts[has], halo, weights=load_w[has])
    owner = grid.owner(pts)
    tot = flat[0] + flat[1]
    own = np.bincount(owner, weights=tot, minlength=ranks)
    own_w = np.bincount(owner, weights=flat[1], minlength=ranks)
    slab_of_x = np.searchsorted([_split(nxl, ranks, s)[1] for s in range(ranks)],
                                np.arange(nxl), side="right")
    slab = np.repeat(slab_of_x, nyl)
    matrix = np.bincount(slab * ranks + owner, weights=tot, minlength=ranks * ranks
                         ).reshape(ranks, ranks).astype(np.int64)
    sleeve = np.array([sleeve_count(grid, r, pts[owner != r], weights=tot[owner != r])
                       for r in range(ranks)], dtype=np.int64)
    cap = np.array([headroom(int(o), int(s)) for o, s in zip(own, sleeve)])
    np.savez(folder / "grid.npz", nxl=nxl, matrix=matrix, x_bounds=grid.x_bounds,
             y_bounds=grid.y_bounds)
    print(f"  2. the first slice grid from those counts (walls weighed {WALL_COST_WEIGHT:.3f} of a "
          f"fluid particle, as `sojo run` builds it with balance = \"time\"; halo {halo:.3g} m): "
          f"exact particles per rank {own.min():,.0f}-{own.max():,.0f} (mean {own.mean():,.0f}); "
          f"sleeve {sleeve.min():,}-{sleeve.max():,}; a rank's arrays hold (owned + sleeve) "
          "x 1.05")
    if pieces is None:      # rank 0, the last, the largest and the smallest by capacity
        pieces = [0, ranks - 1]
        order = [int(v) for v in np.argsort(cap, kind="stable")]
        pieces.append(next(r for r in reversed(order) if r not in pieces))
        pieces.append(next(r for r in order if r not in pieces))
    # 3. the pieces, one fresh process each, one at a time
    res = []
    for r in pieces:
        out = _wait(_run(["--worker-piece", folder, ranks, layout[0], layout[1], r,
                          json.dumps(list(sets))]), f"piece {r}")
        line = [ln for ln in out.splitlines() if ln.startswith("RESULT ")][0]
        d = json.loads(line[7:])
        res.append(d)
    print(f"  3. pieces set up here, each in a fresh process (NUMBA_NUM_THREADS=1), one at a time: "
          f"ranks {', '.join(map(str, pieces))} (rank 0, the last rank, the largest and the "
          "smallest piece by capacity, owned + sleeve, unless --pieces)")
    rows = []
    for d in res:
        r = d["rank"]
        assert d["n"] == int(own[r]), (d["n"], own[r])
        rows.append([r, f"{planned['rank_plan']['owned'][r]:,.0f}", f"{own[r]:,.0f}", f"{d['n']:,}",
                     f"{own_w[r] / max(own[r], 1):.2f}", f"{matrix[r, r] / max(own[r], 1):.2f}",
                     f"{d['capacity']:,}",
                     f"{planned['rank_plan']['memory_mb'][r]:,.0f}", f"{d['base_mb']:.0f}",
                     f"{d['peak_mb']:.0f}", f"{d['peak_mb'] - d['base_mb']:.0f}",
                     f"{d['pass1_s']:.1f} / {d['pass3_s']:.1f} / {d['setup_s']:.1f}",
                     "yes" if (d["own_slab_counts_equal"] and d["send_counts_equal"]
                               and d["grid_equal"]) else "NO"])
    _table(["rank", "planned owned", "exact owned", "built", "walls", "own slab", "capacity",
            "planned RSS MB", "imports MB", "peak RSS MB", "above MB", "s: pass 1/to migrate/all",
            "checks"], rows)
    print("  planned = rank_plan's; exact = from the measured column counts and the run's first "
          f"grid; walls = their fraction of the piece (exact); own slab = the fraction of the "
          "piece built from the rank's own slab (real particles; the rest are the stand-in's "
          "zeros); built, capacity, RSS and times measured; checks: the rank's own slab counts = the summed ones there, its migrate "
          "send counts = the grid's, its grid = the one repeated here. The peak is the "
          "set-up's (passes 1-3), not the run's (rank_plan's planned RSS is for the run: no "
          "lattice, ghosts held).")
    # extrapolation to every rank. Memory: a piece's peak less its own particle arrays
    # (Particles at its capacity, and the migrated fields of its particles) is its lattice's
    # part; every slab has the same lattice to one x index, but what it holds (water, walls)
    # moves that part, so the estimate for a rank is the measured pieces' mean lattice part
    # plus the rank's own arrays (exact counts), the bound their largest plus the arrays (as
    # if the lattice's peak and the arrays' coincided). Time: pass 1 of every slab was
    # measured (1., two at a time); a rank's set-up is its slab's pass-1 time there times
    # the measured pieces' ratio (set-up alone / their slab's pass-1 time in 1.).
    from nearshore.particles import Particles
    probe = Particles(3, capacity=16)
    b_part = sum(getattr(probe, f).itemsize * int(np.prod(getattr(probe, f).shape[1:]))
                 for f in probe.FIELDS)
    b_mig = 3 * 8 + 3 * 8 + 8 + 8 + 1 + 4        # position, normal, pressure, id, kind, face
    arrays = lambda n, c: (n * b_mig + c * b_part) / 2 ** 20
    parts = np.array([d["peak_mb"] - d["base_mb"] - arrays(d["n"], d["capacity"]) for d in res])
    pred_m = parts.mean() + arrays(own, cap)
    bound = parts.max() + arrays(own, cap)
    ratio = float(np.mean([d["setup_s"] / secs[d["rank"]] for d in res]))
    pred_t = secs * ratio
    base = float(np.mean([d["base_mb"] for d in res]))
    peaks = [d["peak_mb"] for d in res]
    print(f"  measured set-up peaks {min(peaks):.0f}-{max(peaks):.0f} MB: the lattice's part "
          f"{parts.min():.0f}-{parts.max():.0f} MB (a piece's peak less its arrays: "
          f"{b_part} B a Particles slot x capacity + {b_mig} B a migrated particle), set by "
          "the slab, not by the rank's particles. Extrapolated to the "
          f"{ranks} ranks (estimated): peak = the mean lattice part + the rank's arrays, bound "
          f"= the largest + the rank's arrays; set-up time = the rank's slab's pass-1 time in 1. "
          f"x {ratio:.2f} (the measured pieces' set-up alone / their slab's pass 1 in 1., mean; "
          "1. ran two at a time on a shared machine); the collectives' time is not in it")
    big = int(np.argmax(pred_m))
    slow = int(np.argmax(pred_t))
    _table(["extrapolated", "capacity", "set-up peak RSS MB", "bound MB", "set-up s (one core)"],
           [["largest arrays", f"{cap[big]:,} (rank {big})", f"{base + pred_m[big]:,.0f}",
             f"{base + bound[big]:,.0f}", f"{pred_t[big]:.1f}"],
            ["slowest slab", f"{cap[slow]:,} (rank {slow})", f"{base + pred_m[slow]:,.0f}",
             f"{base + bound[slow]:,.0f}", f"{pred_t[slow]:.1f}"],
            ["mean", f"{cap.mean():,.0f}", f"{base + pred_m.mean():,.0f}",
             f"{base + bound.mean():,.0f}", f"{pred_t.mean():.1f}"],
            ["rank 0", f"{cap[0]:,}", f"{base + pred_m[0]:,.0f}", f"{base + bound[0]:,.0f}",
             f"{pred_t[0]:.1f}"]])
    # not measured here: the rest of the run's set-up. The expanding walls' candidates
    # (nearshore.expanding.ExpandingWalls.from_pieces): each rank holds its piece's walls
    # and copies of those within the band W = margin + max(halo - support, skin) of it
    # (ExpandingWalls.band: support + 2 dx here), counted from the columns' wall counts;
    # a candidate is position, normal (float64 x 3 each), key, key order (int64), face
    # (int32), done, own and marks (1 byte each)
    support = 2.0 * params.h
    wide = grid.copy()
    wide.halo = support + 2.0 * float(params.spacing)
    held = np.array([own_w[r] + sleeve_count(wide, r, pts[owner != r],
                                             weights=flat[1][owner != r])
                     for r in range(ranks)])
    b_cand = 24 + 24 + 8 + 8 + 4 + 1 + 1 + 1
    print(f"  not measured: the run's set-up after these passes; e.g. the expanding walls' "
          f"candidates held per rank (its piece's {n_wall / 1e6:.2f} M / {ranks} walls and a "
          f"band of {wide.halo:.3g} m): {held.min():,.0f}-{held.max():,.0f} x {b_cand} B = "
          f"{held.min() * b_cand / 2 ** 20:,.0f}-{held.max() * b_cand / 2 ** 20:,.0f} MB a rank "
          f"(the whole list would be {n_wall * b_cand / 2 ** 20:,.0f} MB on every rank; "
          "estimated from the exact column counts)")
    return {"counts": (n_fluid, n_wall), "own": own, "cap": cap, "grid": grid, "pieces": res,
            "predicted_mb": base + pred_m, "predicted_s": pred_t, "pass1_s": secs, "halo": halo}


# --------------------------------------------------------------------------- D. moving front
def _classify(pos, fluid, dp):
    """cases.scaling._classes's classes (0 interior, 1 surface, 2 near-wall fluid, 3 wet, 4 dry
    wall) and each fluid particle's support fill (neighbours / the median's)."""
    import numpy as np
    from scipy.spatial import cKDTree
    n = pos.shape[0]
    k = np.zeros(n, dtype=np.int8)
    fill = np.ones(n)
    r = 2.8 * dp
    tf, tw = cKDTree(pos[fluid]), cKDTree(pos[~fluid])
    near = tw.query(pos[fluid], k=1, distance_upper_bound=r)[0] < r
    cnt = tf.query_ball_point(pos[fluid], r, return_length=True)
    full = np.median(cnt)
    k[fluid] = np.where(cnt < 0.8 * full, 1, np.where(near, 2, 0))
    fill[fluid] = cnt / full
    wet = tf.query(pos[~fluid], k=1, distance_upper_bound=r)[0] < r
    k[~fluid] = np.where(wet, 3, 4)
    return k, fill


def section_front(scene, ranks, layout, frame_dp, halo):
    import numpy as np
    from cases.planner import nearshore_estimate
    from cases.counts import count_scales
    from nearshore.balance import TimeBalancer, cost_map_bounds, imbalance
    from nearshore.balance_sim import CostModel, Scene, piece_times
    from nearshore.distributed import PRIOR_STEP_COSTS, WALL_COST_WEIGHT
    from nearshore.particles import WALL
    from nearshore.setup import build_particles
    from nearshore.slicegrid import SliceGrid
    from cases.site import site_geometry
    near = scene.nearshore
    dp = near.spacing
    t = time.perf_counter()
    geo = site_geometry(near)
    geo["spacing"] = frame_dp
    lo = list(near.domain_min)
    hi = list(near.domain_max[:2]) + [FLOOD_LEVEL]
    P = build_particles(**geo, fluid=[{"min": lo, "max": hi}])
    n = P.n
    pos = P.position[:n]
    fluid = P.kind[:n] != WALL
    still = fluid & (pos[:, 2] < 0.0)
    # classes of the flood and of the still water, each on its own set (walls with both)
    k_flood, fill_flood = _classify(pos, fluid, frame_dp)
    sel = still | ~fluid
    k_s, _ = _classify(pos[sel], still[sel], frame_dp)
    k_still = np.full(n, -1, np.int8)
    k_still[sel] = k_s
    build_s = time.perf_counter() - t
    f = frame_dp / dp
    s_fluid, s_wall = count_scales(3, f)
    # the measured step costs (s per particle-step): fluid, wall, ghost; a free-surface
    # particle costs its support's fill of a full one (the run's model weighs fluid by
    # rho/rho0); the ghost cost is per ghost received, CostModel charges sent + received
    c_f, c_w, c_g = PRIOR_STEP_COSTS
    surf = fill_flood[fluid & (k_flood == 1)].mean()
    cost = CostModel(fluid=c_f, surface=c_f * surf, near_wall=c_f, wall_wet=c_w, wall_dry=c_w,
                     ghost=0.5 * c_g)
    est = nearshore_estimate(scene)
    window = near.decomposition.balance_every * est.dt
    u = 2.0 * math.sqrt(9.81 * (FLOOD_LEVEL - 2.0))
    step = u * window
    r_front = 2.8 * frame_dp
    # each coarse particle stands for f^2 columns of the 0.30 m lattice: its plan position is
    # spread uniformly over its frame_dp x frame_dp cell (a fixed seed), so a cut falls
    # anywhere, as between 0.30 m columns, not only between frame_dp planes (at 1.2 m a plane
    # of the deep water near the line holds ~14 % of a column's work)
    rng = np.random.default_rng(16)
    plan = pos[:, :2] + rng.uniform(-0.5 * frame_dp, 0.5 * frame_dp, size=(n, 2))
    x = plan[:, 0]          # the front passes these, so the flood grows smoothly too

    def frame(xf):
        on = ~fluid | still | (x >= xf)
        k = np.where(still & (x < xf), k_still, k_flood)
        # the front's face: the flood's water within a support of x_f is free surface
        k = np.where(fluid & ~still & (x >= xf) & (x < xf + r_front), 1, k)
        # walls: wet next to the still water, or next to the flood east of the front
        wet = (k_still == 3) | ((k_flood == 3) & (x >= xf - r_front))
        k = np.where(~fluid, np.where(wet, 3, 4), k)
        sc = Scene.from_particles(plan[on], k[on])
        sc.counts[:, :3] *= s_fluid
        sc.counts[:, 3:] *= s_wall
        return sc

    frames = {}

    def get(xf):
        key = round(xf, 6)
        if key not in frames:
            if len(frames) > 64:
                frames.clear()
            frames[key] = frame(max(xf, near.domain_min[0]))
        return frames[key]

    s0 = get(near.domain_max[0] + 1.0)       # the still water
    wts = s0.counts[:, :3].sum(axis=1) + WALL_COST_WEIGHT * s0.counts[:, 3:].sum(axis=1)
    first = SliceGrid.initial(layout[0], layout[1], s0.positions, halo, weights=wts)
    fronts = [xf - k * step for xf in WINDOW_FRONTS for k in range(WINDOW_ROUNDS)]
    print(f"\nD. The balancer on the moving front, {ranks} pieces ({layout[0]} x {layout[1]}), "
          f"nearshore.balance_sim: the flood (water to +{FLOOD_LEVEL:g} m) and the still water "
          f"built at {frame_dp:g} m ({n:,} particles, classes and build {build_s:.0f} s), scaled "
          f"x {s_fluid:.3g} fluid, x {s_wall:.3g} walls; the front moves {step:.2f} m a round "
          f"(u = {u:.2f} m/s x {near.decomposition.balance_every} steps x dt {est.dt:.3g} s); "
          f"costs (us per particle-step, measured: nearshore.distributed.PRIOR_STEP_COSTS): "
          f"fluid {1e6 * c_f:.2f}, surface {1e6 * cost.surface:.2f} (x the class's mean fill "
          f"{surf:.2f}), wall {1e6 * c_w:.2f}, ghost {1e6 * c_g:.2f} per ghost received; "
          f"message {1e6 * cost.message:.0f} us per partner and exchange (a placeholder, not "
          "measured)")
    out = {}
    # the map with the ghosts each piece receives (what the run loop's map places): every
    # particle of a point costs c_g on the piece it is a ghost on
    def ghosts_of(sc):
        return c_g * sc.counts.sum(axis=1)

    modes = ("map+ghosts+lead", "map+ghosts", "map", "map+lead", "off")
    for mode in modes:
        grid = first.copy()
        b = TimeBalancer(grid)
        hist, tps, comp, share = [], [], [], []
        for k, xf in enumerate(fronts):
            start = k % WINDOW_ROUNDS == 0
            if start and mode != "off" and k > 0:
                # the round before the window: the balancer placed on the frame one step back
                prev = get(xf + step - (0.5 * step if mode.endswith("lead") else 0.0))
                w = prev.counts @ cost.per_class()
                gh = ghosts_of(prev) if "ghosts" in mode else None
                b.place(*cost_map_bounds(grid, prev.positions[:, 0], prev.positions[:, 1], w,
                                         lambda a: a, b.min_width, ghost=gh), np.ones(grid.size))
            sc = get(xf)
            tt = piece_times(grid, sc, cost)
            hist.append(tt["imbalance"])
            tps.append(tt["time_per_step"])
            comp.append(imbalance(tt["compute"]))
            share.append(float((tt["comm"] / tt["total"]).mean()))
            if mode != "off":
                nxt = get(xf - 0.5 * step) if mode.endswith("lead") else sc
                w = nxt.counts @ cost.per_class()
                gh = ghosts_of(nxt) if "ghosts" in mode else None
                b.place(*cost_map_bounds(grid, nxt.positions[:, 0], nxt.positions[:, 1], w,
                                         lambda a: a, b.min_width, ghost=gh), tt["total"])
        out[mode] = (np.array(hist), np.array(tps), np.array(comp), np.array(share))
    rows = []
    for j, xf in enumerate(WINDOW_FRONTS):
        sl = slice(j * WINDOW_ROUNDS, (j + 1) * WINDOW_ROUNDS)
        sc = get(fronts[j * WINDOW_ROUNDS + WINDOW_ROUNDS - 1])
        fl = sc.counts[:, :3].sum()
        row = [f"x_f = {xf:g} .. {fronts[sl][-1]:.1f}", _m(fl), _m(sc.counts[:, 3:].sum())]
        for mode in modes:
            h = out[mode][0][sl]
            rest = h[1:] if (j == 0 and mode != "off") else h
            row.append(f"{100 * rest.mean():.1f} / {100 * rest.max():.1f}")
        c = out["map"][2][sl]
        c = c[1:] if j == 0 else c
        row.append(f"{100 * c.mean():.1f} / {100 * c.max():.1f}")
        row.append(f"{100 * out['map'][3][sl].mean():.0f} %")
        row.append(f"{out['map'][1][sl].mean():.3g}")
        rows.append(row)
    _table(["window (10 rounds)", "fluid at its end", "walls", "run's: map+ghosts+lead: mean / max %",
            "map+ghosts %", "map %", "map+lead %", "off %", "map, compute only %", "map: comm share",
            "map: modelled s per step"], rows)
    h = out["map"][0]
    print(f"  first round (the run's first grid on the still water): {100 * h[0]:.1f} %; every "
          f"round after it, cost map: {' '.join(f'{100 * v:.1f}' for v in h[1:])}")
    hl = out["map+lead"][0]
    print(f"  the same with the map half a window ahead: {' '.join(f'{100 * v:.1f}' for v in hl[1:])}")
    over = [i for i, v in enumerate(h[1:], 1) if v > 0.05]
    print(f"  rounds over 5 % (map, after the first): {len(over)} of {len(h) - 1}"
          + (f" (rounds {over})" if over else ""))
    for mode in ("map+ghosts", "map+ghosts+lead"):
        hg = out[mode][0]
        over = [i for i, v in enumerate(hg[1:], 1) if v > 0.05]
        print(f"  {mode}{' (the run loop default)' if mode.endswith('lead') else ''}: "
              f"{' '.join(f'{100 * v:.1f}' for v in hg[1:])}; rounds over 5 %: {len(over)} of "
              f"{len(hg) - 1}" + (f" (rounds {over})" if over else ""))
    print("  compute only = the imbalance of the pieces' compute alone, what the cost map "
          "places (it leaves the ghosts' and messages' cost out); comm share = the ghosts' and "
          "messages' part of a piece's modelled time, mean over the pieces")
    return out


# --------------------------------------------------------------------------- main
def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--dem-only"]:
        print(scene_file(argv[1]))
        return
    if argv[:1] == ["--worker-pass1"]:
        f, ranks, nx, ny, slabs, out, sets = argv[1:8]
        return worker_pass1(f, int(ranks), (int(nx), int(ny)), [int(s) for s in slabs.split(",")],
                            out, json.loads(sets))
    if argv[:1] == ["--worker-piece"]:
        f, ranks, nx, ny, r, sets = argv[1:7]
        return worker_piece(f, int(ranks), (int(nx), int(ny)), int(r), json.loads(sets))
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dir", default=None, help="work folder (default: a new temporary one)")
    ap.add_argument("--ranks", type=int, default=SEED["domains"])
    ap.add_argument("--pieces", default=None, help="ranks to set up, e.g. 0,33,66,99")
    ap.add_argument("--jobs", type=int, default=2, help="processes for pass 1 of all slabs")
    ap.add_argument("--frame-spacing", type=float, default=1.2)
    ap.add_argument("--no-offshore", action="store_true", help="skip the inflow estimate")
    ap.add_argument("--no-front", action="store_true", help="skip D, the moving front")
    ap.add_argument("--front-only", action="store_true", help="run D, the moving front, alone")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a scene override, as `sojo plan` takes it (for trial runs)")
    a = ap.parse_args(argv)
    folder = pathlib.Path(a.dir or tempfile.mkdtemp(prefix="seed_site_"))
    t0 = time.perf_counter()
    scene = load(folder, a.set)
    from cases.stage_nearshore import mpi_layout
    layout = mpi_layout(scene, a.ranks)
    print(f"seed_site: {scene_file(folder)} (work folder {folder}); {a.ranks} ranks as "
          f"{layout[0]} x {layout[1]}; machine: {os.cpu_count()} cores, load average "
          f"{os.getloadavg()[0]:.1f}")
    if a.front_only:
        from cases.stage_nearshore import _params
        params = _params(scene.nearshore)
        section_front(scene, a.ranks, layout, a.frame_spacing, 2.0 * params.h + float(params.spacing))
        print(f"\ntotal {time.perf_counter() - t0:.0f} s; load average {os.getloadavg()[0]:.1f}")
        return
    planned = section_planner(scene, folder, offshore=not a.no_offshore)
    planned["rank_plan"] = section_rank_plan(scene, a.ranks)
    pieces = [int(v) for v in a.pieces.split(",")] if a.pieces else None
    c = section_pieces(scene, folder, a.ranks, layout, pieces, a.jobs, planned, a.set)
    if not a.no_front:
        section_front(scene, a.ranks, layout, a.frame_spacing, c["halo"])
    print(f"\ntotal {time.perf_counter() - t0:.0f} s; load average {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
