"""``mpiexec -n N sojo run SCENE``: the nearshore stage over the slice grid from the pipeline.

The bundled 2D dam break, coarsened (spacing 0.01 m: 568 particles, walls included) and shortened (0.05 s),
runs once without mpiexec and once under ``mpiexec -n 2`` (and once under ``-n 1``). Both
folders must pass the public contract (/work/shared/contract_check.py); the 2-rank run writes
one HDF5 file per rank and step joined by one particles.xdmf, and its summary carries the
ranks, the imbalance history and the time-per-step series. Conserved exactly: the particle
count (serial == 2 ranks, every step file's rows summed over the ranks); the fluid mass is
the same sum of equal masses in another order (1e-14 relative). One rank under mpiexec
takes the serial path: the snapshots are bit-identical. A scene with an offshore stage or
coupling is refused on 2 ranks with exit status 2 and a message naming why.
"""
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

CONTRACT = Path("/work/shared/contract_check.py")
SETS = ["--set", "nearshore.spacing=0.01", "--set", "scene.duration=0.05"]


def _mpiexec():
    here = Path(sys.executable).parent / "mpiexec"
    return str(here) if here.exists() else shutil.which("mpiexec")


needs_mpiexec = pytest.mark.skipif(_mpiexec() is None, reason="mpiexec not found next to python or on PATH")


def _sojo(ranks, *args, timeout=300):
    env = dict(os.environ, NUMBA_NUM_THREADS="1", OMP_NUM_THREADS="1")
    cmd = [sys.executable, "-m", "cases.cli", *args]
    if ranks:
        cmd = [_mpiexec(), "-n", str(ranks)] + cmd
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env)


def _contract(out):
    if not CONTRACT.exists():
        pytest.skip(f"{CONTRACT} not found")
    p = subprocess.run([sys.executable, str(CONTRACT), str(out)], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stdout + p.stderr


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
    out = {}
    for key, ranks in (("serial", None), ("mpi1", 1), ("mpi2", 2)):
        d = base / key
        p = _sojo(ranks, "run", "dam_break_2d", *SETS, "--out", str(d), "--quiet")
        assert p.returncode == 0, f"{key}: {p.stdout[-2000:]}\n{p.stderr[-4000:]}"
        out[key] = (d, json.loads((d / "summary.json").read_text()), p)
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
def test_scenes_with_coupling_are_refused_on_two_ranks(tmp_path):
    p = _sojo(2, "run", "coupled_beach", "--out", str(tmp_path / "c"), "--quiet", timeout=120)
    assert p.returncode == 2, p.stdout + p.stderr
    assert "cannot run on 2 MPI ranks" in p.stderr and "coupling" in p.stderr
    assert p.stderr.count("cannot run on 2 MPI ranks") == 1    # said once, by rank 0
    assert not (tmp_path / "c").exists()                      # refused before anything ran
