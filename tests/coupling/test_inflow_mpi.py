"""The inflow buffer under MPI: a coupled run split by a restart equals the unbroken one."""
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from tests.mpi_tools import mpiexec, needs_mpiexec

SCRIPTS = Path(__file__).parent / "mpi_scripts"




@pytest.mark.mpi
@needs_mpiexec
def test_restart_on_two_ranks_covers_the_inflow_buffer_bit_for_bit(tmp_path):
    """120 steps straight against 60 + per-rank checkpoints + 60 resumed with fresh particles
    and a fresh buffer, 2 ranks (a balancing round falls after the restart): every fluid and
    buffer particle and the buffer's books are the same."""
    env = dict(os.environ, NUMBA_NUM_THREADS="1", OMP_NUM_THREADS="1")
    p = subprocess.run([mpiexec(), "-n", "2", sys.executable, str(SCRIPTS / "inflow_restart_ranks.py"),
                        "60", str(tmp_path)], capture_output=True, text=True, timeout=120, env=env)
    assert p.returncode == 0, p.stdout + p.stderr
    lines = [ln for ln in p.stdout.splitlines() if ln.startswith("RESULT ")]
    assert len(lines) == 1, p.stdout
    r = json.loads(lines[0][7:])
    assert r["books_a"]["particles_created"] > 0          # the buffer made rows in both halves
    assert all(r["same"].values()), r
    assert r["books_a"] == r["books_b"]
    assert r["time_a"] == r["time_b"]


def test_the_buffer_uses_a_run_only_through_its_domain():
    # coupling.inflow reaches the distributed run through nearshore.domain.RunDomain (comm,
    # owns, settle) and the particle store's own methods: no halo, slice grid or send plan
    import ast
    import pathlib

    import coupling.inflow as inflow
    from nearshore.distributed import Halo
    from nearshore.domain import RunDomain
    tree = ast.parse(pathlib.Path(inflow.__file__).read_text())
    reached = {n.attr for n in ast.walk(tree) if isinstance(n, ast.Attribute)}
    assert not reached & {"halo", "grid", "owner", "plan", "halo_targets"}, reached
    for name in ("owns", "settle"):
        assert callable(getattr(Halo, name)) and hasattr(RunDomain, name)
