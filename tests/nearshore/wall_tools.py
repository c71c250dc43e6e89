"""Helpers the wall tests share: the fluid's pair forces on walls (nearshore.wallforce) over a
solver's particles, and a run sampled over a window of time."""
import numpy as np

from nearshore.forms import FREE_SURFACE_FORMS, GRADIENT_FORMS
from nearshore.neighbours import CellList
from nearshore.wallforce import face_fluid_forces

RHO0 = 1000.0


def wall_forces(s, x, free, targets):
    """face_fluid_forces over the solver's particles at positions x; targets = list of
    (normal, top, lo, hi) (normal None: every wall particle, all the fluid)."""
    P, dim = s.p, s.prm.dim
    n = P.n
    cl = CellList(dim, s.h)
    cl.build(x, n)
    nt = len(targets)
    nrm, top = np.zeros((nt, dim)), np.zeros(nt)
    lo, hi = np.zeros((nt, dim)), np.zeros((nt, dim))
    for t, (nv, tp, l, h) in enumerate(targets):
        if nv is not None:
            nrm[t], top[t], lo[t], hi[t] = nv, tp, l, h
    out = np.zeros((nt, dim))
    face_fluid_forces(x, P.pressure, P.mass, P.density, P.kind, free, n, dim, cl.lo, cl.inv_cs,
                      cl.nc, 2, cl.cell_start, cl.sorted_idx, s.h, s.kid, RHO0, 1.0 / s.lattice_m,
                      GRADIENT_FORMS[s.prm.pressure_gradient],
                      FREE_SURFACE_FORMS[s.prm.free_surface][2],
                      np.zeros(n, np.int64), np.zeros(nt, np.int64), nrm, top, lo, hi,
                      0.5 * s.prm.spacing, s.prm.spacing, out)
    return out


def sample_between(s, t_start, t_end, read):
    """Step solver s to t_end; the list of read() after every step from t_start on."""
    rows = []
    while s.time < t_end:
        s.step()
        if s.time >= t_start:
            rows.append(read())
    return rows
