"""The nearshore run loop: EISPH stepped to a duration, with snapshots, probes and checkpoints.

``run_nearshore`` advances the solver from ``start_time`` to ``start_time + duration``.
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
``out_dir/checkpoint.h5``. ``restart=PATH`` (with the same other arguments) resumes from
it and continues bit for bit. An in-memory copy is also kept every ``keep_every`` steps:
when the solver raises ``InstabilityError`` that last good state is written to
``out_dir/checkpoint_last_good.h5`` and the error is raised again with its step and time.
"""
from __future__ import annotations

import dataclasses
import math
import pathlib
import time as _time

import numpy as np

from . import checkpoint as ckpt
from .output import DEFAULT_FIELDS, SnapshotWriter
from .probes import Probes


@dataclasses.dataclass
class NearshoreResult:
    """What a nearshore run did; ``summary()`` is the ``nearshore`` block of summary.json."""

    particles: object
    solver: object
    time: float
    start_time: float
    steps: int
    particle_steps: int
    particles_max: int
    dt_min: float
    dt_max: float
    wall_s: float
    mass_start: float
    mass_end: float
    mass_error: float
    time_per_step: np.ndarray
    particles_per_step: np.ndarray
    dt_per_step: np.ndarray
    dt_limit_counts: dict
    snapshot_times: list
    snapshot_files: list
    probes: object = None
    out_dir: object = None
    checkpoint: object = None
    ranks: int = 1
    imbalance: list = dataclasses.field(default_factory=list)
    escaped: dict | None = None         # Escape.books(): fluid that left the box, by face

    @property
    def particle_steps_per_s(self):
        return self.particle_steps / self.wall_s if self.wall_s > 0 else math.nan

    def summary(self):
        return {
            "ran": True,
            "wall_s": float(self.wall_s),
            "steps": int(self.steps),
            "particles_max": int(self.particles_max),
            "particle_steps": int(self.particle_steps),
            "particle_steps_per_s": float(self.particle_steps_per_s),
            "dt_min": float(self.dt_min),
            "dt_max": float(self.dt_max),
            "dt_limits": dict(self.dt_limit_counts),
            "mass_error": float(self.mass_error),
            "escaped": self.escaped,
            "start_time": float(self.start_time),
            "end_time": float(self.time),
            "snapshots": len(self.snapshot_times),
            "ranks": int(self.ranks),
            "imbalance": [float(v) for v in self.imbalance],
            **_series(self.time_per_step, self.particles_per_step),
        }


def _series(wall, count, points=200):
    """The time-per-step against particle-count series, thinned to at most ``points`` entries
    (means over consecutive blocks of steps) for summary.json."""
    k = len(wall)
    if k == 0:
        return {"time_per_step": [], "particles": []}
    edges = np.linspace(0, k, min(points, k) + 1).astype(int)
    w = [float(np.mean(wall[a:b])) for a, b in zip(edges[:-1], edges[1:])]
    c = [float(np.mean(count[a:b])) for a, b in zip(edges[:-1], edges[1:])]
    return {"time_per_step": w, "particles": c}


class _RunBooks:
    """Counters of the run; a stateful part like any other so a restart continues them."""

    def __init__(self, mass_start):
        self.steps = 0
        self.particle_steps = 0
        self.particles_max = 0
        self.dt_min = math.inf
        self.dt_max = 0.0
        self.wall_s = 0.0
        self.mass_start = float(mass_start)
        self.limits = {}
        self.snapshot_times = []
        self._wall = np.zeros(256)
        self._count = np.zeros(256, dtype=np.int64)
        self._dt = np.zeros(256)

    def record(self, dt, n, wall, which):
        k = self.steps
        if k == self._wall.shape[0]:
            self._wall = np.concatenate([self._wall, np.zeros(k)])
            self._count = np.concatenate([self._count, np.zeros(k, dtype=np.int64)])
            self._dt = np.concatenate([self._dt, np.zeros(k)])
        self._wall[k], self._count[k], self._dt[k] = wall, n, dt
        self.steps += 1
        self.particle_steps += n
        self.particles_max = max(self.particles_max, n)
        self.dt_min = min(self.dt_min, dt)
        self.dt_max = max(self.dt_max, dt)
        self.wall_s += wall
        self.limits[which] = self.limits.get(which, 0) + 1

    def state(self):
        k = self.steps
        return {"steps": k, "particle_steps": self.particle_steps,
                "particles_max": self.particles_max, "dt_min": self.dt_min, "dt_max": self.dt_max,
                "wall_s": self.wall_s, "mass_start": self.mass_start,
                "limits": dict(self.limits), "snapshot_times": list(self.snapshot_times),
                "wall": self._wall[:k].copy(), "count": self._count[:k].copy(), "dt": self._dt[:k].copy()}

    def load_state(self, d):
        k = int(d["steps"])
        self.steps = k
        self.particle_steps = int(d["particle_steps"])
        self.particles_max = int(d["particles_max"])
        self.dt_min, self.dt_max = float(d["dt_min"]), float(d["dt_max"])
        self.wall_s = float(d["wall_s"])
        self.mass_start = float(d["mass_start"])
        self.limits = {str(a): int(b) for a, b in d["limits"].items()}
        self.snapshot_times = [float(t) for t in d["snapshot_times"]]
        cap = max(256, 2 * k)
        self._wall, self._count, self._dt = np.zeros(cap), np.zeros(cap, dtype=np.int64), np.zeros(cap)
        self._wall[:k], self._count[:k], self._dt[:k] = d["wall"], d["count"], d["dt"]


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


class CheckpointClock:
    """When a run loop writes its checkpoint: every ``steps`` steps and/or at the first step
    that reaches each multiple of ``seconds`` of simulated time after ``start_time`` (a scene's
    ``nearshore.checkpoint_every``); from a restart at t the next multiple after t."""

    def __init__(self, steps=None, seconds=None, start_time=0.0, t=None):
        _check("checkpoint_interval", seconds,
               seconds is None or (np.isfinite(seconds) and seconds > 0), "must be None or > 0 (s)")
        self.steps, self.seconds, self.start = steps, seconds, float(start_time)
        self.next_t = None
        if seconds is not None:
            self._after(self.start if t is None else float(t))

    @property
    def on(self) -> bool:
        return self.steps is not None or self.seconds is not None

    def _after(self, t):
        k = np.floor((t - self.start) / self.seconds * (1 + 1e-12) + 1e-9)
        self.next_t = self.start + (k + 1) * self.seconds

    def due(self, step: int, t: float) -> bool:
        hit = self.steps is not None and step % self.steps == 0
        if self.seconds is not None and t >= self.next_t - 1e-12 * max(1.0, abs(t)):
            self._after(t)
            hit = True
        return hit


def _make_solver(particles, params):
    from .eisph import EISPH
    return EISPH(particles, params)


def _instability_error():
    try:
        from .eisph import InstabilityError
    except ImportError:         # the solver module is not there: nothing to catch by name
        return ()
    return InstabilityError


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


def run_nearshore(particles, params, duration, out_dir=None, snapshot_every=None, probes=(),
                  fields=DEFAULT_FIELDS, progress=True, checkpoint_every=None, on_step=(),
                  start_time=0.0, restart=None, *, solver=None, stateful=None, probe_every=1,
                  keep_every=10, max_steps=None, dtype="float32", rng=None, comm=None,
                  decomposition=None, balance="time", balance_every=50, skin=None,
                  balance_clock="model", balancer_options=None, checkpoint_interval=None):
    """Run EISPH from ``start_time`` to ``start_time + duration``; returns NearshoreResult.

    ``params`` is an ``EISPHParams`` (a solver ``EISPH(particles, params)`` is built) unless
    ``solver`` is given. ``probes`` is a list of probe specs (see :mod:`nearshore.probes`)
    or a :class:`Probes`. ``on_step`` callbacks ``f(t, particles, solver)`` run after each
    step (inflow buffers act there); give the stateful ones in ``stateful`` (name ->
    object with ``state``/``load_state``) so checkpoints hold them. ``max_steps`` stops
    after that many steps in this call (before the end time). ``rng`` (a numpy
    Generator used by the callbacks) is checkpointed too.

    MPI: with ``comm`` of more than one rank the run goes over the slice grid
    (:func:`nearshore.distributed.run_distributed`): ``decomposition = (nx, ny)`` pieces
    (default (ranks, 1)), ``balance`` = "time" | "count" | "off" every ``balance_every``
    steps on the step kernels' time by ``balance_clock`` = "model" (default: per-particle
    costs fitted to the measured CPU times; see ``run_distributed``), "cpu" or "wall", ``balancer_options`` (``damping``,
    ``lead``) for the balancer, sleeve ``skin`` (m, default one spacing); ``particles`` the full set on rank 0
    (others None) or on every rank; checkpoints are per rank (``checkpoint_rRRRR.h5``) and
    ``restart=out_dir/checkpoint.h5`` resumes on the same number of ranks (each rank's
    ``stateful`` parts, e.g. its inflow buffer, in its own file). With ``comm``
    None or of one rank nothing changes.
    """
    if comm is not None and comm.size > 1:
        from .distributed import run_distributed
        return run_distributed(comm, particles, params, duration, out_dir=out_dir,
                               snapshot_every=snapshot_every, probes=probes, fields=fields,
                               progress=progress, on_step=on_step, start_time=start_time,
                               solver=solver, probe_every=probe_every, max_steps=max_steps,
                               dtype=dtype, decomposition=decomposition, balance=balance,
                               balance_every=balance_every, skin=skin, balance_clock=balance_clock,
                               balancer_options=balancer_options, checkpoint_every=checkpoint_every,
                               restart=restart, stateful=stateful, rng=rng,
                               checkpoint_interval=checkpoint_interval, keep_every=keep_every)
    _check("duration", duration, np.isfinite(duration) and duration > 0, "must be a finite number > 0")
    _check("start_time", start_time, np.isfinite(start_time), "must be finite")
    _check("snapshot_every", snapshot_every,
           snapshot_every is None or (np.isfinite(snapshot_every) and snapshot_every > 0),
           "must be None or a number > 0 (s)")
    for name, v in (("checkpoint_every", checkpoint_every), ("max_steps", max_steps)):
        _check(name, v, v is None or (isinstance(v, (int, np.integer)) and v > 0),
               "must be None or an integer > 0 (steps)")
    for name, v in (("probe_every", probe_every), ("keep_every", keep_every)):
        _check(name, v, isinstance(v, (int, np.integer)) and v > 0, "must be an integer > 0 (steps)")
    on_step = tuple(on_step) if not callable(on_step) else (on_step,)
    stateful = dict(stateful or {})
    for name in stateful:
        _check("stateful", name, name not in ("run", "probes", "snapshots", "escape"),
               "names 'run', 'probes', 'snapshots' and 'escape' are the loop's own")

    snap = None
    if restart is not None:
        snap = restart if isinstance(restart, dict) else ckpt.load_checkpoint(restart)
        particles = snap["particles"]
        solver = None       # the old solver belongs to the old particles
    escape = _escape_of(particles, params, solver)
    mass_start = fluid_mass(particles)
    if escape is not None and snap is None:
        # a particle already outside goes before the solver sizes its runaway speed on it
        escape(particles)
    if solver is None:
        solver = _make_solver(particles, params)
    dim = particles.dim
    end_time = float(start_time) + float(duration)

    out = pathlib.Path(out_dir) if out_dir is not None else None
    writer = SnapshotWriter(out, dim, fields, dtype) if out is not None else None
    if isinstance(probes, Probes):
        probe_set = probes
    elif probes:
        probe_set = Probes(list(probes), particles, params.spacing, _smoothing_length(solver, params))
    else:
        probe_set = None
    books = _RunBooks(mass_start)

    parts = dict(stateful)
    parts["run"] = books
    if escape is not None:
        parts["escape"] = escape
    if probe_set is not None:
        parts["probes"] = probe_set
    if writer is not None:
        parts["snapshots"] = writer

    t = float(start_time)
    if snap is not None:
        # probes, snapshots and the escape books (a checkpoint older than them) not in the
        # checkpoint start afresh; the rest must be there
        missing = [k for k in parts if k not in snap["extra"]
                   and k not in ("probes", "snapshots", "escape")]
        _check("restart", "checkpoint", not missing, f"the checkpoint lacks the state of {missing}")
        t, _ = ckpt.restore(snap, solver, {k: v for k, v in parts.items() if k in snap["extra"]}, rng)
        # EISPH.load_state rebuilds its own particle store: follow it, or the loop would
        # write snapshots of a set the solver no longer moves
        particles = getattr(solver, "p", particles)
        if escape is not None:
            escape(particles)       # a checkpoint written before the escape existed

    clock = CheckpointClock(checkpoint_every, checkpoint_interval, start_time, t)

    def grab(step_t):
        return ckpt.capture(particles, solver, parts, time=step_t, step=books.steps, rng=rng)

    def write_snapshot(step_t):
        if writer is not None:
            writer.write(particles, step_t)
        books.snapshot_times.append(step_t)

    if snap is None:
        write_snapshot(t)
        if probe_set is not None:
            probe_set.sample(particles, t, solver=solver)

    every = snapshot_every
    if every is not None:
        k_next = math.floor((t - start_time) / every + 1e-9) + 1
        target_snap = lambda: min(start_time + k_next * every, end_time)
    else:
        target_snap = lambda: end_time

    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=float(end_time - start_time), initial=float(t - start_time), unit="s",
                   desc="nearshore", dynamic_ncols=True,
                   bar_format="{desc}: {percentage:3.0f}%|{bar}| t={n:.4g}/{total:.4g} s "
                              "[{elapsed}<{remaining}{postfix}]")

    last_good = grab(t)
    instability = _instability_error()
    steps_here = 0
    wall0 = _time.perf_counter()
    tol = 1e-12 * max(1.0, abs(end_time))
    try:
        while end_time - t > tol and (max_steps is None or steps_here < max_steps):
            tic = _time.perf_counter()
            dt_stable, which = solver.stable_dt()
            if not (np.isfinite(dt_stable) and dt_stable > 0):
                raise _make_instability(instability, f"stable dt = {dt_stable} ({which}) at t = {t}")
            target = target_snap()
            dt, lands = _next_dt(t, dt_stable, target)
            n = int(particles.n)
            taken = solver.step(dt)
            if taken is not None and taken != dt:
                # the solver may only shorten the step; then the target was not reached
                dt, lands = float(taken), False
            t = target if lands else t + dt
            for cb in on_step:
                cb(t, particles, solver)
            if escape is not None:
                escape(particles)
            steps_here += 1
            books.record(dt, n, _time.perf_counter() - tic, str(which) if dt == dt_stable else "clip")
            if probe_set is not None and books.steps % probe_every == 0:
                probe_set.sample(particles, t, solver=solver)
            if lands and (every is not None or end_time - t <= tol):
                write_snapshot(t)
                if every is not None:
                    k_next += 1
            if out is not None and clock.due(books.steps, t):
                ckpt.write_snapshot(out / "checkpoint.h5", grab(t))
            if books.steps % keep_every == 0:
                last_good = grab(t)
            if bar is not None:
                bar.update(dt)
                wall = _time.perf_counter() - wall0
                bar.set_postfix_str(f"{books.particle_steps / max(wall, 1e-9):.3g} particle-steps/s, "
                                    f"n={particles.n}, dt={dt:.3g}", refresh=False)
    except instability as err:
        where = ""
        if out is not None:
            path = ckpt.write_snapshot(out / "checkpoint_last_good.h5", last_good)
            where = f"; last good state (t = {last_good['time']:.6g} s, step {last_good['step']}) " \
                    f"written to {path}"
        again = type(err)(f"{err} [run stopped at step {books.steps + 1}, t = {t:.6g} s{where}]")
        again.__dict__.update(err.__dict__)      # keep step, time, particle id, position, quantity
        again.last_good = where and out / "checkpoint_last_good.h5"
        raise again from err
    finally:
        if bar is not None:
            bar.close()

    if probe_set is not None and out is not None:
        probe_set.write(out / "probes.nc")
    mass_end = fluid_mass(particles)
    m0 = books.mass_start
    k = books.steps
    escaped = None if escape is None else escape.books()
    return NearshoreResult(
        particles=particles, solver=solver, time=t, start_time=float(start_time), steps=k,
        particle_steps=books.particle_steps, particles_max=max(books.particles_max, int(particles.n)),
        dt_min=books.dt_min if k else math.nan, dt_max=books.dt_max if k else math.nan,
        wall_s=books.wall_s, mass_start=m0, mass_end=mass_end,
        mass_error=_mass_error(mass_end, 0.0 if escaped is None else escaped["mass"], m0),
        escaped=escaped,
        time_per_step=books._wall[:k].copy(), particles_per_step=books._count[:k].copy(),
        dt_per_step=books._dt[:k].copy(), dt_limit_counts=dict(books.limits),
        snapshot_times=list(books.snapshot_times),
        snapshot_files=[] if writer is None else [p for _, p in writer.xdmf.steps],
        probes=probe_set, out_dir=out,
        checkpoint=None if out is None or not clock.on else out / "checkpoint.h5",
    )


def _make_instability(cls, message):
    if isinstance(cls, type):
        return cls(message)
    return FloatingPointError(message)


def validate_restart(spacing=0.01, steps=200, a=0.1):
    """Full-size restart check for ``sojo validate``: a 2D dam break (column a x 2a in a
    4a x 3a tank) run ``steps`` steps straight and run steps/2, checkpointed to disk,
    loaded into fresh objects and run steps/2 more. Passes when positions, velocities
    and pressures are bit-identical. Returns the measured differences."""
    import tempfile

    from .eisph import EISPHParams
    from .setup import build_particles

    def build():
        return build_particles(2, spacing, [0.0, 0.0], [4 * a, 3 * a],
                               fluid=[{"min": [0.0, 0.0], "max": [a, 2 * a]}])

    prm = EISPHParams(dim=2, spacing=spacing)
    whole = run_nearshore(build(), prm, duration=1e3, max_steps=steps, progress=False)
    with tempfile.TemporaryDirectory() as tmp:
        run_nearshore(build(), prm, duration=1e3, max_steps=steps // 2, out_dir=tmp,
                      checkpoint_every=steps // 2, progress=False)
        rest = run_nearshore(None, prm, duration=1e3, out_dir=tmp, max_steps=steps - steps // 2,
                             restart=pathlib.Path(tmp) / "checkpoint.h5", progress=False)
    out = {"steps": steps, "particles": int(whole.particles.n), "time": whole.time}
    same = True
    for name in ("position", "velocity", "pressure"):
        x, y = whole.particles.view(name), rest.particles.view(name)
        out[f"max_abs_diff_{name}"] = float(np.max(np.abs(x - y))) if x.size else 0.0
        same &= bool(np.array_equal(x, y))
    out["passed"] = same and rest.time == whole.time
    return out
