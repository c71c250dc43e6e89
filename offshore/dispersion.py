r"""Frequency dispersion for the staggered leapfrog schemes: linear Boussinesq (Peregrine type).

The momentum equations of ``offshore.leapfrog`` gain the dispersive term of the linear
Boussinesq equations in flux form (as in JAGURS, Baba et al. 2015; d the still depth at the face,
M = h u on x-faces, N = h v on y-faces):

    M_t + g d eta_x = (d^2/3) d/dx (M_xt + N_yt)
    N_t + g d eta_y = (d^2/3) d/dy (M_xt + N_yt)

On the leapfrog the hydrostatic kernel gives the increments b = (dM*, dN*) = M*^{n+1/2} - M^{n-1/2};
the dispersive increments x = (dM, dN) solve

    A x = b,   A = I - C G D,

with D the cell divergence of face fluxes ((M_E - M_W)/dx + (N_N - N_S)/dy), G the face gradient
of cell values (G = -D^T on the C-grid) and C = diag(d_f^2/3) at the open faces.  Closed faces
(land on either side, the boundary faces of each row and column) keep their increment: their rows
of A are the identity, and the increment they hold when ``correct`` is called enters the
divergence as a known value (zero on land and walls; the open/series value where the boundary
routine has already run, so the divergence the continuity step sees is the one solved for).

Instead of the face system (2 N unknowns) a cell system is solved.  Applying D to A x = b gives,
for psi = D x (the divergence of the corrected increments),

    (I - D C G) psi = D b,   i.e.  psi - div((d^2/3) grad psi) = div(dM*, dN*)      (Helmholtz)
    x = b + C G psi,         i.e.  dM = dM* + (d^2/3) dpsi/dx on open faces

(the push-through identity D (I + C D^T D)^{-1} = (I + D C D^T)^{-1} D).  The cell matrix
S = I + D C D^T is the 5-point stencil, symmetric positive definite whatever the depth, with zero
coupling across closed faces (Neumann at walls and coasts).  A row decouples when no y-face is
open (ny = 1, ``use_y=False``): S is then tridiagonal per row and solved by the Thomas algorithm.

Stability: eliminating the fluxes, eta^{n+1} - 2 eta^n + eta^{n-1} = -dt^2 g S^{-1} S_2 eta^n with
S_2 = D diag(d_f) D^T; S^{-1} S_2 has real eigenvalues (S, S_2 symmetric, S > 0) no larger than
those of S_2 (S >= I), so the hydrostatic CFL limit stays sufficient, and the leapfrog invariant
|D M^{n+1/2}|_S^2 + g eta^{n+1}.S_2 eta^n is conserved.

Discrete dispersion relation of the corrected scheme for a Fourier mode (kx, ky) on a flat bed
(``scheme_frequency``): sin(omega dt/2) = (dt/2) sqrt(g d K^2 / (1 + d^2 K^2/3)),
K^2 = (2 sin(kx dx/2)/dx)^2 + (2 sin(ky dy/2)/dy)^2; the continuous limit is Peregrine's
omega^2 = g d k^2 / (1 + (k d)^2/3), against Airy's omega^2 = g k tanh(k d).

Varying depth: the (d^2/3) form is exact for a flat bed only.  Divided by d and expanded, its
right side is (d^2/3) u_xxt + (2/3) d d_x u_xt + (d d_xx/3) u_t, where Peregrine's
u_t + g eta_x = (d/2)(d u_t)_xx - (d^2/6) u_xxt has d d_x u_xt and (d d_xx/2) u_t.
"""

from __future__ import annotations

import math
import time

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numba import njit, prange

from .effects import dispersion_matters  # the criterion lives in effects; exported here too

__all__ = ["DispersionOperator", "dispersion_matters", "scheme_frequency", "peregrine_frequency",
           "airy_frequency", "SOLVERS", "benchmark"]

SOLVERS = ("auto", "thomas", "cg", "direct")


# ------------------------------------------------------------------ dispersion relations
def airy_frequency(k, d, g=9.81):
    """Linear (Airy) water waves: omega = sqrt(g k tanh(k d)) (rad/s)."""
    k = np.asarray(k, dtype=float)
    return np.sqrt(g * k * np.tanh(k * d))


def peregrine_frequency(k, d, g=9.81):
    """Linear Boussinesq (Peregrine 1967): omega = k sqrt(g d / (1 + (k d)^2 / 3))."""
    k = np.asarray(k, dtype=float)
    return k * np.sqrt(g * d / (1.0 + (k * d) ** 2 / 3.0))


def scheme_frequency(kx, ky, d, dx, dy, dt, g=9.81, dispersive=True):
    """Exact frequency of the Fourier mode (kx, ky) on the staggered leapfrog over a flat bed.

    sin(omega dt/2) = (dt/2) sqrt(g d K^2 / (1 + beta d^2 K^2/3)), K^2 = sx^2 + sy^2,
    sx = 2 sin(kx dx/2)/dx (the C-grid's D G eigenvalue is -K^2); beta = 1 with the dispersive
    correction, 0 without.  Returns nan where the mode is unstable (the argument exceeds 1).
    """
    sx = 2.0 * np.sin(0.5 * np.asarray(kx, float) * dx) / dx
    sy = 2.0 * np.sin(0.5 * np.asarray(ky, float) * dy) / dy
    K2 = sx * sx + sy * sy
    beta = 1.0 if dispersive else 0.0
    arg = 0.5 * dt * np.sqrt(g * d * K2 / (1.0 + beta * d * d * K2 / 3.0))
    with np.errstate(invalid="ignore"):
        return np.where(arg <= 1.0, 2.0 / dt * np.arcsin(np.minimum(arg, 1.0)), np.nan)


# ------------------------------------------------------------------ kernels
@njit(parallel=True, cache=True)
def _divergence(dM, dN, dx, dy, use_y, r):
    """r = D b over every face as passed (closed faces' increments are known values)."""
    ny, nx = r.shape
    for j in prange(ny):
        for i in range(nx):
            s = (dM[j, i + 1] - dM[j, i]) / dx
            if use_y:
                s += (dN[j + 1, i] - dN[j, i]) / dy
            r[j, i] = s


@njit(parallel=True, cache=True)
def _add_gradient(dM, dN, psi, cx, cy, dx, dy, use_y):
    """dM += cx dpsi/dx (cx = d^2/3 on open faces, 0 on closed ones, so those keep dM*)."""
    ny, nx = psi.shape
    for j in prange(ny):
        for f in range(1, nx):
            c = cx[j, f]
            if c != 0.0:
                dM[j, f] += c * (psi[j, f] - psi[j, f - 1]) / dx
    if use_y:
        for f in prange(1, ny):
            for i in range(nx):
                c = cy[f, i]
                if c != 0.0:
                    dN[f, i] += c * (psi[f, i] - psi[f - 1, i]) / dy


@njit(parallel=True, cache=True)
def _thomas_factor(diag, off, w, inv):
    """Forward elimination factors of the per-row tridiagonal S (off[j, i] couples cells i and
    i + 1, negative): w[j, i] = off[j, i-1] / piv[j, i-1], inv = 1 / piv.  S is diagonally dominant
    (its diagonal is 1 + the off-diagonal sum), so no pivoting is needed."""
    ny, nx = diag.shape
    for j in prange(ny):
        piv = diag[j, 0]
        inv[j, 0] = 1.0 / piv
        for i in range(1, nx):
            w[j, i] = off[j, i - 1] * inv[j, i - 1]
            piv = diag[j, i] - w[j, i] * off[j, i - 1]
            inv[j, i] = 1.0 / piv


@njit(parallel=True, cache=True)
def _thomas_solve(off, w, inv, r, psi):
    ny, nx = r.shape
    for j in prange(ny):
        psi[j, 0] = r[j, 0]
        for i in range(1, nx):
            psi[j, i] = r[j, i] - w[j, i] * psi[j, i - 1]
        psi[j, nx - 1] *= inv[j, nx - 1]
        for i in range(nx - 2, -1, -1):
            psi[j, i] = (psi[j, i] - off[j, i] * psi[j, i + 1]) * inv[j, i]


@njit(parallel=True, cache=True)
def _cg_project(r, s, y1, y2, b1, b2, b):
    """b = s r, the right side of the Jacobi-scaled system S~ y = s r (S~ = s S s, s =
    diag(S)^-1/2, unit diagonal), and the dot products of the Galerkin warm start over the last
    two solutions y1, y2 (S~ y_k = b_k to the CG tolerance, so V^T S~ V needs no product with S~):
    returns (b.y1, b.y2, y1.b1, y1.b2, y2.b1, y2.b2, b.b)."""
    ny, nx = r.shape
    g1 = g2 = h11 = h12 = h21 = h22 = bb = 0.0
    for j in prange(ny):
        for i in range(nx):
            v = s[j, i] * r[j, i]
            b[j, i] = v
            g1 += v * y1[j, i]
            g2 += v * y2[j, i]
            h11 += y1[j, i] * b1[j, i]
            h12 += y1[j, i] * b2[j, i]
            h21 += y2[j, i] * b1[j, i]
            h22 += y2[j, i] * b2[j, i]
            bb += v * v
    return g1, g2, h11, h12, h21, h22, bb


@njit(parallel=True, cache=True)
def _cg_start(b, c1, c2, y1, y2, ax, ay, y, res):
    """y = c1 y1 + c2 y2 (the warm start) and res = b - S~ y in one sweep; returns res.res."""
    ny, nx = b.shape
    rr = 0.0
    for j in prange(ny):
        for i in range(nx):
            yc = c1 * y1[j, i] + c2 * y2[j, i]
            v = yc
            if i > 0:
                v += ax[j, i] * (c1 * y1[j, i - 1] + c2 * y2[j, i - 1])
            if i < nx - 1:
                v += ax[j, i + 1] * (c1 * y1[j, i + 1] + c2 * y2[j, i + 1])
            if j > 0:
                v += ay[j, i] * (c1 * y1[j - 1, i] + c2 * y2[j - 1, i])
            if j < ny - 1:
                v += ay[j + 1, i] * (c1 * y1[j + 1, i] + c2 * y2[j + 1, i])
            y[j, i] = yc
            rv = b[j, i] - v
            res[j, i] = rv
            rr += rv * rv
    return rr


@njit(parallel=True, cache=True)
def _cg_direction_apply(beta, res, p_old, ax, ay, p, q):
    """p = res + beta p_old and q = S~ p in one sweep (the neighbours' p are formed on the fly,
    so p_old and p must be different arrays); returns p.q."""
    ny, nx = res.shape
    pq = 0.0
    for j in prange(ny):
        for i in range(nx):
            pc = res[j, i] + beta * p_old[j, i]
            v = pc
            if i > 0:
                v += ax[j, i] * (res[j, i - 1] + beta * p_old[j, i - 1])
            if i < nx - 1:
                v += ax[j, i + 1] * (res[j, i + 1] + beta * p_old[j, i + 1])
            if j > 0:
                v += ay[j, i] * (res[j - 1, i] + beta * p_old[j - 1, i])
            if j < ny - 1:
                v += ay[j + 1, i] * (res[j + 1, i] + beta * p_old[j + 1, i])
            p[j, i] = pc
            q[j, i] = v
            pq += pc * v
    return pq


@njit(parallel=True, cache=True)
def _cg_update(alpha, p, q, y, res):
    """y += alpha p, res -= alpha q; returns res.res."""
    ny, nx = p.shape
    rr = 0.0
    for j in prange(ny):
        for i in range(nx):
            y[j, i] += alpha * p[j, i]
            rv = res[j, i] - alpha * q[j, i]
            res[j, i] = rv
            rr += rv * rv
    return rr


@njit(parallel=True, cache=True)
def _scale(a, s, out):
    ny, nx = a.shape
    for j in prange(ny):
        for i in range(nx):
            out[j, i] = a[j, i] * s[j, i]


# ------------------------------------------------------------------ the operator
class DispersionOperator:
    r"""Dispersive correction of the leapfrog flux increments (linear Boussinesq, flux form).

    ``correct(dM, dN)`` turns the hydrostatic increments dM* = M*^{n+1/2} - M^{n-1/2} (and dN*)
    into the solution of (I - C G D) x = (dM*, dN*): it solves the cell Helmholtz equation
    psi - div((d^2/3) grad psi) = div(dM*, dN*) and adds (d^2/3) grad psi on the open faces
    (see the module docstring for the derivation and the stability argument).

    Parameters
    ----------
    d : (ny, nx) array
        Still depth at cells (m), <= 0 on land.  The face depth is the mean of its two cells
        (as ``leapfrog.linear_momentum``).
    dx, dy : float
        Cell sizes (m).
    closed_x, closed_y : boolean arrays (ny, nx + 1) and (ny + 1, nx), optional
        Faces that keep the hydrostatic increment.  Default: the boundary faces of every row and
        column and the faces with still depth <= 0 on either side.  Faces with depth <= 0 are
        always closed.
    use_y : bool
        False for a 1D channel: the y-faces are left alone and take no part in the divergence.
    solver : {"auto", "thomas", "cg", "direct"}
        "thomas": per-row tridiagonal (only when no y-face is open); "cg": conjugate gradients
        with a Jacobi preconditioner, warm-started from the best combination of the last two
        solutions, to relative residual ``rtol``; "direct": sparse LU (SuperLU, symmetric
        ordering, no pivoting) of S factorised once.  "auto": thomas where it applies, else cg
        (O(N) memory and set-up, parallel; see ``benchmark`` for the measured costs).
    rtol : float
        CG stopping rule on the Jacobi-scaled system (unit diagonal): |s (D b - S psi)| <=
        rtol |s D b|, s = diag(S)^(-1/2).  The default 1e-8 perturbs the periods by ~1e-8 and the
        leapfrog invariant by ~1e-7 over 2000 steps, far below the scheme's truncation error.

    Attributes: ``solver`` (the one in use), ``unknowns`` (cells in S), ``nnz`` (non-zeros of S),
    ``nnz_factor`` (of the triangular factors; Thomas: 3 per cell, cg: 0), ``factor_s`` (set-up
    time, s), ``factor_bytes``, ``iterations`` (CG iterations of the last solve).
    """

    def __init__(self, d, dx, dy, closed_x=None, closed_y=None, use_y=True, solver="auto",
                 rtol=1e-8):
        t0 = time.perf_counter()
        d = np.ascontiguousarray(d, dtype=np.float64)
        if d.ndim != 2:
            raise ValueError(f"d: expected a (ny, nx) array, got shape {d.shape}")
        if solver not in SOLVERS:
            raise ValueError(f"solver = {solver!r}: unknown; allowed: {list(SOLVERS)}")
        if not (dx > 0.0 and dy > 0.0):
            raise ValueError(f"dx = {dx!r}, dy = {dy!r}: must be > 0")
        if not (0.0 < rtol < 1.0):
            raise ValueError(f"rtol = {rtol!r}: must lie in (0, 1)")
        ny, nx = d.shape
        self.shape = (ny, nx)
        self.dx, self.dy = float(dx), float(dy)
        self.use_y = bool(use_y) and ny > 1
        self.rtol = float(rtol)

        wet = d > 0.0
        open_x = np.zeros((ny, nx + 1), dtype=bool)
        open_x[:, 1:-1] = wet[:, :-1] & wet[:, 1:]
        open_y = np.zeros((ny + 1, nx), dtype=bool)
        open_y[1:-1, :] = wet[:-1, :] & wet[1:, :]
        if closed_x is not None:
            open_x &= ~_mask(closed_x, (ny, nx + 1), "closed_x")
        if closed_y is not None:
            open_y &= ~_mask(closed_y, (ny + 1, nx), "closed_y")
        if not self.use_y:
            open_y[:] = False
        self.open_x, self.open_y = open_x, open_y
        self.cx = np.zeros((ny, nx + 1))
        self.cy = np.zeros((ny + 1, nx))
        self.cx[:, 1:-1] = (0.5 * (d[:, :-1] + d[:, 1:])) ** 2 / 3.0
        self.cy[1:-1, :] = (0.5 * (d[:-1, :] + d[1:, :])) ** 2 / 3.0
        self.cx[~open_x] = 0.0
        self.cy[~open_y] = 0.0

        # S = I + D C D^T: off-diagonals -c/h^2 across open faces, diagonal 1 + their sum
        self._ax = np.ascontiguousarray(-self.cx[:, :nx] / self.dx ** 2)  # [j, f] couples f-1, f
        self._ay = np.ascontiguousarray(-self.cy[:ny, :] / self.dy ** 2)
        self._ax[:, 0] = 0.0
        self._ay[0, :] = 0.0
        self._diag = 1.0 + (self.cx[:, :-1] + self.cx[:, 1:]) / self.dx ** 2 \
            + (self.cy[:-1, :] + self.cy[1:, :]) / self.dy ** 2
        self.unknowns = ny * nx
        self.nnz = int(ny * nx + 2 * np.count_nonzero(self._ax) + 2 * np.count_nonzero(self._ay))

        row_only = not open_y.any()
        if solver == "auto":
            solver = "thomas" if row_only else "cg"
        if solver == "thomas" and not row_only:
            raise ValueError("solver = 'thomas': needs every y-face closed (ny = 1 or "
                             "use_y=False); allowed here: 'cg', 'direct'")
        self.solver = solver
        self._r = np.zeros((ny, nx))
        self._psi = np.zeros((ny, nx))
        self.iterations = 0
        self.nnz_factor = 0
        if solver == "thomas":
            self._off = np.ascontiguousarray(self._ax[:, 1:]) if nx > 1 else np.zeros((ny, 1))
            self._w = np.zeros((ny, nx))
            self._inv = np.zeros((ny, nx))
            _thomas_factor(self._diag, self._off, self._w, self._inv)
            self.nnz_factor = 3 * ny * nx
            self.factor_bytes = 3 * 8 * ny * nx
        elif solver == "cg":
            # unit diagonal: Jacobi preconditioning folded into the matrix saves two streams
            self._s = 1.0 / np.sqrt(self._diag)
            self._sx = self._ax.copy()
            self._sx[:, 1:] *= self._s[:, :-1] * self._s[:, 1:]
            self._sy = self._ay.copy()
            self._sy[1:, :] *= self._s[:-1, :] * self._s[1:, :]
            (self._y, self._y1, self._y2, self._b, self._b1, self._b2, self._res, self._p,
             self._p_old, self._q) = (np.zeros((ny, nx)) for _ in range(10))
            self.factor_bytes = 13 * 8 * ny * nx  # s, sx, sy and the ten work arrays
        else:
            S = self.matrix().tocsc()
            # S is symmetric positive definite: symmetric ordering, no pivoting (Cholesky-like)
            self._lu = spla.splu(S, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                                 options={"SymmetricMode": True})
            self.nnz_factor = int(self._lu.L.nnz + self._lu.U.nnz)
            self.factor_bytes = 12 * self.nnz_factor  # value + row index per entry
        self.factor_s = time.perf_counter() - t0

    def matrix(self):
        """The cell matrix S = I + D C D^T (scipy CSR, row-major cell order)."""
        ny, nx = self.shape
        idx = np.arange(ny * nx).reshape(ny, nx)
        rows, cols, vals = [idx.ravel()], [idx.ravel()], [self._diag.ravel()]
        for a, lo, hi in ((self._ax[:, 1:], idx[:, :-1], idx[:, 1:]),
                          (self._ay[1:, :], idx[:-1, :], idx[1:, :])):
            m = a != 0.0
            rows += [lo[m], hi[m]]
            cols += [hi[m], lo[m]]
            vals += [a[m], a[m]]
        return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                             shape=(ny * nx, ny * nx))

    def correct(self, dM, dN):
        """Replace the hydrostatic increments dM (ny, nx + 1), dN (ny + 1, nx) (float64,
        C-contiguous) in place by the dispersive ones; returns psi = div(dM, dN) (cells), the
        divergence of the corrected increments (the operator's own buffer: the CG warm start;
        copy it to keep it)."""
        ny, nx = self.shape
        if dM.shape != (ny, nx + 1) or dN.shape != (ny + 1, nx):
            raise ValueError(f"dM {dM.shape}, dN {dN.shape}: expected {(ny, nx + 1)}, "
                             f"{(ny + 1, nx)}")
        _divergence(dM, dN, self.dx, self.dy, self.use_y, self._r)
        if self.solver == "thomas":
            _thomas_solve(self._off, self._w, self._inv, self._r, self._psi)
        elif self.solver == "cg":
            self._cg()
        else:
            self._psi[:] = self._lu.solve(self._r.ravel()).reshape(ny, nx)
        _add_gradient(dM, dN, self._psi, self.cx, self.cy, self.dx, self.dy, self.use_y)
        return self._psi

    def _cg(self):
        sx, sy, res = self._sx, self._sy, self._res
        g1, g2, h11, h12, h21, h22, bb = _cg_project(self._r, self._s, self._y1, self._y2,
                                                     self._b1, self._b2, self._b)
        if bb == 0.0:  # no divergence to correct (at rest): psi = 0 exactly
            self._y[:] = 0.0
            self._psi[:] = 0.0
            self.iterations = 0
            return
        # warm start: the best combination (S~-norm) of the last two solutions; the increments
        # change smoothly in time, so it removes most of the error before CG starts
        h12 = 0.5 * (h12 + h21)
        det = h11 * h22 - h12 * h12
        c1 = c2 = 0.0
        if h11 > 0.0 and h22 > 0.0 and det > 1e-10 * h11 * h22:
            c1, c2 = (h22 * g1 - h12 * g2) / det, (h11 * g2 - h12 * g1) / det
        elif h11 > 0.0:
            c1 = g1 / h11
        y = self._y
        rr = _cg_start(self._b, c1, c2, self._y1, self._y2, sx, sy, y, res)
        tol2 = self.rtol ** 2 * bb
        beta = 0.0
        p, p_old = self._p, self._p_old
        p_old[:] = 0.0
        it = 0
        while rr > tol2 and it < 10 * self.unknowns:
            pq = _cg_direction_apply(beta, res, p_old, sx, sy, p, self._q)
            rr_new = _cg_update(rr / pq, p, self._q, y, res)
            beta = rr_new / rr
            rr = rr_new
            p, p_old = p_old, p
            it += 1
        self.iterations = it
        _scale(y, self._s, self._psi)
        # the solution and its right side become the newest pair of the warm-start basis
        self._y, self._y1, self._y2 = self._y2, y, self._y1
        self._b, self._b1, self._b2 = self._b2, self._b, self._b1


def _mask(m, shape, name):
    m = np.asarray(m, dtype=bool)
    if m.shape != shape:
        raise ValueError(f"{name}: expected shape {shape}, got {m.shape}")
    return m


# ------------------------------------------------------------------ cost
def benchmark(n, steps=20, solver="auto", depth=4000.0, dx=2000.0, noise=0.1, g=9.81):
    """Cost of ``correct`` against the hydrostatic linear step on an n x n flat basin (walls)
    carrying a standing mode (3, 2) plus ``noise`` times as much white noise (the noise is the hard
    part for CG: high wavenumbers change fastest, so the warm start helps least).  Returns a dict:
    seconds per step (min over ``steps`` of the warm loop), set-up time and memory, the mean CG
    iterations.  Threads: numba's current
    setting (set NUMBA_NUM_THREADS before the import to change it)."""
    import numba

    from . import leapfrog
    from .watch import OFF

    rng = np.random.default_rng(0)
    ny = nx = int(n)
    d = np.full((ny, nx), float(depth))
    z = -d
    x = np.arange(nx) * dx
    eta = 1e-3 * (np.cos(2 * np.pi * 3 * x / (nx * dx))[None, :]
                  * np.cos(2 * np.pi * 2 * x / (nx * dx))[:, None]
                  + noise * rng.standard_normal((ny, nx)))
    M = np.zeros((ny, nx + 1))
    N = np.zeros((ny + 1, nx))
    h = np.zeros((ny, nx))
    flat = [np.zeros(ny * nx) for _ in range(4)]
    dt = 0.8 / (math.sqrt(g * depth) * math.sqrt(2.0) / dx)
    t0 = time.perf_counter()
    op = DispersionOperator(d, dx, dx, solver=solver)
    setup = time.perf_counter() - t0
    M0, N0 = M.copy(), N.copy()
    hyd, cor, its = [], [], []
    for _ in range(steps + 2):
        # the dispersive path's cost: saving M^{n-1/2}, forming dM*, correct, M = M^{n-1/2} + dM
        t0 = time.perf_counter()
        np.copyto(M0, M)
        np.copyto(N0, N)
        t1 = time.perf_counter()
        leapfrog.linear_momentum(M, N, eta, d, dt, dx, dx, g, 0.0, 0.0)
        t2 = time.perf_counter()
        np.subtract(M, M0, out=M)
        np.subtract(N, N0, out=N)
        op.correct(M, N)
        M += M0
        N += N0
        t3 = time.perf_counter()
        leapfrog.linear_continuity(M, N, eta, d, z, dt, dx, dx, 1e-6, h, *flat, *OFF)
        t4 = time.perf_counter()
        hyd.append((t2 - t1) + (t4 - t3))
        cor.append((t1 - t0) + (t3 - t2))
        its.append(op.iterations)
    return {"n": n, "cells": ny * nx, "solver": op.solver, "threads": numba.get_num_threads(),
            "hydrostatic_s": min(hyd[2:]), "correct_s": min(cor[2:]),
            "ratio": min(cor[2:]) / min(hyd[2:]), "setup_s": setup, "nnz": op.nnz,
            "nnz_factor": op.nnz_factor, "factor_MB": op.factor_bytes / 1e6,
            "cg_iterations": float(np.mean(its[2:])), "d_over_dx": depth / dx}
