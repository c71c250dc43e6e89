"""Stabilized explicit incompressible SPH (EISPH): Asai et al. (2012), Ogasawara et al. (2017).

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
   Signs: the PPE is <lap p_i> = sum_j A_ij (p_i - p_j) = B_i; compression (div u* < 0,
   rho > rho0) makes B_i < 0 and, since sum_j A_ij < 0, p_i > 0.  Checked on the tank.
   div and lap are divided by their full-lattice moments M and K (exact on the lattice).
   Band particles: sum_j A_ij -> its full-lattice value, the missing part at p = -p_s.
   Inflow buffer (kind 2, kinematic: coupling.inflow): not solved but hydrostatic,
   p_i = rho0 g (z_top,i - z_i) + rho0 g dx/2 on r* (buffer_hydrostatic; z_top,i the top
   fluid or buffer particle of i's spacing-wide bin in x (and y), as
   setup.hydrostatic_pressure starts the water), set before the wall extrapolation.  Solved,
   its support cut off at the outer face (kernel sum 0.77 rho0 on the outer column, which
   is then flagged a free surface, 0.99 on the next; tank at rest) made p fall from
   hydrostatic at the inner face to ~0.1 rho0 g h at the outer one; with the bed under the
   strip extrapolated from it, the fluid at the inner face sank through the bed
   (coupled_beach at dx = 0.005 m: 882 particles lost, now 0, run-up at dx = 0.01 m 0.0453
   -> 0.0534 m against 0.0554 offshore; tests/nearshore/test_buffer_pressure.py).
   Left: the fluid's own discrete equilibrium sits 0.04-0.09 rho0 g dx above the analytic
   profile, so still water beside the strip keeps a bounded circulation of ~4e-3 sqrt(g H)
   (a closed tank: 7e-4).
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
of the tests).  Variants measured and rejected: "adami_div" (no dt term, u*_w = 0 in the
divergence; the PPE alone must stop the water) and "projection" (the same with the wall
moving as water at rest would): both let the one-sweep pressure arrive too late -- the
tank's floor pressure drifts 10% ("adami_div") and water goes through a 3 dx building wall
("projection").  The price of the dt term is that a wall particle's own pressure at an
impact is a contact impulse ~ rho0 u_n d/dt (20 rho0 g H at Kleefsman's box), not the
pressure the water feels; pressure sensors therefore read the fluid (probes.Probes), as
the Kleefsman check does.  Walls are extrapolated from p^n before the sweep and again from
p^{n+1} for the corrector.

Findings (issue 3; each measured with the scripts' numbers in the report):
 * The "sliding columns" in the tank were a lattice instability of the symmetric pressure
   gradient, not a wall defect.  Its p_i gamma_i term makes a uniform pressure p act like a
   pair potential (p V/rho0) sum_pairs W(r_ij); the square lattice is a saddle of that
   potential for most h/dx: the dynamical matrix D(k) = sum_j Hess W(R_j)(1 - cos k.R_j) has
   min eigenvalue -0.031/dx^4 at h = 1.3 dx (k = (pi, 0): neighbouring columns sliding
   past each other), so columns at depth z slide apart at sigma = sqrt(2 p |lambda|/(rho0 M
   dx^2)) ~ 19 /s at mid depth -- the measured e-folding.  At h = 1.4 dx the minimum is
   -2.2e-4 in 2D and >= 0 in 3D (checked on 49^2 and 13^3 k grids): 140x weaker, below
   what any other term notices, so h_factor = 1.4 (16% more neighbours in 2D, 25% in 3D).
   The difference and corrected gradients have no such term but are not the adjoint of the
   SPH divergence, so they are not energy-stable: a collapsing column in a closed tank
   gained 2.8% ("difference") and 8.4% ("corrected") energy; "symmetric_rho0" loses energy.
 * Walls above the water clipped at p = 0 push the top-layer particles beside them
   (3e-3 sqrt(gH)); holding them at the ghosts' -p_s makes the corner look like the rest
   of the surface.  Ceilings keep the clip: suction let a particle into a door lintel.
 * The mean density drifts (-0.25%/s with alpha = 2e-4) because the sweep's fixed point
   needs <lap p> = B: where the ghost model leaves a residual Laplacian of the hydrostatic
   field (the top layer's second ghost row), a steady div u* creeps the surface band up.
   alpha = 1e-3 (= ALPHA_MAX, radius of the linearised step 1 + 1e-8 at h = 1.4 dx) holds
   it below 1e-4 over 1 s.  Dropping alpha in the band made it worse (-0.4%/s).
 * 3D drifts no more than 2D: the mean density drift is set by the layers per depth, not
   the dimension (tank of depth 0.2 m, 1 s, alpha = 1e-3; scripts in the issue-3 report):
   10 layers: 2D -0.160%, 3D -0.161% (a steady expansion of the top five layers, the
   column rising ~0.02 dx); 20 layers: 2D +0.037%, 3D +0.056% (bounded, oscillating).
   The surface band (2h = 2.8 dx deep) is 30% of a 10-layer column and 15% of a 20-layer
   one.  checks.hydrostatic therefore runs 3D at depth/20 like 2D (it ran at depth/10).
 * Dam break (Martin & Moyce 1952, a = 2.25 in): the front is 10-17% ahead at T = 0.8-2.6
   and this is converged, not a defect that can be fixed here: the same within 1% for a
   p = 0 or hydrostatic start, dt/3.5, every gradient form and wall model above, the wall
   function and a = 0.01 viscosity; the front is a tongue one to two particles thick, no
   isolated particles ahead; it *increases* with resolution (Z(1.22) = 1.63, 1.73, 1.75 at
   a/10, a/20, a/40) towards the inviscid tongue.  Never ahead of Ritter.  The data's early
   lag (gate lift, lab-scale friction and surface tension at a = 5.7 cm) is outside an
   inviscid model at a = 0.2 m; the check keeps its 10% tolerance and is marked xfail.

Performance (issue 3; old and new timed back to back in one script by CPU time -- the
2-core machine was shared, wall times meaningless -- 1 thread, the benchmark's cases:
3D dam break of 34 k particles, 2/3 of them walls; 2D of 6.4 k):
 * Search: the gather loops search a grid of cells of edge h (GRID_REACH = 2 cells either
   side: 5^3 cells of h^3 = 125 h^3 scanned for the (4/3) pi (2h)^3 = 33.5 h^3 support, against
   27 x 8 h^3 = 216 h^3 with 2h cells) and scan a row of 2 reach + 1 cells as one range
   (the counting sort puts consecutive cells of a row side by side).
 * Kernel values without divisions: W and (dW/dr)/r from q = r/h by kernels.w_q / f_q
   (sigma, 1/h, sigma/h^2 once per call; Wendland's (dW/dr)/r = -5 sigma/h^2 (1 - q/2)^3
   needs no 1/r), V_j = m_j/rho0 by a product: one division per pair is left, the
   1/(r^2 + eta^2) of the Laplacian.  fastmath "contract" only (FMA; no reassociation,
   so sums keep their order and a run is reproducible).
 * C_i^-1 (72 bytes a particle in 3D) is computed and stored only for the "corrected"
   gradient; walls skip it.  Kernels loop over the owned rows only (MPI ghosts skipped).
 * Neighbour list (neighbour_list; default on in 2D, off in 3D): the density pass (the
   first on r*) writes each particle's neighbours (for a wall only its fluid neighbours)
   into a flat int32 list with headroom (neighbours.NeighbourList; a particle that outgrew
   its room is moved to the tail and refilled by list_refill); the two wall extrapolations,
   the sweep and the corrector read it in the same order as the search, so the results
   are bit-identical with and without it (tested).  The predictor (on r^n) and the density
   pass still search.
 CPU ms a step, old -> new without list -> new with list (one script, quiet machine):
   3D: predict 31 -> 21 -> 19, density 66 -> 31 -> 32, 2 x wall 27 -> 20 -> 2.3, sweep
       32 -> 19 -> 7, correct 33 -> 19 -> 6; step 190 -> 111 (1.7x) -> 67 (2.8x);
       bytes a particle 255 -> 180 -> 324 (the list: 77 neighbours x 4 bytes x 1.1 a fluid
       particle), hence off by default in 3D (budget 300).
   2D: step 10.6 -> 6.0 (1.8x) -> 4.7 ms (2.2x); bytes 178 -> ~190 -> 244.
   At 2 threads (machine shared) the ratios hold: 2D 2.1x, 3D 1.8x / 2.7x.
 Results equal to round-off: max |dp| 1e-6 Pa of 2.6 kPa after 8 steps in 3D, 1e-11 Pa in
 2D (the lagged sweep's amplification of 1e-16 differences in the kernel arithmetic).
 Tried and dropped: branch-free compaction of the predictor's candidates into a scratch
 list before the pair loop (predict 19.5 -> 16.6 ms, 4% of a step, not worth the buffer).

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
for alpha <= 1e-3 (1 + 1e-8 at 1e-3, 1 + 2.8e-4 at 5e-3; at h = 1.3 dx: 4e-4 at 3e-3,
2e-3 at 7e-3): alpha above
ALPHA_MAX = 1e-3 is refused (ValueError).  The lagged sweep is not a
solver but a wave system.  Pressure news travels one kernel radius 2h per step, so the
coupled (p, u) update behaves like a compressible fluid with the effective sound speed
c_e = kappa h / dt (kappa = O(1), set by the largest eigenvalue of the sweep).  Gravity drives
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
from dataclasses import asdict, dataclass

import numpy as np
from numba import njit, prange

from .kernels import SUPPORT, f_q, kernel_id, kernel_norm, w_q
from .neighbours import CellList, NeighbourList, cell_coord, cell_order
from .particles import FLUID, INFLOW, WALL, Particles


# contract: let LLVM fuse a*b + c into FMAs (round-off only; no reassociation, so the
# neighbour sums keep their order and a run is reproducible)
_FM = {"contract"}


# ---------------------------------------------------------------------------------------
# numba gather loops of one step.  Every loop is a gather: prange over receiving particles
# i, neighbours j from the cell list, results written to index i only, so there are no
# races.  Positions are read from x (r^n) or xs (the predicted r*).
# ---------------------------------------------------------------------------------------
@njit(cache=True, inline="always")
def _cells_of(x, i, dim, lo, inv_cs, nc, nr):
    """Cell ranges [x0, x1) x [y0, y1) x [z0, z1) within nr cells of particle i's cell."""
    cx = cell_coord(x[i, 0], lo[0], inv_cs, nc[0])
    cy = cell_coord(x[i, 1], lo[1], inv_cs, nc[1])
    zlo, zhi = 0, 1
    if dim == 3:
        cz = cell_coord(x[i, 2], lo[2], inv_cs, nc[2])
        zlo, zhi = max(cz - nr, 0), min(cz + nr + 1, nc[2])
    return (max(cx - nr, 0), min(cx + nr + 1, nc[0]), max(cy - nr, 0), min(cy + nr + 1, nc[1]),
            zlo, zhi)


@njit(cache=True, parallel=True, fastmath=_FM)
def sps_viscosity(x, vel, kind, mass, n, dim, lo, inv_cs, nc, nr, cs, srt, h, kid, rho0,
                  inv_m, cs2dx2, nut):
    """Smagorinsky sub-particle-scale eddy viscosity (Gotoh et al. 2001, Dalrymple & Rogers
    2006) of each fluid particle, nu_t,i = (C_s dx)^2 |S_i|, |S| = sqrt(2 S_ab S_ab),
    S = (G + G^T)/2 from the SPH velocity gradient
        G_ab,i = (1/M) sum_j V_j (u_j,a - u_i,a) (grad_i W_ij)_b   (walls: u_j = 0, no slip),
    M the lattice gradient moment (exact for a linear field on the lattice).  nut = 0 for
    walls and buffers.  cs2dx2 = (C_s dx)^2."""
    ih = 1.0 / h
    sf = kernel_norm(h, kid, dim) * ih * ih
    r2max = 4.0 * h * h
    irho0 = 1.0 / rho0
    for i in prange(n):
        if kind[i] != FLUID:
            nut[i] = 0.0
            continue
        g00 = 0.0
        g01 = 0.0
        g02 = 0.0
        g10 = 0.0
        g11 = 0.0
        g12 = 0.0
        g20 = 0.0
        g21 = 0.0
        g22 = 0.0
        xi0 = x[i, 0]
        xi1 = x[i, 1]
        xi2 = x[i, 2] if dim == 3 else 0.0
        ui0 = vel[i, 0]
        ui1 = vel[i, 1]
        ui2 = vel[i, 2] if dim == 3 else 0.0
        x0, x1, y0, y1, z0, z1 = _cells_of(x, i, dim, lo, inv_cs, nc, nr)
        for cz in range(z0, z1):
            for cy in range(y0, y1):
                c = x0 + nc[0] * (cy + nc[1] * cz)
                for kk in range(cs[c], cs[c + x1 - x0]):
                    j = srt[kk]
                    if j == i:
                        continue
                    e0 = xi0 - x[j, 0]
                    e1 = xi1 - x[j, 1]
                    e2 = xi2 - x[j, 2] if dim == 3 else 0.0
                    r2 = e0 * e0 + e1 * e1 + e2 * e2
                    if r2 >= r2max:
                        continue
                    f = mass[j] * irho0 * f_q(math.sqrt(r2) * ih, kid, sf)
                    if kind[j] == WALL:
                        d0 = -ui0
                        d1 = -ui1
                        d2 = -ui2
                    else:
                        d0 = vel[j, 0] - ui0
                        d1 = vel[j, 1] - ui1
                        d2 = vel[j, 2] - ui2 if dim == 3 else 0.0
                    g00 += f * d0 * e0
                    g01 += f * d0 * e1
                    g10 += f * d1 * e0
                    g11 += f * d1 * e1
                    if dim == 3:
                        g02 += f * d0 * e2
                        g12 += f * d1 * e2
                        g20 += f * d2 * e0
                        g21 += f * d2 * e1
                        g22 += f * d2 * e2
        s01 = 0.5 * (g01 + g10)
        s02 = 0.5 * (g02 + g20)
        s12 = 0.5 * (g12 + g21)
        ss = g00 * g00 + g11 * g11 + g22 * g22 + 2.0 * (s01 * s01 + s02 * s02 + s12 * s12)
        nut[i] = cs2dx2 * math.sqrt(2.0 * ss) * inv_m


@njit(cache=True, parallel=True, fastmath=_FM)
def predict(x, vel, kind, mass, n, dim, lo, inv_cs, nc, nr, cs, srt, h, kid, rho0, nu, eta2,
            g, dt, nrm, dx, nu_mol, wall_fn, av, sps, nut, inv_k, xs, us):
    # nu arrives already divided by the lattice Laplacian constant K (eisph.lattice_moments)
    """u* = u + dt (nu lap u + g) (Morris 1997 Laplacian, walls no-slip u_w = 0);
    r* = r + dt u* for fluid; walls keep r, buffers move with their prescribed u.
    sps = 1: the pair viscosity is nu + (nu_t,i + nu_t,j)/2 (Morris' variable-viscosity
    form with the arithmetic mean; nut the SPS eddy viscosity, nut_w = 0 on walls)."""
    ih = 1.0 / h
    sf = kernel_norm(h, kid, dim) * ih * ih
    irho0 = 1.0 / rho0
    r2max = 4.0 * h * h
    for i in prange(n):
        k_i = kind[i]
        if k_i == WALL:
            for d in range(dim):
                xs[i, d] = x[i, d]
                us[i, d] = 0.0
            continue
        if k_i != FLUID:
            for d in range(dim):
                us[i, d] = vel[i, d]
                xs[i, d] = x[i, d] + dt * vel[i, d]
            continue
        l0 = 0.0
        l1 = 0.0
        l2 = 0.0
        dmin = 1e30
        jw = -1
        v0 = 0.0
        v1 = 0.0
        v2 = 0.0
        xi0 = x[i, 0]
        xi1 = x[i, 1]
        xi2 = x[i, 2] if dim == 3 else 0.0
        ui0 = vel[i, 0]
        ui1 = vel[i, 1]
        ui2 = vel[i, 2] if dim == 3 else 0.0
        nut_i = 0.5 * nut[i] * inv_k if sps else 0.0
        x0, x1, y0, y1, z0, z1 = _cells_of(x, i, dim, lo, inv_cs, nc, nr)
        for cz in range(z0, z1):
            for cy in range(y0, y1):
                c = x0 + nc[0] * (cy + nc[1] * cz)
                for kk in range(cs[c], cs[c + x1 - x0]):
                    j = srt[kk]
                    if j == i:
                        continue
                    e0 = xi0 - x[j, 0]
                    e1 = xi1 - x[j, 1]
                    e2 = xi2 - x[j, 2] if dim == 3 else 0.0
                    r2 = e0 * e0 + e1 * e1 + e2 * e2
                    if r2 >= r2max:
                        continue
                    fr = f_q(math.sqrt(r2) * ih, kid, sf)       # (dW/dr)/r
                    vj = mass[j] * irho0
                    a = 2.0 * vj * fr * r2 / (r2 + eta2)
                    if sps:
                        a *= nu + nut_i + 0.5 * nut[j] * inv_k
                    wall_j = kind[j] == WALL
                    if av > 0.0:
                        # Monaghan (1992) viscosity on approaching pairs, av = alpha_v h c
                        uj0 = 0.0
                        uj1 = 0.0
                        uj2 = 0.0
                        if not wall_j:
                            uj0 = vel[j, 0]
                            uj1 = vel[j, 1]
                            if dim == 3:
                                uj2 = vel[j, 2]
                        ur = (ui0 - uj0) * e0 + (ui1 - uj1) * e1 + (ui2 - uj2) * e2
                        if ur < 0.0:
                            fa = vj * av * ur / (r2 + eta2) * fr
                            v0 += fa * e0
                            v1 += fa * e1
                            v2 += fa * e2
                    if wall_j:
                        if r2 < dmin:
                            dmin = r2
                            jw = j
                        l0 += a * ui0
                        l1 += a * ui1
                        l2 += a * ui2
                    else:
                        l0 += a * (ui0 - vel[j, 0])
                        l1 += a * (ui1 - vel[j, 1])
                        if dim == 3:
                            l2 += a * (ui2 - vel[j, 2])
        cv = 1.0 if sps else nu     # sps: the pair viscosities are inside l already
        us[i, 0] = ui0 + dt * (cv * l0 + g[0] + v0)
        us[i, 1] = ui1 + dt * (cv * l1 + g[1] + v1)
        if dim == 3:
            us[i, 2] = ui2 + dt * (cv * l2 + g[2] + v2)
        if wall_fn and jw >= 0:
            # wall function: distance y to the wall surface (half a spacing in front of the
            # first wall layer along its normal); only the first fluid layer (y < dx)
            y = 0.0
            for d in range(dim):
                y += (x[i, d] - x[jw, d]) * nrm[jw, d]
            y -= 0.5 * dx
            if 0.0 < y < dx:
                un = 0.0
                for d in range(dim):
                    un += us[i, d] * nrm[jw, d]
                ut2 = 0.0
                for d in range(dim):
                    t = us[i, d] - un * nrm[jw, d]
                    ut2 += t * t
                ut = math.sqrt(ut2)
                if ut > 0.0:
                    # log law u_t / u_tau = ln(E y u_tau / nu) / kappa (E = 9.8, kappa = 0.41),
                    # viscous sublayer u_tau^2 = nu u_t / y below y+ = 11.2
                    utau = math.sqrt(nu_mol * ut / y)
                    if utau * y / nu_mol > 11.2:
                        for _ in range(8):
                            utau = 0.41 * ut / math.log(9.8 * y * utau / nu_mol)
                    # the stress rho u_tau^2 on the particle's wall area dx^(dim-1)
                    dv = dt * utau * utau / dx
                    fac = max(0.0, 1.0 - dv / ut)
                    for d in range(dim):
                        t = us[i, d] - un * nrm[jw, d]
                        us[i, d] = un * nrm[jw, d] + fac * t
        for d in range(dim):
            xs[i, d] = x[i, d] + dt * us[i, d]


@njit(cache=True, parallel=True, fastmath=_FM)
def density(x, kind, mass, n, dim, lo, inv_cs, nc, nr, cs, srt, h, kid, rho0, thr, inv_lat,
            m_lat, free_code, rho, free, cmat, want_c, nst, ncnt, nidx, use_list):
    """<rho_i> = sum_j m_j W_ij / S (walls included), S = dx^dim sum_lattice W the kernel sum
    of a full lattice (1.0105 for Wendland C2, h = 1.3 dx, 2D), so that water at rest on the
    initial lattice has rho = rho0 exactly; free[i] = 1 where rho_i < thr rho0.
    want_c = 1 (only the "corrected" gradient reads it): cmat[i] = C_i^-1 for non-wall i,
    C_i = -sum_j m_j/rho0 dW/dr / r  r_ij (x) r_ij (Bonet & Lok 1999 kernel
    gradient correction), so that C_i^-1 sum_j V_j (p_j - p_i) grad W_ij is exact for a linear
    p even where the support is cut by the free surface; where C_i is near singular
    (det < 0.05 M^dim, isolated spray) C_i^-1 = I / M.
    Neighbour list (read by the wall extrapolation, the sweep and the corrector, which see
    the same r*): the j != i within 2h in search order -- for a wall i only the non-wall j --
    at nidx[nst[i] : nst[i] + ncnt[i]]; ncnt[i] counts all of them, also beyond the room
    nst[i+1] - nst[i] planned for i (the caller then moves i to a larger room and refills
    its list: list_refill)."""
    ih = 1.0 / h
    sg = kernel_norm(h, kid, dim)
    sf = sg * ih * ih
    irho0 = 1.0 / rho0
    r2max = 4.0 * h * h
    for i in prange(n):
        s = 0.0
        c00 = 0.0
        c01 = 0.0
        c02 = 0.0
        c11 = 0.0
        c12 = 0.0
        c22 = 0.0
        xi0 = x[i, 0]
        xi1 = x[i, 1]
        xi2 = x[i, 2] if dim == 3 else 0.0
        wall_i = kind[i] == WALL
        wc = want_c and not wall_i
        k0 = nst[i] if use_list else 0
        room = nst[i + 1] - k0 if use_list else 0
        m = 0
        x0, x1, y0, y1, z0, z1 = _cells_of(x, i, dim, lo, inv_cs, nc, nr)
        for cz in range(z0, z1):
            for cy in range(y0, y1):
                c = x0 + nc[0] * (cy + nc[1] * cz)
                for kk in range(cs[c], cs[c + x1 - x0]):
                    j = srt[kk]
                    a0 = xi0 - x[j, 0]
                    a1 = xi1 - x[j, 1]
                    a2 = xi2 - x[j, 2] if dim == 3 else 0.0
                    r2 = a0 * a0 + a1 * a1 + a2 * a2
                    if r2 < r2max:
                        if use_list and j != i and not (wall_i and kind[j] == WALL):
                            if m < room:
                                nidx[k0 + m] = j
                            m += 1
                        q = math.sqrt(r2) * ih
                        s += mass[j] * w_q(q, kid, sg)
                        if wc and r2 > 0.0:
                            f = -mass[j] * irho0 * f_q(q, kid, sf)
                            c00 += f * a0 * a0
                            c01 += f * a0 * a1
                            c11 += f * a1 * a1
                            if dim == 3:
                                c02 += f * a0 * a2
                                c12 += f * a1 * a2
                                c22 += f * a2 * a2
        if use_list:
            ncnt[i] = m
        s *= inv_lat
        rho[i] = s
        free[i] = free_code if (kind[i] != WALL and s < thr * rho0) else 0
        if not wc:
            continue
        for k in range(dim * dim):
            cmat[i, k] = 0.0
        if dim == 2:
            det = c00 * c11 - c01 * c01
            if det > 0.05 * m_lat * m_lat:
                cmat[i, 0] = c11 / det
                cmat[i, 1] = -c01 / det
                cmat[i, 2] = -c01 / det
                cmat[i, 3] = c00 / det
            else:
                cmat[i, 0] = 1.0 / m_lat
                cmat[i, 3] = 1.0 / m_lat
        else:
            i00 = c11 * c22 - c12 * c12
            i01 = c02 * c12 - c01 * c22
            i02 = c01 * c12 - c02 * c11
            det = c00 * i00 + c01 * i01 + c02 * i02
            if det > 0.05 * m_lat * m_lat * m_lat:
                cmat[i, 0] = i00 / det
                cmat[i, 1] = i01 / det
                cmat[i, 2] = i02 / det
                cmat[i, 3] = i01 / det
                cmat[i, 4] = (c00 * c22 - c02 * c02) / det
                cmat[i, 5] = (c02 * c01 - c00 * c12) / det
                cmat[i, 6] = i02 / det
                cmat[i, 7] = (c02 * c01 - c00 * c12) / det
                cmat[i, 8] = (c00 * c11 - c01 * c01) / det
            else:
                cmat[i, 0] = 1.0 / m_lat
                cmat[i, 4] = 1.0 / m_lat
                cmat[i, 8] = 1.0 / m_lat


@njit(cache=True, parallel=True)
def list_refill(x, kind, over, k, dim, lo, inv_cs, nc, nr, cs, srt, h, nst, nidx):
    """The neighbour lists of the particles over[:k] (moved to new rooms by
    NeighbourList.overflowed), written as the density pass writes them: same search order,
    same rule (j != i within 2h; a wall keeps only non-wall j)."""
    r2max = 4.0 * h * h
    for m in prange(k):
        i = over[m]
        wall_i = kind[i] == WALL
        k0 = nst[i]
        c_ = 0
        xi0 = x[i, 0]
        xi1 = x[i, 1]
        xi2 = x[i, 2] if dim == 3 else 0.0
        x0, x1, y0, y1, z0, z1 = _cells_of(x, i, dim, lo, inv_cs, nc, nr)
        for cz in range(z0, z1):
            for cy in range(y0, y1):
                c = x0 + nc[0] * (cy + nc[1] * cz)
                for kk in range(cs[c], cs[c + x1 - x0]):
                    j = srt[kk]
                    a0 = xi0 - x[j, 0]
                    a1 = xi1 - x[j, 1]
                    a2 = xi2 - x[j, 2] if dim == 3 else 0.0
                    r2 = a0 * a0 + a1 * a1 + a2 * a2
                    if r2 < r2max and j != i and not (wall_i and kind[j] == WALL):
                        nidx[k0 + c_] = j
                        c_ += 1


@njit(cache=True, parallel=True, fastmath=_FM)
def wall_extrapolate(x, us, p, kind, n, dim, lo, inv_cs, nc, nr, cs, srt,
                     nst, ncnt, nidx, use_list, h, kid, rho0, dt,
                     g, adami, nrm, wall_suction, free, p_out):
    """Wall pressure and velocity from the fluid around each wall particle w
    (Adami et al. 2012 with the required acceleration (u*_f - u_w^{n+1})/dt in place of
    g - a_w, u_w^{n+1} = 0 for fixed walls):
        p_w  = max(0, sum_f W_wf [p_f + rho0 g.(r_w - r_f)
                                   + rho0/dt ((u*_f - g dt).n_w)(n_w.(r_w - r_f))] / sum_f W_wf)
    (for a kinematic neighbour f -- kind 2, 3: u*_f = u_f imposed, no g dt in it -- the
    velocity term is rho0/dt (u*_f.n_w)(n_w.(r_w - r_f)), so at rest the wall keeps the
    hydrostatic increment) with n_w the wall normal: the hydrostatic part in every
    direction (Adami: wall particles above the water get less pressure, not the pressure
    of the water beside them), and the normal velocity the wall must remove in the normal
    direction only (tangential flow along a wall must not raise its pressure)
        u*_w = sum_f W_wf u*_f / sum_f W_wf   (so walls add no spurious div u*)."""
    ih = 1.0 / h
    sg = kernel_norm(h, kid, dim)
    r2max = 4.0 * h * h
    rdt = rho0 / dt
    g2 = g[2] if dim == 3 else 0.0
    for i in prange(n):
        if kind[i] != WALL:
            continue
        sw = 0.0
        sp = 0.0
        sws = 0.0
        sps = 0.0
        u0 = 0.0
        u1 = 0.0
        u2 = 0.0
        xi0 = x[i, 0]
        xi1 = x[i, 1]
        xi2 = x[i, 2] if dim == 3 else 0.0
        n0 = nrm[i, 0]
        n1 = nrm[i, 1]
        n2 = nrm[i, 2] if dim == 3 else 0.0
        # neighbours: the density pass's list (one range of nidx), or the cell rows
        # around i (ranges of srt) when the list is off
        x0, x1, y0, y1, z0, z1 = 0, 0, 0, 1, 0, 1
        if use_list:
            nrow = 1
            ids = nidx
        else:
            x0, x1, y0, y1, z0, z1 = _cells_of(x, i, dim, lo, inv_cs, nc, nr)
            nrow = (z1 - z0) * (y1 - y0)
            ids = srt
        for row in range(nrow):
            if use_list:
                k_lo = nst[i]
                k_hi = k_lo + ncnt[i]
            else:
                cz = z0 + row // (y1 - y0)
                c = x0 + nc[0] * (y0 + row % (y1 - y0) + nc[1] * cz)
                k_lo = cs[c]
                k_hi = cs[c + x1 - x0]
            for kk in range(k_lo, k_hi):
                    j = ids[kk]
                    if kind[j] == WALL:
                        continue
                    e0 = xi0 - x[j, 0]
                    e1 = xi1 - x[j, 1]
                    e2 = xi2 - x[j, 2] if dim == 3 else 0.0
                    r2 = e0 * e0 + e1 * e1 + e2 * e2
                    if r2 >= r2max:
                        continue
                    uj0 = us[j, 0]
                    uj1 = us[j, 1]
                    uj2 = us[j, 2] if dim == 3 else 0.0
                    gt = g[0] * e0 + g[1] * e1 + g2 * e2
                    ud = gt * dt
                    if not adami:
                        if kind[j] == FLUID:
                            un = ((uj0 - g[0] * dt) * n0 + (uj1 - g[1] * dt) * n1
                                  + (uj2 - g2 * dt) * n2)
                        else:
                            # kinematic (buffer) j: u* is the imposed velocity, no g dt
                            # in it, so nothing to take off (else the wall loses its
                            # hydrostatic increment g.(r_w - r_j) under the strip)
                            un = uj0 * n0 + uj1 * n1 + uj2 * n2
                        ud += un * (n0 * e0 + n1 * e1 + n2 * e2)
                    wv = w_q(math.sqrt(r2) * ih, kid, sg)
                    sw += wv
                    sp += wv * (p[j] + rdt * ud)
                    if free[j] == 1:
                        sws += wv
                        sps += wv * p[j]
                    u0 += wv * uj0
                    u1 += wv * uj1
                    u2 += wv * uj2
        if sw > 0.0:
            # walls above the water hold the mirror value -p_s of the surface ghosts (a
            # wall next to the top layer must look like the ghosts beside it); elsewhere
            # no suction
            ng = 0.0
            gg = 0.0
            for d in range(dim):
                ng += nrm[i, d] * g[d]
                gg += g[d] * g[d]
            side = ng * ng < 0.25 * gg
            fl = -sps / sws if (sws > 0.0 and side and wall_suction) else 0.0
            p_out[i] = max(fl, sp / sw)
            if adami != 2:
                us[i, 0] = u0 / sw
                us[i, 1] = u1 / sw
                if dim == 3:
                    us[i, 2] = u2 / sw
            if adami == 3:
                # the wall moves, in the PPE, normal to itself as water at rest would
                # (u* = g dt): only the dynamic normal velocity of the water is a source
                un = 0.0
                gn = 0.0
                for d in range(dim):
                    un += us[i, d] * nrm[i, d]
                    gn += g[d] * dt * nrm[i, d]
                for d in range(dim):
                    us[i, d] += (gn - un) * nrm[i, d]
        else:
            p_out[i] = 0.0
            for d in range(dim):
                us[i, d] = 0.0


@njit(cache=True)
def buffer_bins(x, kind, n, dim, inv_dx):
    """The bins (spacing-wide in x, and y in 3D: floor(x/dx), floor(y/dx), as
    setup.hydrostatic_pressure bins its columns) the inflow buffer (kind 2) of rows [0, n)
    occupies: returns (count, bx0, nbx, by0, nby), the buffer count and the bin ranges
    [bx0, bx0 + nbx) x [by0, by0 + nby) (nby = 1 in 2D)."""
    cnt = 0
    bx0 = 0
    bx1 = -1
    by0 = 0
    by1 = 0
    for i in range(n):
        if kind[i] != INFLOW:
            continue
        bx = int(math.floor(x[i, 0] * inv_dx))
        by = int(math.floor(x[i, 1] * inv_dx)) if dim == 3 else 0
        if cnt == 0:
            bx0 = bx
            bx1 = bx
            by0 = by
            by1 = by
        else:
            bx0 = min(bx0, bx)
            bx1 = max(bx1, bx)
            by0 = min(by0, by)
            by1 = max(by1, by)
        cnt += 1
    return cnt, bx0, bx1 - bx0 + 1, by0, by1 - by0 + 1


@njit(cache=True)
def buffer_hydrostatic(x, kind, n, dim, inv_dx, dx, rho0g, bx0, nbx, by0, nby, top, p):
    """Hydrostatic pressure of the inflow buffer (kind 2):
        p_i = rho0 g (z_top,i - z_i) + rho0 g dx/2,
    z_top,i the highest fluid or buffer particle in i's bin (buffer_bins; the column's top
    layer then carries the rho0 g dx/2 of its own half layer, as the fluid's does and as
    setup.hydrostatic_pressure starts it).  The buffer's kernel support is cut off at the
    outer face, so a solved buffer pressure falls to ~0.1 rho0 g h there, and the bed under
    the strip with it: the fluid at the inner face then sank through the bed (module
    docstring of coupling.inflow, step 5).  Rows [0, n); top (>= nbx nby) is work space.
    Serial (a max over bins): the loop is a scatter."""
    nb = nbx * nby
    for b in range(nb):
        top[b] = -np.inf
    zc = dim - 1
    for i in range(n):
        k = kind[i]
        if k != FLUID and k != INFLOW:
            continue
        bx = int(math.floor(x[i, 0] * inv_dx)) - bx0
        if bx < 0 or bx >= nbx:
            continue
        by = int(math.floor(x[i, 1] * inv_dx)) - by0 if dim == 3 else 0
        if by < 0 or by >= nby:
            continue
        b = bx + nbx * by
        if x[i, zc] > top[b]:
            top[b] = x[i, zc]
    for i in range(n):
        if kind[i] != INFLOW:
            continue
        bx = int(math.floor(x[i, 0] * inv_dx)) - bx0
        by = int(math.floor(x[i, 1] * inv_dx)) - by0 if dim == 3 else 0
        p[i] = rho0g * (top[bx + nbx * by] - x[i, zc] + 0.5 * dx)


@njit(cache=True, parallel=True, fastmath=_FM)
def pressure_sweep(x, us, p_old, kind, mass, rho, free, n, dim, lo, inv_cs, nc, nr, cs, srt,
                   nst, ncnt, nidx, use_list,
                   h, kid, rho0, alpha, eta2, dt, inv_m, inv_k, a_full, free_virtual, omega,
                   p_new):
    """One explicit sweep of the PPE (Ogasawara et al. 2017, eq. 6):
        p_i^{n+1} = (B_i + sum_j A_ij p_j^n) / sum_j A_ij,
        A_ij = m_j (2/rho0) (r_ij . grad W_ij) / (r_ij^2 + eta^2)   (< 0),
        B_i  = rho0/dt <div u*_i> + alpha (rho0 - <rho_i>)/dt^2,
        <div u*_i> = sum_j m_j/rho0 (u*_j - u*_i) . grad_i W_ij.
    The divergence is divided by the lattice gradient moment M and A_ij by the lattice
    Laplacian constant K (both exact on the initial lattice, see eisph.lattice_moments):
    scaling A by K is the same as dividing B by K.
    Free surface: for a free-surface particle (free[i] = 1) the empty part of its kernel
    support counts as neighbours at p = 0, i.e. the diagonal sum_j A_ij is replaced by its
    full-lattice value a_full (< 0); so p = 0 holds on the virtual particles just outside the
    water, half a spacing above the top layer, and the top layer carries the ~rho0 g dx/2 of
    its own half-layer (free[i] = 2: strict p_i = 0 instead, Asai et al. 2012).
    Negative pressures are cut to 0, walls and inflow buffers (kind 2, hydrostatic:
    buffer_hydrostatic) keep p_old.  omega < 1 under-relaxes the sweep,
    p_new = omega p_sweep + (1 - omega) p_old (damped Jacobi: the checkerboard mode of the
    lagged sweep, eigenvalue 1 - L/D -> -1, becomes 1 - omega L/D >= 1 - 2 omega)."""
    ih = 1.0 / h
    sg = kernel_norm(h, kid, dim)
    sf = sg * ih * ih
    irho0 = 1.0 / rho0
    r2max = 4.0 * h * h
    for i in prange(n):
        if kind[i] == WALL or kind[i] == INFLOW:
            # walls: extrapolated; inflow buffer: hydrostatic (buffer_hydrostatic)
            p_new[i] = p_old[i]
            continue
        if free[i] == 2:
            p_new[i] = 0.0
            continue
        aii = 0.0
        s = 0.0
        div = 0.0
        sws = 0.0
        sps = 0.0
        if free[i] == 1:
            w0 = w_q(0.0, kid, sg)
            sws = w0
            sps = w0 * p_old[i]
        xi0 = x[i, 0]
        xi1 = x[i, 1]
        xi2 = x[i, 2] if dim == 3 else 0.0
        ui0 = us[i, 0]
        ui1 = us[i, 1]
        ui2 = us[i, 2] if dim == 3 else 0.0
        # neighbours: the density pass's list (one range of nidx), or the cell rows
        # around i (ranges of srt) when the list is off
        x0, x1, y0, y1, z0, z1 = 0, 0, 0, 1, 0, 1
        if use_list:
            nrow = 1
            ids = nidx
        else:
            x0, x1, y0, y1, z0, z1 = _cells_of(x, i, dim, lo, inv_cs, nc, nr)
            nrow = (z1 - z0) * (y1 - y0)
            ids = srt
        for row in range(nrow):
            if use_list:
                k_lo = nst[i]
                k_hi = k_lo + ncnt[i]
            else:
                cz = z0 + row // (y1 - y0)
                c = x0 + nc[0] * (y0 + row % (y1 - y0) + nc[1] * cz)
                k_lo = cs[c]
                k_hi = cs[c + x1 - x0]
            for kk in range(k_lo, k_hi):
                    j = ids[kk]
                    if j == i:
                        continue
                    e0 = xi0 - x[j, 0]
                    e1 = xi1 - x[j, 1]
                    e2 = xi2 - x[j, 2] if dim == 3 else 0.0
                    r2 = e0 * e0 + e1 * e1 + e2 * e2
                    if r2 >= r2max:
                        continue
                    q = math.sqrt(r2) * ih
                    f = mass[j] * irho0 * f_q(q, kid, sf)      # V_j (dW/dr)/r
                    a = 2.0 * f * r2 / (r2 + eta2)
                    aii += a
                    s += a * p_old[j]
                    if free_virtual == 3 and free[j] == 1:
                        wv = w_q(q, kid, sg)
                        sws += wv
                        sps += wv * p_old[j]
                    du = (us[j, 0] - ui0) * e0 + (us[j, 1] - ui1) * e1
                    if dim == 3:
                        du += (us[j, 2] - ui2) * e2
                    div += f * du
        if free_virtual == 3:
            # surface mirror: the support the free surface cuts off holds p = -p_s, p_s the
            # W-weighted pressure of the flagged (top-layer) particles around i: the
            # antisymmetric image of the top layer about the surface, exact for the first
            # ghost row of every particle within 2h of the surface
            if sws > 0.0 and aii > a_full:
                s -= (a_full - aii) * (sps / sws)
                aii = a_full
        elif free_virtual and aii > a_full:
            if free_virtual == 2:
                # mirror ghosts: the missing support holds p = -p_i^n, so p = 0 lies half a
                # spacing above the top layer, where the water surface is
                s -= (a_full - aii) * p_old[i]
            aii = a_full
        if aii == 0.0:
            p_new[i] = 0.0
            continue
        b = rho0 / dt * div * inv_m + alpha * (rho0 - rho[i]) / (dt * dt)
        p_new[i] = omega * max(0.0, (b * inv_k + s) / aii) + (1.0 - omega) * p_old[i]


@njit(cache=True, parallel=True, fastmath=_FM)
def correct(xs, us, p, kind, mass, rho, n, dim, lo, inv_cs, nc, nr, cs, srt,
            nst, ncnt, nidx, use_list, h, kid, rho0, dt,
            symmetric, inv_m, cmat, free, free_form, x, vel):
    """u^{n+1} = u* - dt/rho0 <grad p>_i and r^{n+1} = r^n + dt u^{n+1} (fluid only).
    symmetric = 1: <grad p>_i = rho0 sum_j m_j (p_i/rho_i^2 + p_j/rho_j^2) grad W_ij;
    symmetric = 0: <grad p>_i = C_i^-1 sum_j m_j/rho0 (p_j - p_i) grad W_ij (corrected,
    exact for linear p also at the free surface and walls);
    symmetric = 2: the same without correction, divided by the lattice moment M;
    symmetric = 4: sum_j m_j/rho0 (p_i + p_j) grad W_ij / M (default).
    free_form 7 ("surface_mirror"): within 2h of a flagged particle the cut-off support
    holds ghosts at -p_s (p_s the W-weighted flagged pressure around i), giving
    sum_j V_j (p_j - p_i) grad W_ij + (p_i + p_s) gamma_i, gamma_i = sum_j V_j grad W_ij;
    elsewhere the chosen form.  Other free forms: a flagged particle (free[i] = 1) uses
    form 3 (ghosts at p = 0) or 4 (ghosts at -p_i)."""
    ih = 1.0 / h
    sg = kernel_norm(h, kid, dim)
    sf = sg * ih * ih
    irho0 = 1.0 / rho0
    r2max = 4.0 * h * h
    for i in prange(n):
        if kind[i] != FLUID:
            if kind[i] != WALL:
                for d in range(dim):
                    x[i, d] = xs[i, d]
            continue
        g0 = 0.0
        g1 = 0.0
        g2 = 0.0
        p_i = p[i]
        pi_ = p_i / (rho[i] * rho[i])
        form = symmetric
        sws = 0.0
        sps = 0.0
        gam0 = 0.0
        gam1 = 0.0
        gam2 = 0.0
        if free_form == 7:
            form = 7
            if free[i] == 1:
                w0 = w_q(0.0, kid, sg)
                sws = w0
                sps = w0 * p_i
        elif free[i] == 1 and symmetric != 0:
            form = free_form
        xi0 = xs[i, 0]
        xi1 = xs[i, 1]
        xi2 = xs[i, 2] if dim == 3 else 0.0
        # neighbours: the density pass's list (one range of nidx), or the cell rows
        # around i (ranges of srt) when the list is off
        x0, x1, y0, y1, z0, z1 = 0, 0, 0, 1, 0, 1
        if use_list:
            nrow = 1
            ids = nidx
        else:
            x0, x1, y0, y1, z0, z1 = _cells_of(xs, i, dim, lo, inv_cs, nc, nr)
            nrow = (z1 - z0) * (y1 - y0)
            ids = srt
        for row in range(nrow):
            if use_list:
                k_lo = nst[i]
                k_hi = k_lo + ncnt[i]
            else:
                cz = z0 + row // (y1 - y0)
                c = x0 + nc[0] * (y0 + row % (y1 - y0) + nc[1] * cz)
                k_lo = cs[c]
                k_hi = cs[c + x1 - x0]
            for kk in range(k_lo, k_hi):
                    j = ids[kk]
                    if j == i:
                        continue
                    e0 = xi0 - xs[j, 0]
                    e1 = xi1 - xs[j, 1]
                    e2 = xi2 - xs[j, 2] if dim == 3 else 0.0
                    r2 = e0 * e0 + e1 * e1 + e2 * e2
                    if r2 >= r2max:
                        continue
                    q = math.sqrt(r2) * ih
                    fg = mass[j] * irho0 * f_q(q, kid, sf)     # V_j (dW/dr)/r
                    if form == 7:
                        f = fg * (p[j] - p_i)
                        gam0 += fg * e0
                        gam1 += fg * e1
                        gam2 += fg * e2
                        if free[j] == 1:
                            wv = w_q(q, kid, sg)
                            sws += wv
                            sps += wv * p[j]
                    elif form == 1:
                        rj = rho[j] if kind[j] != WALL else rho0
                        f = rho0 * rho0 * fg * (pi_ + p[j] / (rj * rj))
                    elif form == 3:
                        f = fg * p[j]
                    elif form == 4:
                        f = fg * (p[j] + p_i)
                    else:
                        f = fg * (p[j] - p_i)
                    g0 += f * e0
                    g1 += f * e1
                    g2 += f * e2
        if form == 7 and sws > 0.0:
            # ghosts at p = -p_s fill the cut support: sum_ghost V grad W = -gamma_i
            q = p_i + sps / sws
            g0 += q * gam0
            g1 += q * gam1
            g2 += q * gam2
        elif form == 7:
            if symmetric == 0:
                form = 0        # away from the surface: the corrected gradient
            elif symmetric == 4:
                q = 2.0 * p_i   # sum (p_i + p_j) grad W = sum (p_j - p_i) grad W + 2 p_i gamma
                g0 += q * gam0
                g1 += q * gam1
                g2 += q * gam2
        if form == 0:
            if dim == 2:
                t0 = cmat[i, 0] * g0 + cmat[i, 1] * g1
                g1 = cmat[i, 2] * g0 + cmat[i, 3] * g1
                g0 = t0
            else:
                t0 = cmat[i, 0] * g0 + cmat[i, 1] * g1 + cmat[i, 2] * g2
                t1 = cmat[i, 3] * g0 + cmat[i, 4] * g1 + cmat[i, 5] * g2
                g2 = cmat[i, 6] * g0 + cmat[i, 7] * g1 + cmat[i, 8] * g2
                g0 = t0
                g1 = t1
            c = dt / rho0
        else:
            c = dt / rho0 * inv_m
        vel[i, 0] = us[i, 0] - c * g0
        vel[i, 1] = us[i, 1] - c * g1
        if dim == 3:
            vel[i, 2] = us[i, 2] - c * g2
        for d in range(dim):
            x[i, d] = x[i, d] + dt * vel[i, d]


@njit(cache=True, parallel=True, fastmath=_FM)
def shift_compute(x, kind, mass, free, n, dim, lo, inv_cs, nc, nr, cs, srt, h, kid, rho0, coef,
                  dmax, out):
    """Particle shifting (Lind et al. 2012): dr_i = -coef h^2 sum_j V_j grad_i W_ij for fluid
    particles away from the free surface (walls included, so they push), each component
    capped at dmax.  out[i] holds dr_i (0 for others)."""
    ih = 1.0 / h
    sf = kernel_norm(h, kid, dim) * ih * ih
    irho0 = 1.0 / rho0
    r2max = 4.0 * h * h
    for i in prange(n):
        for d in range(dim):
            out[i, d] = 0.0
        if kind[i] != FLUID or free[i] != 0:
            continue
        g0 = 0.0
        g1 = 0.0
        g2 = 0.0
        xi0 = x[i, 0]
        xi1 = x[i, 1]
        xi2 = x[i, 2] if dim == 3 else 0.0
        x0, x1, y0, y1, z0, z1 = _cells_of(x, i, dim, lo, inv_cs, nc, nr)
        for cz in range(z0, z1):
            for cy in range(y0, y1):
                c = x0 + nc[0] * (cy + nc[1] * cz)
                for kk in range(cs[c], cs[c + x1 - x0]):
                    j = srt[kk]
                    if j == i:
                        continue
                    e0 = xi0 - x[j, 0]
                    e1 = xi1 - x[j, 1]
                    e2 = xi2 - x[j, 2] if dim == 3 else 0.0
                    r2 = e0 * e0 + e1 * e1 + e2 * e2
                    if r2 >= r2max:
                        continue
                    f = mass[j] * irho0 * f_q(math.sqrt(r2) * ih, kid, sf)
                    g0 += f * e0
                    g1 += f * e1
                    g2 += f * e2
        c = -coef * h * h
        out[i, 0] = min(dmax, max(-dmax, c * g0))
        out[i, 1] = min(dmax, max(-dmax, c * g1))
        if dim == 3:
            out[i, 2] = min(dmax, max(-dmax, c * g2))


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
    density; wall_pressure "kinematic" (alternatives "adami", "adami_div", "projection" are
    the rejected variants, kept for the record); free_surface "surface_mirror".
    sps: the Smagorinsky SPS eddy viscosity in the predictor, C_s = sps_cs in (0, 0.5]
    (module docstring).  neighbour_list: the density pass stores each particle's
    neighbours for the wall, sweep and corrector passes (False: they search the cells
    again; both give the same numbers bit for bit).  It costs ~1.1 x 4 bytes a neighbour
    of a fluid particle: ~90 bytes in 2D, ~340 in 3D (77 neighbours), so None (default)
    means on in 2D (2.2x the old step; 1.3x searching) and off in 3D (1.7x the old step;
    on: 2.8x, but 324 instead of 180 bytes a particle on the 3D benchmark, over the
    300-byte budget).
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
        need("wall_pressure", self.wall_pressure in _WALLP, f"one of {sorted(_WALLP)}")
        need("pressure_gradient", self.pressure_gradient in _GRAD_FORMS,
             f"one of {sorted(_GRAD_FORMS)}")
        need("free_surface", self.free_surface in _FREE,
             "'surface_mirror' (missing support holds minus the pressure of the top layer), 'mirror' (missing support holds -p_i: p = 0 half a spacing above the top "
             "layer), 'virtual' (missing support holds p = 0) or 'dirichlet' (p_i = 0)")
        need("omega", 0 < self.omega <= 1, "0 < omega <= 1 (sweep under-relaxation)")
        need("reorder_every", self.reorder_every >= 0, ">= 0 (0: never)")
        need("sps_cs", 0 < self.sps_cs <= 0.5, "0 < sps_cs <= 0.5 (Smagorinsky constant, "
             "typically 0.12)")

    @property
    def h(self):
        return self.h_factor * self.spacing

    @property
    def use_neighbour_list(self) -> bool:
        return self.dim == 2 if self.neighbour_list is None else bool(self.neighbour_list)

    @property
    def eta(self):
        return self.eta_factor * self.h


ALPHA_MAX = 1.0e-3
# search grid: cells of edge 2h / GRID_REACH, GRID_REACH cells either side (measured in 3D:
# reach 1 (2h cells) 209 ms, 2: 189 ms, 3: 188 ms a step before the other changes)
GRID_REACH = 2
C_PRESSURE = 0.1
# free-surface treatment -> (flag in density, mode in the sweep, gradient form in corrector)
_FREE = {"mirror": (1, 2, 4), "virtual": (1, 1, 3), "dirichlet": (2, 0, 1),
         "surface_mirror": (1, 3, 7)}
_WALLP = {"kinematic": 0, "adami": 1, "adami_div": 2, "projection": 3}
_GRAD_FORMS = {"corrected": 0, "symmetric": 1, "difference": 2, "virtual": 3, "symmetric_rho0": 4}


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
        self.grid = CellList(params.dim, SUPPORT * self.h / GRID_REACH)
        self.nlist = NeighbourList()
        self.lattice_sum, self.lattice_m, self.lattice_k, self.lattice_a = lattice_moments(
            params.dim, params.spacing, self.h, self.kid, self.eta2)
        self.time = 0.0
        self.step_count = 0
        self.last_dt = None
        self.halo = None      # distributed runs: an object with sync(names), reduce_min(x)
        self._cap = 0
        self._grow()
        if params.max_speed is None:
            k = particles.kind[: particles.n]
            z = particles.position[: particles.n, -1]
            height = float(z.max() - z.min()) if particles.n else 1.0
            self.max_speed = 20.0 * math.sqrt(2.0 * max(params.g, 1e-3) * max(height, params.spacing))
            del k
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
        self.nut = np.zeros(cap if self.prm.sps else 1)
        self._nut_step = None
        self._cap = cap
        if not hasattr(self, "_top"):
            self._top = np.empty(64)     # buffer column tops (buffer_hydrostatic)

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
    def dt_pressure_limit(self) -> float:
        """C_p h / sqrt(g H), H the vertical extent of the fluid (module docstring)."""
        P = self.p
        if self.prm.g == 0 or P.n == 0:
            return math.inf
        H = self.fluid_height() + self.prm.spacing
        return C_PRESSURE * self.h / math.sqrt(self.prm.g * H)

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
                "pressure": self.dt_pressure_limit()}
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
        else:
            dt = float(dt)
            if not (dt > 0 and math.isfinite(dt)):
                raise ValueError(f"dt={dt!r} is not allowed: a finite dt > 0 (s)")
            for name, lim in (("explicit-pressure stability limit", self.dt_pressure_limit()),
                              ("viscous limit 0.125 h^2/(nu + nu_t)", self.dt_viscous_limit())):
                if dt > lim * (1.0 + 1e-12):
                    raise ValueError(f"dt={dt:.6g} s exceeds the {name} {lim:.6g} s")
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
        sps = self._sps_update()          # builds the grid on r^n
        if not sps:
            self.grid.build(P.position, n)
        predict(P.position, P.velocity, P.kind, P.mass, no, dim, *self._cell_args(), h, kid,
                rho0, prm.nu / self.lattice_k, self.eta2, self.gvec, dt, P.normal, prm.spacing,
                max(prm.nu, 1e-12), 1 if prm.wall_function else 0, self._av(), sps, self.nut,
                1.0 / self.lattice_k, self.xs, self.us)
        self._sync(("xs", "us"))
        self.grid.build(self.xs, n)
        ca = self._cell_args()
        want_c = 1 if _GRAD_FORMS[prm.pressure_gradient] == 0 else 0
        nl = self.nlist
        ul = 1 if prm.use_neighbour_list else 0
        for _ in range(2):
            if ul:
                nl.plan(no)
            density(self.xs, P.kind, P.mass, no, dim, *ca, h, kid, rho0,
                    prm.free_surface_threshold, 1.0 / self.lattice_sum, self.lattice_m,
                    _FREE[prm.free_surface][0], P.density, self.free, self.cmat, want_c,
                    nl.start, nl.count, nl.index, ul)
            over = nl.overflowed(no) if ul else nl.index[:0]
            if over is not None:
                break           # else many outgrew their rooms: plan from the true counts
        if over.size:           # a few particles with more neighbours than planned
            list_refill(self.xs, P.kind, over, over.size, dim, *ca, h, nl.start, nl.index)
        la = ca + (nl.start, nl.count, nl.index, ul)
        self._sync(("rho", "free"))
        self._buffer_pressure(n)
        wall_extrapolate(self.xs, self.us, P.pressure, P.kind, no, dim, *la, h, kid, rho0, dt,
                         self.gvec, _WALLP[prm.wall_pressure], P.normal,
                         1 if prm.side_wall_mirror else 0, self.free, P.pressure)
        self._sync(("p", "us"))
        self.p_old[:n] = P.pressure[:n]
        pressure_sweep(self.xs, self.us, self.p_old, P.kind, P.mass, P.density, self.free, no,
                       dim, *la, h, kid, rho0, prm.alpha, self.eta2, dt, 1.0 / self.lattice_m,
                       1.0 / self.lattice_k, self.lattice_a * self.lattice_k,
                       _FREE[prm.free_surface][1], prm.omega, P.pressure)
        self._sync(("p_new",))
        if prm.wall_after_sweep:
            wall_extrapolate(self.xs, self.us, P.pressure, P.kind, no, dim, *la, h, kid, rho0,
                             dt, self.gvec, _WALLP[prm.wall_pressure], P.normal,
                             1 if prm.side_wall_mirror else 0, self.free, P.pressure)
            self._sync(("p", "us"))
        correct(self.xs, self.us, P.pressure, P.kind, P.mass, P.density, no, dim, *la, h, kid,
                rho0, dt, _GRAD_FORMS[prm.pressure_gradient], 1.0 / self.lattice_m, self.cmat,
                self.free, _FREE[prm.free_surface][2], P.position, P.velocity)
        self._sync(("x", "vel"))
        if prm.shifting:
            shift_compute(P.position, P.kind, P.mass, self.free, no, dim, *ca, h, kid, rho0,
                          prm.shifting_coef, 0.05 * prm.spacing, self.us)
            P.position[:no] += self.us[:no]
            self._sync(("x",))
        self.time += dt
        self.step_count += 1
        self.last_dt = dt
        self._check()
        return dt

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
                "params": asdict(self.prm), "last_dt": self.last_dt}

    def load_state(self, d: dict) -> None:
        """Restore in place: the Particles object the caller holds is refilled."""
        src = Particles.from_state(d["particles"])
        P = self.p
        P.reserve(src.n)
        for name in P.FIELDS:
            getattr(P, name)[: src.n] = getattr(src, name)[: src.n]
        P.n, P.next_id, P.faces = src.n, src.next_id, src.faces
        self.time = float(d["time"])
        self.step_count = int(d["step"])
        self.last_dt = d.get("last_dt")
        self._cap = 0
        self._grow()
        self._nut_step = None
