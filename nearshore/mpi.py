"""MPI access for the nearshore model: one communicator, global reductions, abort on error.

Every MPI feature of sojo runs unchanged on one process without ``mpiexec``:
:func:`comm` returns ``MPI.COMM_WORLD`` (size 1 when started as plain ``python``) or, if
mpi4py cannot be imported or initialised, a :class:`SerialComm` stand-in that implements
the few buffer calls sojo uses (``Alltoall``, ``Alltoallv``, ``Allgather``, ``Allgatherv``, ``Allreduce``,
``allreduce``, ``Barrier``, ``Abort``) for a single rank.

Global reductions (time step, probes, diagnostics) go through :func:`allreduce_min`,
:func:`allreduce_max` and :func:`allreduce_sum`, which take and return a float (or an
array, reduced element-wise).

:func:`abort_on_error` turns an exception on any one rank into the end of the whole run:
the rank prints its message and traceback to stderr and calls ``COMM_WORLD.Abort(1)``,
which MPICH's process manager turns into a kill of every rank within about a second. A
rank that raised and simply exited would leave the others waiting in their next
collective for ever.
"""
from __future__ import annotations

import contextlib
import sys
import traceback

import numpy as np

try:  # mpi4py initialises MPI on import; a broken install must not stop serial runs
    from mpi4py import MPI as _MPI
except Exception:  # pragma: no cover - depends on the machine
    _MPI = None


class SerialComm:
    """A one-rank stand-in for an mpi4py communicator (used only without a working MPI).

    Buffer arguments follow mpi4py's forms: ``array`` or ``[array, (counts, displs), type]``;
    on one rank every collective is a copy from the send to the receive buffer.
    """

    rank = 0
    size = 1

    def Get_rank(self) -> int:
        return 0

    def Get_size(self) -> int:
        return 1

    def _copy(self, send, recv):
        if isinstance(send, (list, tuple)) and len(send) >= 2 and isinstance(send[1], (list, tuple)):
            sbuf, (sc, sd) = np.asarray(send[0]), send[1]
            rbuf, (rc, rd) = np.asarray(recv[0]), recv[1]
            sc, sd = int(np.ravel(sc)[0]), int(np.ravel(sd)[0])
            rd = int(np.ravel(rd)[0])
            s = sbuf.reshape(-1)
            r = rbuf.reshape(-1)
            r[rd:rd + sc] = s[sd:sd + sc]
            return
        s = send[0] if isinstance(send, (list, tuple)) else send
        r = recv[0] if isinstance(recv, (list, tuple)) else recv
        np.asarray(r).reshape(-1)[...] = np.asarray(s).reshape(-1)

    def Alltoall(self, send, recv):
        self._copy(send, recv)

    def Alltoallv(self, send, recv):
        self._copy(send, recv)

    def Allgather(self, send, recv):
        self._copy(send, recv)

    def Allgatherv(self, send, recv):
        self._copy(send, recv)

    def Allreduce(self, send, recv, op=None):
        self._copy(send, recv)

    def allreduce(self, value, op=None):
        return value

    def allgather(self, value):
        return [value]

    def gather(self, value, root=0):
        return [value]

    def scatter(self, values, root=0):
        return values[0]

    def bcast(self, value, root=0):
        return value

    def Barrier(self):
        pass

    def Abort(self, errorcode: int = 1):
        sys.stderr.flush()
        raise SystemExit(errorcode)


_SERIAL = SerialComm()


def comm():
    """The world communicator: ``MPI.COMM_WORLD`` or, without a working MPI, a :class:`SerialComm`."""
    return _MPI.COMM_WORLD if _MPI is not None else _SERIAL


def _reduce(value, op_name: str, c):
    c = comm() if c is None else c
    if c.size == 1:
        return value
    op = getattr(_MPI, op_name)
    if np.ndim(value) == 0:
        send = np.array([value], dtype=np.float64)
        recv = np.empty_like(send)
        c.Allreduce(send, recv, op=op)
        return float(recv[0])
    send = np.ascontiguousarray(value, dtype=np.float64)
    recv = np.empty_like(send)
    c.Allreduce(send, recv, op=op)
    return recv


def allreduce_min(value, c=None):
    """min over ranks of ``value`` (float or array, element-wise); e.g. the global dt."""
    return _reduce(value, "MIN", c)


def allreduce_max(value, c=None):
    """max over ranks of ``value`` (float or array, element-wise)."""
    return _reduce(value, "MAX", c)


def allreduce_sum(value, c=None):
    """sum over ranks of ``value`` (float or array, element-wise); e.g. mass, probe sums."""
    return _reduce(value, "SUM", c)


def idle_barrier(c=None, poll: float = 0.005) -> None:
    """A barrier that sleeps while it waits: ``Ibarrier`` tested every ``poll`` seconds.

    MPICH's blocking collectives spin on the CPU while they wait; ranks that wait for rank 0
    through a serial stage (the offshore grid, the FEM) would take the cores rank 0 needs
    when the ranks outnumber them (this project's 2-core machine, a cluster node run
    oversubscribed). Nothing on one rank."""
    import time as _time
    c = comm() if c is None else c
    if c.size == 1:
        return
    if not hasattr(c, "Ibarrier"):       # pragma: no cover - a SerialComm has size 1
        c.Barrier()
        return
    req = c.Ibarrier()
    while not req.Test():
        _time.sleep(poll)


class abort_on_error(contextlib.ContextDecorator):
    """Context manager / decorator: an exception on any rank ends the whole MPI run.

    On an exception the rank writes ``[rank r/N] Type: message`` and the traceback to
    stderr, flushes, and calls ``COMM_WORLD.Abort(1)``; MPICH's hydra then kills every
    rank, so the run ends within seconds with a nonzero status instead of hanging in the
    next collective. On one rank (``size == 1``) the exception is re-raised unchanged,
    so serial runs and pytest see ordinary Python errors.

    Nested, only the outermost aborts: the exception passes the inner ones, so the handlers
    between them run first.

    ``SystemExit(0)`` and ``KeyboardInterrupt`` on one rank are treated like errors
    when ``size > 1`` (a rank leaving early would hang the others too), except
    ``SystemExit`` with code 0 or None, which passes through.
    """

    _depth = 0      # how many are open: only the outermost aborts

    def __init__(self, c=None):
        self._comm = c

    def __enter__(self):
        abort_on_error._depth += 1
        return self

    def __exit__(self, exc_type, exc, tb):
        abort_on_error._depth -= 1
        if exc_type is None:
            return False
        if abort_on_error._depth > 0:
            # an outer one ends the run, after the handlers between them have run (the
            # pipeline's writes the failing rank's summary.json): aborting here raced them
            return False
        if exc_type is SystemExit and getattr(exc, "code", None) in (0, None):
            return False
        c = comm() if self._comm is None else self._comm
        if c.size == 1:
            return False
        msg = "".join(traceback.format_exception(exc_type, exc, tb))
        sys.stderr.write(f"[rank {c.rank}/{c.size}] {exc_type.__name__}: {exc}\n{msg}")
        sys.stderr.flush()
        sys.stdout.flush()
        world = _MPI.COMM_WORLD if _MPI is not None else c
        world.Abort(1)
        return False  # pragma: no cover - Abort does not return
