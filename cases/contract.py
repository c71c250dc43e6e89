"""Check a `sojo run` output folder against the public contract (DESIGN.md section 3).

    python -m cases.contract OUT_DIR [--require-force-fluid]

Checks the names, dimensions and units the contract fixes, for whichever files the run
wrote (a file that is absent is not a problem: the scene may not ask for it); prints one
line per problem and exits 1 if there is any. It does not judge the physics.

What is checked, file by file:

- ``summary.json``: ``scene``; ``stages`` a non-empty object of ``offshore``, ``nearshore``,
  ``loads``, each with ``ran``; a stage that ran has ``wall_s`` and ``steps`` (offshore also
  ``cells``, nearshore ``particles_max`` and ``particle_steps``), one that did not has a
  ``reason``; ``effects`` entries (if any) each say ``on``.
- ``offshore.nc``: ``eta(time, y, x)``, ``eta_max(y, x)``, ``arrival_time(y, x)``, ``z(y, x)``;
  ``x``, ``y`` in m; ``time`` in seconds, the first snapshot at t = 0.
- ``gauges.nc``: ``eta(time, gauge)``, ``u``, ``v``; ``gauge`` a string coordinate.
- ``boundary.nc``: ``h(time, point)``, ``u``, ``v``, ``x(point)``, ``y(point)``.
- ``probes.nc``: ``water_level(time, probe)``, ``pressure(time, probe)``,
  ``force(time, face)``; ``force_fluid(time, face)`` only with ``require_force_fluid``
  (DESIGN names it; it is being added, so its absence is not yet reported by default).
- ``inundation.nc``: ``max_depth(y, x)``, ``max_speed(y, x)`` and the variable saying which
  model each cell came from (``model``, with ``flag_values``/``flag_meanings``).
- ``loads.nc``: ``force(time, face)``, ``displacement_max``, ``von_mises_max``; beside it
  ``structure.vtu``.
- ``particles/step_*.h5``: ``position`` (N x dim), ``velocity`` (N x dim), ``pressure``,
  ``density``, ``kind`` (values 0..3), ``id``, root attribute ``time``; ``particles.xdmf``.

Time is "in seconds": the unit ``s`` or CF's ``seconds since <epoch>`` (sojo writes the
latter; the files are read with ``decode_times=False`` so the numbers are the seconds).
"""
from __future__ import annotations

import argparse
import json
import pathlib
import sys

STAGES = ("offshore", "nearshore", "loads")


def problems(out_dir, require_force_fluid: bool = False) -> list[str]:
    """Every way the folder ``out_dir`` departs from DESIGN.md section 3, one line each."""
    out = pathlib.Path(out_dir)
    if not out.is_dir():
        return [f"{out}: not a folder"]
    found: list[str] = []
    found += _summary(out)
    found += _offshore(out / "offshore.nc")
    found += _netcdf(out / "gauges.nc", {"eta": ("time", "gauge"), "u": ("time", "gauge"),
                                         "v": ("time", "gauge")}, string_coord="gauge")
    found += _netcdf(out / "boundary.nc", {"h": ("time", "point"), "u": ("time", "point"),
                                           "v": ("time", "point"), "x": ("point",),
                                           "y": ("point",)})
    want = {"water_level": ("time", "probe"), "pressure": ("time", "probe"),
            "force": ("time", "face")}
    if require_force_fluid:
        want["force_fluid"] = ("time", "face")
    found += _netcdf(out / "probes.nc", want)
    found += _inundation(out / "inundation.nc")
    found += _netcdf(out / "loads.nc", {"force": ("time", "face"), "displacement_max": None,
                                        "von_mises_max": None})
    if (out / "loads.nc").exists() and not (out / "structure.vtu").exists():
        found.append("loads.nc exists but structure.vtu does not")
    found += _particles(out)
    return found


def _summary(out):
    path = out / "summary.json"
    if not path.exists():
        return ["summary.json is missing"]
    try:
        s = json.loads(path.read_text())
    except ValueError as err:
        return [f"summary.json: not valid JSON ({err})"]
    found = []
    if "scene" not in s:
        found.append("summary.json: 'scene' is missing")
    stages = s.get("stages")
    if not isinstance(stages, dict) or not stages:
        return found + ["summary.json: 'stages' must be a non-empty object"]
    for name, st in stages.items():
        if name not in STAGES:
            found.append(f"summary.json: unknown stage '{name}' (allowed: {', '.join(STAGES)})")
            continue
        if not isinstance(st, dict) or "ran" not in st:
            found.append(f"summary.json: stage '{name}' has no 'ran'")
            continue
        if st["ran"]:
            need = ["wall_s", "steps"] + {"offshore": ["cells"],
                                          "nearshore": ["particles_max", "particle_steps"]}.get(name, [])
            found += [f"summary.json: stage '{name}' ran but has no '{k}'" for k in need if k not in st]
        elif not st.get("reason"):
            found.append(f"summary.json: stage '{name}' was skipped without a 'reason'")
    effects = s.get("effects", {})
    if not isinstance(effects, dict):
        found.append("summary.json: 'effects' must be an object")
    else:
        found += [f"summary.json: effect '{k}' has no 'on'" for k, e in effects.items()
                  if not isinstance(e, dict) or "on" not in e]
    return found


def _open(path):
    import xarray as xr
    return xr.open_dataset(path, decode_times=False)


def _time_in_seconds(name, ds):
    if "time" not in ds.coords:
        return [f"{name}: coordinate 'time' is missing"]
    units = str(ds["time"].attrs.get("units", ""))
    if units != "s" and not units.startswith("seconds since "):
        return [f"{name}: time units are {units!r}, want 's' or 'seconds since <epoch>'"]
    return []


def _metres(name, ds, coords):
    found = []
    for c in coords:
        if c not in ds.variables:
            found.append(f"{name}: coordinate '{c}' is missing")
        elif ds[c].attrs.get("units") != "m":
            found.append(f"{name}: {c} units are {ds[c].attrs.get('units')!r}, want 'm'")
    return found


def _variables(name, ds, want):
    found = []
    for v, dims in want.items():
        if v not in ds.variables:
            found.append(f"{name}: variable '{v}' is missing")
        elif dims is not None and tuple(ds[v].dims) != tuple(dims):
            found.append(f"{name}: {v} dims are {tuple(ds[v].dims)}, want {tuple(dims)}")
    return found


def _netcdf(path, want, string_coord=None):
    if not path.exists():
        return []
    try:
        ds = _open(path)
    except Exception as err:      # a file that cannot be read is the problem to report
        return [f"{path.name}: cannot be read ({type(err).__name__}: {err})"]
    with ds:
        found = _variables(path.name, ds, want)
        if any("time" in (d or ()) for d in want.values()):
            found += _time_in_seconds(path.name, ds)
        if string_coord is not None:
            if string_coord not in ds.coords:
                found.append(f"{path.name}: coordinate '{string_coord}' is missing")
            elif ds[string_coord].dtype.kind not in "OUS":
                found.append(f"{path.name}: {string_coord} is {ds[string_coord].dtype}, want strings")
    return found


def _offshore(path):
    want = {"eta": ("time", "y", "x"), "eta_max": ("y", "x"), "arrival_time": ("y", "x"),
            "z": ("y", "x")}
    found = _netcdf(path, want)
    if not path.exists() or any("cannot be read" in f for f in found):
        return found
    with _open(path) as ds:
        found += _metres(path.name, ds, ("x", "y"))
        if "time" in ds.coords and ds["time"].size and abs(float(ds["time"][0])) > 1e-9:
            found.append(f"offshore.nc: the first snapshot is at t = {float(ds['time'][0])} s, not 0")
    return found


def _inundation(path):
    found = _netcdf(path, {"max_depth": ("y", "x"), "max_speed": ("y", "x"), "model": ("y", "x")})
    if not path.exists() or any("cannot be read" in f for f in found):
        return found
    with _open(path) as ds:
        found += _metres(path.name, ds, ("x", "y"))
        if "model" in ds and not {"flag_values", "flag_meanings"} <= set(ds["model"].attrs):
            found.append("inundation.nc: model has no flag_values/flag_meanings saying which "
                         "model each value names")
    return found


def _particles(out):
    folder = out / "particles"
    steps = sorted(folder.glob("*.h5")) if folder.is_dir() else []
    if not steps:
        return []
    import h5py
    import numpy as np
    found = []
    for f in (steps[0], steps[-1]) if len(steps) > 1 else steps:
        try:
            h = h5py.File(f, "r")
        except OSError as err:
            found.append(f"particles/{f.name}: cannot be read ({err})")
            continue
        with h:
            for d in ("position", "velocity", "pressure", "density", "kind", "id"):
                if d not in h:
                    found.append(f"particles/{f.name}: dataset '{d}' is missing")
            if "time" not in h.attrs:
                found.append(f"particles/{f.name}: root attribute 'time' is missing")
            if "position" in h:
                n, dim = (h["position"].shape + (0,))[:2]
                if h["position"].ndim != 2 or dim not in (2, 3):
                    found.append(f"particles/{f.name}: position is {h['position'].shape}, want (N, 2|3)")
                for d in ("velocity",):
                    if d in h and h[d].shape != h["position"].shape:
                        found.append(f"particles/{f.name}: {d} is {h[d].shape}, want {h['position'].shape}")
                for d in ("pressure", "density", "kind", "id", "rank"):
                    if d in h and h[d].shape != (n,):
                        found.append(f"particles/{f.name}: {d} is {h[d].shape}, want ({n},)")
            if "kind" in h and not np.isin(h["kind"][:], [0, 1, 2, 3]).all():
                found.append(f"particles/{f.name}: kind holds values outside 0..3")
    if not (out / "particles.xdmf").exists():
        found.append("particles/ exists but particles.xdmf does not")
    return found


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m cases.contract",
                                 description="Check a sojo output folder against DESIGN.md section 3.")
    ap.add_argument("out_dir")
    ap.add_argument("--require-force-fluid", action="store_true",
                    help="report a probes.nc without force_fluid(time, face)")
    a = ap.parse_args(argv)
    bad = problems(a.out_dir, require_force_fluid=a.require_force_fluid)
    for line in bad:
        print(line)
    print(f"contract: {len(bad)} problem(s)")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
