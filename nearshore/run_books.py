"""What a nearshore run records: its books (counters and series, per rank, checkpointed),
the result it returns (``summary()`` is summary.json's ``nearshore`` block) and the clock
that says when it writes a checkpoint. The run loop itself is ``nearshore.model``.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np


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
    # N ranks only (None on one): the slice grid's parts and the balancer's rounds
    halo: object = None
    grid: object = None
    balancer: object = None
    load_per_step: np.ndarray | None = None     # this rank's measured kernel time per step
    round_times: np.ndarray | None = None       # (rounds, ranks): what the balancer got
    round_counts: np.ndarray | None = None      # (rounds, ranks): owned particles
    round_wall: np.ndarray | None = None        # (rounds, ranks): wall-clock kernel time
    round_cpu: np.ndarray | None = None         # (rounds, ranks): CPU kernel time
    round_feats: np.ndarray | None = None       # (rounds, ranks, 3): fluid, wall, ghosts
    round_model: np.ndarray | None = None       # (rounds, ranks): modelled (clock "model")
    step_costs: list | None = None              # last fitted s/particle: fluid, wall, ghost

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


class CheckpointClock:
    """When a run loop writes its checkpoint: every ``steps`` steps and/or at the first step
    that reaches each multiple of ``seconds`` of simulated time after ``start_time`` (a scene's
    ``nearshore.checkpoint_every``); from a restart at t the next multiple after t."""

    def __init__(self, steps=None, seconds=None, start_time=0.0, t=None):
        if not (seconds is None or (np.isfinite(seconds) and seconds > 0)):
            raise ValueError(f"checkpoint_interval={seconds!r}: must be None or > 0 (s)")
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


class RunBooks:
    """The run loop's counters and series (this rank's); stateful so a restart continues them."""

    def __init__(self, mass_start):
        self.mass_start = float(mass_start)
        self.steps = 0
        self.owned_steps = 0      # sum of this rank's owned particles over the steps
        self.wall, self.count, self.dts, self.loads = [], [], [], []
        self.imbalance, self.limits = [], {}
        self.round_times, self.round_counts, self.round_wall, self.round_cpu = [], [], [], []
        self.win = []             # per step of the window: load, wall, cpu, fluid, wall, ghosts
        self.round_feats, self.round_model, self.costs = [], [], []
        self.snapshot_times, self.snapshot_files = [], []
        self.k_next = 1
        self.t_load, self.n_load = 0.0, 0
        self.rebuilds = None      # the halo's sleeve rebuilds at the checkpoint (None: unknown)
        self.wall_before = 0.0    # wall time of the loop before a restart (s, this rank)
        self.wall_total = 0.0     # ... and up to the checkpoint, as written

    def record(self, dt, n, wall, load, which):
        """One step: its dt, owned particles n, wall time and measured load."""
        self.steps += 1
        self.owned_steps += n
        self.t_load += load
        self.n_load += 1
        self.wall.append(wall)
        self.loads.append(load)
        self.count.append(n)
        self.dts.append(dt)
        self.limits[which] = self.limits.get(which, 0) + 1

    def state(self):
        return {"mass_start": self.mass_start, "steps": self.steps, "wall": np.array(self.wall),
                "count": np.array(self.count, dtype=np.int64), "dts": np.array(self.dts),
                "loads": np.array(self.loads), "imbalance": np.array(self.imbalance),
                "limits": dict(self.limits), "snapshot_times": np.array(self.snapshot_times),
                "snapshot_files": [str(f) for f in self.snapshot_files], "k_next": self.k_next,
                "t_load": self.t_load, "n_load": self.n_load,
                "round_times": np.array(self.round_times), "round_counts": np.array(self.round_counts),
                "win": np.array(self.win, dtype=np.float64).reshape(-1, 6),
                "round_feats": np.array(self.round_feats, dtype=np.float64).reshape(-1, 3),
                "round_cpu": np.array(self.round_cpu, dtype=np.float64),
                "costs": np.array(self.costs),
                **({} if self.rebuilds is None else {"rebuilds": int(self.rebuilds)}),
                "wall_total": float(self.wall_total)}

    def load_state(self, d):
        self.mass_start, self.steps = float(d["mass_start"]), int(d["steps"])
        self.wall = [float(v) for v in np.atleast_1d(d["wall"])]
        self.count = [int(v) for v in np.atleast_1d(d["count"])]
        self.dts = [float(v) for v in np.atleast_1d(d["dts"])]
        self.loads = [float(v) for v in np.atleast_1d(d["loads"])]
        self.imbalance = [float(v) for v in np.atleast_1d(d["imbalance"])]
        self.limits = {str(k): int(v) for k, v in d["limits"].items()}
        self.snapshot_times = [float(v) for v in np.atleast_1d(d["snapshot_times"])]
        self.snapshot_files = list(d["snapshot_files"])
        self.k_next, self.t_load, self.n_load = int(d["k_next"]), float(d["t_load"]), int(d["n_load"])
        self.round_times = np.asarray(d.get("round_times", []), dtype=np.float64).tolist()
        self.round_counts = np.asarray(d.get("round_counts", []), dtype=np.int64).tolist()
        win = np.asarray(d.get("win", np.zeros((0, 6))), dtype=np.float64).reshape(-1, 6)
        self.win = [tuple(r) for r in win]
        nr = len(self.round_times)
        feats = np.asarray(d.get("round_feats", np.zeros((0, 3))), dtype=np.float64)
        self.round_feats = feats.reshape(nr, -1, 3).tolist() if nr else []
        self.round_cpu = np.asarray(d.get("round_cpu", []), dtype=np.float64).tolist()
        self.costs = np.asarray(d.get("costs", []), dtype=np.float64).tolist()
        self.rebuilds = None if d.get("rebuilds") is None else int(d["rebuilds"])
        self.wall_before = self.wall_total = float(d.get("wall_total", 0.0))
        self.owned_steps = int(sum(self.count))
