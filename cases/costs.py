"""Measured throughput behind `sojo plan`'s time and memory estimates.

The figures come from `python benchmarks/bench_offshore.py` and
`python benchmarks/bench_nearshore.py` on this project's reference machine (2 cores); they
are conservative single-thread rates, so estimates err on the long side. Update them when
the benchmarks change.
"""

# bench_offshore.py, 1000 x 1000, one thread, idle machine (2026-12-14)
OFFSHORE_CELL_UPDATES_PER_S = {"linear": 93e6, "nonlinear": 20.1e6, "fv2": 21.1e6}
# `bench_offshore.py --n 700 --repeat 7 --threads 1` (2026-12-15, machine shared, so taken as
# ratios to the plain scheme of the same run and applied to the figures above):
# the nonlinear scheme with every face in its linear region ("nonlinear h_nl=0"), 24.2 M against
# 15.7 M nonlinear: x 1.54
OFFSHORE_MASKED_LINEAR_CELL_UPDATES_PER_S = 31.0e6
# extra wall time, as a fraction of the plain scheme's, of Coriolis ("+coriolis", f = 1e-4:
# linear 123.3 -> 102.3 M, nonlinear 15.7 -> 15.4 M, fv2 within the noise, taken as 2 %) and of
# Manning friction on every face ("+manning", n = 0.025: 123.3 -> 24.3 M, 15.7 -> 10.0 M,
# 17.8 -> 13.7 M; the D^(7/3) power is most of it)
OFFSHORE_CORIOLIS_OVERHEAD = {"linear": 0.21, "nonlinear": 0.02, "fv2": 0.02}
OFFSHORE_FRICTION_OVERHEAD = {"linear": 4.1, "nonlinear": 0.57, "fv2": 0.30}
# tracemalloc peak of building the grid, initial condition and solver and taking 3 steps
# (okada_coast 476, plant 506 bytes a cell, 2026-12-19; tests/cases/test_costs.py); the
# earlier 8 * 24 counted the solver's float64 arrays only, not landlab's grid
OFFSHORE_BYTES_PER_CELL = 520

# bench_nearshore.py --quick, one thread, idle machine (2026-12-14); 3D with the neighbour list
# (on by default since 2026-12-23): 3.4e5 searching x 1.46, the ratio of 3d+list to 3d measured
# side by side at one thread (4.41-4.46e5 against 3.02-3.03e5, a loaded machine)
NEARSHORE_PARTICLE_STEPS_PER_S = {2: 1.29e6, 3: 5.0e5}
# the larger of 2D (305) and 3D (392), neighbour list on (bench_nearshore.py, 2026-12-24: the
# list's skin, where it was written, the walls' sums over walls, the grid of the non-walls)
NEARSHORE_BYTES_PER_PARTICLE = 400
NEARSHORE_CFL = 0.25
# peak RSS of a nearshore run with almost no particles: python, numpy, numba, h5py, mpi4py,
# scipy and the loaded kernels (benchmarks/rank_memory.py's tiny tank: 200-204 MB a rank on
# 1, 2 and 4 ranks, 2026-12-23); a rank's planned memory is this + its particles' bytes
RUN_BASELINE_MB = 202.0
# what a run holds a particle, beyond the kernels' arrays above: the last good state it keeps
# every keep_every steps (one copy of the particle state since checkpoint.capture shares it
# with the solver's), the arrays' headroom, the halo's buffers: a 577 k tank (3D, list on)
# peaked 589 bytes a particle above the baseline on 1 rank, 617 on 2
# (benchmarks/rank_memory.py --scene TANK, 2026-12-23), and 60 bytes more since the kernels'
# arrays grew by that much (NEARSHORE_BYTES_PER_PARTICLE, 2026-12-24; not re-measured on the
# tank); memory plans use this
RUN_BYTES_PER_PARTICLE = 660
# and what a rank adds where it writes or reads netCDF (rank 0's probes.nc and loads.nc, every
# rank's boundary.nc in a coupled run: xarray, pandas, netCDF4):
# dam_break_3d at 0.08 m on 2 ranks, rank 0 263 MB against rank 1's 205 MB
# (benchmarks/rank_memory.py --scene dam_break_3d --set nearshore.spacing=0.08, 2026-12-23)
NETCDF_MB = 58.0
# dt <= factor * dp / sqrt(g H): EISPH's C_PRESSURE h / sqrt(g H) = 0.1 x 1.4 dp (nearshore.eisph)
NEARSHORE_DT_PRESSURE_FACTOR = 0.14
NEARSHORE_PARALLEL_EFFICIENCY = 0.82     # bench_scaling.py, 3D 230 k particles, 1 -> 2 ranks
RANK_TARGET_WALL_S = 3600.0               # `sojo plan` sizes ranks_for_1h for an hour's run
SMOOTHING_FACTOR = 1.4                    # h = factor * spacing
WALL_LAYERS = 3

# the loads stage of `sojo run plant` (scikit-fem, order 2, 12 k dofs, one building; 2026-12-14)
FEM_WALL_S_PER_BUILDING = 5.4
# and its growth with the dofs (a sparse direct solve of a 3D mesh: ~dofs^2): flood_building's
# 19.3 k dofs took 170 s at a wall-clock slowdown of 9.5 (18 s idle; 2026-12-19), 12 k -> 19.3 k
# dofs x 3.3 in time reads an exponent 2.5, taken as 2.2 between that and the theory's 2
FEM_REFERENCE_DOFS = 12_078
FEM_DOFS_EXPONENT = 2.2

# linear Boussinesq dispersion (offshore.dispersion), extra seconds per cell update, one thread:
# the CG Helmholtz solve at d/dx = 2 (22 iterations) costs 85-95 ns a cell on 200^2 .. 1000^2
# grids, 10.4-10.9x the hydrostatic linear step; a 1D channel's Thomas solve ~6 ns
# (`python -c "from offshore.dispersion import benchmark; print(benchmark(N, 20, solver='cg'))"`,
# 2026-12-18, machine shared: taken as ratios to the hydrostatic step of the same run). CG
# iterations grow with d/dx (14 at 1, 38 at 5).
OFFSHORE_DISPERSION_S_PER_CELL = {"2d": 9.0e-8, "1d": 6.0e-9}

# outputs on disk (`sojo plan`'s room check; upper bounds: the netCDF fields are written
# float32 with zlib, which only shrinks them; HDF5 particle fields as nearshore.output stores
# them). Per offshore cell and snapshot: eta float32; per cell once: eta_max, arrival_time, z.
OFFSHORE_SNAPSHOT_BYTES_PER_CELL = 4
OFFSHORE_MAP_BYTES_PER_CELL = 3 * 4
# per offshore step: gauges.nc eta, u, v (float64) per gauge; boundary.nc h, u, v, eta per point
GAUGE_BYTES_PER_STEP = 3 * 8
BOUNDARY_BYTES_PER_STEP_POINT = 4 * 8
INUNDATION_BYTES_PER_CELL = 4 * 8
PNG_BYTES = 400e3                           # one figure (eta_max.png, front.png, ...)
# the last good state a failed nearshore run leaves (checkpoint_last_good.h5, float64)
CHECKPOINT_BYTES_PER_PARTICLE = NEARSHORE_BYTES_PER_PARTICLE
FEM_OUTPUT_BYTES_PER_BUILDING = 5e6        # loads.nc + structure_<b>.vtu + .png, order 2

# -- start-up and numba kernels (`sojo plan`'s time: cases.plan_time.time_estimate) ----------
# Idle-machine seconds, measured on the shared machine and divided by its slowdown at the
# time (benchmarks/bench_startup.slowdown: the fv2 throughput against the idle figure
# above; imports by the wall-clock factor, kernels by the CPU-time factor), 2026-12-19.
# Imports of each part beyond what an earlier part imported (a run imports a library once).
IMPORT_S = {"base": 0.18,               # python, numpy, the cases package
            "offshore": 1.6,            # numba, landlab (with xarray, matplotlib, scipy), netCDF4
            "nearshore": 1.05,          # numba, h5py, scipy.ndimage, xarray, netCDF4
            "loads": 0.5}               # scikit-fem
IMPORT_SHARED_S = 0.85                  # numba and xarray, counted once when both stages run
FIGURE_S = 0.45                         # matplotlib's first figure (Agg): import + draw + PNG
KERNEL_FIRST_LOAD_S = 0.19              # the first cached kernel sets up LLVM's target machine
KERNEL_LOAD_S = 0.004                   # each further cached kernel
KERNEL_COMPILE_DEFAULT_S = 2.0          # a kernel not in the table below
# compile seconds of each kernel when its cache is cold (the project's kernels, inclusive of
# what numba compiles inside them): CPU seconds of cold `python benchmarks/bench_planner.py`
# probes over the CPU slowdown at the time (2.4-3.6), the mean where two probes compiled it
KERNEL_COMPILE_S = {
    # offshore: fv2 (okada_coast, coupled_beach), the leapfrogs (dam_break_1d, scheme set)
    "offshore/fv.py:stage": 50.0, "offshore/fv.py:store": 1.25, "offshore/fv.py:load": 0.5,
    "offshore/fv.py:rotate": 0.26, "offshore/watch.py:scan": 1.5,
    "offshore/okada.py:_sum_faults": 0.92,
    "offshore/leapfrog.py:faces_from_cells": 0.93, "offshore/leapfrog.py:store": 0.47,
    "offshore/leapfrog.py:depth_from_eta": 0.48, "offshore/leapfrog.py:max_speed_rate": 1.68,
    "offshore/leapfrog.py:linear_momentum": 1.5, "offshore/leapfrog.py:linear_continuity": 0.71,
    "offshore/leapfrog.py:boundary_fluxes": 0.67, "offshore/leapfrog.py:max_face_rate": 2.8,
    "offshore/leapfrog.py:nonlinear_momentum": 5.3,
    "offshore/leapfrog.py:nonlinear_continuity": 1.66,
    # nearshore (dam_break_3d, coupled_beach; one compile serves 2D and 3D)
    "nearshore/momentum.py:predict": 5.4, "nearshore/momentum.py:correct": 4.7,
    "nearshore/pressure.py:density": 3.9, "nearshore/pressure.py:wall_extrapolate": 4.0,
    "nearshore/pressure.py:pressure_sweep": 3.7, "nearshore/pressure.py:buffer_bins": 0.2,
    "nearshore/pressure.py:buffer_hydrostatic": 0.27, "nearshore/kernels.py:w_k": 0.2,
    "nearshore/kernels.py:dw_k": 0.1, "nearshore/eisph.py:speed_check": 0.13,
    "nearshore/eisph.py:fluid_z_extent": 0.16, "nearshore/neighbours.py:_bounds": 0.11,
    "nearshore/neighbours.py:build_cells": 0.34, "nearshore/neighbours.py:_plan": 0.08,
    "nearshore/neighbours.py:_overflow": 0.1,
    "nearshore/probe_points.py:_point_partials": 0.72,
    "nearshore/probe_points.py:_point_finish": 0.66, "nearshore/expanding.py:_mark_candidates": 0.64,
    "coupling/inflow_kernels.py:_classify": 0.12, "coupling/inflow_kernels.py:_measure": 0.22,
    "coupling/inflow_kernels.py:_impose": 0.24, "coupling/inflow_kernels.py:_trim": 0.23,
    "coupling/inflow_kernels.py:_sink": 0.11, "nearshore/probe_faces.py:_face_planes": 0.16,
    "nearshore/probe_faces.py:_face_extents": 0.22,
    "nearshore/probe_faces.py:_face_pressure_sums": 0.25,
}
# the kernels each part of a run (cases.plan_time.scene_parts) calls from its first steps on
# (the cache files a short cold run of it writes); kernels of rarer paths (a neighbour-list
# overflow) are left out, so a warm cache is never taken for a cold one
_FV2 = ("offshore/fv.py:load", "offshore/fv.py:store", "offshore/fv.py:stage",
        "offshore/watch.py:scan")
_LEAP = ("offshore/leapfrog.py:faces_from_cells", "offshore/leapfrog.py:store",
         "offshore/leapfrog.py:boundary_fluxes", "offshore/watch.py:scan")
STAGE_KERNELS = {
    "offshore:fv2": _FV2,
    "offshore:linear": _LEAP + ("offshore/leapfrog.py:depth_from_eta",
                                "offshore/leapfrog.py:max_speed_rate",
                                "offshore/leapfrog.py:linear_momentum",
                                "offshore/leapfrog.py:linear_continuity"),
    "offshore:nonlinear": _LEAP + ("offshore/leapfrog.py:max_face_rate",
                                   "offshore/leapfrog.py:nonlinear_momentum",
                                   "offshore/leapfrog.py:nonlinear_continuity"),
    "coriolis:fv2": ("offshore/fv.py:rotate",),
    "okada": ("offshore/okada.py:_sum_faults",),
    "nearshore": ("nearshore/kernels.py:w_k", "nearshore/kernels.py:dw_k",
                  "nearshore/eisph.py:speed_check", "nearshore/eisph.py:fluid_z_extent",
                  "nearshore/neighbours.py:_bounds", "nearshore/neighbours.py:build_cells",
                  "nearshore/momentum.py:predict", "nearshore/pressure.py:density",
                  "nearshore/pressure.py:buffer_bins", "nearshore/pressure.py:wall_extrapolate",
                  "nearshore/pressure.py:pressure_sweep", "nearshore/momentum.py:correct"),
    # the neighbour list, on by default (EISPHParams.neighbour_list)
    "nearshore:2d": ("nearshore/neighbours.py:_plan", "nearshore/neighbours.py:_overflow"),
    "nearshore:3d": ("nearshore/neighbours.py:_plan", "nearshore/neighbours.py:_overflow"),
    "nearshore:probes": ("nearshore/probe_points.py:_point_partials",
                         "nearshore/probe_points.py:_point_finish"),
    "nearshore:expanding": ("nearshore/expanding.py:_mark_candidates",),
    "nearshore:force": ("nearshore/probe_faces.py:_face_planes",
                        "nearshore/probe_faces.py:_face_extents",
                        "nearshore/probe_faces.py:_face_pressure_sums"),
    "coupling:inflow": ("coupling/inflow_kernels.py:_classify", "coupling/inflow_kernels.py:_measure",
                        "coupling/inflow_kernels.py:_impose", "coupling/inflow_kernels.py:_trim",
                        "coupling/inflow_kernels.py:_sink", "nearshore/pressure.py:buffer_hydrostatic"),
}
# the converged start's confirming sweeps (cases.plan_time.converged_start_estimate), seconds
# per particle and sweep (2D: dam_break_2d at 0.01 m, 0.39 s for 818 sweeps of 568 particles
# at a wall-clock slowdown of 6.6; 3D: flood_building at 0.05 m, 0.05 s a sweep of 7.8 k
# particles at a slowdown of 14)
START_SWEEP_S_PER_PARTICLE = {2: 1.3e-7, 3: 4.6e-7}
# the converged start on one rank is a linear solve (nearshore.ppe: SuperLU in 2D and small
# 3D systems, GMRES + AMG above ppe.SMALL_SYSTEM), seconds per unknown (fluid and wall
# particles), assembly and the active-set rounds included: 2D 0.18 s at 2.2 k, 0.89 s at
# 7.6 k; 3D 0.83 s at 5.1 k (SuperLU), 2.2 s at 13.6 k and 17.3 s at 69 k (AMG, 4 rounds),
# wall clock, one thread, on the busy 2-core machine (benchmarks/start_solve.py tank, 2026-12-20) --
# an idle machine's are lower; 3D grows a little faster than n (the larger figure kept).
# Since the loose active-set rounds (ppe.ROUND_RTOL): 3D 120 k unknowns 9.4-11.4 s, 572 k
# 75 s (1.3e-4 s an unknown), 2 threads, load average 3.5 on the 2 cores (2026-12-23); the
# same 572 k on the quiet machine 37.1 s (6.5e-5 s an unknown, 2 threads, load 0.5): the
# figure kept is the shared machine's, what a plan should not undercut
START_SOLVE_S_PER_UNKNOWN = {2: 1.2e-4, 3: 1.5e-4}
# and its peak memory above the run's own (the matrix, its AMG hierarchy or LU factors, the
# Krylov basis), bytes an unknown, 3D: 3.3 kB at 80-102 k unknowns (flood_building at 0.02 m,
# dam_break_3d at 0.025 m: benchmarks/rank_memory.py --scene ..., 1 rank, 2026-12-23), 4.2 kB
# at 176 k (dam_break_3d at 0.02 m), 6.1 kB at 572 k (3.9 GB, start_solve.py above): it grows
# with the system; 4.5 kB keeps the three within 30 %. 2D taken as 3D's (not measured)
START_SOLVE_BYTES_PER_UNKNOWN = {2: 4.5e3, 3: 4.5e3}
