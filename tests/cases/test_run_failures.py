"""A run that goes unstable in the real solvers, through `sojo run`: exit status 3, summary.json
with its `failed` block (stage, where, when, which quantity) and the last good state kept.

Neither solver goes unstable for a legal setting: the offshore step follows its CFL bound
(offshore.cfl is capped at each scheme's stability limit) and every EISPH limit is computed
(nearshore.cfl <= 0.5, alpha <= ALPHA_MAX). Tried and stable: fv2, linear and nonlinear at
their largest cfl on dry- and wet-bed dam breaks (1D and radial 2D, dx = 0.0625 m),
supercritical flow (Froude 5) under the nonlinear leapfrog; EISPH at cfl = 0.5, the cubic
kernel and alpha = 0 on the 2D dam break, and a Froude-20 inflow. What ends a run is bad
data, so each test feeds the real solver data no sea makes:
* offshore: an initial-velocity file with 1e50 m/s at one column of nodes (finite, so the
  scene is read); fv2 turns it into NaN a few hundred steps later (x velocity, near x = 0);
* nearshore: `--from` a boundary series with a 300 m/s inflow; EISPH's runaway check
  (speed above 20 sqrt(2 g H)) stops the first step and writes checkpoint_last_good.h5.
"""
import json
import os
import subprocess
import sys

import numpy as np
import pytest
import xarray as xr
from tests.mpi_tools import mpiexec, needs_mpiexec

OFFSHORE = """
[scene]
name = "bad_velocity"
duration = 1.0
outputs = ["snapshots", "maxima"]
[offshore]
grid = { dx = 0.25, extent = [-50.0, 50.0, 0.0, 0.5] }
bathymetry = { profile = "flat", depth = 1.0 }
source = { type = "file", file = "init.nc", u = "u" }
snapshot_every = 0.1
"""


def sojo(*args, timeout=600):
    env = dict(os.environ, NUMBA_NUM_THREADS="1")
    return subprocess.run([sys.executable, "-m", "cases.cli", *args], capture_output=True,
                          text=True, timeout=timeout, env=env)


def test_an_offshore_instability_exits_3_with_its_failed_block_and_the_last_good_snapshots(tmp_path):
    dx = 0.25
    x = np.arange(-50.0, 50.0 + dx / 2, dx)
    y = np.arange(0.0, 0.5 + dx / 2, dx)
    u = np.zeros((y.size, x.size))
    u[:, 200] = 1e50                                    # at x = 0
    xr.Dataset({"eta": (("y", "x"), np.zeros_like(u)), "u": (("y", "x"), u)},
               coords={"x": x, "y": y}).to_netcdf(tmp_path / "init.nc")
    (tmp_path / "s.toml").write_text(OFFSHORE)
    out = tmp_path / "out"
    p = sojo("run", str(tmp_path / "s.toml"), "--out", str(out), "--quiet")
    assert p.returncode == 3, p.stdout + p.stderr
    assert "the run went unstable" in p.stderr and "Traceback" not in p.stderr
    summary = json.loads((out / "summary.json").read_text())
    f = summary["failed"]
    assert f["stage"] == "offshore" and f["error"] == "InstabilityError"
    assert f["quantity"] in ("surface_water__depth", "surface_water__x_velocity",
                             "surface_water__y_velocity", "water_surface__elevation")
    assert f["step"] > 1 and 0.0 < f["time"] < 1.0
    assert -50.0 <= f["x"] <= 50.0 and 0.0 <= f["y"] <= 0.5
    assert summary["stages"]["offshore"]["ran"] is False
    # the snapshots taken before the failure are kept, finite
    assert f["last_good"].startswith("offshore.nc")
    with xr.open_dataset(out / "offshore.nc", decode_times=False) as ds:
        times = ds["time"].values.astype(float)         # seconds since the start
        assert times.size >= 2 and times[-1] < f["time"]
        assert np.allclose(times, 0.1 * np.arange(times.size))
        assert np.all(np.isfinite(ds["eta"].values))


def _boundary_series(path, u0):
    """coupled_beach's line x = 2 (offshore y 0..0.2), still depth 2 * 0.050378 m plus a
    0.01 m rise, flowing shoreward at u0 m/s."""
    from coupling.boundary import line_points, write_boundary
    xs, ys, s = line_points([(2.0, 0.0), (2.0, 0.2)], 0.05)
    t = np.linspace(0.0, 2.0, 201)
    eta = np.full((t.size, xs.size), 0.01)
    h = 2.0 * 0.050378 + eta
    write_boundary(path, t, h, np.full_like(h, u0), np.zeros_like(h), eta, xs, ys, s,
                   {"origin_x": 0.0, "origin_y": 0.1, "rotation_deg": 0.0, "line_axis": "x"})


def test_a_nearshore_instability_exits_3_with_its_failed_block_and_the_last_good_state(tmp_path):
    _boundary_series(tmp_path / "boundary.nc", -300.0)
    out = tmp_path / "out"
    p = sojo("run", "coupled_beach", "--from", str(tmp_path / "boundary.nc"), "--set",
             "scene.duration=0.5", "--set", "nearshore.spacing=0.01", "--out", str(out), "--quiet")
    assert p.returncode == 3, p.stdout + p.stderr
    assert "EISPH instability" in p.stderr and "Traceback" not in p.stderr
    summary = json.loads((out / "summary.json").read_text())
    f = summary["failed"]
    assert f["stage"] == "nearshore" and f["error"] == "InstabilityError"
    assert "runaway limit" in f["quantity"] and f["step"] >= 1
    assert isinstance(f["particle_id"], int) and len(f["position"]) == 2
    # the particle is one of the buffer's, at the +x face x = 2 (within the 4-layer buffer)
    assert 2.0 - 5 * 0.01 <= f["position"][0] <= 2.0 + 5 * 0.01
    from nearshore.checkpoint import load_checkpoint
    snap = load_checkpoint(f["last_good"])
    assert snap["step"] < f["step"] and np.all(np.isfinite(snap["particles"].velocity))
    assert summary["stages"]["nearshore"]["ran"] is False




@pytest.mark.mpi
@needs_mpiexec
def test_a_nearshore_instability_on_two_ranks_keeps_each_ranks_last_good_state(tmp_path):
    """The same runaway inflow under `mpiexec -n 2`: the rank that owns the inflow face (the
    +x piece, rank 1) fails, every rank writes its last good state, and the summary names
    the failing rank, the quantity and the files."""
    _boundary_series(tmp_path / "boundary.nc", -300.0)
    out = tmp_path / "out"
    env = dict(os.environ, NUMBA_NUM_THREADS="1", OMP_NUM_THREADS="1")
    p = subprocess.run([mpiexec(), "-n", "2", sys.executable, "-m", "cases.cli", "run",
                        "coupled_beach", "--from", str(tmp_path / "boundary.nc"),
                        "--set", "scene.duration=0.5", "--set", "nearshore.spacing=0.01",
                        "--out", str(out), "--quiet"],
                       capture_output=True, text=True, timeout=600, env=env)
    assert p.returncode != 0, p.stdout + p.stderr
    assert "[rank 1/2] InstabilityError" in p.stderr
    f = json.loads((out / "summary.json").read_text())["failed"]
    assert f["stage"] == "nearshore" and f["error"] == "InstabilityError"
    assert f["rank"] == 1 and f["ranks"] == 2
    assert "runaway limit" in f["quantity"] and f["step"] >= 1
    assert 2.0 - 5 * 0.01 <= f["position"][0] <= 2.0 + 5 * 0.01
    assert f["last_good"].endswith("checkpoint_last_good_r0001.h5")
    assert "on rank 1 of 2" in f["message"]
    from nearshore.checkpoint import load_checkpoint
    for r in (0, 1):
        snap = load_checkpoint(out / f"checkpoint_last_good_r{r:04d}.h5")
        assert snap["step"] < f["step"] and snap["particles"].n > 0
        assert np.all(np.isfinite(snap["particles"].velocity[:snap["particles"].n]))
        assert int(snap["extra"]["mpi"]["rank"]) == r


@pytest.mark.parametrize("bad", ["truncated", "garbage", "empty", "nan", "time_backwards"])
def test_a_damaged_boundary_series_is_refused_before_anything_runs(tmp_path, bad):
    good = tmp_path / "good.nc"
    _boundary_series(good, -0.1)
    f = tmp_path / "b.nc"
    data = good.read_bytes()
    if bad == "truncated":
        f.write_bytes(data[: len(data) // 2])
    elif bad == "garbage":
        f.write_bytes(bytes(range(256)) * 20)
    elif bad == "empty":
        f.write_bytes(b"")
    else:
        with xr.open_dataset(good, decode_times=False) as ds:
            ds = ds.load()
        if bad == "nan":
            ds["u"][3, 1] = np.nan
        else:
            t = ds["time"].values.copy()
            t[5] = t[2]
            ds = ds.assign_coords(time=t)
        ds.to_netcdf(f)
    want = {"truncated": "cannot be read as netCDF", "garbage": "cannot be read as netCDF",
            "empty": "the file is empty", "nan": "'u' holds 1 NaN",
            "time_backwards": "time must increase"}[bad]
    for cmd in ("plan", "run"):
        p = sojo(cmd, "coupled_beach", "--from", str(f), "--out", str(tmp_path / "out"))
        assert p.returncode == 2, p.stdout + p.stderr
        assert want in p.stderr and f"--from {f}" in p.stderr and "Traceback" not in p.stderr
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("keep", [0.5, 0.05])
def test_a_truncated_checkpoint_is_refused_with_what_is_wrong(tmp_path, keep):
    from nearshore.checkpoint import save_checkpoint
    from nearshore.eisph import EISPHParams
    from nearshore.model import run_nearshore
    from nearshore.setup import build_particles
    P = build_particles(2, 0.02, [0.0, 0.0], [0.4, 0.3],
                        fluid=[{"min": [0.0, 0.0], "max": [0.1, 0.2]}])
    good = save_checkpoint(tmp_path / "checkpoint.h5", P, time=0.1, step=3)
    cut = tmp_path / "cut.h5"
    cut.write_bytes(good.read_bytes()[: int(good.stat().st_size * keep)])
    with pytest.raises(ValueError, match="cannot be read as HDF5.*truncated"):
        run_nearshore(None, EISPHParams(2, 0.02), 0.01, restart=cut, progress=False)


def test_a_checkpoint_with_damaged_values_is_refused(tmp_path):
    import h5py

    from nearshore.checkpoint import load_checkpoint, save_checkpoint
    from nearshore.setup import build_particles
    P = build_particles(2, 0.02, [0.0, 0.0], [0.4, 0.3],
                        fluid=[{"min": [0.0, 0.0], "max": [0.1, 0.2]}])
    path = save_checkpoint(tmp_path / "checkpoint.h5", P, time=0.1, step=3)
    with h5py.File(path, "r+") as h:
        h["particles/velocity"][4, 0] = np.nan
    with pytest.raises(ValueError, match=r"particle fields \['velocity'\] hold NaN"):
        load_checkpoint(path)
    with h5py.File(path, "r+") as h:
        del h["extra"]
    with pytest.raises(ValueError, match="lacks extra"):
        load_checkpoint(path)
