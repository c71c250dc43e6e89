"""The nearshore stage of the pipeline: particles from the scene, the EISPH run, its outputs
and the scene's reference check (Martin & Moyce front, Kleefsman impact)."""
from __future__ import annotations

import math
import pathlib
import time

import numpy as np

from .scene import Scene
from .stage_context import NearshoreOutputs, StageContext

G = 9.81


from .site import site_geometry, site_solids


def probe_specs(near) -> list[dict]:
    """The probes' specs for nearshore.probes.Probes: a pressure probe on a wall, obstacle or
    terrain face (within one spacing of it, the scene check's tolerance: a sensor on the face,
    as Kleefsman's P1-P8)
    gets that face's normal into the water, unless the scene gives one, so it also reads
    half a spacing into the fluid."""
    from nearshore.probe_sites import face_point_near, wall_normal_at
    solids = None
    out = []
    for p in near.probes:
        d = p.as_dict()
        if p.kind == "pressure":
            solids = solids or site_solids(near)
            # a sensor set in a wall (within one spacing of its face, the scene check's
            # tolerance) reads on that face
            geo = {k: solids[k] for k in ("dim", "obstacles", "buildings", "terrain")}
            on = face_point_near(d["at"], near.spacing, **geo)
            if on is not None:
                d["at"] = [float(v) for v in on]
        if p.kind == "pressure" and p.normal is None:
            nrm = wall_normal_at(d["at"], open_faces=near.open, within=near.spacing,
                                 **solids)
            if nrm is not None:
                d["normal"] = [float(v) for v in nrm]
        out.append(d)
    return out


def particle_setup(scene: Scene, comm=None, decomposition=None, balance="time"):
    """Particles and solver parameters for the scene's [nearshore] section.

    With ``comm`` of N > 1 ranks (collective) each rank builds only its piece of the set
    (``nearshore.setup.build_particles_on_ranks``: the whole set's particles and ids where
    the first slice grid ``decomposition`` puts them, walls weighed as ``make_grid`` weighs
    them for ``balance``), which ``run_nearshore`` keeps as it is."""
    from nearshore.setup import build_particles, build_particles_on_ranks

    near = scene.nearshore
    level = 0.0 if not near.fluid else None
    blocks = [{"min": list(lo), "max": list(hi)} for lo, hi in near.fluid]
    params = _params(near)
    if comm is not None and comm.size > 1:
        from nearshore.distributed import WALL_COST_WEIGHT
        # the run's sleeve: kernel support + skin (run_nearshore's default skin, one spacing)
        halo = 2.0 * params.h + float(params.spacing)
        particles, _ = build_particles_on_ranks(
            comm, decomposition, halo, **site_geometry(near), fluid=blocks, still_water_level=level,
            wall_weight=WALL_COST_WEIGHT if balance == "time" else 1.0)
    else:
        particles = build_particles(**site_geometry(near), fluid=blocks, still_water_level=level)
    return particles, params


def _params(near):
    from nearshore.eisph import EISPHParams
    # a fluid block need not be at rest (a dam-break column): its first pressure is the
    # incompressible one at t = 0+, the first sweep iterated to convergence (the hydrostatic
    # guess puts 2.7x the exact heel pressure under a released column); still water over
    # the terrain starts hydrostatic, which is its rest state
    kw = dict(dim=near.dimension, spacing=near.spacing, nu=near.nu, alpha=near.alpha,
              kernel=near.kernel, sps=near.sps, sps_cs=near.sps_cs, shifting=near.shifting,
              wall_function=near.wall_function,
              start_pressure="converged" if near.fluid else "given")
    if near.cfl:
        kw["cfl"] = near.cfl
    if near.dt:
        kw["dt_max"] = near.dt
    if near.pressure_cfl:
        kw["pressure_cfl"] = near.pressure_cfl
    return EISPHParams(**kw)


def builds_pieces(scene: Scene, ranks: int) -> bool:
    """Whether the nearshore stage on ``ranks`` builds each rank's piece only (no rank holds
    the whole set): on several ranks. What is made from the whole set before the run is
    made from the pieces: expanding walls' candidates (each rank's piece's wall particles
    and a band around it, ``ExpandingWalls.from_pieces``), the coupling's inflow buffer (its strip's
    sums gathered in the whole set's order) and the loads' wall-pressure recorder (its
    walls gathered)."""
    return ranks > 1


def expanding_walls(scene: Scene, particles, params, comm=None):
    """nearshore.walls = "expanding": drop the site's wall particles and make them as the
    water comes within a kernel support + skin (nearshore.expanding), so terrain, buildings
    and inner walls the water never reaches never exist. Walls whose pressures are read from
    the first step -- buildings named by [loads] or by a force probe -- are made up front.
    On a set built piece by piece (``particles.piece_grid``; ``comm``, collective) each rank
    holds the candidates of its piece and a band around it, never the site's list, and makes
    those it owns (``ExpandingWalls.from_pieces``, ``start_on_pieces``): the whole set's
    walls and ids."""
    from nearshore.expanding import ExpandingWalls
    from nearshore.particles import WALL

    near = scene.nearshore
    named = {p.building for p in near.probes if p.kind == "force"}
    if scene.loads is not None and "loads" in scene.outputs:
        named |= set(scene.loads.buildings)
    grid = getattr(particles, "piece_grid", None)
    if grid is not None:
        walls = ExpandingWalls.from_pieces(particles, comm, near.spacing,
                                           2.0 * params.h_factor * near.spacing, grid=grid)
        particles.remove(particles.kind[:particles.n] == WALL)
        walls.start_on_pieces(particles, sorted(named), comm, grid)
        return walls
    particles.remove(particles.kind[:particles.n] == WALL)
    walls = ExpandingWalls.from_geometry(**site_geometry(near), h_factor=params.h_factor)
    walls.make_buildings(particles, sorted(named))
    walls.activate(particles)
    return walls


def walls_summary(walls, buildings, comm=None, made_before: int = 0) -> dict:
    """summary.json's account of the walls made, and the buildings the water never reached.

    With ``comm`` of N > 1 ranks (collective): the ``made_before`` walls made on the full
    set before the run are on every rank's count, those made during the run only on their
    owner's (``ExpandingWalls.created``), so these are summed over the ranks, and so are the
    candidates and the made ones per building, each counted by its owner."""
    per = walls.by_building(comm)
    made = int(walls.created)
    if comm is not None and comm.size > 1:
        from nearshore.mpi import allreduce_sum
        made = made_before + int(round(allreduce_sum(float(made - made_before), comm)))
    return {"mode": "expanding", "made": made, "candidates": walls.count_candidates(comm),
            "by_building": {b: {"made": m, "candidates": c} for b, (m, c) in per.items()},
            "not_reached": [b.name for b in buildings if per.get(b.name, (0, 0))[0] == 0]}


class FrontTracker:
    """on_step callback: the surge front x_front(t) = max x of fluid particles (+ dx/2).

    With ``comm`` of several ranks each rank takes the max over its owned particles (rows
    [0, n_owned); the ghosts after them are copies) and one ``allreduce_max`` gives every
    rank the global front."""

    def __init__(self, spacing: float, comm=None):
        self.half = 0.5 * spacing
        self.comm = comm if comm is not None and comm.size > 1 else None
        self.t: list[float] = []
        self.x: list[float] = []

    def __call__(self, t, particles, solver):
        n = particles.n if self.comm is None else particles.n_owned
        fluid = particles.kind[:n] == 0
        x = float(particles.position[:n, 0][fluid].max()) if fluid.any() else -math.inf
        if self.comm is not None:
            from nearshore.mpi import allreduce_max
            x = allreduce_max(x, self.comm)
        self.t.append(t)
        self.x.append(x + self.half)

    # checkpointed with the run (the front check of a resumed run reads the whole history)
    def state(self):
        return {"t": np.asarray(self.t, float), "x": np.asarray(self.x, float)}

    def load_state(self, st):
        self.t, self.x = [float(v) for v in st["t"]], [float(v) for v in st["x"]]


def default_layout(near, ranks: int) -> tuple[int, int]:
    """The slice grid a scene that names none gets, the one ``sojo plan --ranks`` predicts:
    in 3D the (nx, ny) with nx * ny = ranks whose pieces of the domain's plan are closest to
    square (nearshore.balance_sim.choose_layout), so that a piece's halo is the smallest for
    its volume; in 2D (x-z) slices along x, (ranks, 1)."""
    if near.dimension == 2:
        return ranks, 1
    from nearshore.balance_sim import choose_layout
    lx = near.domain_max[0] - near.domain_min[0]
    ly = near.domain_max[1] - near.domain_min[1]
    return choose_layout(ranks, lx, ly)


def mpi_layout(scene: Scene, ranks: int) -> tuple[int, int]:
    """The slice grid (nx, ny) for ``ranks``: the scene's decomposition where it names one
    with nx * ny == ranks, ``default_layout`` where it names none (nx = ny = 1)."""
    d = scene.nearshore.decomposition
    if d.nx * d.ny == ranks:
        return d.nx, d.ny
    if d.nx * d.ny == 1:
        return default_layout(scene.nearshore, ranks)
    from .validation import SceneError
    raise SceneError(f"nearshore.decomposition: nx * ny = {d.nx} * {d.ny} = {d.nx * d.ny} pieces, "
                     f"but mpiexec started {ranks} ranks; one piece per rank is needed")


def run_nearshore_stage(scene: Scene, out: pathlib.Path, progress: bool, context: StageContext,
                        summary: dict, from_boundary: str | None = None, comm=None) -> dict:
    """The nearshore stage; with ``comm`` of N > 1 ranks every rank calls it and runs its
    piece of the slice grid (each rank builds only its piece of the particles,
    ``particle_setup`` with ``comm``, where ``builds_pieces``; otherwise every rank builds
    the same whole set, deterministically, and keeps those it owns); the returned block is
    the same on every rank (global counts).
    Every rank reads the boundary series (``context.boundary_path``, shared by rank 0
    after the offshore stage, or ``--from``) and runs the inflow buffer over the particles
    it owns (coupling.inflow, MPI); the coupling books are summed over the ranks. Every
    callback that keeps state is checkpointed per rank (``stateful``): the inflow buffer,
    the expanding walls, the front tracker, the site's inundation maxima, the loads' wall
    pressures and front-flow maxima, and the offshore stage's record (rank 0's), so that
    ``--restart`` continues all the stages after this one read."""
    from nearshore.model import run_nearshore

    near = scene.nearshore
    ranks = 1 if comm is None else comm.size
    mpi_kw = {}
    if ranks > 1:
        d = near.decomposition
        mpi_kw = dict(comm=comm, decomposition=mpi_layout(scene, ranks), balance=d.balance,
                      balance_every=d.balance_every)
    t0 = time.perf_counter()
    pieces = builds_pieces(scene, ranks)
    if pieces:
        # each rank builds only its piece of the particles (issue 16: no rank holds the set)
        particles, params = particle_setup(scene, comm, mpi_kw["decomposition"], mpi_kw["balance"])
    else:
        particles, params = particle_setup(scene)
    piece_comm = comm if pieces else None
    walls = expanding_walls(scene, particles, params, piece_comm) \
        if near.walls == "expanding" else None
    walls_before = 0 if walls is None else int(walls.created)
    particles_start = _global_n_of(particles, comm) if pieces else int(particles.n)
    hooks, stateful = [], {}
    if walls is not None:
        hooks.append(walls)
        stateful["walls"] = walls
    front = FrontTracker(near.spacing, comm)
    hooks.append(front)
    stateful["front"] = front
    start_time = 0.0
    duration = scene.duration
    coupling_books = None
    if scene.coupling is not None:
        from coupling.handover import make_inflow

        from .handover_site import handover_site
        inflow, start_time, coupling_books = make_inflow(
            handover_site(scene), particles, params,
            from_boundary or context.boundary_path, comm=piece_comm)
        hooks.insert(0, inflow)
        stateful["inflow"] = inflow
        duration = scene.duration - start_time
    site = None
    if "inundation" in scene.outputs and near.dimension == 3 and scene.offshore is not None:
        from .site_inundation import SiteInundation
        site = SiteInundation(near, comm=comm)
        hooks.append(site)
        stateful["site_inundation"] = site
    probes = probe_specs(near)
    load_hooks = None
    if scene.loads is not None and "loads" in scene.outputs:
        from .stage_loads import load_hooks as make_load_hooks
        from nearshore.distributed import rank_path
        stream = out / "wall_pressures.h5"      # streamed as the run goes (issue 16)
        load_hooks, extra_probes = make_load_hooks(
            scene, particles, comm=piece_comm,
            path=stream if ranks == 1 else rank_path(stream, comm.rank))
        hooks += load_hooks
        stateful["loads_pressures"], stateful["loads_front_flow"] = load_hooks
        taken = {p["name"] for p in probes}
        probes += [p for p in extra_probes if p["name"] not in taken]
    if context.offshore_record is not None:
        # what the stages after this one need of the offshore stage, for --restart
        stateful["offshore_stage"] = context.offshore_record
    setup_s = time.perf_counter() - t0
    write_particles = "particles" in scene.outputs
    res = run_nearshore(particles, params, duration,
                        out_dir=out if write_particles or "probes" in scene.outputs else None,
                        snapshot_every=near.snapshot_every,
                        probes=probes,
                        fields=near.fields, progress=progress, on_step=hooks,
                        start_time=start_time, stateful=stateful,
                        checkpoint_interval=near.checkpoint_every,
                        restart=out / "checkpoint.h5" if context.restart else None,
                        **mpi_kw)
    if ranks > 1:
        comm.Barrier()      # every rank has written its last step file
    if not write_particles and (comm is None or comm.rank == 0):
        for p in (out / "particles").glob("*.h5") if (out / "particles").is_dir() else []:
            p.unlink()
    st = res.summary()
    wall_s = time.perf_counter() - t0
    if ranks > 1:
        from nearshore.mpi import allreduce_max
        wall_s = allreduce_max(wall_s, comm)
        setup_s = allreduce_max(setup_s, comm)
    st.update({"setup_s": setup_s, "wall_s": wall_s, "ranks": ranks,
               "dimension": near.dimension, "spacing": near.spacing,
               "particles_start": particles_start, "time_per_step": res.time_per_step.tolist(),
               "particles": res.particles_per_step.tolist(),
               "particles_end": int(res.particles.n) if ranks == 1 else _global_n(res, comm),
               "fluid_mass_end": float(res.mass_end)})
    if walls is not None:
        st["walls"] = walls_summary(walls, near.buildings, comm, walls_before)
    if ranks > 1:
        st["decomposition"] = list(mpi_kw["decomposition"])
        st["balance"] = mpi_kw["balance"]
        st["balance_every"] = mpi_kw["balance_every"]
        st["imbalance_particles"] = [float(v) for v in _count_imbalance(res)]
        # sleeve rebuilds: by displacement, balancing, and every step an inflow buffer or
        # new walls changed some rank's particles (the cost the coupling adds under MPI)
        st["sleeve_rebuilds"] = int(res.halo.rebuilds)
    context.nearshore = NearshoreOutputs(res, front, load_hooks)
    if site is not None:
        context.nearshore_inundation = site.result()      # collective under MPI
    if coupling_books is not None:
        books = coupling_books()
        # the books count buffer particles made and removed: they balance the fluid + buffer
        # mass, so the strip's mass at the end is measured beside the fluid's (collective)
        books["buffer_mass_end"] = inflow.buffer_mass(res.particles, comm if ranks > 1 else None)
        summary["coupling"] = books
        st["mass_error"] = coupled_mass_error(res, books)
    check = nearshore_check(scene, front, res, out, plot=comm is None or comm.rank == 0)
    if check:
        summary["checks"][check["name"]] = check
    return st


def coupled_mass_error(res, books: dict) -> float:
    """A coupled run's mass error: what the inflow buffer's books and the escape's don't explain,
        (M_end - M_start - mass_created + mass_removed + M_escaped) / M_start,
    M the fluid (kind 0, ``res.mass_start``/``res.mass_end``) and buffer (kind 2,
    ``books["buffer_mass_start"]``/``["buffer_mass_end"]``) mass together: the buffer makes
    its rows as buffer and removes buffer particles, so its books balance that sum exactly,
    not the fluid's alone (the strip's own content changes with the boundary depth: the
    plant's 264 -> 475 buffer particles read -14.2 % against the fluid alone). Round-off on
    a run that loses nothing; a leak under the floor (``mass_lost``, a solver defect kept
    out of the books) reads -mass_lost / M_start."""
    m0 = res.mass_start + books["buffer_mass_start"]
    m1 = res.mass_end + books["buffer_mass_end"]
    escaped = res.escaped["mass"] if res.escaped else 0.0     # nearshore.escape, st["escaped"]
    return ((m1 - m0 - books["mass_created"] + books["mass_removed"] + escaped) / m0) \
        if m0 else 0.0


def martin_moyce_error(t, x_front, a: float, height: float) -> dict:
    """Front Z(T) against Martin & Moyce (1952), a = 2.25 in series, up to T = 3.345
    (cases.checks.nearshore.front_against_martin_moyce: the error, the lag, the best time shift and
    the front speed once released), and `ahead_of_ritter_m`, the largest lead of the front over
    Ritter's dry-bed front a + 2 sqrt(g H) t (<= 0 when it never leads)."""
    from cases.checks.nearshore import front_against_martin_moyce
    t, xf = np.asarray(t), np.asarray(x_front)
    m = front_against_martin_moyce(t, xf, a, G)
    ritter = a + 2 * math.sqrt(G * height) * t
    return {**m, "ahead_of_ritter_m": float(np.max(xf - ritter))}


def _global_n_of(particles, comm) -> int:
    from nearshore.mpi import allreduce_sum
    return int(round(allreduce_sum(float(particles.n), comm)))


def _global_n(res, comm) -> int:
    from nearshore.distributed import global_counts
    return global_counts(comm, res.particles)["n"]


def _count_imbalance(res):
    """max(n)/mean(n) - 1 of the owned particle counts at each balancing round (beside the
    time imbalance, the particle-count option's measure)."""
    from nearshore.balance import imbalance
    counts = getattr(res, "round_counts", None)
    return [] if counts is None else [imbalance(c) for c in counts]


def nearshore_check(scene: Scene, front: FrontTracker, res, out: pathlib.Path,
                    plot: bool = True) -> dict | None:
    near = scene.nearshore
    if scene.reference == "martin_moyce" and near.fluid:
        lo, hi = near.fluid[0]
        a, height = hi[0] - lo[0], hi[-1] - lo[-1]
        t = np.array(front.t) - res.start_time
        x = np.array(front.x) - lo[0]
        m = martin_moyce_error(t, x, a, height)
        if plot:
            plot_front(out / "front.png", t, x, a, scene.name)
        # what the data decide (cases.checks.nearshore.dam_break_2d): the surge's speed, and every
        # point after one time shift (the experiment's release); the unshifted error reported
        from cases.checks.nearshore import MAX_SHIFT_T, MM_SHIFTED_TOLERANCE, meets_martin_moyce
        ok = meets_martin_moyce(m) and m["ahead_of_ritter_m"] <= 0.5 * near.spacing
        return {"name": "martin_moyce_front",
                "quantity": "max relative error of Z(T), T <= 3.345, after one time shift "
                            f"of 0 .. {MAX_SHIFT_T} in T; the speed dZ/dT from T = 2 within 5 %",
                "reference": "Martin & Moyce (1952), a = 2.25 in; Ritter's 2 sqrt(gH) bound",
                "error": m["error_after_shift"], "tolerance": MM_SHIFTED_TOLERANCE,
                "passed": bool(ok),
                "error_unshifted": m["error"],
                "ahead_of_ritter_m": m["ahead_of_ritter_m"], "T": m["T"], "Z": m["Z_model"],
                "Z_exp": m["Z_ref"], "lag_T": m["lag_T"], "shift_T": m["shift_T"],
                "error_after_shift": m["error_after_shift"], "speed_error": m["speed_error"],
                "speed_error_same_T": m["speed_error_same_T"]}
    return None


def plot_front(path: pathlib.Path, t, x, a: float, title: str) -> None:
    import os

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from cases.checks.nearshore import front_series
    fig, ax = plt.subplots(figsize=(6, 4.2))
    T = np.asarray(t) * math.sqrt(2 * G / a)
    ax.plot(T, np.asarray(x) / a, "-", label="sojo EISPH")
    for ref, mk, lab in (("martin_moyce", "o", "Martin & Moyce 1952, a = 2.25 in"),
                         ("martin_moyce_small", "s", "Martin & Moyce 1952, a = 1.125 in"),
                         ("koshizuka_oka", "^", "Koshizuka & Oka 1996")):
        ax.plot(*front_series(ref), mk, mfc="none", label=lab)
    # Ritter's front a + 2 sqrt(g H) t with H = 2a reads Z = 1 + 2 T in these variables
    ax.plot(T, 1 + 2 * T, "k:", lw=1, label="Ritter front 2 sqrt(gH) t")
    ax.set_xlim(0, max(T.max(), 1.0))
    ax.set_ylim(1, max(np.asarray(x).max() / a * 1.1, 2))
    ax.set_xlabel("T = t sqrt(2g/a)")
    ax.set_ylabel("Z = x_front / a")
    ax.set_title(f"surge front: {title}")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    part = path.with_name(path.name + ".part.png")
    fig.savefig(part, dpi=110)
    plt.close(fig)
    os.replace(part, path)
