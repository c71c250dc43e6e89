"""The nearshore run loop: EISPH stepped to a duration, with snapshots, probes and checkpoints.

``run_nearshore`` advances the solver from ``start_time`` to ``start_time + duration``, on one
process or on the ranks of an MPI communicator: one loop, in which one rank leaves out the
halo (``nearshore.distributed.Halo``), the balancer and the per-step collectives, so that the
one-rank run is the EISPH step alone and every feature (escape, last good state, restart,
stateful callbacks, the rng) is the same on one rank and many.
Each step takes the solver's own stable dt (CFL, viscous and explicit-pressure limits,
``EISPH.stable_dt``); only where a snapshot time lies within the next step is dt cut, to
land on it exactly (and where it lies within two steps, the remaining interval is split
in halves rather than leaving a sliver step). Snapshots include t = start and t = end.

Per step the loop counts ``steps``, ``particle_steps`` (sum of n over steps),
``particles_max``, ``dt_min``/``dt_max``, the wall time of the step and the particle
count (``time_per_step``/``particles_per_step``: the per-step wall time against particle
count curve of the study). The mass error is the relative change of the fluid mass
(kind 0) less what left the box, ``(M_end + M_escaped - M_start) / M_start``: zero to
round-off in a closed tank. With an inflow buffer (kind 2 particles, ``coupling.inflow``) it
is not a conservation check: the fluid also gains and loses what crosses the buffer's inner
face; the coupled stage's ``mass_error`` adds the buffer's mass to the fluid's and balances
it against the buffer's books (``cases.stage_nearshore.coupled_mass_error``).

Escape (``nearshore.escape``): a fluid particle beyond a face of the box the particles were
built in (``particles.domain``) by more than (L + 1) dx, L the wall layers, is removed at
the end of the step in which it got there (after the ``on_step`` callbacks: an inflow
buffer books the leaks under its floor itself) and before the run starts (a set that holds
one already), and booked by face in ``summary()["escaped"]``; ``M_escaped`` is its mass.
Left in, it fell for ever and its height made the pressure step dt ~ 1/sqrt(g H) collapse.

Restart: every ``checkpoint_every`` steps (and/or every ``checkpoint_interval`` seconds of
simulated time: ``CheckpointClock``) the full state -- particles, solver, probe
history, snapshot list, run counters and every object in ``stateful`` -- goes to
``out_dir/checkpoint.h5`` (``checkpoint_rRRRR.h5``, each rank's, on N ranks). ``restart=PATH`` (with the same other arguments) resumes from
it and continues bit for bit. An in-memory copy is also kept every ``keep_every`` steps:
when the solver raises ``InstabilityError`` that last good state is written to
``out_dir/checkpoint_last_good.h5`` and the error is raised again with its step and time.
"""
from __future__ import annotations

import math
import pathlib
import time as _time

import numpy as np

from . import checkpoint as ckpt
from . import mpi as _mpi
from .balance import CountBalancer, TimeBalancer
from .balance_round import balancing_round, fluid_work
from .distributed import (BALANCE_CLOCKS, BALANCE_MODES, Halo, distribute, global_counts, make_grid,
                          owned_only, rank_path, renumber_new)
from .eisph import EISPH, InstabilityError
from .output import DEFAULT_FIELDS, SnapshotWriter
from .probes import Probes
from .run_books import CheckpointClock, NearshoreResult, RunBooks
from .slicegrid import SliceGrid


def fluid_mass(particles):
    """Total mass of the fluid particles (kind 0; an inflow buffer's, kind 2, not counted)."""
    n = particles.n
    kind = particles.kind[:n]
    return float(np.sum(particles.mass[:n][kind == 0]))


def _check(name, value, ok, allowed):
    if not ok:
        raise ValueError(f"{name}={value!r}: {allowed}")


def _escape_of(particles, params, solver=None):
    """The run's ``nearshore.escape.Escape`` for the box of ``particles`` (None: it has none,
    or no spacing is known)."""
    from .escape import Escape
    prm = params if params is not None else getattr(solver, "prm", None)
    spacing = getattr(prm, "spacing", None)
    if spacing is None:
        return None
    return Escape.of(particles, spacing, getattr(prm, "h_factor", 1.4), getattr(prm, "g", 9.81))


def _mass_error(mass_end, escaped_mass, mass_start):
    """(M_end + M_escaped - M_start) / M_start of the fluid (kind 0): what no book explains
    (0 where M_start is) where no inflow buffer turns particles into fluid and back; with one
    the coupled stage replaces it (``cases.stage_nearshore.coupled_mass_error``)."""
    return (mass_end + escaped_mass - mass_start) / mass_start if mass_start > 0 else 0.0


def _smoothing_length(solver, params):
    for obj in (solver, params):
        h = getattr(obj, "h", None)
        if h is not None and not callable(h):
            return float(h)
    raise ValueError("params: neither the solver nor its params give the smoothing length 'h'")


def _next_dt(t, dt_stable, target):
    """The step to take from t towards target: the stable dt, cut to land on target."""
    left = target - t
    if left <= dt_stable:
        return left, True
    if left < 2.0 * dt_stable:
        return 0.5 * left, False
    return dt_stable, False


class _OneRank:
    """The halo of a run on one rank: no ghosts, nothing to exchange or wait for. The solver
    keeps its own cell reorder (a ``Halo`` switches it off for its send plan)."""

    sync_s = 0.0
    sync_cpu = 0.0
    rebuilds = 0

    def before_step(self):
        pass

    def rebuild(self):
        pass

    def settle(self, changed, fields=()):
        return False


LOOP_PARTS = ("run", "mpi", "balancer", "probes", "snapshots", "escape")


def run_nearshore(particles, params, duration, out_dir=None, snapshot_every=None, probes=(),
                  fields=DEFAULT_FIELDS, progress=True, checkpoint_every=None, on_step=(),
                  start_time=0.0, restart=None, *, solver=None, stateful=None, probe_every=1,
                  keep_every=10, max_steps=None, dtype="float32", rng=None, comm=None,
                  decomposition=None, balance="time", balance_every=50, skin=None,
                  balance_clock="model", balancer_options=None, checkpoint_interval=None,
                  rebuild_every=None, domain=None):
    """Run EISPH from ``start_time`` to ``start_time + duration`` on the ranks of ``comm``
    (None: one process); returns a NearshoreResult, the same on every rank (global counts,
    mass and series), with ``ranks`` and ``imbalance``. One loop for one rank and many: on
    one rank the halo, the balancer and the step's collectives are left out.

    ``params`` is an ``EISPHParams``; a solver ``EISPH(particles, params)`` is built unless
    ``solver`` is given (one rank only). ``probes`` is a list of probe specs (see
    :mod:`nearshore.probes`) or a :class:`Probes`. ``on_step`` callbacks ``f(t, particles,
    solver)`` run after each step (inflow buffers, expanding walls, load recorders act
    there); give the stateful ones in ``stateful`` (name -> object with
    ``state``/``load_state``) so checkpoints hold them. ``max_steps`` stops after that many
    steps in this call (before the end time). ``rng`` (a numpy Generator used by the
    callbacks; each rank its own) is checkpointed too.

    Checkpoints: every ``checkpoint_every`` steps and/or ``checkpoint_interval`` s of
    simulated time (``CheckpointClock``) the full state -- particles, solver, probe history,
    snapshot list, the loop's books, every ``stateful`` part and ``rng`` -- goes to
    ``out_dir/checkpoint.h5`` (one rank) or ``out_dir/checkpoint_rRRRR.h5`` (each rank its
    owned particles, grid and balancer, right after a sleeve rebuild). ``restart =
    out_dir/checkpoint.h5`` (or, on one rank, a loaded checkpoint dict) resumes on the same
    number of ranks. A rebuild of the same owned particles is deterministic, so on one
    rank, and on N with ``balance="count"`` or ``"off"``, the resumed run is bit-identical
    to the straight one; with ``"time"`` the bounds depend on measured times.

    An instability (the solver's ``InstabilityError``, or a stable dt that is not a positive
    number) on any rank is made known to every rank in the step it happens (one allreduce a
    step on N ranks); each rank writes the last good state it kept (every ``keep_every``
    steps) to ``out_dir/checkpoint_last_good.h5`` (``_rRRRR`` on N ranks), and the lowest
    failing rank raises the error with where and when and the files named, while the
    others sleep until the job's abort (``nearshore.mpi.abort_on_error``) ends them.

    N ranks (the slice grid, DESIGN.md §1.3): ``particles`` the full set on rank 0 (others
    None), on every rank, or each rank's piece (``nearshore.setup.build_particles_on_ranks``;
    see :func:`nearshore.distributed.distribute`). ``decomposition = (nx, ny)`` (default
    (ranks, 1)); ``balance``: ``"time"`` (TimeBalancer), ``"count"`` (CountBalancer on the
    owned count) or ``"off"`` (bounds stay; the imbalance is still measured), every
    ``balance_every`` steps; ``skin`` (m, default one spacing) widens the sleeve beyond the
    support, rebuilt every ``rebuild_every`` steps or by displacement. The measured time of
    a rank is that of its step kernels: from the sleeve rebuild check to the end of
    ``solver.step``, less the time inside the halo's collectives and rebuilds (mostly
    waiting) and without the callbacks. ``balance_clock="cpu"`` takes it as process CPU
    time, ``"wall"`` as wall time; per window the balancer gets the *median* step of the
    ``balance_every`` steps. ``balance_clock="model"`` (default) balances T_r = f_r . c, the
    counts f_r (owned fluid weighted by its support's fill rho_i / rho0, the other owned
    particles, ghosts) times per-particle costs c fitted to the last ``MODEL_ROUNDS``
    rounds' measured CPU times (:func:`nearshore.balance_round.fit_step_costs`), and places
    the bounds on the cost map of the particles predicted half a window ahead
    (``placement="map"``, :func:`nearshore.balance.cost_map_bounds`; the prior
    ``PRIOR_STEP_COSTS`` before ``MAP_MIN_ROUNDS``). Why: on a shared core a rank's CPU time
    is inflated by 20-30 % in single windows (SMT, cache contention), and a balancer fed
    those times moves the bounds of a balanced load (benchmarks/bench_scaling.py --front
    --still). The recorded ``imbalance`` is always the measured one (CPU clock, or wall for
    ``"wall"``). ``balancer_options`` go to the balancer (``damping``, ``lead``,
    ``min_width``, ``placement``, ``map_lead``). The result then carries ``halo``, ``grid``,
    ``balancer``, ``round_times`` (what the balancer got, rounds x ranks), ``round_cpu``,
    ``round_wall``, ``round_counts``, ``round_feats``, ``round_model`` and ``step_costs``.
    """
    comm = _mpi.SerialComm() if comm is None else comm
    ranks = comm.size
    many = ranks > 1
    _check("duration", duration, np.isfinite(duration) and duration > 0, "must be a finite number > 0")
    _check("start_time", start_time, np.isfinite(start_time), "must be finite")
    _check("snapshot_every", snapshot_every,
           snapshot_every is None or (np.isfinite(snapshot_every) and snapshot_every > 0),
           "must be None or a number > 0 (s)")
    for name, v in (("checkpoint_every", checkpoint_every), ("max_steps", max_steps)):
        _check(name, v, v is None or (isinstance(v, (int, np.integer)) and v > 0),
               "must be None or an integer > 0 (steps)")
    for name, v in (("probe_every", probe_every), ("keep_every", keep_every),
                    ("balance_every", balance_every)):
        _check(name, v, isinstance(v, (int, np.integer)) and v > 0, "must be an integer > 0 (steps)")
    _check("balance", balance, balance in BALANCE_MODES, f"allowed are {BALANCE_MODES}")
    _check("balance_clock", balance_clock, balance_clock in BALANCE_CLOCKS,
           f"allowed are {BALANCE_CLOCKS}")
    decomposition = (ranks, 1) if decomposition is None else tuple(decomposition)
    _check("decomposition", decomposition, len(decomposition) == 2, "must be (nx, ny)")
    on_step = tuple(on_step) if not callable(on_step) else (on_step,)
    stateful = dict(stateful or {})
    for name in stateful:
        _check("stateful", name, name not in LOOP_PARTS,
               f"the names {LOOP_PARTS} are the run loop's own")
    if solver is not None and many:
        raise ValueError("solver: give params on several ranks; each rank builds its own solver")
    out = pathlib.Path(out_dir) if out_dir is not None else None
    if many:
        skin = float(params.spacing) if skin is None else float(skin)
        sleeve = 2.0 * params.h + skin       # the halo: kernel support + skin

    def own_file(name):
        """This rank's file in out_dir: ``name`` on one rank, ``stem_rRRRR.h5`` on N."""
        return rank_path(out / name, comm.rank) if many else out / name

    with _mpi.abort_on_error(comm):
        snap = None
        if restart is not None:
            if isinstance(restart, dict):
                snap = restart
            else:
                path = rank_path(restart, comm.rank) if many else restart
                snap = ckpt.load_checkpoint(path)
            meta = snap["extra"].get("mpi")
            if meta is None:
                raise ValueError(f"restart={restart}: a checkpoint of an older run loop (before "
                                 "one loop served one rank and many); run again from the start")
            if int(meta["ranks"]) != ranks:
                raise ValueError(f"restart={restart}: written on {meta['ranks']} ranks, this run "
                                 f"has {ranks}")
            P = snap["particles"]
            solver = None       # the old solver belongs to the old particles
            grid = SliceGrid.from_state(meta["grid"]) if many else None
        elif many:
            grid = make_grid(comm, particles, decomposition, sleeve, domain,
                             weigh_walls=balance == "time")
            P = distribute(comm, particles, grid)
        else:
            P, grid = particles, None
        # fluid that left the box (nearshore.escape): removed from the owned rows, booked
        # per rank, summed at the end. One already outside goes now (no ghosts yet), before
        # the solver sizes its runaway speed on it; the start mass holds it, its book too
        escape = _escape_of(P, params, solver)
        mass_start = global_counts(comm, P)["fluid_mass"]
        if escape is not None and snap is None:
            escape(P)
        if solver is None:
            solver = EISPH(P, params)
        if snap is not None:
            ckpt.restore(snap, solver)
            P = solver.p
            if escape is not None:
                if "escape" in snap["extra"]:
                    escape.load_state(snap["extra"]["escape"])
                escape(P)           # a checkpoint written before the escape existed
        prm = getattr(solver, "prm", params)
        if many:
            halo = Halo(comm, grid, P, solver, skin, rebuild_every)
            opts = dict(balancer_options or {})
            balancer = {"time": TimeBalancer, "count": CountBalancer}.get(balance)
            balancer = None if balancer is None else balancer(grid, balance_every=balance_every, **opts)
        else:
            halo, balancer = _OneRank(), None
        end_time = float(start_time) + float(duration)
        writer = SnapshotWriter(out, P.dim, fields, dtype, comm=comm if many else None) \
            if out is not None else None
        probe_set = None
        if isinstance(probes, Probes):
            probe_set = probes
        elif probes:
            with owned_only(P):
                probe_set = Probes(list(probes), P, prm.spacing, _smoothing_length(solver, params))
        books = RunBooks(mass_start)
        t = float(start_time)
        if snap is not None:
            missing = [k for k in stateful if k not in snap["extra"]]
            _check("restart", restart, not missing, f"the checkpoint lacks the state of {missing}")
            parts = {"run": books, **stateful}
            for name, obj in (("balancer", balancer), ("snapshots", writer), ("probes", probe_set)):
                if obj is not None and name in snap["extra"]:
                    parts[name] = obj
            t, _ = ckpt.restore(snap, None, parts, rng)
            if books.rebuilds is not None:
                # the count goes on from the checkpoint's (its sleeve is the one rebuilt here)
                halo.rebuilds = books.rebuilds

        def snapshot(tt):
            if writer is not None:
                with owned_only(P):
                    books.snapshot_files.append(str(writer.write(P, tt)))
            books.snapshot_times.append(tt)

        def sample(tt):
            if probe_set is not None:
                rows = P.n          # with the ghosts: the fluid-side face force reads them
                with owned_only(P):
                    probe_set.sample(P, tt, comm=comm, solver=solver, rows=rows)

        def capture(tt):
            """This rank's state: its owned particles, solver, grid, balancer and books."""
            books.rebuilds = halo.rebuilds
            books.wall_total = books.wall_before + (_time.perf_counter() - wall0)
            meta = {"ranks": ranks, "rank": comm.rank}
            if grid is not None:
                meta["grid"] = grid.state()
            extra = {"run": books, "mpi": meta, **stateful}
            for name, obj in (("escape", escape), ("balancer", balancer), ("snapshots", writer),
                              ("probes", probe_set)):
                if obj is not None:
                    extra[name] = obj
            with owned_only(P):
                return ckpt.capture(P, solver, extra, time=tt, step=books.steps, rng=rng)

        def write_checkpoint(tt):
            halo.rebuild()        # the restart rebuilds the same sleeve from the same owned rows
            # a run resumed here has no neighbour list to read: this one steps on as it will
            solver.nlist.forget()
            ckpt.write_snapshot(own_file("checkpoint.h5"), capture(tt))

        def stop_unstable(err, tt):
            """Every rank: keep the last good state; the lowest failing rank raises."""
            failing = int(_mpi.allreduce_min(float(comm.rank if err is not None else ranks), comm)) \
                if many else 0
            where = ""
            if out is not None:
                mine = ckpt.write_snapshot(own_file("checkpoint_last_good.h5"), last_good)
                where = (f"; last good state (t = {last_good['time']:.6g} s, step "
                         f"{last_good['step']}) written to {mine}")
                if many:
                    where += " and each other rank's checkpoint_last_good_rRRRR.h5 beside it"
            if many:
                comm.Barrier()          # every rank's state is on disk before the abort lands
                if comm.rank != failing:
                    _mpi.idle_barrier(comm)     # the failing rank never joins: the abort ends it
                    raise RuntimeError("the run stopped on another rank's instability")
            on = f", on rank {comm.rank} of {ranks}" if many else ""
            again = type(err)(f"{err} [run stopped at step {books.steps + 1}, t = {tt:.6g} s"
                              f"{on}{where}]")
            again.__dict__.update(err.__dict__)     # step, time, particle id, position, quantity
            again.last_good = where and own_file("checkpoint_last_good.h5")
            raise again from err

        wall0 = _time.perf_counter()
        if snap is None:
            snapshot(t)
            sample(t)
        clock = CheckpointClock(checkpoint_every, checkpoint_interval, start_time, t)
        every = snapshot_every
        bar = None
        if progress and comm.rank == 0:
            from tqdm import tqdm
            bar = tqdm(total=float(duration), initial=float(t - start_time), unit="s",
                       desc="nearshore" + (f" x{ranks}" if many else ""), dynamic_ncols=True,
                       bar_format="{desc}: {percentage:3.0f}%|{bar}| t={n:.4g}/{total:.4g} s "
                                  "[{elapsed}<{remaining}{postfix}]")
        tol = 1e-12 * max(1.0, abs(end_time))
        steps_here = 0
        owned0 = books.owned_steps
        last_good = capture(t)
        while end_time - t > tol and (max_steps is None or steps_here < max_steps):
            tic = _time.perf_counter()
            c0, s0, sc0 = _time.process_time(), halo.sync_s, halo.sync_cpu
            halo.before_step()
            dt_stable, which = solver.stable_dt()
            if not (np.isfinite(dt_stable) and dt_stable > 0):
                # the same on every rank (a global minimum): rank 0 reports it
                stop_unstable(InstabilityError(f"stable dt = {dt_stable} ({which}) at t = {t}")
                              if comm.rank == 0 else None, t)
            target = min(start_time + books.k_next * every, end_time) if every is not None else end_time
            dt, lands = _next_dt(t, dt_stable, target)
            no = P.n_owned
            failed = None
            try:
                taken = solver.step(dt)
            except InstabilityError as err:      # raised after the step's last exchange
                failed, taken = err, None
            # every rank takes part in the flag's allreduce, the failing one too
            flag = 0.0 if failed is None else 1.0
            if (_mpi.allreduce_max(flag, comm) if many else flag) > 0.0:
                stop_unstable(failed, t)
            if taken is not None and taken != dt:
                # the solver may only shorten the step; then the target was not reached
                dt, lands = float(taken), False
            # the load is the step kernels' own time: the rebuild and the halo's collectives
            # (waiting for slower ranks) and the callbacks after the step are left out
            load_wall = (_time.perf_counter() - tic) - (halo.sync_s - s0)
            load_cpu = (_time.process_time() - c0) - (halo.sync_cpu - sc0)
            load = load_wall if balance_clock == "wall" else load_cpu   # "model" fits to CPU
            if many:
                nf, wf = fluid_work(P.kind, P.density, no, 1.0 / P.rho0)
                books.win.append((load, load_wall, load_cpu, wf, no - nf, P.n - no))
            t = target if lands else t + dt
            id0 = P.next_id
            for cb in on_step:
                cb(t, P, solver)
            # particles the callbacks made (inflow rows, expanding walls) took ids from this
            # rank's counter: one Allgather makes them unique over the ranks
            renumber_new(comm, P, id0)
            if escape is not None:
                # after the callbacks; a rank that removed dropped its ghosts, so the sleeve
                # is rebuilt on every rank where any did (one allreduce_max when none did)
                halo.settle(escape(P) > 0, ())
            steps_here += 1
            books.record(dt, no, _time.perf_counter() - tic, load,
                         str(which) if dt == dt_stable else "clip")
            if books.steps % probe_every == 0:
                sample(t)
            if lands and (every is not None or end_time - t <= tol):
                snapshot(t)
                books.k_next += 1
            if many and books.steps % balance_every == 0:
                balancing_round(books, grid, P, halo, balancer, balance, balance_clock,
                               balance_every * dt, sleeve, comm)
            if out is not None and clock.due(books.steps, t):
                write_checkpoint(t)
            if books.steps % keep_every == 0:
                last_good = capture(t)
            if bar is not None:
                bar.update(dt)
                rate = (books.owned_steps - owned0) / max(_time.perf_counter() - wall0, 1e-9)
                bar.set_postfix_str(f"{rate:.3g} particle-steps/s{' on rank 0' if many else ''}, "
                                    f"n={P.n_owned}, dt={dt:.3g}", refresh=False)
        # the run's wall time over its parts (a restart's books hold the time before it)
        total_wall = books.wall_before + (_time.perf_counter() - wall0)
        if bar is not None:
            bar.close()
        if probe_set is not None and out is not None and comm.rank == 0:
            probe_set.write(out / "probes.nc")
        end = global_counts(comm, P)
        k = books.steps
        count_g = np.asarray(books.count, dtype=np.int64)
        wall_g = np.asarray(books.wall, dtype=np.float64)
        if many and k:
            count_g = np.asarray(_mpi.allreduce_sum(count_g.astype(np.float64), comm)).round().astype(np.int64)
            wall_g = np.asarray(_mpi.allreduce_max(wall_g, comm))
        m0 = books.mass_start
        escaped = None if escape is None else escape.books(comm)
        parts = {}
        if many:
            parts = dict(halo=halo, grid=grid, balancer=balancer,
                         load_per_step=np.asarray(books.loads),
                         round_times=np.asarray(books.round_times),
                         round_counts=np.asarray(books.round_counts),
                         round_wall=np.asarray(books.round_wall),
                         round_cpu=np.asarray(books.round_cpu),
                         round_feats=np.asarray(books.round_feats),
                         round_model=np.asarray(books.round_model), step_costs=list(books.costs))
        return NearshoreResult(
            particles=P, solver=solver, time=t, start_time=float(start_time), steps=k,
            particle_steps=int(count_g.sum()), particles_max=int(max(count_g.max(initial=0), end["n"])),
            dt_min=min(books.dts) if k else math.nan, dt_max=max(books.dts) if k else math.nan,
            wall_s=_mpi.allreduce_max(total_wall, comm) if many else total_wall,
            mass_start=m0, mass_end=end["fluid_mass"],
            mass_error=_mass_error(end["fluid_mass"], 0.0 if escaped is None else escaped["mass"], m0),
            escaped=escaped,
            time_per_step=wall_g, particles_per_step=count_g, dt_per_step=np.asarray(books.dts),
            dt_limit_counts=dict(books.limits), snapshot_times=list(books.snapshot_times),
            snapshot_files=list(books.snapshot_files), probes=probe_set, out_dir=out,
            checkpoint=None if out is None or not clock.on else out / "checkpoint.h5",
            ranks=ranks, imbalance=list(books.imbalance), **parts)
