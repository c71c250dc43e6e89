"""`sojo run SCENE --out DIR --restart` of a coupled scene (offshore -> boundary.nc -> inflow
particles -> 3D EISPH -> loads): a run on 2 ranks killed right after a nearshore checkpoint
and resumed with --restart writes what the unbroken run writes, bit for bit -- the particle
files and their index, probes.nc, loads.nc and structure.vtu, inundation.nc (the site's
maxima) and summary.json's counters. The offshore stage is not run again: its outputs in DIR
(offshore.nc, gauges.nc, boundary.nc) and its record in the checkpoint are reused, and a
folder that lacks them, or a scene that is not the one that wrote them, is refused before
anything runs. The state each stateful callback keeps goes through a checkpoint file and
back exactly (tests without mpiexec, below).

The split: the first run's `sojo` ends every rank with os._exit right after the first
checkpoint at or past STOP_AT (a job killed by its scheduler there: no probes.nc, loads.nc
or summary.json). STOP_AT lies inside the loads' filter window around t* (spike_duration
0.1 s, t* the last full window: the water reaches B1 at 1.30 s, and the filter decides only
on windows inside the record, so the run goes on to 1.45 s), so the wall-pressure record before the restart enters the FEM load:
with the recorder left out of the checkpoint, loads.nc's response and structure.vtu differ
(checked when this test was written); without the site's inundation maxima,
inundation.nc's site_max_depth and site_max_speed differ."""
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
import xarray as xr
from tests.mpi_tools import mpiexec, needs_mpiexec

# a 3D site 0.8 m x 0.2 m at 0.02 m (about 2900 particles at the end): the solitary wave of
# the offshore channel enters at x = 1.6 m from t = 0.61 s, runs up the 1:5 site and loads
# the building B1 on the shore from t = 1.30 s (the run: 1.45 s)
SCENE = """
[scene]
name = "tiny_coupled_site"
description = "tiny 3D coupled site: offshore -> inflow -> EISPH run-up onto a loaded building"
duration = 1.45
outputs = ["maxima", "gauges", "boundary", "particles", "probes", "inundation", "loads"]

[offshore]
grid = { dx = 0.05, extent = [-1.0, 8.0, 0.0, 0.3] }
bathymetry = { profile = "plane_beach", depth = 0.3, slope = 0.05, shore_x = 0.0 }
source = { type = "solitary", height = 0.03, x0 = 3.0, direction = "west" }
boundaries = { west = "wall", east = "open", south = "wall", north = "wall" }
gauges = [ { name = "line", x = 1.6, y = 0.15 } ]

[coupling]
line = { x = 1.6 }
origin = [0.0, 0.05]
threshold = 0.002

[nearshore]
dimension = 3
spacing = 0.02
domain = { min = [0.8, 0.0, -0.1], max = [1.6, 0.2, 0.16] }
terrain = { slope = 0.2, shore_x = 1.2 }
open = ["top", "east"]
checkpoint_every = 0.05
snapshot_every = 0.05
# the count balancer: bounds from particle counts, the same in every run (the time
# balancer's depend on measured times, so no two runs need share them)
decomposition = { balance = "count", balance_every = 20 }

[[nearshore.buildings]]
name = "B1"
min = [0.97, 0.06, 0.0]
max = [1.15, 0.14, 0.12]
wall = 0.04

[loads]
buildings = ["B1"]
material = { E = 3.0e10, nu = 0.2 }
spike_duration = 0.1
"""

STOP_AT = 1.3           # s: the run is killed after its checkpoint at t = 1.31 s (step 231)

# `sojo` killed on every rank right after its first nearshore checkpoint at or past
# SOJO_TEST_STOP_AT seconds (each rank writes its file of that step, then they meet and end)
STOPPER = '''
import os, sys
import nearshore.checkpoint as ckpt
STOP = float(os.environ["SOJO_TEST_STOP_AT"])
_write = ckpt.write_snapshot
def write_then_stop(path, snap):
    out = _write(path, snap)
    if "last_good" not in str(path) and snap["time"] >= STOP:
        from cases.pipeline import launched_ranks
        if launched_ranks() > 1:
            from nearshore import mpi
            mpi.comm().Barrier()
        os._exit(0)
    return out
ckpt.write_snapshot = write_then_stop
from cases.cli import main
sys.exit(main())
'''






def sojo(*args, ranks=None, script=None, env=None, timeout=600):
    cmd = [sys.executable, *(["-m", "cases.cli"] if script is None else [str(script)]), *args]
    if ranks:
        cmd = [mpiexec(), "-n", str(ranks)] + cmd
    env = dict(os.environ, NUMBA_NUM_THREADS="1", OMP_NUM_THREADS="1", **(env or {}))
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env)


@pytest.fixture(scope="module")
def split_runs(tmp_path_factory):
    """The unbroken run, the killed one (kept as it was left, for the refusals) and the
    killed one resumed, all on 2 ranks."""
    base = tmp_path_factory.mktemp("restart_coupled")
    scene = base / "tiny_coupled_site.toml"
    scene.write_text(SCENE)
    stopper = base / "stop_at_checkpoint.py"
    stopper.write_text(STOPPER)
    whole, split, killed = base / "whole", base / "split", base / "killed"
    p = sojo("run", str(scene), "--out", str(whole), "--quiet", ranks=2)
    assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-4000:]
    p = sojo("run", str(scene), "--out", str(split), "--quiet", ranks=2, script=stopper,
             env={"SOJO_TEST_STOP_AT": str(STOP_AT)})
    assert sorted(f.name for f in split.glob("checkpoint_r*.h5")) == \
        ["checkpoint_r0000.h5", "checkpoint_r0001.h5"], p.stdout[-2000:] + p.stderr[-4000:]
    assert not (split / "summary.json").exists() and not (split / "loads.nc").exists()
    shutil.copytree(split, killed)
    offshore_files = {n: (split / n).stat().st_mtime_ns
                      for n in ("offshore.nc", "gauges.nc", "boundary.nc")}
    p = sojo("run", str(scene), "--out", str(split), "--quiet", "--restart", ranks=2)
    assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-4000:]
    return scene, whole, split, killed, offshore_files


def _same_netcdf(a, b):
    with xr.open_dataset(a, decode_times=False) as A, xr.open_dataset(b, decode_times=False) as B:
        assert sorted(A.variables) == sorted(B.variables), a.name
        for v in A.variables:
            assert np.array_equal(A[v].values, B[v].values, equal_nan=A[v].dtype.kind == "f"), \
                (a.name, v)
        return dict(A.sizes)


@pytest.mark.mpi
@needs_mpiexec
def test_a_coupled_run_killed_and_resumed_on_two_ranks_writes_what_the_unbroken_run_writes(
        split_runs):
    _, whole, split, _, offshore_files = split_runs
    fa = sorted((whole / "particles").glob("*.h5"))
    fb = sorted((split / "particles").glob("*.h5"))
    assert [f.name for f in fa] == [f.name for f in fb] and len(fa) >= 20    # 2 ranks x steps
    for a, b in zip(fa, fb):
        with h5py.File(a) as A, h5py.File(b) as B:
            assert sorted(A) == sorted(B) and A.attrs["time"] == B.attrs["time"]
            for k in A:
                assert np.array_equal(A[k][...], B[k][...]), (a.name, k)
    assert (whole / "particles.xdmf").read_text() == (split / "particles.xdmf").read_text()
    assert _same_netcdf(whole / "probes.nc", split / "probes.nc")["time"] > 200
    _same_netcdf(whole / "loads.nc", split / "loads.nc")
    assert (whole / "structure.vtu").read_bytes() == (split / "structure.vtu").read_bytes()
    _same_netcdf(whole / "inundation.nc", split / "inundation.nc")
    with xr.open_dataset(split / "inundation.nc") as ds:
        assert np.nanmax(ds["site_max_depth"].values) > 0      # the site's land was flooded
    sa = json.loads((whole / "summary.json").read_text())
    sb = json.loads((split / "summary.json").read_text())
    # the offshore stage was not run again: its block is the killed run's, its files too
    assert sb["restart"]["checkpoint"] == "checkpoint_r0000.h5"
    assert sb["restart"]["time"] >= STOP_AT and "not run again" in sb["restart"]["offshore"]
    oa, ob = sa["stages"]["offshore"], sb["stages"]["offshore"]
    clock = ("wall_s", "setup_s", "cell_updates_per_s")
    assert ob["ran"] and {k: v for k, v in oa.items() if k not in clock} == \
        {k: v for k, v in ob.items() if k not in clock}
    for name, mtime in offshore_files.items():
        assert (split / name).stat().st_mtime_ns == mtime, name     # left as they were
        _same_netcdf(whole / name, split / name)
    assert sa["effects"] == sb["effects"] and sa["checks"] == sb["checks"]
    na, nb = sa["stages"]["nearshore"], sb["stages"]["nearshore"]
    for k in ("steps", "particle_steps", "particles_max", "particles_start", "particles_end",
              "particles", "dt_min", "dt_max", "dt_limits", "start_time", "end_time", "snapshots",
              "mass_error", "fluid_mass_end", "escaped", "decomposition", "imbalance_particles",
              "sleeve_rebuilds", "walls"):
        assert na.get(k) == nb.get(k), k
    assert nb["steps"] > 200 and nb["ranks"] == 2
    ca, cb = sa["coupling"], sb["coupling"]
    assert ca["particles_created"] > 100
    for k in ca:
        if k != "boundary":         # the path of its folder's boundary.nc
            assert ca[k] == cb[k] or (ca[k] != ca[k] and cb[k] != cb[k]), k      # nan == nan
    la, lb = sa["stages"]["loads"]["buildings"]["B1"], sb["stages"]["loads"]["buildings"]["B1"]
    assert la["loaded"] and la == lb


def _refusal(scene, folder, *extra):
    p = sojo("run", str(scene), "--out", str(folder), "--restart", "--quiet", *extra, ranks=2,
             timeout=300)
    assert p.returncode == 2, p.stdout[-2000:] + p.stderr[-4000:]
    assert "Traceback" not in p.stderr
    return p.stderr


@pytest.mark.mpi
@needs_mpiexec
def test_a_restart_without_the_offshore_outputs_or_of_another_scene_is_refused(split_runs,
                                                                              tmp_path):
    scene, _, _, killed, _ = split_runs

    def copy(name):
        d = tmp_path / name
        shutil.copytree(killed, d)
        return d

    d = copy("no_offshore_nc")
    (d / "offshore.nc").unlink()
    err = _refusal(scene, d)
    assert "lacks the offshore stage's outputs offshore.nc" in err and "not run again" in err
    d = copy("no_boundary")
    (d / "boundary.nc").unlink()
    assert "boundary.nc" in _refusal(scene, d)
    d = copy("cut_boundary")                    # half a file: not the complete series
    data = (d / "boundary.nc").read_bytes()
    (d / "boundary.nc").write_bytes(data[: len(data) // 2])
    err = _refusal(scene, d)
    assert "boundary.nc is not the complete hand-over series" in err
    # another duration: the offshore outputs in the folder are not this scene's
    err = _refusal(scene, killed, "--set", "scene.duration=1.6")
    assert "scene.duration" in err and "1.45" in err and "1.6" in err
    # the ranks' files of two different steps (a kill while they were being written)
    d = copy("torn")
    with h5py.File(d / "checkpoint_r0001.h5", "r+") as h:
        h.attrs["step"] = h.attrs["step"] - 20
    err = _refusal(scene, d)
    assert "not of one step" in err and "checkpoint_r0001.h5" in err
    # a checkpoint without the offshore stage's record (a nearshore-only run's, say)
    d = copy("no_record")
    for r in (0, 1):
        with h5py.File(d / f"checkpoint_r000{r}.h5", "r+") as h:
            del h["extra/offshore_stage"]
    assert "holds no record of the offshore stage" in _refusal(scene, d)
    # nothing was written into the refused folders
    assert not (d / "summary.json").exists() and not (killed / "summary.json").exists()


def test_a_coupled_scene_stopped_before_its_offshore_stage_finished_is_refused(tmp_path):
    scene = tmp_path / "tiny_coupled_site.toml"
    scene.write_text(SCENE)
    out = tmp_path / "out"
    out.mkdir()
    (out / "offshore.nc.part").write_bytes(b"")          # what a killed offshore stage leaves
    p = sojo("run", str(scene), "--out", str(out), "--restart", "--quiet", timeout=300)
    assert p.returncode == 2 and "holds no checkpoint" in p.stderr
    assert "no boundary.nc either" in p.stderr and "before its offshore stage finished" in p.stderr


# -- the stateful callbacks' states through a checkpoint file and back (no mpiexec) --------------
def _scene():
    import tomllib

    from cases.scene import parse_scene
    return parse_scene(tomllib.loads(SCENE))


def _through_file(tmp_path, obj):
    """obj's state written into a checkpoint file and read back."""
    from nearshore import checkpoint as ckpt
    from nearshore.particles import Particles
    path = ckpt.save_checkpoint(tmp_path / "checkpoint.h5", Particles(3), None, {"part": obj})
    return ckpt.load_checkpoint(path)["extra"]["part"]


class _Halo:
    class comm:
        size = 2


class _Solver:
    halo = _Halo()


def _building_particles():
    from nearshore.setup import build_particles
    return build_particles(dim=3, spacing=0.05, domain_min=[0.0, 0.0, 0.0],
                           domain_max=[1.0, 0.5, 0.4], still_water_level=0.2,
                           buildings=[{"name": "B1", "min": [0.3, 0.1, 0.0],
                                       "max": [0.6, 0.4, 0.3], "wall": 0.1}])


@pytest.mark.parametrize("distributed", [False, True])
def test_the_wall_pressure_stream_cut_back_at_a_checkpoint_goes_on_as_the_unbroken_one(
        tmp_path, distributed):
    """A run killed after its checkpoint had streamed more steps to its file; the resumed
    recorder cuts the file back to the checkpoint and goes on: file and window means equal
    the unbroken run's bit for bit."""
    import h5py

    from cases.load_recorders import WallPressureRecorder
    P = _building_particles()
    solver = _Solver() if distributed else None
    walls = np.flatnonzero(P.face[:P.n] >= 0)
    base_face = P.face[:P.n].copy()

    def steps(rec, ks):
        for k in ks:            # the same pressures and owners at step k, whoever records it
            rng = np.random.default_rng(100 + k)
            if distributed:     # this rank owns another part of the walls at every step
                owned = np.zeros(P.n, bool)
                owned[rng.permutation(walls)[: walls.size // 2]] = True
                P.face[:P.n] = np.where(owned | (base_face < 0), base_face, -1)
            P.load_pressure[:P.n] = rng.normal(size=P.n)
            rec(0.01 * k + 1e-3, P, solver)
        P.face[:P.n] = base_face

    whole = WallPressureRecorder(P, ["B1"], path=tmp_path / "whole.h5")
    whole.FLUSH = 500           # several writes, one of them inside the killed stretch
    steps(whole, range(12))
    killed = WallPressureRecorder(P, ["B1"], path=tmp_path / "split.h5")
    killed.FLUSH = 500
    steps(killed, range(7))
    state = _through_file(tmp_path, killed)
    steps(killed, range(7, 10))            # streamed after the checkpoint, then killed
    killed.close()
    with h5py.File(tmp_path / "split.h5") as f:
        assert f["t"].shape[0] == 10
    resumed = WallPressureRecorder(P, ["B1"], path=tmp_path / "split.h5")
    resumed.FLUSH = 500
    resumed.load_state(state)
    assert resumed.calls == 7 and resumed.steps == 7
    steps(resumed, range(7, 12))
    for rec in (whole, resumed):
        rec.flush()
    with h5py.File(tmp_path / "whole.h5") as A, h5py.File(tmp_path / "split.h5") as B:
        names = ["t", "length", "p"] + (["rows"] if distributed else [])
        assert sorted(A) == sorted(B) == sorted(names)
        for k in names:
            assert np.array_equal(A[k][...], B[k][...]), k
        if distributed:         # each step holds only this rank's half of the walls, a row each
            assert A["rows"].shape == A["p"].shape and A["length"][0] < whole.ids.size
    if not distributed:         # (one rank's half of the walls fails window_mean's count)
        for t_star in (0.031, 0.105):
            assert np.array_equal(whole.window_mean(t_star, 0.02),
                                  resumed.window_mean(t_star, 0.02))


def test_the_wall_pressure_window_mean_is_the_mean_of_the_recorded_steps(tmp_path):
    """window_mean read back from the stream, chunk by chunk, against the mean of the
    pressures handed to it, kept here in memory."""
    from cases.load_recorders import WallPressureRecorder
    P = _building_particles()
    rec = WallPressureRecorder(P, ["B1"], path=tmp_path / "w.h5")
    rec.FLUSH, rec.READ_CHUNK = 300, 2 * rec.ids.size + 1    # two steps a read
    rng = np.random.default_rng(5)
    sel = np.isin(P.face[:P.n], rec.face_ids)
    kept, times = [], 0.01 * np.arange(40)
    for t in times:
        P.load_pressure[:P.n] = rng.normal(size=P.n)
        rec(t, P, None)
        kept.append(P.load_pressure[:P.n][sel][np.argsort(P.id[:P.n][sel])].astype(np.float32))
    kept = np.array(kept, dtype=np.float64)
    assert np.array_equal(rec.times(), times)
    m = np.abs(times - 0.2) <= 0.05 * (1 + 1e-9)
    assert m.sum() == 11
    assert np.allclose(rec.window_mean(0.2, 0.05), kept[m].mean(axis=0), rtol=0, atol=1e-12)
    # no step within the window: the nearest one alone
    assert np.allclose(rec.window_mean(5.0, 0.001), kept[-1], rtol=0, atol=0)


def test_the_front_flow_and_site_inundation_maxima_go_through_a_checkpoint_exactly(tmp_path):
    from cases.site_inundation import SiteInundation
    from cases.load_recorders import FrontFlowMonitor
    from nearshore.particles import Particles
    scene = _scene()
    mon = FrontFlowMonitor(scene, ["B1"])
    site = SiteInundation(scene.nearshore, every=2)
    # water in the band seaward of B1 (x 1.15 .. 1.21), and over the site
    P = Particles(3)
    rng = np.random.default_rng(5)
    pos = np.column_stack([rng.uniform(1.15, 1.21, 40), rng.uniform(0.06, 0.14, 40),
                           rng.uniform(0.0, 0.05, 40)])
    P.add(pos, velocity=rng.normal(size=(40, 3)), kind=0, mass=1.0)
    for k in range(5):
        P.position[:P.n, 2] += 0.003 * rng.normal(size=P.n)
        mon(0.1 * k, P, None)
        site(0.1 * k, P, None)
    assert max(mon.h_max.values()) > 0 and np.isfinite(site.top).any()
    mon2, site2 = FrontFlowMonitor(scene, ["B1"]), SiteInundation(scene.nearshore, every=2)
    mon2.load_state(_through_file(tmp_path, mon))
    site2.load_state(_through_file(tmp_path, site))
    assert mon2.h_max == mon.h_max and mon2.hu2_max == mon.hu2_max
    assert site2.calls == site.calls == 5
    assert np.array_equal(site2.top, site.top) and np.array_equal(site2.speed, site.speed)
    with pytest.raises(ValueError, match="buildings"):
        FrontFlowMonitor(scene, []).load_state(mon.state())


def test_the_offshore_stage_record_goes_through_a_checkpoint_exactly(tmp_path):
    from cases.stage_offshore import OffshoreRecord, offshore_fingerprint
    scene = _scene()
    grid = {"x": np.linspace(-1, 8, 5), "y": np.array([0.0, 0.3]), "z": np.ones((2, 5)) / 3,
            "max_depth": np.full((2, 5), 0.1), "max_speed": None}
    rec = OffshoreRecord.of_stage(scene, {"ran": True, "steps": np.int64(206), "dt_min": 1 / 3,
                                          "mass_error": float("nan")},
                                  {}, {"coriolis": {"on": False}}, ["offshore.nc", "boundary.nc"],
                                  grid)
    back = OffshoreRecord()
    back.load_state(_through_file(tmp_path, rec))
    d = back.data
    assert d["stage"]["steps"] == 206 and d["stage"]["dt_min"] == 1 / 3
    assert d["files"] == ["offshore.nc", "boundary.nc"]
    assert d["fingerprint"] == offshore_fingerprint(scene)
    assert sorted(back.grid) == ["max_depth", "x", "y", "z"]
    assert all(np.array_equal(back.grid[k], grid[k]) for k in back.grid)
    assert OffshoreRecord().empty and not back.empty
