"""A rank that raises inside ``mpiexec -n 2 sojo run`` ends the whole job, non-zero, and the
run's summary.json says which rank failed and why.

The fault is a real one on one rank only: rank 1 cannot write its first particle file
(``particles/step_000000_r0001.h5`` is a folder, so the atomic rename onto it fails), while
rank 0 writes its own and goes on into the next step's collectives. The failing rank writes
summary.json before its MPI_Abort ends rank 0 too (nearshore.mpi.abort_on_error). The
job must end, not hang: the subprocess timeout is the bound (no wall-clock assert here; the
seconds from the failure to the job's end are printed, and the lead's note carries them)."""
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from tests.mpi_tools import mpiexec, needs_mpiexec

pytestmark = pytest.mark.mpi




@needs_mpiexec
def test_a_rank_that_raises_ends_the_job_and_the_summary_names_it(tmp_path):
    out = tmp_path / "out"
    (out / "particles" / "step_000000_r0001.h5").mkdir(parents=True)
    env = dict(os.environ, NUMBA_NUM_THREADS="1", OMP_NUM_THREADS="1")
    cmd = [mpiexec(), "-n", "2", sys.executable, "-m", "cases.cli", "run", "dam_break_2d",
           "--set", "nearshore.spacing=0.01", "--set", "scene.duration=0.05", "--out", str(out),
           "--force", "--quiet"]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=env)
    ended = time.time()
    assert p.returncode != 0, p.stdout + p.stderr
    summary = json.loads((out / "summary.json").read_text())
    f = summary["failed"]
    assert f["rank"] == 1 and f["ranks"] == 2 and f["stage"] == "nearshore"
    assert f["error"] == "IsADirectoryError" and "step_000000_r0001.h5" in f["message"]
    assert "[rank 1/2] IsADirectoryError" in p.stderr
    # (whether rank 0 has written its own first file when rank 1's abort lands is a race: with
    # a cold numba cache rank 0 may still be compiling, so it is not asserted)
    print(f"job ended {ended - f['failed_at_unix_s']:.1f} s after rank 1 failed")
