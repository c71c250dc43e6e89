"""cases.contract: a folder that meets DESIGN.md section 3 passes, and each way of breaking it
is reported by name (the checker can fail), through the function and the CLI."""
import json
import subprocess
import sys

import h5py
import numpy as np
import pytest
import xarray as xr

from cases.contract import problems

T = np.array([0.0, 1.0, 2.0])


def _folder(out):
    from offshore.output import write_gauges, write_offshore
    x, y = np.linspace(0.0, 4.0, 5), np.linspace(0.0, 2.0, 3)
    eta = np.zeros((3, 3, 5))
    write_offshore(out / "offshore.nc", x, y, T, eta, eta[0], eta[0], eta[0] - 1.0)
    write_gauges(out / "gauges.nc", ["g1"], T, np.zeros((3, 1)), np.zeros((3, 1)), np.zeros((3, 1)))
    xr.Dataset({"water_level": (("time", "probe"), np.zeros((3, 1))),
                "pressure": (("time", "probe"), np.zeros((3, 1))),
                "force": (("time", "face"), np.zeros((3, 1)))},
               coords={"time": ("time", T, {"units": "seconds since 1970-01-01 00:00:00"}),
                       "probe": ["p"], "face": ["F"]}).to_netcdf(out / "probes.nc")
    (out / "particles").mkdir()
    with h5py.File(out / "particles" / "step_000000.h5", "w") as h:
        h.attrs["time"] = 0.0
        for name, a in (("position", np.zeros((4, 2))), ("velocity", np.zeros((4, 2))),
                        ("pressure", np.zeros(4)), ("density", np.full(4, 1e3)),
                        ("kind", np.array([0, 1, 2, 3], np.int8)), ("id", np.arange(4))):
            h[name] = a
    (out / "particles.xdmf").write_text("<Xdmf/>")
    summary = {"scene": "t", "stages": {
        "offshore": {"ran": True, "wall_s": 1.0, "steps": 3, "cells": 15},
        "nearshore": {"ran": True, "wall_s": 1.0, "steps": 3, "particles_max": 4, "particle_steps": 12},
        "loads": {"ran": False, "reason": "the scene has no [loads] section"}},
        "effects": {"coriolis": {"on": False, "reason": "latitude 0"}}}
    (out / "summary.json").write_text(json.dumps(summary))
    return summary


def test_a_folder_that_meets_the_contract_passes(tmp_path):
    _folder(tmp_path)
    assert problems(tmp_path) == []
    # force_fluid (DESIGN.md names it; being added) is asked for only behind the flag
    assert problems(tmp_path, require_force_fluid=True) == [
        "probes.nc: variable 'force_fluid' is missing"]


def _edit_summary(out, fn):
    s = json.loads((out / "summary.json").read_text())
    fn(s)
    (out / "summary.json").write_text(json.dumps(s))


def _rewrite(path, fn):
    with xr.open_dataset(path, decode_times=False) as ds:
        new = fn(ds.load())
    new.to_netcdf(path)


def _set_kind(out, kind):
    with h5py.File(out / "particles" / "step_000000.h5", "a") as h:
        h["kind"][...] = np.asarray(kind, np.int8)


BREAKS = {
    "no scene": (lambda o: _edit_summary(o, lambda s: s.pop("scene")), "summary.json: 'scene' is missing"),
    "skipped without reason": (lambda o: _edit_summary(o, lambda s: s["stages"]["loads"].pop("reason")),
                               "stage 'loads' was skipped without a 'reason'"),
    "unknown stage": (lambda o: _edit_summary(o, lambda s: s["stages"].update(coupling={"ran": True})),
                      "unknown stage 'coupling'"),
    "no particle_steps": (lambda o: _edit_summary(o, lambda s: s["stages"]["nearshore"].pop("particle_steps")),
                          "nearshore' ran but has no 'particle_steps'"),
    "eta dims": (lambda o: _rewrite(o / "offshore.nc", lambda d: d.transpose("time", "x", "y")),
                 "offshore.nc: eta dims are ('time', 'x', 'y'), want ('time', 'y', 'x')"),
    "time in hours": (lambda o: _rewrite(o / "gauges.nc", lambda d: d.assign_coords(
        time=("time", d["time"].values, {"units": "hours since 1970-01-01"}))),
        "gauges.nc: time units are 'hours since 1970-01-01'"),
    "first snapshot late": (lambda o: _rewrite(o / "offshore.nc", lambda d: d.assign_coords(
        time=("time", d["time"].values + 5.0, d["time"].attrs))),
        "offshore.nc: the first snapshot is at t = 5.0 s, not 0"),
    "gauge not a string": (lambda o: _rewrite(o / "gauges.nc", lambda d: d.assign_coords(gauge=[7])),
                           "gauges.nc: gauge is int64, want strings"),
    "no eta_max": (lambda o: _rewrite(o / "offshore.nc", lambda d: d.drop_vars("eta_max")),
                   "offshore.nc: variable 'eta_max' is missing"),
    "x not in metres": (lambda o: _rewrite(o / "offshore.nc", lambda d: d.assign_coords(
        x=("x", d["x"].values, {"units": "km"}))), "offshore.nc: x units are 'km', want 'm'"),
    "no probes force": (lambda o: _rewrite(o / "probes.nc", lambda d: d.drop_vars("force")),
                        "probes.nc: variable 'force' is missing"),
    "kind out of range": (lambda o: _set_kind(o, [0, 1, 2, 9]), "kind holds values outside 0..3"),
    "no xdmf": (lambda o: (o / "particles.xdmf").unlink(), "particles/ exists but particles.xdmf does not"),
    "unreadable netCDF": (lambda o: (o / "boundary.nc").write_text("not netCDF"), "boundary.nc: cannot be read"),
}


@pytest.mark.parametrize("name", sorted(BREAKS))
def test_each_break_of_the_contract_is_reported(name, tmp_path):
    _folder(tmp_path)
    brk, expect = BREAKS[name]
    brk(tmp_path)
    found = problems(tmp_path)
    assert any(expect in f for f in found), found


def test_the_cli_prints_one_line_a_problem_and_exits_1(tmp_path):
    _folder(tmp_path)
    run = lambda: subprocess.run([sys.executable, "-m", "cases.contract", str(tmp_path)],
                                 capture_output=True, text=True, timeout=120)
    ok = run()
    assert ok.returncode == 0 and ok.stdout.strip() == "contract: 0 problem(s)"
    (tmp_path / "summary.json").unlink()
    bad = run()
    assert bad.returncode == 1 and bad.stdout.splitlines() == ["summary.json is missing",
                                                               "contract: 1 problem(s)"]
