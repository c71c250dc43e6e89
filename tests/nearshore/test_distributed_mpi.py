"""The EISPH step over MPI ranks gives the single-process answer to round-off.

The same 2D dam break (column 0.1 m x 0.2 m in a 0.4 m x 0.3 m tank, spacing 0.01 m,
508 particles) runs on 1, 2 and 4 ranks (4 oversubscribed on 2 cores) under mpiexec, 200
steps (the surge crosses the tank to x = 0.37 m). Rank 0 also runs it on one process in
the same interpreter (same code), and every fluid particle is compared by id.
Conserved exactly: the particle count, and every id once (no particle lost or duplicated
by migration). The fluid mass is a sum of equal masses in another order: equal to 1e-14
relative. Positions differ only by the order of the kernel sums (ghosts sit at other
indices), ~1e-17 m after one step, and the dam break amplifies that: measured (solver of
this writing) max |dx| 7e-17 m after 100 steps, 3e-15 to 2e-14 m after 200 (the surge
reaching the east wall), 5e-14 m after 300; max |du| 2e-13 to 1.4e-12 m/s after 200.
Asserted after 200 steps: |dx| <= 1e-13 m, |du| <= 1e-11 m/s, front <= 1e-13 m; the
horizon is kept short because the growth is exponential once the surge hits the wall. An error in the halo (a stale ghost field, a missing
neighbour) shows at 1e-6 m or more within a few steps, as a wrong dt from a local-only
fluid extent did (4e-7 s in dt, then 1e-5 m in the front).
"""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from nearshore import mpi
from nearshore.eisph import EISPHParams
from nearshore.model import run_nearshore

SCRIPTS = Path(__file__).parent / "mpi_scripts"
SCRIPT = SCRIPTS / "dam_break_ranks.py"
sys.path.insert(0, str(SCRIPTS))
from dam_break_ranks import build  # noqa: E402
from tests.mpi_tools import mpiexec, needs_mpiexec






def _run(ranks, *args, timeout=120, script=SCRIPT):
    """mpiexec the script; a hang ends at ``timeout`` (subprocess.TimeoutExpired fails the test)."""
    env = dict(os.environ, NUMBA_NUM_THREADS="1", OMP_NUM_THREADS="1")
    cmd = [mpiexec(), "-n", str(ranks), sys.executable, str(script)] + [str(a) for a in args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env)


def _result(p):
    assert p.returncode == 0, p.stdout + p.stderr
    lines = [ln for ln in p.stdout.splitlines() if ln.startswith("RESULT ")]
    assert len(lines) == 1, p.stdout
    return json.loads(lines[0][7:])


def test_one_rank_comm_is_bit_identical_to_the_serial_run():
    prm = EISPHParams(dim=2, spacing=0.01)
    a = run_nearshore(build(2, 0.01), prm, duration=1e3, max_steps=40, progress=False)
    b = run_nearshore(build(2, 0.01), prm, duration=1e3, max_steps=40, progress=False,
                      comm=mpi.comm(), decomposition=(1, 1), balance="time")
    for name in ("position", "velocity", "pressure", "density", "id"):
        assert np.array_equal(a.particles.view(name), b.particles.view(name)), name
    assert a.time == b.time and b.ranks == 1


def test_bad_balance_mode_is_refused():
    with pytest.raises(ValueError, match="balance"):
        run_nearshore(None, EISPHParams(dim=2, spacing=0.01), 1.0, comm=mpi.comm(), balance="fast")


@pytest.mark.mpi
@needs_mpiexec
def test_dam_break_on_1_2_4_ranks_conserves_particles_and_matches_the_front_to_roundoff():
    steps = 200
    one = _result(_run(1, 2, steps, 0.01, 1, 1))
    assert one["ids_conserved"] and one["n"] == one["n0"]
    assert one["max_dx"] == 0.0 and one["max_du"] == 0.0     # one rank: the serial path itself
    for ranks in (2, 4):
        r = _result(_run(ranks, 2, steps, 0.01, ranks, 1, "time"))
        assert r["ranks"] == ranks and r["steps"] == steps
        assert r["n"] == one["n"] == r["n0"]
        assert r["ids_conserved"] and r["same_fluid_ids"]
        assert abs(r["mass"] - one["mass"]) <= 1e-14 * one["mass"]
        assert r["rebuilds"] > 1            # migration happened
        assert r["fronts"][-1] > 0.35       # the surge crossed most of the tank
        assert r["max_dx"] <= 1e-13
        assert r["max_du"] <= 1e-11
        assert r["max_dfront"] <= 1e-13
        assert abs(r["time"] - r["time_ref"]) <= 1e-13


@pytest.mark.mpi
@needs_mpiexec
def test_3d_dam_break_on_2x2_slice_grid_matches_one_rank():
    r = _result(_run(4, 3, 20, 0.02, 2, 2, "count"))
    assert r["n"] == r["n0"] and r["ids_conserved"] and r["same_fluid_ids"]
    assert abs(r["mass"] - r["mass0"]) <= 1e-14 * r["mass0"]
    assert r["max_dx"] <= 1e-13 and r["max_du"] <= 1e-11 and r["max_dfront"] <= 1e-13


@pytest.mark.mpi
@needs_mpiexec
def test_a_rank_that_raises_ends_the_whole_run():
    """Rank 1 raises mid-run; rank 0 would wait in the next collective for ever unless the
    raise aborts the job: the run must end by itself (a hang fails at the subprocess
    timeout; how fast it ends is for a benchmark, not a test) with a non-zero exit and
    rank 1's message, and never reach its result."""
    p = _run(2, 2, 50, 0.01, 2, 1, "time", 1, timeout=120)
    assert p.returncode != 0
    assert "rank 1 failed on purpose" in p.stderr and "RAISING_AT" in p.stderr
    assert "RESULT" not in p.stdout


@pytest.mark.mpi
@needs_mpiexec
def test_the_callbacks_generator_resumes_from_each_ranks_checkpoint(tmp_path):
    """As above with each rank's callback nudging its fluid by draws of its own numpy
    Generator (``rng``): 60 steps straight equal 30 + 30 resumed only if every rank's
    checkpoint carried its generator's state."""
    env = dict(os.environ, NUMBA_NUM_THREADS="1", OMP_NUM_THREADS="1")
    p = subprocess.run([mpiexec(), "-n", "2", sys.executable, str(SCRIPTS / "restart_ranks.py"), "30",
                        str(tmp_path), "rng"], capture_output=True, text=True, timeout=60, env=env)
    r = _result(p)
    assert all(r["same"].values()), r["diff"]
    assert r["time_a"] == r["time_b"] and r["steps_b"] == 60


@pytest.mark.mpi
@needs_mpiexec
def test_per_rank_checkpoints_resume_bit_for_bit(tmp_path):
    """60 steps straight against 30 + checkpoint (one file per rank) + 30 resumed, 2 ranks,
    count balancing every 20 steps (a round falls after the restart)."""
    env = dict(os.environ, NUMBA_NUM_THREADS="1", OMP_NUM_THREADS="1")
    p = subprocess.run([mpiexec(), "-n", "2", sys.executable, str(SCRIPTS / "restart_ranks.py"), "30",
                        str(tmp_path)], capture_output=True, text=True, timeout=60, env=env)
    r = _result(p)
    assert all(r["same"].values()), r["diff"]
    assert r["time_a"] == r["time_b"] and r["steps_b"] == 60
    assert sorted(f.name for f in (tmp_path / "split").glob("checkpoint_r*.h5")) == \
        ["checkpoint_r0000.h5", "checkpoint_r0001.h5"]
    assert (tmp_path / "straight" / "particles.xdmf").exists()
    assert len(list((tmp_path / "straight" / "particles").glob("step_000000_r*.h5"))) == 2


@pytest.mark.mpi
@needs_mpiexec
@pytest.mark.parametrize("dim, spacing, ranks, how", [(2, 0.01, 2, "direct"), (2, 0.01, 4, "direct"),
                                                      (3, 0.02, 2, "direct"),
                                                      (2, 0.01, 2, "iterative")])
def test_the_converged_start_on_ranks_is_the_one_rank_solve(dim, spacing, ranks, how):
    """start_pressure = "converged" on N ranks: rank 0 solves the gathered system
    (nearshore.ppe), so the released column's first pressure is one rank's -- to round-off
    by SuperLU, to GMRES's tolerance by AMG -- and one sweep confirms it. The ranks used to
    sweep instead: 790 sweeps and 3.9e-5 rho0 g H apart in 2D (248 and 2.2e-5 in 3D), which
    the flow then amplified (flood_building's loads: docs/eisph_findings.md)."""
    r = _result(_run(ranks, dim, spacing, ranks, 1, *(["iterative"] if how == "iterative" else []),
                     timeout=300, script=SCRIPTS / "start_ranks.py"))
    assert r["same_ids"] and r["p_max"] > 0.3
    assert r["method"] == r["serial_method"] == ("superlu" if how == "direct" else "gmres+amg")
    assert r["sweeps"] == r["serial_sweeps"] <= 2
    assert r["max_dp"] <= (1e-13 if how == "direct" else 1e-8), r
