"""Migration and sleeve exchange conserve particles, on one rank and under mpiexec.

The mpiexec runs use MPICH's hydra from the virtualenv; 4 ranks on 2 cores are simply
oversubscribed (no special settings are needed with the ``mpich`` wheel)."""
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from nearshore import mpi
from nearshore.exchange import halo_exchange, migrate, refresh_ghosts
from nearshore.mpi import SerialComm

SCRIPTS = Path(__file__).parent / "mpi_scripts"
sys.path.insert(0, str(SCRIPTS))
from exchange_check import run_check  # noqa: E402


def _mpiexec():
    here = Path(sys.executable).parent / "mpiexec"
    return str(here) if here.exists() else shutil.which("mpiexec")


def _run(args, timeout=120):
    """Run a command; a hang ends at ``timeout`` (subprocess.TimeoutExpired fails the test)."""
    env = dict(os.environ, NUMBA_NUM_THREADS="1", OMP_NUM_THREADS="1")
    return subprocess.run(args, capture_output=True, text=True, timeout=timeout, env=env)


needs_mpiexec = pytest.mark.skipif(_mpiexec() is None,
                                   reason="optional tool mpiexec not found next to python or on PATH")


class _ThreadComm:
    """``size`` ranks as threads of this process: the four buffer collectives the exchange
    uses (Alltoall, Alltoallv, Allgather, Allgatherv), in mpi4py's buffer forms, over a
    shared list and a barrier. Lets the exchange be checked on several ranks without mpiexec."""

    def __init__(self, rank, size, shared):
        self.rank, self.size = rank, size
        self._box, self._barrier = shared

    def _everyone(self, item):
        self._box[self.rank] = item
        self._barrier.wait()
        items = list(self._box)
        self._barrier.wait()
        return items

    def Alltoall(self, send, recv):
        items = self._everyone(np.array(send, copy=True))
        recv[...] = [items[r][self.rank] for r in range(self.size)]

    def Alltoallv(self, send, recv):
        (sbuf, (sc, sd), _), (rbuf, (rc, rd), _) = send, recv
        items = self._everyone((np.array(sbuf, copy=True), np.array(sc), np.array(sd)))
        for r, (buf, c, d) in enumerate(items):
            k, o = int(c[self.rank]), int(d[self.rank])
            assert k == rc[r], "receive count differs from what the sender sends"
            rbuf[rd[r]:rd[r] + k] = buf[o:o + k]

    def Allgather(self, send, recv):
        recv[...] = np.concatenate(self._everyone(np.array(send, copy=True).ravel()))

    def Allgatherv(self, send, recv):
        (sbuf, _), (rbuf, (rc, rd), _) = send, recv
        for r, buf in enumerate(self._everyone(np.array(sbuf, copy=True).ravel())):
            rbuf[rd[r]:rd[r] + rc[r]] = buf


class _PoolPerThread:
    """The exchange's module-level send-buffer pool, one per thread: ranks are processes
    under MPI and never share it; threads standing in for ranks must not either."""

    def __init__(self):
        import threading
        self._local = threading.local()

    def get(self, key, nbytes):
        from nearshore.exchange import BufferPool
        if not hasattr(self._local, "pool"):
            self._local.pool = BufferPool()
        return self._local.pool.get(key, nbytes)


def _run_threads(size, fn):
    import threading
    shared = ([None] * size, threading.Barrier(size))
    results, errors = [None] * size, []

    def one(r):
        try:
            results[r] = fn(_ThreadComm(r, size, shared))
        except BaseException as e:      # a rank's failure fails the test, the others go on
            errors.append(e)
            shared[1].abort()

    threads = [threading.Thread(target=one, args=(r,)) for r in range(size)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=120)
    assert not errors, errors
    return results


@pytest.mark.parametrize("dim", [3, 2])
def test_ids_conserved_and_fields_travel_on_the_serial_stand_in(dim):
    """One rank: migration keeps every particle and field (run_check asserts both against
    the global set) and there is nothing to exchange."""
    r = run_check(SerialComm(), n=800, dim=dim)
    assert r["owned"] == 800 and r["ghosts"] == 0


@pytest.mark.parametrize("ranks, dim", [(2, 3), (4, 3), (4, 2)])
def test_ids_conserved_and_ghosts_exact_on_ranks_as_threads(ranks, dim, monkeypatch):
    """The exchange on 2 and 4 ranks without mpiexec: run_check asserts on every rank that
    each id is owned once with its fields, and that the ghosts are exactly the brute-force
    set of other ranks' particles within the halo, before and after the particles move."""
    import nearshore.exchange
    monkeypatch.setattr(nearshore.exchange, "_POOL", _PoolPerThread())
    res = _run_threads(ranks, lambda c: run_check(c, n=1500, dim=dim))
    assert sum(r["owned"] for r in res) == 1500
    assert all(r["ghosts"] > 0 for r in res)          # every piece borders another


def test_single_process_without_mpiexec():
    p = _run([sys.executable, str(SCRIPTS / "exchange_check.py")])
    assert p.returncode == 0, p.stderr
    assert "EXCHANGE OK" in p.stdout and "'size': 1" in p.stdout


@pytest.mark.mpi
@needs_mpiexec
@pytest.mark.parametrize("ranks, dim", [(2, 3), (4, 3), (4, 2)])
def test_ids_conserved_and_ghosts_exact_under_mpiexec(ranks, dim):
    p = _run([_mpiexec(), "-n", str(ranks), sys.executable, str(SCRIPTS / "exchange_check.py"), str(dim)])
    assert p.returncode == 0, p.stdout + p.stderr
    assert p.stdout.count("EXCHANGE OK") == ranks


@pytest.mark.mpi
@needs_mpiexec
def test_a_rank_that_raises_ends_the_whole_run():
    """The other rank waits in a collective for ever unless the raise aborts the job: the
    run must end by itself (a hang fails at the subprocess timeout) with a non-zero exit."""
    p = _run([_mpiexec(), "-n", "2", sys.executable, str(SCRIPTS / "abort_check.py")], timeout=120)
    out = p.stdout + p.stderr
    assert p.returncode != 0
    assert "rank 1 failed on purpose" in out and "[rank 1/2] RuntimeError" in out
    assert "unreachable" not in out


def test_abort_on_error_reraises_on_one_rank():
    with pytest.raises(ZeroDivisionError):
        with mpi.abort_on_error(SerialComm()):
            1 / 0

    @mpi.abort_on_error(SerialComm())
    def f():
        raise KeyError("x")

    with pytest.raises(KeyError):
        f()


def test_reductions_on_one_rank():
    c = SerialComm()
    assert mpi.allreduce_min(2.5, c) == 2.5 and mpi.allreduce_max(1.0, c) == 1.0
    assert np.array_equal(mpi.allreduce_sum(np.array([1.0, 2.0]), c), [1.0, 2.0])
    # started without mpiexec (as pytest is), the communicator is one rank of its own
    world = mpi.comm()
    assert world.size == 1 and world.rank == 0
    assert mpi.allreduce_max(3.5, world) == 3.5


def test_exchange_refuses_bad_arrays():
    c = SerialComm()
    a = {"id": np.arange(5), "pressure": np.zeros(4)}
    with pytest.raises(ValueError, match="first dimension"):
        migrate(c, a, np.zeros(5, int))
    a = {"id": np.arange(5)}
    with pytest.raises(ValueError, match="dest_rank"):
        migrate(c, a, np.ones(5, int))
    with pytest.raises(ValueError, match="C-contiguous"):
        migrate(c, {"v": np.zeros((5, 3))[:, ::2]}, np.zeros(5, int))
    g = halo_exchange(c, a, (np.zeros(6, np.int64), np.zeros(0, np.int32)))
    with pytest.raises(ValueError, match="out"):
        refresh_ghosts(c, g.plan, np.zeros(5), out=np.zeros(3))
    with pytest.raises(ValueError, match="own rank"):
        halo_exchange(c, a, (np.array([0, 1, 1, 1, 1, 1]), np.zeros(1, np.int32)))


def test_sleeve_rebuild_is_due_when_half_the_skin_is_used():
    from nearshore.exchange import sleeve_rebuild_due
    c = SerialComm()
    assert not sleeve_rebuild_due(c, 0.04, 0.1) and sleeve_rebuild_due(c, 0.05, 0.1)
    with pytest.raises(ValueError, match="skin"):
        sleeve_rebuild_due(c, 0.01, 0.0)
