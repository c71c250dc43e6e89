"""What an ``on_step`` callback that adds or removes particles (an open boundary such as
``coupling.inflow.InflowBuffer``) uses of a run on several ranks, and nothing more: the
communicator, which points this rank owns, and the settling of the sleeve after an edit.
``nearshore.distributed.Halo`` implements it; a run on one rank has none (every point is its
own, nothing to settle). Kept apart from the halo so that a boundary imports no solver."""
from __future__ import annotations

from typing import Protocol

import numpy as np


class RunDomain(Protocol):
    """What an ``on_step`` callback that adds or removes particles (an open boundary such as
    ``coupling.inflow.InflowBuffer``) may use of a run on several ranks: the communicator,
    which of some points this rank owns (new particles go to their owner), and ``settle``
    after the edit (collective). Before it edits the owned rows it drops the ghosts
    (``Particles.drop_ghosts``). ``nearshore.distributed.Halo`` is one; :func:`run_domain`
    finds it."""

    comm: object

    def owns(self, positions) -> np.ndarray: ...

    def settle(self, changed: bool, fields=("velocity",)) -> bool: ...


def run_domain(solver) -> RunDomain | None:
    """The run's domain of ``solver`` when it spans several ranks, else None (one rank: every
    point is this rank's, nothing to settle)."""
    halo = getattr(solver, "halo", None)
    return halo if halo is not None and getattr(halo, "comm", None) is not None \
        and halo.comm.size > 1 else None
