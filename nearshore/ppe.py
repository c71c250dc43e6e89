"""The pressure equation of one EISPH step assembled as a sparse matrix and solved at once.

EISPH advances the pressure by one explicit sweep a step (eq. 6, ``pressure.pressure_sweep``):
a Jacobi iteration of the PPE whose fixed point is the incompressible pressure.  Where that
fixed point itself is wanted -- the incompressible pressure of a released column at t = 0+
(``start_pressure = "converged"``), or a step whose dt jumps, which the lagged pressure of
the last step does not fit -- Jacobi needs ~(L/dx)^2 sweeps for the longest mode (20,000 on
a 1 m column at dx = 0.02 m).  Here the same equations are assembled once and solved:

fluid row i (not Dirichlet):   D_i p_i - sum_j A_ij p_j + g_i = K B_i
    A_ij = 2 V_j (r_ij . grad W_ij)/(r_ij^2 + eta^2) (< 0),  D_i = sum_j A_ij,
    B_i  = rho0/dt <div u*_i>/M + alpha (rho0 - <rho_i>)/dt^2,
    g_i the free-surface ghosts of the sweep's mode: the missing support (a_full - D_i)
        holds p = -p_s,i ("surface_mirror", p_s,i = sum_{flagged j} W_ij p_j / sum W_ij,
        i itself included when flagged), -p_i ("mirror") or 0 ("virtual"), and D_i -> a_full;
wall row w (extrapolated between sweeps):
    p_w - sum_f W_wf p_f / sum_f W_wf = sum_f W_wf rho0/dt ud_wf / sum_f W_wf
    (pressure.wall_extrapolate; fluid f are unknowns, buffer f are known values);
Dirichlet (free = 2), buffer (kind 2, 3) and walls held fixed: p = the given value.

Every coefficient is the sweep's own, from the same neighbours (the cell search), so the
solution is the sweep's fixed point up to its two clips, p_i >= 0 and a wall's max(f_w, .)
(a side wall above the water holds the ghosts' -p_s): those are applied afterwards, and
the caller's sweeps finish the job (EISPH._converge: a few sweeps where thousands were).

The rows are scaled by their diagonal; the system is nonsymmetric (the wall rows and the
ghost terms), so it is solved by GMRES preconditioned with smoothed-aggregation algebraic
multigrid (pyamg) -- a direct LU (scipy's SuperLU) below SMALL_SYSTEM unknowns, where the
fill-in is no concern.
"""
from __future__ import annotations

import math
import time

import numpy as np
from numba import njit, prange

from .kernels import f_q, kernel_norm, w_q
from .neighbours import cell_row, cell_rows
from .particles import FLUID, WALL
from .pressure import floor_wall, wall_ud

#: at or below this many unknowns (by dimension) the system is factorised directly
#: (SuperLU); above, GMRES + AMG. 3D fill-in grows fast: a 3D tank of 13.6 k unknowns took
#: 13.8 s by SuperLU (4 active-set rounds) and 2.2 s by GMRES + AMG; at 5.1 k 0.8 s and
#: 1.3 s; 2D 7.6 k unknowns 0.9 s by SuperLU (benchmarks/start_solve.py tank, busy 2-core machine)
SMALL_SYSTEM = {2: 20000, 3: 5000}
#: relative residual the iterative solve is taken to (the sweeps' START_TOL finishes it)
RTOL = 1e-9
#: ... and while the active set of clipped rows still changes (the set is checked again after
#: the tight solve, so the answer is the tight fixed point): a 3D tank of 120 k unknowns took
#: 71 GMRES steps over 4 rounds at RTOL each round, 32 over 5 this way, 46 at 1e-5
#: (benchmarks/start_solve.py tank --dx 0.01)
ROUND_RTOL = 1e-3


@njit(cache=True, parallel=True)
def row_counts(x, kind, free, n, dim, lo, inv_cs, nc, nr, cs, srt, h, walls_solved, cnt):
    """Entries of each row: the diagonal plus the neighbours within 2h that enter it (for a
    wall row only its non-wall neighbours, as wall_extrapolate reads them)."""
    r2max = 4.0 * h * h
    for i in prange(n):
        k = kind[i]
        if (k != FLUID and not (k == WALL and walls_solved)) or free[i] == 2:
            cnt[i] = 1
            continue
        m = 1
        xi0 = x[i, 0]
        xi1 = x[i, 1]
        xi2 = x[i, 2] if dim == 3 else 0.0
        rows = cell_rows(x, i, dim, lo, inv_cs, nc, nr)
        for rz in range(rows[5]):
            for ry in range(rows[3]):
                k_lo, k_hi = cell_row(rz, ry, rows, cs, nc)
                for kk in range(k_lo, k_hi):
                    j = srt[kk]
                    if j == i or (k == WALL and kind[j] != FLUID):
                        continue
                    e0 = xi0 - x[j, 0]
                    e1 = xi1 - x[j, 1]
                    e2 = xi2 - x[j, 2] if dim == 3 else 0.0
                    if e0 * e0 + e1 * e1 + e2 * e2 < r2max:
                        m += 1
        cnt[i] = m


@njit(cache=True, parallel=True)
def assemble(x, us, p, kind, mass, rho, free, nrm, n, dim, lo, inv_cs, nc, nr, cs, srt,
             h, kid, rho0, alpha, eta2, dt, inv_m, lat_k, a_full, free_virtual, g,
             walls_solved, wall_suction, rowptr, col, val, aux, rhs, val_c, rhs_c):
    """CSR rows (rowptr from row_counts), each scaled by its diagonal so that the diagonal
    is 1: the fluid rows of the sweep's equation, the wall rows of the extrapolation, the
    identity elsewhere (module docstring).  val_c, rhs_c: the same rows where the sweep's
    clip holds (same pattern): p_i = 0 for fluid, p_w = f_w for walls (f_w = -p_s,w,
    the W-weighted pressure of the flagged fluid around a side wall, with wall_suction;
    else 0).  aux is work space of val's size."""
    ih = 1.0 / h
    sg = kernel_norm(h, kid, dim)
    sf = sg * ih * ih
    irho0 = 1.0 / rho0
    r2max = 4.0 * h * h
    rdt = rho0 / dt
    g2 = g[2] if dim == 3 else 0.0
    w0 = w_q(0.0, kid, sg)
    for i in prange(n):
        k0 = rowptr[i]
        col[k0] = i
        val[k0] = 1.0
        val_c[k0] = 1.0
        aux[k0] = 0.0
        rhs_c[i] = 0.0
        ki = kind[i]
        fluid_row = ki == FLUID and free[i] != 2
        wall_row = ki == WALL and walls_solved
        if not (fluid_row or wall_row):
            rhs[i] = 0.0 if (ki == FLUID and free[i] == 2) else p[i]
            rhs_c[i] = rhs[i]
            continue
        xi0 = x[i, 0]
        xi1 = x[i, 1]
        xi2 = x[i, 2] if dim == 3 else 0.0
        ui0 = us[i, 0]
        ui1 = us[i, 1]
        ui2 = us[i, 2] if dim == 3 else 0.0
        n0 = nrm[i, 0]
        n1 = nrm[i, 1]
        n2 = nrm[i, 2] if dim == 3 else 0.0
        m = k0 + 1
        aii = 0.0
        div = 0.0
        sws = 0.0
        known = 0.0      # fluid row: sum_j A_ij p_j of the known j; wall row: the constants
        kflag = 0.0      # sum W_ij p_j of the flagged known j (ghost and suction terms)
        if fluid_row and free[i] == 1:
            sws = w0
        ng = n0 * g[0] + n1 * g[1] + n2 * g2
        gg = g[0] * g[0] + g[1] * g[1] + g2 * g2
        floor = floor_wall(ng, gg, n0 * n0 + n1 * n1 + n2 * n2 == 0.0)
        if wall_row:
            sws = 0.0
        rows = cell_rows(x, i, dim, lo, inv_cs, nc, nr)
        for rz in range(rows[5]):
            for ry in range(rows[3]):
                k_lo, k_hi = cell_row(rz, ry, rows, cs, nc)
                for kk in range(k_lo, k_hi):
                    j = srt[kk]
                    if j == i or (wall_row and kind[j] != FLUID):
                        continue
                    e0 = xi0 - x[j, 0]
                    e1 = xi1 - x[j, 1]
                    e2 = xi2 - x[j, 2] if dim == 3 else 0.0
                    r2 = e0 * e0 + e1 * e1 + e2 * e2
                    if r2 >= r2max:
                        continue
                    q = math.sqrt(r2) * ih
                    col[m] = j
                    aux[m] = 0.0
                    val_c[m] = 0.0
                    if fluid_row:
                        f = mass[j] * irho0 * f_q(q, kid, sf)
                        a = 2.0 * f * r2 / (r2 + eta2)
                        aii += a
                        kj = kind[j]
                        unknown = kj == FLUID and free[j] != 2 or (kj == WALL and walls_solved)
                        if unknown:
                            val[m] = -a
                        else:
                            val[m] = 0.0
                            known += a * (0.0 if (kj == FLUID) else p[j])
                        if free_virtual == 3 and free[j] == 1:
                            wv = w_q(q, kid, sg)
                            sws += wv
                            if unknown:
                                aux[m] = wv
                            else:
                                kflag += wv * p[j]
                        du = (us[j, 0] - ui0) * e0 + (us[j, 1] - ui1) * e1
                        if dim == 3:
                            du += (us[j, 2] - ui2) * e2
                        div += f * du
                    else:
                        # wall_extrapolate's sum over fluid j: W (p_j + rho0/dt ud)
                        wv = w_q(q, kid, sg)
                        ud, _ = wall_ud(e0, e1, e2, us[j, 0], us[j, 1],
                                        us[j, 2] if dim == 3 else 0.0, False, g[0], g[1], g2,
                                        n0, n1, n2, ng, floor, dt)
                        aii += wv
                        val[m] = -wv
                        known += wv * rdt * ud
                        if free[j] == 1:
                            sws += wv
                            aux[m] = wv
                    m += 1
        if wall_row:
            # wall_extrapolate also reads kinematic (buffer) neighbours at their known p
            for rz in range(rows[5]):
                for ry in range(rows[3]):
                    k_lo, k_hi = cell_row(rz, ry, rows, cs, nc)
                    for kk in range(k_lo, k_hi):
                        j = srt[kk]
                        kj = kind[j]
                        if kj == FLUID or kj == WALL:
                            continue
                        e0 = xi0 - x[j, 0]
                        e1 = xi1 - x[j, 1]
                        e2 = xi2 - x[j, 2] if dim == 3 else 0.0
                        r2 = e0 * e0 + e1 * e1 + e2 * e2
                        if r2 >= r2max:
                            continue
                        wv = w_q(math.sqrt(r2) * ih, kid, sg)
                        ud, _ = wall_ud(e0, e1, e2, us[j, 0], us[j, 1],
                                        us[j, 2] if dim == 3 else 0.0, True, g[0], g[1], g2,
                                        n0, n1, n2, ng, floor, dt)
                        aii += wv
                        known += wv * (p[j] + rdt * ud)
                        if free[j] == 1:
                            sws += wv
                            kflag += wv * p[j]
            if aii > 0.0:
                inv = 1.0 / aii
                for kk in range(k0 + 1, m):
                    val[kk] *= inv
                rhs[i] = known * inv
            else:
                for kk in range(k0 + 1, m):
                    val[kk] = 0.0
                rhs[i] = 0.0
            # the clip max(f_w, .): a side wall (|n.g| < |g|/2) with flagged fluid around
            # it holds -p_s,w, i.e. p_w + sum_flagged W p_f / sum_flagged W = 0
            if wall_suction and sws > 0.0 and ng * ng < 0.25 * gg:
                for kk in range(k0 + 1, m):
                    val_c[kk] = aux[kk] / sws
                rhs_c[i] = -kflag / sws
            continue
        b_div = rho0 / dt * div * inv_m
        b = b_div + alpha * (rho0 - rho[i]) / (dt * dt)
        diag = aii
        if free_virtual == 3:
            if sws > 0.0 and aii > a_full:
                b = b_div      # the band's kernel sum reads the cut support, not compression
                cg = (a_full - aii) / sws      # ghosts at -p_s: + cg sum_flagged W_ij p_j
                for kk in range(k0 + 1, m):
                    val[kk] += cg * aux[kk]
                known -= cg * kflag
                diag = a_full + (cg * w0 if free[i] == 1 else 0.0)
        elif free_virtual != 0 and aii > a_full:
            diag = a_full + ((a_full - aii) if free_virtual == 2 else 0.0)
        if diag == 0.0:
            rhs[i] = 0.0
            for kk in range(k0 + 1, m):
                val[kk] = 0.0
            continue
        inv = 1.0 / diag
        for kk in range(k0 + 1, m):
            val[kk] *= inv
        rhs[i] = (lat_k * b + known) * inv


def solve_pressure(solver, dt: float, walls_solved: bool = True) -> dict:
    """Solve the current step's pressure equation at once (module docstring) for the
    owned rows of ``solver`` (an EISPH after its density pass and first wall
    extrapolation, before the sweeps); writes P.pressure (fluid and, with walls_solved,
    walls) and returns {"unknowns", "nnz", "method", "active_set_rounds", "iterations"
    (GMRES steps over all rounds; 0 by SuperLU), "clipped", "residual", "wall_s"}.

    The sweep's clips (p_i >= 0; a wall's max(f_w, .)) make the fixed point the solution
    of a complementarity problem; it is found by the primal-dual active-set iteration:
    solve with the clipped rows where the last solution violated a clip, until the set of
    clipped rows no longer changes (a few rounds: the clips sit in the top layers and on
    the walls above the water).

    On N ranks (``solver.halo``) each rank assembles its owned rows, their columns named by
    particle id (a ghost's id is its owner's row), and rank 0 solves the whole system, the
    same equations one rank would solve, and hands each rank its rows back. So the start of
    an N-rank run is one rank's to the solver's tolerance, not to the Jacobi sweeps'
    START_TOL, which the flow then amplified (flood_building's loads, docs/eisph_findings.md);
    rank 0 holds the whole matrix for it, as one rank does."""
    t0 = time.perf_counter()
    s, P = solver, solver.p
    n = P.n_owned
    rows = _assemble_rows(s, dt, walls_solved)
    kind = P.kind[:n]
    clippable = (kind == FLUID) & (s.free[:n] != 2)
    if walls_solved:
        clippable |= kind == WALL
    if s.halo is None:
        sol, info = _active_set_solve(*rows, clippable, P.pressure[:n].copy(), s.prm.dim)
    else:
        sol, info = _solve_on_rank0(s.halo.comm, P.id[:P.n], n, rows, clippable,
                                    P.pressure[:n].copy(), s.prm.dim)
    fluid = kind == FLUID
    P.pressure[:n][fluid] = np.maximum(sol[fluid], 0.0)
    if walls_solved:
        wall = kind == WALL
        P.pressure[:n][wall] = sol[wall]
    info["wall_s"] = time.perf_counter() - t0
    return info


def _assemble_rows(s, dt: float, walls_solved: bool):
    """The owned rows of the step's system: (rowptr, col, val, val_c, rhs, rhs_c), columns
    local particle indices (ghosts beyond n_owned)."""
    from .forms import FREE_SURFACE_FORMS
    P, prm = s.p, s.prm
    n, dim = P.n_owned, prm.dim
    lo, inv_cs, nc, nr, cs, srt = s._cell_args()
    cnt = np.empty(n, dtype=np.int64)
    row_counts(s.xs, P.kind, s.free, n, dim, lo, inv_cs, nc, nr, cs, srt, s.h,
               walls_solved, cnt)
    rowptr = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(cnt, out=rowptr[1:])
    nnz = int(rowptr[-1])
    col = np.empty(nnz, dtype=np.int64)
    val, val_c, aux = np.empty(nnz), np.empty(nnz), np.empty(nnz)
    rhs, rhs_c = np.empty(n), np.empty(n)
    assemble(s.xs, s.us, P.pressure, P.kind, P.mass, P.density, s.free, P.normal, n, dim,
             lo, inv_cs, nc, nr, cs, srt, s.h, s.kid, prm.rho0, s.alpha_step, s.eta2,
             dt, 1.0 / s.lattice_m, s.lattice_k, s.lattice_a,
             FREE_SURFACE_FORMS[prm.free_surface][1], s.gvec, walls_solved,
             bool(prm.side_wall_mirror), rowptr, col, val, aux, rhs, val_c, rhs_c)
    return rowptr, col, val, val_c, rhs, rhs_c


def _solve_on_rank0(comm, ids, n, rows, clippable, sol0, dim):
    """The N-rank solve (solve_pressure): every rank's rows gathered on rank 0 in rank
    order, columns mapped from particle ids to those rows, solved there, and each rank's
    part of the solution sent back. Returns (this rank's solution, the solve's report)."""
    rowptr, col, val, val_c, rhs, rhs_c = rows
    part = (ids[:n].copy(), np.diff(rowptr), ids[col], val, val_c, rhs, rhs_c, clippable, sol0)
    got = comm.gather(part, root=0)
    if comm.rank == 0:
        owned, cnt, col_id, val, val_c, rhs, rhs_c, clip, x0 = (
            np.concatenate([g[k] for g in got]) for k in range(9))
        sizes = [len(g[0]) for g in got]
        order = np.argsort(owned, kind="stable")
        col_g = order[np.searchsorted(owned, col_id, sorter=order)]
        rowptr_g = np.zeros(len(owned) + 1, dtype=np.int64)
        np.cumsum(cnt, out=rowptr_g[1:])
        sol, info = _active_set_solve(rowptr_g, col_g, val, val_c, rhs, rhs_c, clip, x0, dim)
        info["ranks"] = comm.size
        ends = np.cumsum(sizes)
        parts = [(sol[e - k:e], info) for e, k in zip(ends, sizes)]
    else:
        parts = None
    return comm.scatter(parts, root=0)


def _active_set_solve(rowptr, col, val, val_c, rhs, rhs_c, clippable, sol, dim):
    """The system's solution under the sweep's clips (solve_pressure), and the report."""
    import scipy.sparse as sp
    n = len(rhs)
    row_of = np.repeat(np.arange(n), np.diff(rowptr))
    A_n = sp.csr_matrix((val, col, rowptr), shape=(n, n))
    A_c = sp.csr_matrix((val_c, col, rowptr), shape=(n, n))
    active = np.zeros(n, dtype=bool)
    method = None
    rounds = 0
    pre = {}         # the first round's AMG preconditioner, kept for the later rounds
    rtol = ROUND_RTOL    # loose while the active set still moves, RTOL once it stands
    for rounds in range(1, ACTIVE_SET_ROUNDS + 1):
        A = sp.csr_matrix((np.where(active[row_of], val_c, val), col, rowptr), shape=(n, n))
        b = np.where(active, rhs_c, rhs)
        sol, method = _linear_solve(A, b, sol, pre, SMALL_SYSTEM[dim], rtol)
        # the clips: fluid max(0, lin), wall max(f_w, lin); lin, f_w from the rows
        lin = rhs - (A_n @ sol - sol)
        clip = rhs_c - (A_c @ sol - sol)
        new = clippable & (clip > lin)
        if np.array_equal(new, active):
            if rtol == RTOL or method == "superlu":
                break
            rtol = RTOL         # the set stood on a loose solve: solve it tight, check again
            continue
        active = new
    A = sp.csr_matrix((np.where(active[row_of], val_c, val), col, rowptr), shape=(n, n))
    b = np.where(active, rhs_c, rhs)
    res = float(np.linalg.norm(A @ sol - b) / max(np.linalg.norm(b), 1e-300))
    return sol, {"unknowns": n, "nnz": int(rowptr[-1]), "method": method,
                 "active_set_rounds": rounds, "iterations": pre.get("iterations", 0),
                 "clipped": int(active.sum()), "residual": res}


#: at most this many active-set rounds (each one linear solve)
ACTIVE_SET_ROUNDS = 30


def _linear_solve(A, b, x0, pre: dict, small: int, rtol: float = None):
    """x with A x = b: SuperLU up to ``small`` unknowns, else GMRES preconditioned by
    smoothed-aggregation AMG (pyamg) to ``rtol`` (RTOL by default); the preconditioner is
    built once per ``pre`` (the active-set rounds change a few rows only).  Returns
    (x, method)."""
    rtol = RTOL if rtol is None else rtol
    n = A.shape[0]
    if n <= small:
        from scipy.sparse.linalg import spsolve
        return spsolve(A.tocsc(), b), "superlu"
    from scipy.sparse.linalg import gmres
    if "M" not in pre:
        import pyamg
        # Gauss-Seidel smoothing (pyamg's nonsymmetric default works on the normal
        # equations, several times the cost) and the prolongation smoothed with a row-wise
        # spectral estimate (no Arnoldi): setup ~160 matvecs, ~14 GMRES steps to 1e-9
        # (3D tank, 32 k unknowns, 50 entries a row)
        gs = ("gauss_seidel", {"sweep": "symmetric"})
        ml = pyamg.smoothed_aggregation_solver(
            A, symmetry="nonsymmetric", max_coarse=500, presmoother=gs, postsmoother=gs,
            smooth=("jacobi", {"omega": 4.0 / 3.0, "weighting": "local"}))
        pre["M"] = ml.aspreconditioner()
    def count(_):
        pre["iterations"] = pre.get("iterations", 0) + 1
    x, info = gmres(A, b, x0=x0, rtol=rtol, restart=50, maxiter=40, M=pre["M"],
                    callback=count, callback_type="pr_norm")
    return x, "gmres+amg" if info == 0 else f"gmres+amg (stopped, info={info})"
