"""The particle snapshots a run wrote (particles/step_NNNNNN(_rRRRR).h5), read back for the
report and the resolution section: grouped by saved time, and subsampled with h5py stride
slicing so that a snapshot of any size costs at most READ_CAP particles."""
from __future__ import annotations

import pathlib
import re
from dataclasses import dataclass

import numpy as np

READ_CAP = 200_000          # particles read per time slice: a 100 M snapshot is never read whole


def _particle_files(out: pathlib.Path) -> list[list[pathlib.Path]]:
    """particles/step_NNNNNN(_rRRRR).h5 grouped by step (one group per saved time)."""
    groups: dict[int, list[pathlib.Path]] = {}
    for f in sorted((out / "particles").glob("step_*.h5")):
        m = re.fullmatch(r"step_(\d+)(?:_r\d+)?\.h5", f.name)
        if m:
            groups.setdefault(int(m.group(1)), []).append(f)
    return [groups[k] for k in sorted(groups)]


@dataclass
class _Frame:
    """The particles read of one saved time: every ``stride``-th of ``total`` in each piece."""
    time: float
    position: np.ndarray
    kind: np.ndarray
    velocity: np.ndarray
    total: int
    stride: int


def _read_stride(sizes, cap: int) -> int:
    """The smallest k for which every k-th particle of each piece adds up to at most cap."""
    k = max(1, -(-sum(sizes) // cap))
    # each piece rounds its share up, so a frame of many pieces may need a little more
    while sum(-(-n // k) for n in sizes) > cap:
        k += 1
    return k


def _read_particles(paths, cap: int | None = None) -> _Frame:
    """One saved time, read with h5py stride slicing so that a snapshot of any size costs at
    most ``cap`` (default READ_CAP) particles: the position, the kind (which picks the
    fluid) and the velocity (which colours it), nothing else."""
    import h5py
    cap = READ_CAP if cap is None else cap
    files = [h5py.File(p, "r") for p in paths]
    try:
        sizes = [h["position"].shape[0] for h in files]
        k = _read_stride(sizes, cap)
        pos, kind, vel = [], [], []
        for h in files:
            P = h["position"][::k].astype(float)
            pos.append(P)
            kind.append(h["kind"][::k] if "kind" in h else np.zeros(len(P), np.int8))
            vel.append(h["velocity"][::k].astype(float) if "velocity" in h else np.zeros_like(P))
        t = float(files[-1].attrs["time"])
    finally:
        for h in files:
            h.close()
    return _Frame(t, np.concatenate(pos), np.concatenate(kind), np.concatenate(vel),
                  sum(sizes), k)
