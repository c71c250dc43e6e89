"""`sojo run SCENE --out DIR --restart` continues a nearshore run from the checkpoint its
`nearshore.checkpoint_every` left in DIR: a run stopped at 0.05 s and resumed to 0.1 s writes
what the unbroken 0.1 s run writes, bit for bit (particle files, index, probes, the front
check), on 1 and 2 ranks; what it cannot resume is refused before anything runs."""
import json
import os
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
import xarray as xr
from tests.mpi_tools import mpiexec, needs_mpiexec

COARSE = ["--set", "nearshore.spacing=0.01", "--set", "nearshore.checkpoint_every=0.05", "--quiet"]




def sojo(*args, ranks=None, timeout=300):
    cmd = [sys.executable, "-m", "cases.cli", *args]
    if ranks:
        cmd = [mpiexec(), "-n", str(ranks)] + cmd
    env = dict(os.environ, NUMBA_NUM_THREADS="1", OMP_NUM_THREADS="1")
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env)


def _split_and_unbroken(tmp_path, ranks=None):
    whole, split = tmp_path / "whole", tmp_path / "split"
    for out, args in ((whole, ["--set", "scene.duration=0.1"]),
                      (split, ["--set", "scene.duration=0.05"]),
                      (split, ["--set", "scene.duration=0.1", "--restart"])):
        p = sojo("run", "dam_break_2d", *COARSE, *args, "--out", str(out), ranks=ranks)
        assert p.returncode == 0, p.stdout + p.stderr
    return whole, split


def _same_outputs(whole, split):
    fa = sorted((whole / "particles").glob("*.h5"))
    fb = sorted((split / "particles").glob("*.h5"))
    assert [f.name for f in fa] == [f.name for f in fb] and len(fa) >= 3
    for a, b in zip(fa, fb):
        with h5py.File(a) as A, h5py.File(b) as B:
            assert sorted(A) == sorted(B)
            for k in A:
                assert np.array_equal(A[k][...], B[k][...]), (a.name, k)
    assert (whole / "particles.xdmf").read_text() == (split / "particles.xdmf").read_text()
    sa = json.loads((whole / "summary.json").read_text())
    sb = json.loads((split / "summary.json").read_text())
    na, nb = sa["stages"]["nearshore"], sb["stages"]["nearshore"]
    for k in ("steps", "particle_steps", "dt_min", "dt_max", "end_time", "snapshots", "mass_error"):
        assert na[k] == nb[k], k
    # the converged start's sweeps are the first step's: a resumed run reports them too
    assert na.get("start_sweeps") == nb.get("start_sweeps")
    # the front tracker's history came back with the checkpoint: the check reads all of it
    ca, cb = sa["checks"]["martin_moyce_front"], sb["checks"]["martin_moyce_front"]
    assert ca == cb           # Z(T) read off the whole front history
    return sa


def test_a_run_resumed_from_its_checkpoint_writes_what_the_unbroken_run_writes(tmp_path):
    whole, split = _split_and_unbroken(tmp_path)
    s = _same_outputs(whole, split)
    assert s["stages"]["nearshore"]["end_time"] == pytest.approx(0.1)
    with xr.open_dataset(whole / "probes.nc") as A, xr.open_dataset(split / "probes.nc") as B:
        assert A.sizes == B.sizes and A.sizes["time"] > 50
        for v in ("water_level", "pressure"):
            assert np.array_equal(A[v].values, B[v].values, equal_nan=True), v


@pytest.mark.mpi
@needs_mpiexec
def test_a_run_on_two_ranks_resumed_from_its_checkpoints_equals_the_unbroken_one(tmp_path):
    whole, split = _split_and_unbroken(tmp_path, ranks=2)
    assert sorted(f.name for f in split.glob("checkpoint_r*.h5")) == \
        ["checkpoint_r0000.h5", "checkpoint_r0001.h5"]
    _same_outputs(whole, split)


def test_what_cannot_be_resumed_is_refused_naming_why(tmp_path):
    # no checkpoint in the folder
    empty = tmp_path / "empty"
    empty.mkdir()
    p = sojo("run", "dam_break_2d", *COARSE, "--out", str(empty), "--restart")
    assert p.returncode == 2 and "holds no checkpoint" in p.stderr and "checkpoint_every" in p.stderr
    # a scene with no nearshore stage: nothing to resume (coupled scenes:
    # tests/cases/test_restart_coupled.py)
    p = sojo("run", "dam_break_1d", "--out", str(empty), "--restart", "--quiet")
    assert p.returncode == 2 and "has no nearshore stage" in p.stderr and "offshore" in p.stderr
    # checkpoints written by 2 ranks, resumed on 1
    (empty / "checkpoint_r0000.h5").write_bytes(b"")
    (empty / "checkpoint_r0001.h5").write_bytes(b"")
    p = sojo("run", "dam_break_2d", *COARSE, "--out", str(empty), "--restart")
    assert p.returncode == 2 and "checkpoint_r0000.h5" in p.stderr and "rank count" in p.stderr
