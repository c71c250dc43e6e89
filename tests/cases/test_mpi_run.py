"""``mpiexec -n N sojo run SCENE``: the nearshore stage over the slice grid from the pipeline.

The bundled 2D dam break, coarsened (spacing 0.01 m: 568 particles, walls included) and shortened (0.05 s),
runs once without mpiexec and once under ``mpiexec -n 2`` (and once under ``-n 1``). Both
folders must pass the public contract (cases.contract, DESIGN.md section 3); the 2-rank run writes
one HDF5 file per rank and step joined by one particles.xdmf, and its summary carries the
ranks, the imbalance history and the time-per-step series. Conserved exactly: the particle
count (serial == 2 ranks, every step file's rows summed over the ranks); the fluid mass is
the same sum of equal masses in another order (1e-14 relative). One rank under mpiexec
takes the serial path: the snapshots are bit-identical. A scene with no nearshore stage is
refused on 2 ranks with exit status 2 and a message naming why.

The full pipeline: ``coupled_beach`` (offshore on rank 0, boundary.nc, inflow buffers on
both ranks) equals the serial run in particle count, mass and coupling books, with unique
ids; ``flood_building`` with loads gives the serial loads.nc forces to round-off and the
same FEM response (wall pressures gathered on rank 0).
"""
import json
import os
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from cases.contract import problems as contract_problems
from tests.mpi_tools import mpiexec, needs_mpiexec

# every test here launches mpiexec
pytestmark = pytest.mark.mpi

SETS = ["--set", "nearshore.spacing=0.01", "--set", "scene.duration=0.05"]






def _sojo(ranks, *args, timeout=300):
    env = dict(os.environ, NUMBA_NUM_THREADS="1", OMP_NUM_THREADS="1")
    cmd = [sys.executable, "-m", "cases.cli", *args]
    if ranks:
        cmd = [mpiexec(), "-n", str(ranks)] + cmd
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env)


def _run_each(base, scene, sets, layouts, timeout=300):
    """`sojo run scene` once per (key, ranks) of layouts into base/key: key -> (dir, summary, proc)."""
    out = {}
    for key, ranks in layouts:
        d = base / key
        p = _sojo(ranks, "run", scene, *sets, "--out", str(d), "--quiet", timeout=timeout)
        assert p.returncode == 0, f"{key}: {p.stdout[-2000:]}\n{p.stderr[-4000:]}"
        out[key] = (d, json.loads((d / "summary.json").read_text()), p)
    return out


def _contract(out):
    assert contract_problems(out) == []


def _last_step_rows(out):
    files = sorted((out / "particles").glob("step_*.h5"))
    last = max(f.name.split("_")[1].split(".")[0] for f in files)
    rows = []
    for f in files:
        if f.name.split("_")[1].split(".")[0] == last:
            with h5py.File(f, "r") as h:
                rows.append((h["id"][:], h["position"][:], h["kind"][:]))
    ids = np.concatenate([r[0] for r in rows])
    pos = np.concatenate([r[1] for r in rows])
    kind = np.concatenate([r[2] for r in rows])
    order = np.argsort(ids)
    return ids[order], pos[order], kind[order], len(rows)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("mpi_run")
    out = _run_each(base, "dam_break_2d", SETS, (("serial", None), ("mpi1", 1), ("mpi2", 2)))
    return out


@needs_mpiexec
def test_two_ranks_pass_the_contract_and_conserve_count_and_mass(runs):
    d1, s1, _ = runs["serial"]
    d2, s2, p2 = runs["mpi2"]
    _contract(d1)
    _contract(d2)
    assert p2.stdout.count("wrote ") == 1          # rank 0 alone prints
    n1, n2 = s1["stages"]["nearshore"], s2["stages"]["nearshore"]
    assert n1["ranks"] == 1 and n2["ranks"] == 2 and n2["decomposition"] == [2, 1]
    assert n2["particles_end"] == n1["particles_end"] == n1["particles_start"] == n2["particles_start"]
    assert abs(n2["fluid_mass_end"] - n1["fluid_mass_end"]) <= 1e-14 * n1["fluid_mass_end"]
    assert n2["steps"] == n1["steps"] and n2["end_time"] == pytest.approx(n1["end_time"], abs=1e-12)
    # the seed's series and the balancer's history are in the nearshore block
    assert len(n2["time_per_step"]) == len(n2["particles"]) == n2["steps"]
    assert all(c == n1["particles_start"] for c in n2["particles"])   # global count at every step
    assert len(n2["imbalance"]) == n2["steps"] // 50 and all(v >= 0 for v in n2["imbalance"])
    assert s2["machine"]["mpi_ranks"] == 2
    # one HDF5 per rank and step, one XDMF over them; the rows of the last step are the
    # serial run's particles, every id once
    assert (d2 / "particles.xdmf").exists()
    assert sorted((d2 / "particles").glob("step_000000_r*.h5"))[-1].name == "step_000000_r0001.h5"
    ids1, x1, k1, parts1 = _last_step_rows(d1)
    ids2, x2, k2, parts2 = _last_step_rows(d2)
    assert parts1 == 1 and parts2 == 2
    assert np.array_equal(ids1, ids2) and np.array_equal(k1, k2)
    # float32 snapshots of positions that differ by the order of the sums (~1e-16 m)
    assert np.max(np.abs(x1.astype(float) - x2.astype(float))) <= 1e-6


@needs_mpiexec
def test_one_rank_under_mpiexec_is_the_serial_run(runs):
    d1, s1, _ = runs["serial"]
    dm, sm, _ = runs["mpi1"]
    _contract(dm)
    a, b = s1["stages"]["nearshore"], sm["stages"]["nearshore"]
    for key in ("steps", "particles_end", "fluid_mass_end", "end_time", "dt_min", "dt_max", "ranks"):
        assert a[key] == b[key], key
    ids1, x1, _, _ = _last_step_rows(d1)
    idm, xm, _, _ = _last_step_rows(dm)
    assert np.array_equal(ids1, idm) and np.array_equal(x1, xm)


@needs_mpiexec
def test_a_scene_without_nearshore_stage_is_refused_on_two_ranks(tmp_path):
    p = _sojo(2, "run", "dam_break_1d", "--out", str(tmp_path / "c"), "--quiet", timeout=120)
    assert p.returncode == 2, p.stdout + p.stderr
    assert "cannot run on 2 MPI ranks" in p.stderr and "no nearshore stage" in p.stderr
    assert p.stderr.count("cannot run on 2 MPI ranks") == 1    # said once, by rank 0
    assert not (tmp_path / "c").exists()                      # refused before anything ran


# ---------------------------------------------------------------------------------------
# The full pipeline under mpiexec: offshore on rank 0 -> boundary.nc -> inflow buffers on
# every rank; and the loads stage (wall pressures gathered on rank 0, FEM there).
#
# coupled_beach, coarse (0.02 m) and ended 1.7 s after the hand-over starts (t = 6.76 s):
# the wave has entered (47 particles made, 9 rows; 90 before the face stopped drawing water
# in at rest, coupling/inflow.py), and the run is still the serial one to
# round-off. Later the two drift apart as round-off grows through the run-up's free
# surface (measured: 5e-10 m at t = 8.8 s, 1e-4 m at 10 s, a particle more or less removed
# at the face after 12 s), as a serial run with its particles in another order would.
COUPLED_SETS = ["--set", "nearshore.spacing=0.02", "--set", "scene.duration=8.5"]
LOADS_SETS = ["--set", "nearshore.spacing=0.05"]           # the scene's full 1.2 s


def _last_rows_all(out):
    """id, position and kind of every particle in the last step's files (all ranks)."""
    files = sorted((out / "particles").glob("step_*.h5"))
    last = max(f.name.split("_")[1].split(".")[0] for f in files)
    parts = [f for f in files if f.name.split("_")[1].split(".")[0] == last]
    out_rows = []
    for f in parts:
        with h5py.File(f, "r") as h:
            out_rows.append((h["id"][:], h["position"][:].astype(float), h["kind"][:]))
    return (np.concatenate([r[0] for r in out_rows]), np.concatenate([r[1] for r in out_rows]),
            np.concatenate([r[2] for r in out_rows]), len(parts))


@pytest.fixture(scope="module")
def coupled_runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("mpi_coupled")
    out = _run_each(base, "coupled_beach", COUPLED_SETS, (("serial", None), ("mpi2", 2)), timeout=600)
    # --from the serial run's boundary.nc: no offshore stage, every rank reads the file
    d = base / "mpi2_from"
    p = _sojo(2, "run", "coupled_beach", *COUPLED_SETS, "--from", str(out["serial"][0] / "boundary.nc"),
              "--out", str(d), "--quiet", timeout=600)
    assert p.returncode == 0, f"mpi2_from: {p.stdout[-2000:]}\n{p.stderr[-4000:]}"
    out["mpi2_from"] = (d, json.loads((d / "summary.json").read_text()), p)
    return out


@needs_mpiexec
def test_coupled_beach_from_boundary_on_two_ranks(coupled_runs):
    _, s1, _ = coupled_runs["serial"]
    d3, s3, _ = coupled_runs["mpi2_from"]
    assert s3["stages"]["offshore"]["ran"] is False
    n1, n3 = s1["stages"]["nearshore"], s3["stages"]["nearshore"]
    assert n3["ranks"] == 2 and n3["steps"] == n1["steps"] and n3["particles_end"] == n1["particles_end"]
    for key in ("particles_created", "particles_removed", "particles_turned_fluid"):
        assert s3["coupling"][key] == s1["coupling"][key], key
    assert s3["coupling"]["volume_entered"] == pytest.approx(s1["coupling"]["volume_entered"], rel=1e-12)


@needs_mpiexec
def test_coupled_beach_on_two_ranks_is_the_serial_run(coupled_runs):
    d1, s1, _ = coupled_runs["serial"]
    d2, s2, p2 = coupled_runs["mpi2"]
    _contract(d1)
    _contract(d2)
    assert p2.stdout.count("wrote ") == 1
    # the offshore stage ran once (rank 0) and wrote boundary.nc, which rank 1 read too
    o1, o2 = s1["stages"]["offshore"], s2["stages"]["offshore"]
    assert o2["ran"] and o2["steps"] == o1["steps"]
    assert (d2 / "boundary.nc").exists() and s2["coupling"]["boundary"] == str(d2 / "boundary.nc")
    n1, n2 = s1["stages"]["nearshore"], s2["stages"]["nearshore"]
    assert n2["ranks"] == 2 and n1["ranks"] == 1
    assert n2["steps"] == n1["steps"]
    assert n2["particles_start"] == n1["particles_start"]
    assert n2["particles_end"] == n1["particles_end"]
    assert abs(n2["fluid_mass_end"] - n1["fluid_mass_end"]) <= 1e-14 * n1["fluid_mass_end"]
    assert n2["particles"] == n1["particles"]                       # global count, every step
    assert n2["walls"]["made"] == n1["walls"]["made"]               # expanding walls, all ranks
    # the coupling books: particle counts exactly, volumes to round-off
    c1, c2 = s1["coupling"], s2["coupling"]
    assert c1["particles_created"] > 25                             # the wave did enter: > 5 rows
    for key in ("particles_created", "particles_removed", "particles_turned_fluid",
                "particles_lost"):
        assert c2[key] == c1[key], key
    for key in ("volume_entered", "volume_left", "volume_lost", "volume_through_line",
                "mass_created", "mass_removed", "start_time", "end_time"):
        assert c2[key] == pytest.approx(c1[key], rel=1e-12, abs=1e-15), key
    assert n2["mass_error"] == pytest.approx(n1["mass_error"], abs=1e-12)
    # every id once over the ranks (the rows the buffer made are renumbered across them),
    # and the same particles as the serial run (matched by position: the new rows' ids
    # differ, the fluid's of the start do not)
    ids1, x1, k1, parts1 = _last_rows_all(d1)
    ids2, x2, k2, parts2 = _last_rows_all(d2)
    assert parts1 == 1 and parts2 == 2
    assert np.unique(ids2).size == ids2.size
    assert x1.shape == x2.shape and np.array_equal(np.bincount(k1), np.bincount(k2))
    o1, o2 = np.lexsort(x1.T[::-1]), np.lexsort(x2.T[::-1])
    assert np.max(np.abs(x1[o1] - x2[o2])) <= 1e-6               # float32 snapshots


@pytest.fixture(scope="module")
def loads_runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("mpi_loads")
    out = _run_each(base, "flood_building", LOADS_SETS, (("serial", None), ("mpi2", 2)), timeout=600)
    return out


@pytest.mark.slow      # two flood_building runs of 1.2 s, ~100 s on 2 cores (CI's 30 minutes)
@needs_mpiexec
def test_flood_building_loads_on_two_ranks_are_the_serial_loads(loads_runs):
    import xarray as xr
    d1, s1, _ = loads_runs["serial"]
    d2, s2, _ = loads_runs["mpi2"]
    _contract(d1)
    _contract(d2)
    n1, n2 = s1["stages"]["nearshore"], s2["stages"]["nearshore"]
    assert n2["ranks"] == 2 and n2["steps"] == n1["steps"]
    assert n2["particles_end"] == n1["particles_end"]
    with xr.open_dataset(d1 / "loads.nc") as a, xr.open_dataset(d2 / "loads.nc") as b:
        assert list(a["face"].values) == list(b["face"].values)
        f1, f2 = a["force"].values, b["force"].values
        # the bore did load it: 85 N on the east face by 0.3 s from the load pressure (more
        # than 1/2 rho g h^2 w = 20 N of still water 0.1 m deep on its 0.4 m)
        assert f1.shape == f2.shape and np.abs(f1).max() > 20.0
        # the converged start (flood_building's column) is the same linear solve on both
        # (nearshore.ppe: rank 0 solves the gathered system), to GMRES's 1e-9, and the runs
        # differ at round-off: 1.7e-12 of the peak force by 0.3 s, as before the one-point
        # walls got their faces' normals (1.2e-12 on 5da3d50). The flow then amplifies it
        # faster than it did: water first reaching the room's north inner face (0.36 s)
        # takes it to 2e-8 by 0.4 s, then 1.4e-7 at 0.8 s, 3.5e-5 at 1.0 s, 2.2e-3 at 1.2 s
        # (5da3d50, when water leaked through those walls: 1.5e-9, 2.8e-8, 2.5e-7). When two
        # ranks swept to START_TOL = 1e-5 rho0 g dx instead, the histories were 25 % apart
        # and the applied x-load 114 N against 124 N: a difference in the MPI path shows
        # before the flow amplifies anything, and in the loads
        t = np.asarray(a["time"].values)
        if np.issubdtype(t.dtype, np.datetime64):
            t = (t - t[0]) / np.timedelta64(1, "s")
        peak = np.abs(f1).max()
        for t_end, tol_t in ((0.3, 1e-10), (0.8, 1e-6)):
            w = t <= t_end
            assert np.max(np.abs(f1[w] - f2[w])) <= tol_t * peak, t_end
        assert np.max(np.abs(f1 - f2)) <= 1e-2 * peak
        tol = 5e-3                    # the loads: measured 9e-5 (quasi-static) to 5.6e-4 (raw peak)
        for v in ("quasi_static", "raw_peak"):
            assert np.allclose(a[v].values, b[v].values, rtol=tol, atol=tol * peak), v
        # the FEM saw the same pressures: the gathered per-particle table is the serial one
        for v in ("displacement_max", "von_mises_max", "reaction"):     # measured <= 1.5e-4
            assert np.allclose(a[v].values, b[v].values, rtol=tol,
                               atol=tol * np.abs(a[v].values).max()), v
    b1, b2 = s1["stages"]["loads"]["buildings"]["B1"], s2["stages"]["loads"]["buildings"]["B1"]
    # the steps' dt follow the velocities: the same step, its time to the start's tolerance
    assert b2["t_star"] == pytest.approx(b1["t_star"], rel=1e-6)
    for key in ("h_max_front_m", "hu2_max_front_m3s2"):                # FrontFlowMonitor
        assert b2[key] == pytest.approx(b1[key], rel=1e-4), key
    assert (d2 / "structure.vtu").exists()


@needs_mpiexec
@pytest.mark.parametrize("ranks", [2, 3])
def test_particles_made_on_several_ranks_get_unique_ids(ranks):
    """nearshore.distributed.renumber_new: rank r makes r + 1 + step particles per step, with
    ghost rows carrying another rank's provisional ids; after 3 steps every id is unique,
    the ids are 0 .. N-1 (none skipped) and every rank's counter is N."""
    script = Path(__file__).resolve().parents[1] / "nearshore" / "mpi_scripts" / "renumber_check.py"
    env = dict(os.environ, NUMBA_NUM_THREADS="1", OMP_NUM_THREADS="1")
    p = subprocess.run([mpiexec(), "-n", str(ranks), sys.executable, str(script)],
                       capture_output=True, text=True, timeout=120, env=env)
    assert p.returncode == 0, p.stdout + p.stderr
    r = json.loads([ln for ln in p.stdout.splitlines() if ln.startswith("RESULT ")][0][7:])
    made = [sum(q + 1 + s for q in range(ranks)) for s in range(3)]
    n = 10 + sum(made)
    assert r["totals"] == made
    assert r["n"] == r["unique"] == n and r["max_id"] == n - 1
    assert r["counters"] == [n] * ranks
