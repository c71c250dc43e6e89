"""Stabilized explicit incompressible SPH (EISPH): Asai et al. (2012), Ogasawara et al. (2017).

Size (~800 lines): this docstring states the method's equations and the reason for each
choice, and the module holds the one step that applies them and its parameters; the loops
are in ``pressure``, ``momentum`` and ``ppe``, the findings and timings in docs/eisph_findings.md.

Symbols: r_i, u_i particle position and velocity, m_j mass, rho0 reference density,
W_ij = W(|r_ij|, h) with r_ij = r_i - r_j, V_j = m_j/rho0, nu kinematic viscosity, g gravity,
alpha the density-relaxation coefficient, eta = eta_factor h the Laplacian regulariser,
dx the particle spacing, h = 1.4 dx (Wendland C2, support 2h = 2.8 dx, 3 wall layers).

One step (DESIGN.md §1.2):
1. predictor   u*_i = u_i^n + dt (nu <lap u>_i + g) [+ wall function, + optional viscosity],
               <lap u>_i = sum_j 2 V_j (r_ij . grad W_ij)/(r_ij^2 + eta^2) (u_i - u_j)
               (Morris et al. 1997; wall particles u_j = 0: no slip);
               r*_i = r_i^n + dt u*_i (Asai et al. 2012: density at the predicted positions).
   Wall function (wall_function=True): the first fluid layer (distance y < dx from the wall
   surface) loses tangential speed at the rate u_tau^2/dx, u_tau from the log law
   u_t/u_tau = ln(9.8 y u_tau/nu)/0.41 (viscous sublayer u_tau^2 = nu u_t/y below y+ = 11.2):
   the boundary layer (~sqrt(nu t) = 0.3 mm) is far thinner than dx, so the Morris term
   with the molecular nu gives no bed friction at all.  It changes the dam-break front by
   < 1% (see the findings) and nothing at rest.
   artificial_viscosity = a (default 0): Monaghan (1992) a h c (u_ij.r_ij)/(r^2+eta^2) on
   approaching pairs, c = 10 sqrt(g H).  Not needed by any check; kept as a knob.
   SPS eddy viscosity (sps=True, sps_cs = C_s = 0.12): the Smagorinsky sub-particle-scale
   model (Gotoh et al. 2001, Dalrymple & Rogers 2006) nu_t,i = (C_s dx)^2 |S_i|,
   |S| = sqrt(2 S_ab S_ab), S = (G + G^T)/2, G_ab,i = sum_j V_j (u_j - u_i)_a (grad_i W_ij)_b / M
   (walls u_j = 0; exact for a linear field on the lattice: 0 for rigid translation and
   rotation, |gamma| for the shear u = gamma z), computed from r^n, u^n before the predictor.
   It enters the Morris term as the pair viscosity nu + (nu_t,i + nu_t,j)/2 (Morris et al.
   1997's variable-viscosity form, arithmetic mean): symmetric in i, j, so the pair
   forces stay equal and opposite (momentum conserved) and dissipative; the harmonic mean
   2 nu_i nu_j/(nu_i + nu_j) is meant for sharp jumps between two fluids and would switch
   the eddy viscosity off wherever one side is laminar (the top layer, walls: nu_t,w = 0).
   dt_visc uses nu + max nu_t.
2. density     <rho_i> = sum_j m_j W(r*_ij) / S (walls included; S the full-lattice kernel
               sum, so water at rest on the initial lattice has rho = rho0 exactly).
   free surface: a fluid particle with <rho_i> < free_surface_threshold * rho0 (0.95: its
   support is more than 5% empty; interior particles have rho/rho0 = 1 +- 0.5%, the top layer
   ~0.8) is flagged.  The *surface band* is every fluid particle with a flagged particle
   (itself included) within 2h; p_s,i = sum_{flagged j} W_ij p_j / sum_{flagged j} W_ij is
   the W-weighted pressure of the top layer around i.
   free_surface = "surface_mirror" (default): the part of a band particle's support that
   the surface cuts off is filled with ghosts at p = -p_s,i, the antisymmetric image of the
   top layer about the surface (p = 0 half a spacing above the top layer, where the water
   ends).  This is exact for the first ghost row of *every* band particle (the second layer's
   ghosts lie half a spacing above the surface, mirror images of the top layer), where
   "mirror" (ghosts at -p_i, kept selectable) is exact only for the top layer and pushes the
   second layer up (the band expanded 1.5% in 0.4 s).  "dirichlet" sets p_i = 0 (Asai 2012:
   the surface then sits half a spacing low), "virtual" fills the empty support with p = 0.
3. pressure    A_ij = 2 V_j (r_ij . grad W_ij)/(r_ij^2 + eta^2)   (< 0: dW/dr < 0),
               B_i  = rho0/dt <div u*_i> + alpha (rho0 - <rho_i>)/dt^2,
               p_i^{n+1} = max(0, (B_i + sum_j A_ij p_j^n) / sum_j A_ij)          (eq. 6)
   start_pressure = "converged": on the first step the sweep's fixed point is solved at
   once (nearshore.ppe, on N ranks by rank 0) and the sweep (walls extrapolated between
   sweeps) repeats until no fluid pressure changes by more than START_TOL rho0 g dx: the
   incompressible pressure at t = 0+.  A released column is
   not in hydrostatic equilibrium (the exact heel pressure is 0.74 rho0 g a, not 2 rho0 g a;
   checks.released_column_exact); cases.stage_nearshore starts fluid blocks this way and
   still water over terrain hydrostatic ("given").
   Signs: the PPE is <lap p_i> = sum_j A_ij (p_i - p_j) = B_i; compression (div u* < 0,
   rho > rho0) makes B_i < 0 and, since sum_j A_ij < 0, p_i > 0.  Checked on the tank.
   div and lap are divided by their full-lattice moments M and K (exact on the lattice).
   Band particles: sum_j A_ij -> its full-lattice value, the missing part at p = -p_s.
   Inflow buffer (kind 2, kinematic: coupling.inflow): not solved but hydrostatic,
   p_i = rho0 g (z_top,i - z_i) + rho0 g dx/2 on r* (buffer_hydrostatic; z_top,i the top
   fluid or buffer particle of i's spacing-wide bin in x (and y), as
   setup.hydrostatic_pressure starts the water), set before the wall extrapolation.  Why:
   solved, its support cut off at the outer face, p falls to ~0.1 rho0 g h there, and the
   fluid at the inner face sinks through the bed extrapolated from it
   (tests/nearshore/test_buffer_pressure.py; the figures, and the small circulation still
   water beside the strip keeps, in docs/eisph_findings.md).
4. corrector   u_i^{n+1} = u*_i - dt/rho0 <grad p>_i / M with the symmetric, momentum-
               conserving <grad p>_i = sum_j V_j (p_i + p_j) grad W_ij ("symmetric_rho0",
               default); in the surface band the ghosts at -p_s add (p_i + p_s) gamma_i - 2
               p_i gamma_i, gamma_i = sum_j V_j grad W_ij (the ghosts' sum is -gamma_i), i.e.
               <grad p>_i = sum_j V_j (p_j - p_i) grad W_ij + (p_i + p_s) gamma_i.
               ("corrected" Bonet-Lok, "difference", "symmetric" (1/rho^2) selectable.)
   move        r_i^{n+1} = r_i^n + dt u_i^{n+1}.

Wall pressure: extrapolated, not solved.  Wall particles take (Adami et al. 2012, plus the
normal velocity the wall must remove within the step, n_w the wall normal into the water)
    p_w = max(f_w, sum_f W_wf [p_f + rho0 g.(r_w - r_f)
                              + rho0/dt ((u*_f - g dt).n_w)(n_w.(r_w - r_f))] / sum_f W_wf),
    u*_w = sum_f W_wf u*_f / sum_f W_wf,
((u*_f - g dt) -> u*_f for a kinematic (buffer) f, whose imposed u* holds no g dt: else
the bed under the inflow strip loses its hydrostatic increment), f_w = -p_s,w for a side
wall (|n_w . g| < |g|/2) with top-layer fluid around it
(side_wall_mirror), else 0 (no suction: water leaves a roof or lintel freely).
Why: this is the discrete Neumann condition dp/dn = rho0/dt (u* - u_w^{n+1}).n of the
projection method, exactly hydrostatic at rest (u* = g dt), and it removes in one step the
normal velocity of fluid running into a wall, so no particle crosses a wall (the hard cases
of the tests; the variants measured and rejected are in docs/eisph_findings.md).  The price of the dt term is that a wall particle's own pressure at an
impact is a contact impulse ~ rho0 u_n d/dt (20 rho0 g H at Kleefsman's box), not the
pressure the water feels; pressure sensors therefore read the fluid (probes.Probes), as
the Kleefsman check does.  Walls are extrapolated from p^n before the sweep and again from
p^{n+1} for the corrector.

Why h = 1.4 dx, alpha <= 1e-3, the symmetric gradient and the neighbour list: the measurements
that decided them (the lattice instability of the pressure gradient, the density drift, the
dam-break front against Martin & Moyce and PySPH, the kernels' timings) are in
docs/eisph_findings.md.

Distributed runs (hooks for nearshore.distributed; nothing changes when halo is None):
ghosts are rows [n_owned, n) of the Particles; they are neighbours, the kernels loop only
over the owned rows [0, n_owned), and ``halo.sync(names)`` overwrites the ghost rows with
the owners' values, names being keys of ``EISPH.work`` (with sps the eddy viscosity
"nut" is synced once per step before the predictor).
  ``stable_dt`` returns ``halo.reduce_min(dt)``.  Sync points in ``step``:
    after predict            ("xs", "us")    density and the sweep read r*_j, u*_j
    after density            ("rho", "free") the corrector reads rho_j, every band test free_j
    (buffer pressure: set on rows [0, n), ghosts too -- the first wall extrapolation reads
    them -- and overwritten with the owners' values by the next ("p", "us"))
    after wall extrapolation ("p", "us")     the sweep reads wall p_w^n and u*_w
    after the sweep          ("p_new",)      wall extrapolation and corrector read p_j^{n+1}
    after wall extrapolation ("p", "us")     the corrector reads wall p_w^{n+1}
    after correct/move       ("x", "vel")    the next step's predictor reads r_j, u_j
    after shifting (if on)   ("x",)          shifted positions
The cell reorder permutes only [0, n_owned).

Time step  dt = min(dt_cfl, dt_visc, dt_pressure):
    dt_cfl      = cfl h / u_max                    (cfl = 0.25)
    dt_visc     = 0.125 h^2 / (nu + max nu_t)   (nu_t = 0 without sps)
    dt_pressure = the explicit-pressure limit derived below.

Derivation of the explicit-pressure limit.  Linearise one step about rest on a lattice of
spacing dx, a Fourier mode exp(i k.r) with amplitudes p, theta = div u, s = (rho - rho0)/rho0.
The SPH Laplacian has the symbol -L(k) with 0 <= L <= 2D, D = -sum_j A_ij; div(grad) has the
symbol -G(k).  With pi = D dt^2 p/rho0 and phi = dt theta the step reads
    pi'  = (1 - L/D) pi - (1 + alpha) phi + alpha s       (sweep with the lagged p^n)
    phi' = phi + (G/D) pi'                                (corrector)
    s'   = s - phi'                                       (continuity)
so the amplification matrix depends on L/D, G/D and alpha only: dt drops out.  Its spectral
radius over the lattice modes (checks.sweep_amplification; Wendland C2, h = 1.4 dx, 2D) is 1
(neutral: the sweep is a lossless wave system) for alpha = 0, exceeds 1 by < 1e-5 per step
for alpha <= 1e-3 (1 + 1e-8 at 1e-3, 1 + 2.8e-4 at 5e-3; the radii at h = 1.3 dx in
docs/eisph_findings.md): alpha above ALPHA_MAX = 1e-3 is refused (ValueError).  The lagged
sweep is not a solver but a wave system.  Pressure news travels one kernel radius 2h per
step, so the coupled (p, u) update behaves like a compressible fluid with the effective sound
speed c_e = kappa h / dt (kappa = O(1), set by the largest eigenvalue of the sweep).  Gravity drives
it with the hydrostatic head g H of the deepest water H; the lagged pressure stays bounded
and the flow stays nearly incompressible (density error ~ (sqrt(g H)/c_e)^2) only while
c_e >= c_min sqrt(g H), i.e.
    dt_pressure = C_p h / sqrt(g H),   C_p = kappa / c_min = 0.1,
H the current vertical extent of the fluid.  C_p was checked on the tank (tests:
test_stability.py): at 0.9 dt_pressure the tank at rest stays bounded; at 0.25 sqrt(dx/g)
(~ 8 dt_pressure for H = 0.2 m, dx = 0.01 m) the column collapses, so ``step(dt)`` refuses any
dt above dt_pressure.  This is an engineering bound from the linear picture plus a measured
constant, not a sharp von Neumann result: what is sharp is that dt drops out of the
homogeneous interior problem.
"""
from __future__ import annotations

import math
import warnings
from dataclasses import asdict, dataclass

import numpy as np
from numba import njit

from .forms import FREE_SURFACE_FORMS, GRADIENT_FORMS, WALL_PRESSURE_FORMS
from .kernels import SUPPORT, kernel_id
from .neighbours import CellList, NeighbourList, cell_order
from .particles import FLUID, WALL, Particles
from .momentum import correct, predict, shift_compute, sps_viscosity
from .pressure import (buffer_bins, buffer_hydrostatic, density, list_refill, pressure_sweep,
                       wall_extrapolate, walls_extend)


# ---------------------------------------------------------------------------------------
# the step's loops live in nearshore.momentum (SPS, predictor, corrector, shifting) and
# nearshore.pressure (density, wall pressure, buffer pressure, the sweep); here the
# diagnostics the driver reads between them
# ---------------------------------------------------------------------------------------
@njit(cache=True)
def fluid_z_bounds(x, kind, n, dim):
    """(min z, max z) over the fluid particles among the first n ((inf, -inf) if none)."""
    lo = math.inf
    hi = -math.inf
    for i in range(n):
        if kind[i] == FLUID:
            z = x[i, dim - 1]
            if z < lo:
                lo = z
            if z > hi:
                hi = z
    return lo, hi


@njit(cache=True)
def fluid_z_extent(x, kind, n, dim):
    """max z - min z over fluid particles (0 when there are none)."""
    lo, hi = fluid_z_bounds(x, kind, n, dim)
    return hi - lo if hi >= lo else 0.0


@njit(cache=True)
def speed_check(vel, x, kind, n, dim):
    """(max speed over fluid, its index, index of the first non-finite particle or -1)."""
    vmax = 0.0
    imax = -1
    bad = -1
    for i in range(n):
        if kind[i] == WALL:
            continue
        s = 0.0
        ok = True
        for d in range(dim):
            s += vel[i, d] * vel[i, d]
            if not (math.isfinite(vel[i, d]) and math.isfinite(x[i, d])):
                ok = False
        if not ok:
            if bad < 0:
                bad = i
            continue
        if s > vmax:
            vmax = s
            imax = i
    return math.sqrt(vmax), imax, bad


class InstabilityError(RuntimeError):
    """Raised when a step produces a non-finite value or a runaway speed."""

    def __init__(self, message, step=None, time=None, particle_id=None, position=None,
                 quantity=None):
        super().__init__(message)
        self.step, self.time, self.particle_id = step, time, particle_id
        self.position, self.quantity = position, quantity


@dataclass
class EISPHParams:
    """Parameters of the EISPH solver.

    h = h_factor * spacing with h_factor = 1.4: the Wendland C2 support 2h = 2.8 dx holds
    ~24 neighbours in 2D and ~92 in 3D, a kernel-sum density within 0.7% on a lattice, 3 wall
    layers, and -- unlike 1.3 -- a square lattice that is stable under the symmetric
    pressure gradient (module docstring, findings).  alpha = ALPHA_MAX holds the tank's mean
    density; wall_pressure "kinematic" (the one model: the variants measured and rejected
    are in docs/eisph_findings.md); free_surface "surface_mirror".
    sps: the Smagorinsky SPS eddy viscosity in the predictor, C_s = sps_cs in (0, 0.5]
    (module docstring).  neighbour_list: the density pass stores each particle's
    neighbours within 2h + LIST_SKIN dx, those within 2h first: the wall, sweep and
    corrector passes read that first part (no distance test), the next step's predictor the
    whole list where it still holds there (NeighbourList.holds), and
    the walls' sums over walls while the walls stay the same (density); False: every pass
    searches the cells (the same numbers to round-off: the sums run in another order).  It
    costs ~1.1 x 4 bytes a listed neighbour plus ~44 bytes a particle (where the list was
    written, the walls' sums, the grid of the particles that are not walls): ~130 bytes in
    2D, ~200 in 3D, and the step is faster than searching again in both, so None (default)
    means on in 2D and 3D (the timings: docs/eisph_findings.md).  False trades that speed
    for the memory.
    """
    dim: int
    spacing: float
    rho0: float = 1000.0
    nu: float = 1.0e-6
    g: float = 9.81
    alpha: float = 0.001
    eta_factor: float = 0.1
    h_factor: float = 1.4
    kernel: str = "wendland"
    cfl: float = 0.25
    sps: bool = False
    sps_cs: float = 0.12
    shifting: bool = False
    shifting_coef: float = 0.5
    free_surface_threshold: float = 0.95
    free_surface: str = "surface_mirror"
    wall_pressure: str = "kinematic"
    omega: float = 1.0
    wall_after_sweep: bool = True
    pressure_gradient: str = "symmetric_rho0"
    wall_function: bool = True
    side_wall_mirror: bool = True
    artificial_viscosity: float = 0.0
    reorder_every: int = 20
    neighbour_list: bool | None = None
    max_speed: float | None = None
    dt_max: float | None = None
    start_pressure: str = "given"
    pressure_cfl: float = 0.1

    def __post_init__(self):
        def need(name, ok, allowed):
            if not ok:
                raise ValueError(f"{name}={getattr(self, name)!r} is not allowed: {allowed}")
        need("dim", self.dim in (2, 3), "2 or 3")
        need("spacing", self.spacing > 0, "> 0 (m)")
        need("rho0", self.rho0 > 0, "> 0 (kg/m^3)")
        need("nu", self.nu >= 0, ">= 0 (m^2/s)")
        need("g", self.g >= 0, ">= 0 (m/s^2)")
        need("alpha", 0 <= self.alpha <= ALPHA_MAX,
             f"0 <= alpha <= {ALPHA_MAX} (bound of the linearised lagged sweep)")
        need("eta_factor", 0 < self.eta_factor < 1, "0 < eta_factor < 1")
        need("h_factor", 1.0 <= self.h_factor <= 2.0, "1 <= h_factor <= 2")
        kernel_id(self.kernel)
        need("cfl", 0 < self.cfl <= 0.5, "0 < cfl <= 0.5")
        need("free_surface_threshold", 0.5 < self.free_surface_threshold < 1.0, "(0.5, 1)")
        need("wall_pressure", self.wall_pressure in WALL_PRESSURE_FORMS,
             f"one of {sorted(WALL_PRESSURE_FORMS)}")
        need("pressure_gradient", self.pressure_gradient in GRADIENT_FORMS,
             f"one of {sorted(GRADIENT_FORMS)}")
        need("free_surface", self.free_surface in FREE_SURFACE_FORMS,
             "'surface_mirror' (missing support holds minus the pressure of the top layer), 'mirror' (missing support holds -p_i: p = 0 half a spacing above the top "
             "layer), 'virtual' (missing support holds p = 0) or 'dirichlet' (p_i = 0)")
        need("omega", 0 < self.omega <= 1, "0 < omega <= 1 (sweep under-relaxation)")
        need("reorder_every", self.reorder_every >= 0, ">= 0 (0: never)")
        need("start_pressure", self.start_pressure in START_PRESSURES,
             "'given' (the first sweep starts from the particles' pressure) or 'converged' "
             "(the first step's sweep iterated to the incompressible pressure at t = 0+)")
        need("pressure_cfl", 0 < self.pressure_cfl <= C_PRESSURE,
             f"0 < pressure_cfl <= {C_PRESSURE} (dt = pressure_cfl h / sqrt(g H); "
             f"{C_PRESSURE} is the explicit-pressure stability limit)")
        need("sps_cs", 0 < self.sps_cs <= 0.5, "0 < sps_cs <= 0.5 (Smagorinsky constant, "
             "typically 0.12)")

    @property
    def h(self):
        return self.h_factor * self.spacing

    @property
    def use_neighbour_list(self) -> bool:
        return True if self.neighbour_list is None else bool(self.neighbour_list)

    @property
    def eta(self):
        return self.eta_factor * self.h


def check_spacing(particles, spacing, rtol=1e-6) -> None:
    """The spacing is stated once: the particles were built at it (each of mass rho0 dx^dim,
    nearshore.setup), and EISPHParams.spacing (which sets h = h_factor dx and the lattice
    moments) must be that dx. Refused, with both figures, where the fluid's median mass says
    another dx; a set with no fluid (walls alone) is not checked."""
    n = particles.n
    fluid = particles.kind[:n] == FLUID
    if not fluid.any():
        return
    m = float(np.median(particles.mass[:n][fluid]))
    dx = (m / particles.rho0) ** (1.0 / particles.dim) if m > 0 else 0.0
    if not abs(dx - spacing) <= rtol * spacing:
        raise ValueError(f"EISPHParams.spacing = {spacing!r}: the particles were built at spacing "
                         f"{dx:.6g} (fluid mass rho0 dx^dim = {m:.6g} kg); give the spacing the "
                         "particles were built at")


ALPHA_MAX = 1.0e-3
# search grid: cells of edge 2h / GRID_REACH, GRID_REACH cells either side; 2 was faster
# than 1 (2h cells) and 3 no faster than 2 (the 3D timings: docs/eisph_findings.md)
GRID_REACH = 2
#: the density pass lists the j within 2h + LIST_SKIN dx, so that the next step's predictor
#: may read that list at r^{n+1} instead of searching the cells: it holds while no row has
#: moved more than LIST_SKIN dx / 2 from r* (NeighbourList.holds).  The move r^{n+1} - r* is
#: the pressure correction's dt (u^{n+1} - u*), at most 0.0046 dx over the 3D dam break's
#: first 0.6 s (dx = 0.04, 244 steps); shifting adds its cap, 0.05 dx, to it (SHIFT_CAP)
LIST_SKIN = 0.06
SHIFT_CAP = 0.05
C_PRESSURE = 0.1
#: start_pressure = "converged": the first step's sweep (a Jacobi iteration of the pressure
#: equation, walls extrapolated between sweeps) repeats until no fluid pressure changes by
#: more than START_TOL rho0 g dx, at most START_SWEEPS_MAX times (Jacobi needs ~(layers)^2)
START_PRESSURES = ("given", "converged")
START_TOL = 1e-5
START_SWEEPS_MAX = 20000
#: a step whose dt differs from the last one's by more than this factor (either way), and
#: the step after it, solve their pressure equation instead of sweeping once (EISPH._pressure).
#: 4: the run loop's own cut steps (dt/2 twice to land on an output time, then dt again)
#: sweep once -- a settled tank cycled through cuts of 1/2 .. 1/4 stays at 7.6e-4 sqrt(g H)
#: without a solve (cuts of 1/2: tests/nearshore/test_dt_sequence.py) -- while a step of 0.1 dt or 1e-6 s is solved.
#: At 1.5 the run loop's landings on output times each set off 3D solves (seen in the plant)
DT_JUMP = 4.0


def lattice_moments(dim, dx, h, kid, eta2):
    """Kernel sums of a full square/cubic lattice of spacing dx (V = dx^dim, x = first axis):
        S = V sum W(r)                                  (density, -> 1 as h/dx -> inf)
        M = -V sum x^2/r dW/dr                          (gradient of a linear field)
        K = -V sum (2 r dW/dr/(r^2 + eta^2)) x^2 / 2    (Laplacian of x^2 / 2)
        A = V sum 2 r dW/dr/(r^2 + eta^2)               (full diagonal sum_j A_ij, < 0)
    The discrete operators are divided by them so they are exact on the initial lattice
    (for Wendland C2, h = 1.3 dx, 2D: S = 1.0105, M = 0.974)."""
    from .kernels import dw_k, w_k
    m = int(np.ceil(SUPPORT * h / dx)) + 1
    ax = np.arange(-m, m + 1) * dx
    grids = np.meshgrid(*([ax] * dim), indexing="ij")
    x = grids[0].ravel()
    r = np.sqrt(sum(g ** 2 for g in grids)).ravel()
    V = dx ** dim
    S = V * sum(w_k(ri, h, kid, dim) for ri in r)
    M = K = A = 0.0
    for xi, ri in zip(x, r):
        if ri > 0:
            dw = dw_k(ri, h, kid, dim)
            M -= V * xi * xi / ri * dw
            K -= V * (2.0 * ri * dw / (ri * ri + eta2)) * xi * xi / 2.0
            A += V * 2.0 * ri * dw / (ri * ri + eta2)
    return float(S), float(M), float(K), float(A)


class EISPH:
    """Owns the step of one particle set.  Work arrays are allocated once (and regrown
    only when the particle count outgrows them)."""

    def __init__(self, particles: Particles, params: EISPHParams):
        if particles.dim != params.dim:
            raise ValueError(f"particles.dim={particles.dim} differs from params.dim={params.dim}")
        check_spacing(particles, params.spacing)
        self.p = particles
        self.prm = params
        self.kid = kernel_id(params.kernel)
        self.h = params.h
        self.eta2 = params.eta ** 2
        self.gvec = np.zeros(params.dim)
        self.gvec[-1] = -params.g
        # cells of edge 2h: never built here; its cell_size is the support the distributed
        # halo reads (nearshore.distributed.Halo)
        self.cells = CellList(params.dim, SUPPORT * self.h)
        # the gather loops search a finer grid: cells of edge 2h/reach, reach cells either
        # side (fewer candidates per neighbour: (2 reach + 1)^3 / (8 reach^3) of a (4h)^3 cube)
        self.reach = GRID_REACH
        self.nlist = NeighbourList()
        self.skin = 0.0
        if params.use_neighbour_list:
            self.skin = (LIST_SKIN + (2.0 * SHIFT_CAP if params.shifting else 0.0)) * params.spacing
        # the density pass lists the j within r_list; the grid's cells reach that far
        self.r_list = SUPPORT * self.h + self.skin
        self.grid = CellList(params.dim, self.r_list / GRID_REACH)
        # the same cells over the particles that are not walls: what a wall searches once its
        # sum over the walls is known (density)
        self.others = CellList(params.dim, self.grid.cell_size)
        # and over the rows appended since the list was written (the predictor's)
        self.appended = CellList(params.dim, self.grid.cell_size)
        self.lattice_sum, self.lattice_m, self.lattice_k, self.lattice_a = lattice_moments(
            params.dim, params.spacing, self.h, self.kid, self.eta2)
        self.time = 0.0
        self.step_count = 0
        self.last_dt = None
        self.halo = None      # distributed runs: sync(names), reduce_min(x) and its comm
        # start_pressure = "converged": the first step sweeps until the pressure settles
        self.start_sweeps = 0
        self.start_change = None
        self.start_solve = None       # nearshore.ppe's report of the first step's solve
        self.last_solve = None
        self.pressure_solves = 0      # steps whose pressure was solved, not swept once
        self._after_jump = False
        self._cap = 0
        self._grow()
        if params.max_speed is None:
            z = particles.position[: particles.n, -1]
            height = float(z.max() - z.min()) if particles.n else 1.0
            self.max_speed = 20.0 * math.sqrt(2.0 * max(params.g, 1e-3) * max(height, params.spacing))
        else:
            self.max_speed = float(params.max_speed)

    # work arrays ----------------------------------------------------------------------
    def _grow(self):
        cap = self.p.capacity
        if cap <= self._cap:
            return
        d = self.prm.dim
        self.xs = np.zeros((cap, d))
        self.us = np.zeros((cap, d))
        self.p_old = np.zeros(cap)
        self.free = np.zeros(cap, dtype=np.int8)
        # C_i^-1 only for the "corrected" gradient, nu_t only with sps (a 1-row placeholder
        # keeps the kernels' argument types otherwise)
        self.cmat = np.zeros((cap if self.prm.pressure_gradient == "corrected" else 1, d * d))
        # a wall's kernel sum over the walls (density), kept while the walls stay the same
        rho_w = np.zeros(cap)
        if self._cap:
            rho_w[: self._cap] = self.rho_w
        self.rho_w = rho_w
        self.nut = np.zeros(cap if self.prm.sps else 1)
        self._nut_step = None
        self._cap = cap
        if not hasattr(self, "_top"):
            self._top = np.empty(64)     # buffer column tops (buffer_hydrostatic)

    def bytes_per_particle(self) -> float:
        """What the solver holds a particle: the particle arrays and the work arrays over
        the capacity, the search grids and the neighbour list over the particles in use."""
        P = self.p
        work = sum(a.nbytes for a in (self.xs, self.us, self.p_old, self.free, self.cmat,
                                      self.nut, self.rho_w))
        grids = self.cells.nbytes() + self.grid.nbytes() + self.others.nbytes() \
            + self.appended.nbytes() + self.nlist.nbytes()
        return P.nbytes_per_particle() + work / max(P.capacity, 1) + grids / max(P.n, 1)

    @property
    def work(self) -> dict:
        """name -> the full-capacity array a halo sync overwrites ghost rows of (rows
        [n_owned, n)): the particle fields and the solver's work arrays.  Rebuilt on every
        access, so it always holds the current arrays after a regrow."""
        P = self.p
        return {"x": P.position, "vel": P.velocity, "p": P.pressure, "rho": P.density,
                "xs": self.xs, "us": self.us, "p_old": self.p_old, "free": self.free,
                "cmat": self.cmat, "p_new": P.pressure, "nut": self.nut}

    def _sync(self, names):
        if self.halo is not None:
            self.halo.sync(names)

    def _cell_args(self):
        c = self.grid
        return c.lo, c.inv_cs, c.nc, self.reach, c.cell_start, c.sorted_idx

    # time step limits -----------------------------------------------------------------
    def dt_pressure_limit(self, c: float = C_PRESSURE) -> float:
        """c h / sqrt(g H), H the vertical extent of the fluid: with c = C_PRESSURE the
        explicit-pressure stability limit (module docstring), with prm.pressure_cfl the
        step the solver takes (dt_pressure_rule)."""
        if self.prm.g == 0:
            return math.inf
        # collective with a halo: a rank that holds no particle takes part too
        H = self.fluid_height() + self.prm.spacing
        if self.p.n == 0:
            return math.inf
        return c * self.h / math.sqrt(self.prm.g * H)

    def dt_pressure_rule(self) -> float:
        """pressure_cfl h / sqrt(g H): the pressure's own step, at most the stability limit;
        a smaller pressure_cfl raises the sweep's wave speed c_e ~ 2h/dt against sqrt(g H)
        (less ringing, more steps: cases.checks.kleefsman)."""
        return self.dt_pressure_limit(self.prm.pressure_cfl)

    def fluid_height(self) -> float:
        """H, the vertical extent of the fluid the step's limits depend on: over all ranks
        when a halo is attached (the water's top and bottom may lie on different ranks, and
        every rank must step with the same dt and viscosity), else over this set."""
        if self.halo is not None and hasattr(self.halo, "global_z_extent"):
            return self.halo.global_z_extent()
        P = self.p
        return fluid_z_extent(P.position, P.kind, P.n_owned, self.prm.dim)

    def _av(self) -> float:
        """alpha_v h c of the artificial viscosity, c = 10 sqrt(g H) (H the fluid's
        vertical extent; the sound speed a weakly compressible model would use)."""
        if self.prm.artificial_viscosity == 0 or self.prm.g == 0:
            return 0.0
        H = self.fluid_height() + self.prm.spacing
        return self.prm.artificial_viscosity * self.h * 10.0 * math.sqrt(self.prm.g * H)

    def dt_viscous_limit(self) -> float:
        """0.125 h^2 / (nu + max nu_t), nu_t the SPS eddy viscosity of the current state
        (0 without sps)."""
        nu = self.prm.nu
        if self.prm.sps:
            self._sps_update()
            nu += self._nut_max
        return math.inf if nu == 0 else 0.125 * self.h ** 2 / nu

    def _sps_update(self) -> int:
        """With sps: nu_t of the state at the start of this step (computed once per step,
        ghost rows synced), self._nut_max its maximum; the grid is left built on r^n.
        Returns 1 with sps, else 0."""
        if not self.prm.sps:
            return 0
        P = self.p
        self._grow()
        self.grid.build(P.position, P.n)
        if self._nut_step == self.step_count:
            return 1
        sps_viscosity(P.position, P.velocity, P.kind, P.mass, P.n_owned, self.prm.dim,
                      *self._cell_args(), self.h, self.kid, self.prm.rho0,
                      1.0 / self.lattice_m, (self.prm.sps_cs * self.prm.spacing) ** 2, self.nut)
        self._sync(("nut",))
        no = P.n_owned
        self._nut_max = float(self.nut[:no].max()) if no else 0.0
        self._nut_step = self.step_count
        return 1

    def dt_cfl_limit(self) -> float:
        vmax, _, _ = speed_check(self.p.velocity, self.p.position, self.p.kind, self.p.n,
                                   self.prm.dim)
        return math.inf if vmax == 0 else self.prm.cfl * self.h / vmax

    def stable_dt(self):
        """(dt, name of the limit that sets it)."""
        lims = {"cfl": self.dt_cfl_limit(), "viscous": self.dt_viscous_limit(),
                "pressure": self.dt_pressure_rule()}
        if self.prm.dt_max is not None:
            lims["dt_max"] = float(self.prm.dt_max)
        which = min(lims, key=lims.get)
        if self.halo is not None:
            return self.halo.reduce_min(lims[which]), which
        return lims[which], which

    # the step -------------------------------------------------------------------------
    def step(self, dt: float | None = None) -> float:
        """Advance one step; returns the dt used.  A given dt above a stability limit is
        refused (ValueError naming the limit)."""
        if dt is None:
            dt, _ = self.stable_dt()
            natural = dt
        else:
            dt = float(dt)
            if not (dt > 0 and math.isfinite(dt)):
                raise ValueError(f"dt={dt!r} is not allowed: a finite dt > 0 (s)")
            for name, lim in (("explicit-pressure stability limit", self.dt_pressure_limit()),
                              ("viscous limit 0.125 h^2/(nu + nu_t)", self.dt_viscous_limit())):
                if dt > lim * (1.0 + 1e-12):
                    raise ValueError(f"dt={dt:.6g} s exceeds the {name} {lim:.6g} s")
            natural = max(dt, self.stable_dt()[0])
        # alpha (rho0 - rho)/dt^2 relaxes a share alpha of the density error per step with
        # a velocity ~ alpha (rho0 - rho)/rho0 dx/dt: in a step far shorter than the natural
        # one that velocity is a kick the water keeps.  So the relaxation runs at the
        # natural step's rate, alpha (rho0 - rho)/(dt tau), tau the step stable_dt would take
        self.alpha_step = self.prm.alpha * dt / natural
        P, prm = self.p, self.prm
        self._grow()
        n, dim = P.n, prm.dim
        if prm.reorder_every and self.step_count % prm.reorder_every == 0 and n > 0:
            no = P.n_owned      # ghosts (rows [n_owned, n)) keep their rows
            self.grid.build(P.position, no)
            perm = cell_order(self.grid)
            P.reorder(perm)
            self.nlist.permute(perm)    # the planned room follows its particle
            self._nut_step = None       # nu_t rows follow the old order
        h, kid, rho0 = self.h, self.kid, prm.rho0
        # the kernels loop over the owned rows [0, no) only: ghost rows [no, n) are
        # neighbours, and every phase's ghost results are overwritten by the halo's sync
        no = P.n_owned
        nl = self.nlist
        ul = 1 if prm.use_neighbour_list else 0
        sps = self._sps_update()          # builds the grid on r^n
        # the last density pass's list, where it still holds at r^n, spares the predictor
        # its search of the cells; rows appended since (inflow, walls made) are searched in
        # a grid of their own, and the appended receivers search the cells
        listed = nl.holds(P.position, P.kind, n, no, self.skin) if ul else 0
        if listed < n and not sps:
            self.grid.build(P.position, n)      # for the receivers without a list
        a = self.appended
        n_app = 0
        if 0 < listed < n:
            a.build(P.position, n, first=listed)
            n_app = a.n
        predict(P.position, P.velocity, P.kind, P.mass, no, dim, *self._cell_args(),
                nl.start, nl.count, nl.index, listed,
                a.lo, a.inv_cs, a.nc, a.cell_start, a.sorted_idx, n_app, h, kid,
                rho0, prm.nu / self.lattice_k, self.eta2, self.gvec, dt, P.normal, prm.spacing,
                max(prm.nu, 1e-12), 1 if prm.wall_function else 0, self._av(), sps, self.nut,
                1.0 / self.lattice_k, self.xs, self.us)
        self._sync(("xs", "us"))
        self.grid.build(self.xs, n)
        ca = self._cell_args()
        want_c = 1 if GRADIENT_FORMS[prm.pressure_gradient] == 0 else 0
        walls_known = nl.walls_kept(self.xs, P.kind, n, no) if ul else 0
        o = self.others
        if walls_known:
            o.build(self.xs, n, P.kind, WALL)
            if walls_known < n:     # the walls appended since add to the kept walls' sums
                walls_extend(self.xs, P.kind, P.mass, walls_known, n, dim, *ca, h, kid,
                             self.rho_w)
        for _ in range(2):
            if ul:
                nl.plan(no)
            density(self.xs, P.kind, P.mass, no, dim, *ca, h, kid, rho0,
                    prm.free_surface_threshold, 1.0 / self.lattice_sum, self.lattice_m,
                    FREE_SURFACE_FORMS[prm.free_surface][0], P.density, self.free, self.cmat, want_c,
                    nl.start, nl.count, nl.near, nl.index, ul, self.r_list,
                    o.lo, o.inv_cs, o.nc, o.cell_start, o.sorted_idx, self.rho_w, walls_known)
            over = nl.overflowed(no) if ul else nl.index[:0]
            if over is not None:
                break           # else many outgrew their rooms: plan from the true counts
        if over.size:           # a few particles with more neighbours than planned
            list_refill(self.xs, P.kind, over, over.size, dim, *ca, h, nl.start, nl.count,
                        nl.near, nl.index, self.r_list)
        if ul:
            nl.remember(self.xs, P.kind, n, no)
        # the passes at r*, where the list was written, read its part within 2h
        la = ca + (nl.start, nl.near, nl.index, ul)
        self._sync(("rho", "free"))
        self._buffer_pressure(n)
        wall_extrapolate(self.xs, self.us, P.pressure, P.kind, no, dim, *la, h, kid, rho0, dt,
                         *self._wall_args())
        self._sync(("p", "us"))
        self._pressure(dt, no, la)
        correct(self.xs, self.us, P.pressure, P.kind, P.mass, P.density, no, dim, *la, h, kid,
                rho0, dt, GRADIENT_FORMS[prm.pressure_gradient], 1.0 / self.lattice_m, self.cmat,
                self.free, FREE_SURFACE_FORMS[prm.free_surface][2], P.position, P.velocity)
        self._sync(("x", "vel"))
        if prm.shifting:
            shift_compute(P.position, P.kind, P.mass, self.free, no, dim, *ca, h, kid, rho0,
                          prm.shifting_coef, SHIFT_CAP * prm.spacing, self.us)
            P.position[:no] += self.us[:no]
            self._sync(("x",))
        self.time += dt
        self.step_count += 1
        self.last_dt = dt
        self._check()
        return dt

    def _pressure(self, dt: float, no: int, la: tuple) -> None:
        """p^{n+1}: one sweep of eq. (6) from p^n, or -- on the first step of a converged
        start, on a step whose dt jumps by more than DT_JUMP from the last one, and on the
        step after such a jump -- the sweep's fixed point: solved at once (nearshore.ppe;
        on N ranks by rank 0) and settled by sweeps until no fluid pressure changes by more
        than START_TOL rho0 g dx.  Why the jumps: p^n carries an impulsive part ~ rho0 div/dt
        of its own step that one sweep hands on unscaled; after a step 1e-6 s long in a
        resting tank it is 18x the hydrostatic pressure."""
        P, prm = self.p, self.prm
        n, dim, h, kid, rho0 = P.n, prm.dim, self.h, self.kid, prm.rho0
        wall_args = self._wall_args()
        ratio = dt / self.last_dt if self.last_dt else 1.0
        jump = not (1.0 / DT_JUMP <= ratio <= DT_JUMP)
        settle = self._converging() or jump or self._after_jump
        self._after_jump = jump
        if settle:
            # the fixed point the sweeps would creep to, solved at once; the sweeps below
            # then only settle its clips (p >= 0, walls' max(f_w, .)) to round-off
            from .ppe import solve_pressure
            self.last_solve = solve_pressure(self, dt, walls_solved=prm.wall_after_sweep)
            self._sync(("p",))          # the ghosts' rows: the owners' solution
            self.pressure_solves += 1
            if self.step_count == 0:
                self.start_solve = self.last_solve
            if prm.wall_after_sweep:
                wall_extrapolate(self.xs, self.us, P.pressure, P.kind, no, dim, *la, h, kid,
                                 rho0, dt, *wall_args)
        for _ in range(START_SWEEPS_MAX if settle else 1):
            self.p_old[:n] = P.pressure[:n]
            pressure_sweep(self.xs, self.us, self.p_old, P.kind, P.mass, P.density, self.free,
                           no, dim, *la, h, kid, rho0, self.alpha_step, self.eta2, dt,
                           1.0 / self.lattice_m, self.lattice_k,
                           self.lattice_a, FREE_SURFACE_FORMS[prm.free_surface][1],
                           prm.omega, P.pressure)
            self._sync(("p_new",))
            if prm.wall_after_sweep:
                wall_extrapolate(self.xs, self.us, P.pressure, P.kind, no, dim, *la, h, kid,
                                 rho0, dt, *wall_args)
                self._sync(("p", "us"))
            if not settle or self._start_converged():
                break
        else:
            warnings.warn(f"the pressure of step {self.step_count} (t = {self.time:.6g} s) still "
                          f"changed by {self.start_change:.3g} Pa after {START_SWEEPS_MAX} sweeps "
                          f"(asked {START_TOL} rho0 g dx); the run goes on from there")

    def _wall_args(self) -> tuple:
        """wall_extrapolate's arguments after dt: gravity, normals, suction,
        flags, the wall pressure p_w (in place) and the load pressure (P.load_pressure)."""
        P, prm = self.p, self.prm
        return (self.gvec, P.normal, 1 if prm.side_wall_mirror else 0,
                self.free, P.pressure, 0.5 * prm.spacing, P.load_pressure)

    def _converging(self) -> bool:
        return self.prm.start_pressure == "converged" and self.step_count == 0

    def _start_converged(self) -> bool:
        """One more sweep of the first step done: has the pressure stopped changing
        (max |p - p_old| <= START_TOL rho0 g dx over the fluid, on every rank)?"""
        P, prm = self.p, self.prm
        self.start_sweeps += 1
        f = P.kind[:P.n_owned] == FLUID
        change = float(np.abs(P.pressure[:P.n_owned][f] - self.p_old[:P.n_owned][f]).max()) \
            if f.any() else 0.0
        if self.halo is not None:
            change = -self.halo.reduce_min(-change)
        self.start_change = change
        return change <= START_TOL * prm.rho0 * max(prm.g, 1e-3) * prm.spacing

    def _buffer_pressure(self, n: int) -> int:
        """Inflow buffer (kind 2) at hydrostatic pressure on r* (buffer_hydrostatic); the
        sweep leaves it alone.  Rows [0, n), ghosts included: the first wall extrapolation
        reads the ghosts' values before the ("p", "us") sync overwrites them with the
        owners' (the same numbers where a ghost's bin lies inside the sleeve).  Returns the
        number of buffer particles (0: nothing done)."""
        dx = self.prm.spacing
        inv_dx = 1.0 / dx
        cnt, bx0, nbx, by0, nby = buffer_bins(self.xs, self.p.kind, n, self.prm.dim, inv_dx)
        if cnt == 0:
            return 0
        if self._top.shape[0] < nbx * nby:
            self._top = np.empty(2 * nbx * nby)
        buffer_hydrostatic(self.xs, self.p.kind, n, self.prm.dim, inv_dx, dx,
                           self.prm.rho0 * self.prm.g, bx0, nbx, by0, nby, self._top,
                           self.p.pressure)
        return cnt

    def relax(self, duration: float, damping: float = 0.05) -> int:
        """Settle a state towards rest: steps for ``duration`` seconds with the fluid
        velocity multiplied by (1 - damping) after each step (an initial relaxation as in
        DualSPHysics' damping; it removes the pressure waves that starting from a lattice
        excites, which the nearly lossless lagged sweep would otherwise keep).  The clock
        is reset afterwards.  Returns the number of steps."""
        if not 0 < damping < 1:
            raise ValueError(f"damping={damping!r} must be in (0, 1)")
        k = 0
        t0 = self.time
        f = self.p.kind[: self.p.n] == FLUID
        while self.time - t0 < duration:
            self.step()
            self.p.velocity[: self.p.n][f] *= (1.0 - damping)
            k += 1
        self.time = t0
        return k

    def _check(self):
        P = self.p
        vmax, imax, bad = speed_check(P.velocity, P.position, P.kind, P.n_owned, self.prm.dim)
        if bad >= 0 or vmax > self.max_speed:
            i = bad if bad >= 0 else imax
            what = "non-finite velocity/position" if bad >= 0 else \
                f"speed {vmax:.4g} m/s above the runaway limit {self.max_speed:.4g} m/s"
            raise InstabilityError(
                f"EISPH instability at step {self.step_count}, t = {self.time:.6g} s: {what} "
                f"at particle id {int(P.id[i])}, position {P.position[i].tolist()}",
                step=self.step_count, time=self.time, particle_id=int(P.id[i]),
                position=P.position[i].copy(), quantity=what)

    # diagnostics and state ------------------------------------------------------------
    def diagnostics(self) -> dict:
        P = self.p
        n = P.n_owned      # ghosts are another rank's
        f = P.kind[:n] == FLUID
        m = P.mass[:n][f]
        v = P.velocity[:n][f]
        z = P.position[:n, -1][f]
        speed = np.sqrt((v ** 2).sum(axis=1)) if m.size else np.zeros(0)
        ke = 0.5 * float((m * speed ** 2).sum())
        pe = float((m * self.prm.g * z).sum())
        return {"time": self.time, "step": self.step_count, "n_fluid": int(f.sum()),
                "n_wall": int((P.kind[:n] == WALL).sum()), "mass": float(m.sum()),
                "kinetic_energy": ke, "potential_energy": pe, "energy": ke + pe,
                "max_speed": float(speed.max()) if speed.size else 0.0,
                "mean_density_fluid": float(P.density[:n][f].mean()) if m.size else 0.0,
                "max_pressure": float(P.pressure[:n].max()) if n else 0.0,
                "last_dt": self.last_dt}

    def state(self) -> dict:
        return {"particles": self.p.state(), "time": self.time, "step": self.step_count,
                "params": asdict(self.prm), "last_dt": self.last_dt,
                "after_jump": self._after_jump,
                # the counters the run's summary reports (a resumed run reports the whole run's)
                "start_sweeps": self.start_sweeps, "pressure_solves": self.pressure_solves}

    def load_state(self, d: dict) -> None:
        """Restore in place: the Particles object the caller holds is refilled."""
        src = Particles.from_state(d["particles"])
        P = self.p
        P.reserve(src.n)
        for name in P.FIELDS:
            getattr(P, name)[: src.n] = getattr(src, name)[: src.n]
        P.n, P.next_id, P.faces, P.domain = src.n, src.next_id, src.faces, src.domain
        self.time = float(d["time"])
        self.step_count = int(d["step"])
        self.last_dt = d.get("last_dt")
        self._after_jump = bool(d.get("after_jump", False))
        self.start_sweeps = int(d.get("start_sweeps", 0))
        self.pressure_solves = int(d.get("pressure_solves", 0))
        self._cap = 0
        self._grow()
        self._nut_step = None
        self.nlist.forget()
