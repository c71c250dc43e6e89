"""What the pipeline's stages hand each other, typed: the offshore stage's grid and maxima and
its boundary series, the nearshore stage's result and hooks, the site's maxima. One
:class:`StageContext` per run (``cases.pipeline.run_scene``); each stage fills its part."""
from __future__ import annotations

import pathlib
from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass
class MaximaMap:
    """A plan raster's nodes ``x`` (nx,), ``y`` (ny,), bed ``z`` (ny, nx) and the run's maxima
    of flow depth (m) and speed (m/s) on it, (ny, nx) or None where not tracked: the offshore
    grid, or the nearshore site raster (``cell``: its cell size, m). inundation.nc is made
    from these."""
    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    max_depth: np.ndarray | None = None
    max_speed: np.ndarray | None = None
    cell: float | None = None


@dataclass
class NearshoreOutputs:
    """The nearshore stage's run (``nearshore.run_books.NearshoreResult``), its surge-front tracker
    and the loads stage's hooks (wall-pressure recorder, front-flow monitor) or None."""
    result: Any
    front: Any = None
    load_hooks: tuple | None = None


@dataclass
class StageContext:
    """One run's hand-overs between stages. ``restart``: ``--restart`` (the offshore stage is
    read back, the nearshore one resumed); ``boundary_path``: the boundary series the
    nearshore stage is fed from (the offshore stage's boundary.nc, or ``--from``);
    ``boundary_sampler``: the offshore stage's line sampler while it runs; ``offshore``: its
    grid and maxima; ``offshore_record``: its record for the checkpoints
    (``cases.stage_offshore.OffshoreRecord``); ``nearshore``: the nearshore stage's outputs;
    ``nearshore_inundation``: the site's maxima (3D coupled runs with inundation)."""
    restart: bool = False
    boundary_path: pathlib.Path | None = None
    boundary_sampler: Any = None
    offshore: MaximaMap | None = None
    offshore_record: Any = None
    nearshore: NearshoreOutputs | None = None
    nearshore_inundation: MaximaMap | None = None
