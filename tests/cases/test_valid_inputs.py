"""Inputs that are valid are accepted: a dry flat bed (Ritter's dam break) and a source file
whose coordinates miss the grid's edge by rounding (numpy.arange); one that really falls
short of the grid is still refused when the scene is read, with exit status 2."""
import json
import os
import subprocess
import sys

import numpy as np
import xarray as xr

RITTER = """
[scene]
name = "ritter_dry"
duration = 2.0
outputs = ["snapshots", "maxima", "gauges"]
reference = "ritter"
[offshore]
grid = { dx = 0.25, extent = [-50.0, 50.0, 0.0, 0.5] }
bathymetry = { profile = "flat", depth = 0.0 }
source = { type = "dam_break", x0 = 0.0, h_left = 1.0, h_right = 0.0 }
scheme = "fv2"
boundaries = { west = "open", east = "open", south = "wall", north = "wall" }
gauges = [ { name = "dam", x = 0.0, y = 0.25 } ]
"""

FILE_SOURCE = """
[scene]
name = "file_source"
duration = 0.2
outputs = ["maxima"]
[offshore]
grid = {{ dx = 0.35, extent = [-5.0, {x1}, 0.0, 0.7] }}
bathymetry = {{ profile = "flat", depth = 1.0 }}
source = {{ type = "file", file = "init.nc" }}
"""


def sojo(*args, timeout=300):
    env = dict(os.environ, NUMBA_NUM_THREADS="1")
    return subprocess.run([sys.executable, "-m", "cases.cli", *args], capture_output=True,
                          text=True, timeout=timeout, env=env)


def test_a_dam_break_onto_a_dry_flat_bed_runs_and_meets_ritter(tmp_path):
    scene = tmp_path / "ritter.toml"
    scene.write_text(RITTER)
    plan = sojo("plan", str(scene))
    assert plan.returncode == 0, plan.stderr
    run = sojo("run", str(scene), "--out", str(tmp_path / "out"), "--quiet")
    assert run.returncode == 0, run.stderr
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    check = summary["checks"]["ritter_dam_break"]
    # Ritter (1892): L1 error of the depth at t = 2 s; first-order at the dry front, so
    # 0.25 m cells give a few 1e-3 (measured 2.5e-3), the scene check's bound is 1 %
    assert check["error"] < 0.005 and check["passed"]
    assert summary["stages"]["offshore"]["mass_error"] < 1e-12


def _source_file(path, x):
    y = np.arange(0.0, 0.7 + 0.35 / 2, 0.35)
    X, _ = np.meshgrid(x, y)
    eta = 0.01 * np.exp(-((X - 30.0) / 3.0) ** 2)
    xr.Dataset({"eta": (("y", "x"), eta)}, coords={"x": x, "y": y}).to_netcdf(path)


def test_a_source_file_on_arange_coordinates_covers_the_grid(tmp_path):
    # np.arange(-5, 78.3 + dx/2, dx) ends at 78.29999999999991, the grid's last node is 78.3
    x = np.arange(-5.0, 78.3 + 0.35 / 2, 0.35)
    assert x[-1] < -5.0 + 0.35 * 238
    _source_file(tmp_path / "init.nc", x)
    scene = tmp_path / "s.toml"
    scene.write_text(FILE_SOURCE.format(x1=78.3))
    assert sojo("plan", str(scene)).returncode == 0
    run = sojo("run", str(scene), "--out", str(tmp_path / "out"), "--quiet")
    assert run.returncode == 0, run.stderr
    with xr.open_dataset(tmp_path / "out" / "offshore.nc") as ds:
        # the Gaussian's crest (0.01 m at x = 30) is in the first snapshot
        assert abs(float(ds["eta"].isel(time=0).max()) - 0.01) < 1e-4


def test_a_source_file_short_of_the_grid_is_refused_when_read(tmp_path):
    x = np.arange(-5.0, 78.3 - 0.35 / 2, 0.35)       # one cell short at the east edge
    _source_file(tmp_path / "init.nc", x)
    scene = tmp_path / "s.toml"
    scene.write_text(FILE_SOURCE.format(x1=78.3))
    p = sojo("plan", str(scene))
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert "[offshore.source] file = 'init.nc'" in p.stderr and "covers x -5..77.95" in p.stderr
