"""Checkpoint/restart: everything a run needs to continue bit for bit, in one HDF5 file.

A checkpoint holds

* ``/particles``: every per-particle array of :meth:`Particles.state` at its own dtype
  (float64 in memory, so full precision -- snapshots in ``particles/`` are float32 and
  cannot restart a run), plus ``next_id``, ``dim``, ``rho0`` and the face table;
* ``/solver``: the solver's :meth:`state` (``EISPH.state()``) and, when the solver has a
  dataclass ``params``, those parameters;
* ``/extra/NAME``: the state of each other stateful part (inflow buffers, the load
  balancer, probes, the snapshot writer ...). ``extra`` maps a name to an object with
  ``state()`` (and later ``load_state()``) or to a plain dict;
* root attributes ``time`` and ``step`` and, if given, ``/rng``: the
  ``bit_generator.state`` of a :class:`numpy.random.Generator`.

State dicts are stored generically: a dict is a group, a numpy array a dataset at its
own dtype, a Python/numpy scalar a 0-d dataset (ints beyond int64, as in a PCG64 state,
as decimal text), strings and JSON-able lists as text, other lists as groups of items.
Loading gives back the same types (tuples come back as lists), so ``load_state(d)``
sees what ``state()`` gave.

Writing goes to ``NAME.part`` and then :func:`os.replace`, so a crash while writing
never destroys the previous checkpoint.
"""
from __future__ import annotations

import dataclasses
import json
import os
import pathlib

import h5py
import numpy as np

FORMAT = "sojo-nearshore-checkpoint"
VERSION = 1
_I64 = (-(2**63), 2**63 - 1)


def _put(group, key, value):
    """Store ``value`` under ``group[key]``, recording its Python type in ``pytype``."""
    key = str(key)
    if "/" in key or key in (".", ""):
        raise ValueError(f"state key {key!r}: keys must be non-empty and contain no '/'")
    if isinstance(value, dict):
        sub = group.create_group(key)
        sub.attrs["pytype"] = "dict"
        for k, v in value.items():
            _put(sub, k, v)
    elif isinstance(value, np.ndarray):
        if value.dtype.kind not in "biuf":
            raise ValueError(f"state '{key}': arrays of dtype {value.dtype} cannot be stored")
        d = group.create_dataset(key, data=value)
        d.attrs["pytype"] = "ndarray"
    elif isinstance(value, (bool, np.bool_)):
        group.create_dataset(key, data=np.bool_(value)).attrs["pytype"] = "bool"
    elif isinstance(value, (int, np.integer)):
        v = int(value)
        if _I64[0] <= v <= _I64[1]:
            group.create_dataset(key, data=np.int64(v)).attrs["pytype"] = "int"
        else:
            group.create_dataset(key, data=str(v)).attrs["pytype"] = "bigint"
    elif isinstance(value, (float, np.floating)):
        group.create_dataset(key, data=np.float64(value)).attrs["pytype"] = "float"
    elif isinstance(value, str):
        group.create_dataset(key, data=value).attrs["pytype"] = "str"
    elif value is None:
        group.create_dataset(key, data="null").attrs["pytype"] = "none"
    elif isinstance(value, (list, tuple)):
        try:
            text = json.dumps(value, allow_nan=True)
        except TypeError:
            sub = group.create_group(key)
            sub.attrs["pytype"] = "list"
            sub.attrs["length"] = len(value)
            for i, v in enumerate(value):
                _put(sub, str(i), v)
        else:
            group.create_dataset(key, data=text).attrs["pytype"] = "json"
    else:
        raise ValueError(f"state '{key}': values of type {type(value).__name__} cannot be stored; "
                         "give dicts, numpy arrays, numbers, strings or lists")


def _get(item):
    kind = item.attrs.get("pytype", "dict" if isinstance(item, h5py.Group) else "ndarray")
    if kind == "dict":
        return {k: _get(item[k]) for k in item.keys()}
    if kind == "list":
        return [_get(item[str(i)]) for i in range(int(item.attrs["length"]))]
    if kind == "ndarray":
        return item[()]
    value = item[()]
    if isinstance(value, bytes):
        value = value.decode()
    if kind == "bool":
        return bool(value)
    if kind == "int":
        return int(value)
    if kind == "bigint":
        return int(value)
    if kind == "float":
        return float(value)
    if kind == "str":
        return str(value)
    if kind == "none":
        return None
    if kind == "json":
        return json.loads(value)
    raise ValueError(f"checkpoint item {item.name}: unknown pytype {kind!r}")


def _particles_state(particles):
    if hasattr(particles, "state"):
        return particles.state()
    # a bare structure of arrays (tests, tools): take the known fields
    names = getattr(particles, "FIELDS", ("position", "velocity", "pressure", "density",
                                          "mass", "kind", "id", "face"))
    d = {name: np.array(getattr(particles, name)[: particles.n]) for name in names}
    d["dim"] = int(particles.dim)
    d["faces"] = [dict(f) for f in getattr(particles, "faces", [])]
    return d


def _state_of(obj):
    if obj is None:
        return None
    if isinstance(obj, dict):
        return obj
    if not hasattr(obj, "state"):
        raise ValueError(f"{type(obj).__name__} has no state(): every stateful part of a run "
                         "must provide state()/load_state()")
    return obj.state()


def capture(particles, solver=None, extra=None, *, time=0.0, step=0, rng=None):
    """An in-memory checkpoint: deep copies of every state, cheap enough every k steps.

    A solver whose state embeds its particles' (``EISPH.state()``) shares the one copy of
    them: a run keeps a last good state every few steps, and a second copy of every
    particle cost ~140 bytes a particle for nothing."""
    pstate = _particles_state(particles)        # copies already (Particles.state)
    sstate = _state_of(solver)
    if isinstance(sstate, dict) and getattr(solver, "p", None) is particles and \
            "particles" in sstate:
        sstate = {k: _copy(v) for k, v in sstate.items() if k != "particles"}
        sstate["particles"] = pstate
    else:
        sstate = _copy(sstate)
    snap = {
        "time": float(time),
        "step": int(step),
        "particles": pstate,
        "solver": sstate,
        "params": None,
        "extra": {str(k): _copy(_state_of(v)) for k, v in (extra or {}).items()},
        "rng": None if rng is None else _copy(rng.bit_generator.state),
    }
    params = getattr(solver, "params", None)
    if params is not None and dataclasses.is_dataclass(params):
        snap["params"] = _jsonable(dataclasses.asdict(params))
    return snap


def _copy(value):
    if isinstance(value, dict):
        return {k: _copy(v) for k, v in value.items()}
    if isinstance(value, np.ndarray):
        return value.copy()
    if isinstance(value, list):
        return [_copy(v) for v in value]
    if isinstance(value, tuple):
        return tuple(_copy(v) for v in value)
    return value


def _jsonable(value):
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return value


def _same_state(a, b):
    if not isinstance(a, dict) or not isinstance(b, dict) or a.keys() != b.keys():
        return False
    for k, v in a.items():
        w = b[k]
        if isinstance(v, np.ndarray) or isinstance(w, np.ndarray):
            if not (isinstance(v, np.ndarray) and isinstance(w, np.ndarray)
                    and v.dtype == w.dtype and np.array_equal(v, w)):
                return False
        elif v != w:
            return False
    return True


def write_snapshot(path, snap):
    """Write an in-memory checkpoint (from :func:`capture`) to ``path`` atomically."""
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    part = path.with_name(path.name + ".part")
    with h5py.File(part, "w") as h:
        h.attrs["format"] = FORMAT
        h.attrs["version"] = VERSION
        h.attrs["time"] = np.float64(snap["time"])
        h.attrs["step"] = np.int64(snap["step"])
        _put(h, "particles", snap["particles"])
        solver = h.create_group("solver")
        state = snap["solver"]
        if isinstance(state, dict) and _same_state(state.get("particles"), snap["particles"]):
            # EISPH.state() embeds the particle state: store it once
            state = {k: v for k, v in state.items() if k != "particles"}
            solver.attrs["particles_from_root"] = True
        if state is not None:
            _put(solver, "state", state)
        if snap.get("params") is not None:
            solver.attrs["params"] = json.dumps(snap["params"])
        _put(h, "extra", dict(snap["extra"]))
        if snap.get("rng") is not None:
            _put(h, "rng", snap["rng"])
    os.replace(part, path)
    return path


def save_checkpoint(path, particles, solver=None, extra=None, *, time=0.0, step=0, rng=None):
    """Write a checkpoint of ``particles``, ``solver`` and every part in ``extra``."""
    return write_snapshot(path, capture(particles, solver, extra, time=time, step=step, rng=rng))


def load_checkpoint(path):
    """Read a checkpoint; returns a dict.

    Keys: ``time``, ``step``, ``particles`` (a fresh :class:`Particles`),
    ``particles_state`` (its state dict), ``solver`` (the solver's state dict or None),
    ``params`` (dict or None), ``extra`` (name -> state dict), ``rng`` (bit-generator state
    or None). Give the states to fresh objects with :func:`restore` or their
    ``load_state``.
    """
    path = pathlib.Path(path)
    if not path.exists():
        raise ValueError(f"path={str(path)!r}: no such checkpoint")
    if path.stat().st_size == 0:
        raise ValueError(f"path={str(path)!r}: the checkpoint is empty (0 bytes)")
    try:
        h = h5py.File(path, "r")
    except OSError as err:
        raise ValueError(f"path={str(path)!r}: cannot be read as HDF5 ({err}); the checkpoint "
                         "is truncated, damaged or not a checkpoint") from None
    with h:
        if h.attrs.get("format") != FORMAT:
            raise ValueError(f"path={str(path)!r}: not a sojo nearshore checkpoint")
        missing = [k for k in ("particles", "solver", "extra") if k not in h] + \
            [f"attribute {k}" for k in ("time", "step") if k not in h.attrs]
        if missing:
            raise ValueError(f"path={str(path)!r}: the checkpoint lacks {', '.join(missing)} "
                             "(written incompletely?)")
        try:
            snap = {
                "time": float(h.attrs["time"]),
                "step": int(h.attrs["step"]),
                "particles_state": _get(h["particles"]),
                "solver": _get(h["solver/state"]) if "state" in h["solver"] else None,
                "params": json.loads(h["solver"].attrs["params"]) if "params" in h["solver"].attrs else None,
                "extra": _get(h["extra"]),
                "rng": _get(h["rng"]) if "rng" in h else None,
            }
        except (OSError, KeyError, ValueError, TypeError) as err:
            raise ValueError(f"path={str(path)!r}: the checkpoint's data cannot be read "
                             f"({type(err).__name__}: {err}); it is truncated or damaged") from None
        if h["solver"].attrs.get("particles_from_root", False):
            snap["solver"]["particles"] = snap["particles_state"]
    bad = [k for k, v in snap["particles_state"].items() if isinstance(v, np.ndarray)
           and v.dtype.kind == "f" and not np.all(np.isfinite(v))]
    if bad:
        raise ValueError(f"path={str(path)!r}: the checkpoint's particle fields {bad} hold NaN "
                         "or infinite values (damaged; a checkpoint is only written of a "
                         "finite state)")
    try:
        snap["particles"] = _particles_from_state(snap["particles_state"])
    except (KeyError, ValueError, TypeError, IndexError) as err:
        raise ValueError(f"path={str(path)!r}: the checkpoint's particles are inconsistent "
                         f"({type(err).__name__}: {err})") from None
    return snap


def read_header(path) -> dict:
    """What a checkpoint is of, without reading its particles: ``time``, ``step`` and the
    names of its ``extra`` parts (``extra``). Raises ValueError for a file that is not a
    complete checkpoint (missing, empty, not HDF5, not sojo's, no time/step)."""
    path = pathlib.Path(path)
    if not path.is_file() or path.stat().st_size == 0:
        raise ValueError(f"path={str(path)!r}: no checkpoint there (missing or empty)")
    try:
        with h5py.File(path, "r") as h:
            if h.attrs.get("format") != FORMAT:
                raise ValueError(f"path={str(path)!r}: not a sojo nearshore checkpoint")
            if "time" not in h.attrs or "step" not in h.attrs or "extra" not in h:
                raise ValueError(f"path={str(path)!r}: the checkpoint lacks its time, step or "
                                 "extra parts (written incompletely?)")
            return {"time": float(h.attrs["time"]), "step": int(h.attrs["step"]),
                    "extra": sorted(h["extra"].keys())}
    except OSError as err:
        raise ValueError(f"path={str(path)!r}: cannot be read as HDF5 ({err}); the checkpoint "
                         "is truncated, damaged or not a checkpoint") from None


def read_extra(path, name: str):
    """The state of one ``extra`` part of a checkpoint (what its ``state()`` gave), read alone
    (the particles are not loaded); None when the checkpoint has no part of that name."""
    path = pathlib.Path(path)
    read_header(path)
    with h5py.File(path, "r") as h:
        if name not in h["extra"]:
            return None
        return _get(h["extra"][name])


def _particles_from_state(state):
    try:
        from nearshore.particles import Particles
    except ImportError:         # the store is not there (stand-alone tools): hand back the dict
        return state
    return Particles.from_state(state)


def restore(snap, solver=None, extra=None, rng=None):
    """Load a checkpoint's states into fresh objects; returns ``(time, step)``."""
    if solver is not None:
        if snap["solver"] is None:
            raise ValueError("solver: the checkpoint holds no solver state")
        solver.load_state(snap["solver"])
    for name, obj in (extra or {}).items():
        if name not in snap["extra"]:
            raise ValueError(f"extra[{name!r}]: not in the checkpoint (has {sorted(snap['extra'])})")
        obj.load_state(snap["extra"][name])
    if rng is not None:
        if snap["rng"] is None:
            raise ValueError("rng: the checkpoint holds no RNG state")
        rng.bit_generator.state = snap["rng"]
    return snap["time"], snap["step"]
