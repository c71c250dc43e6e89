"""Measured throughput behind `sojo plan`'s time and memory estimates.

The figures come from `python benchmarks/bench_offshore.py` and
`python benchmarks/bench_nearshore.py` on this project's reference machine (2 cores); they
are conservative single-thread rates, so estimates err on the long side. Update them when
the benchmarks change.
"""

# bench_offshore.py, 1000 x 1000, one thread, idle machine (2026-12-14)
OFFSHORE_CELL_UPDATES_PER_S = {"linear": 93e6, "nonlinear": 20.1e6, "fv2": 21.1e6}
OFFSHORE_BYTES_PER_CELL = 8 * 24          # float64 fields and work arrays per cell
DEFAULT_CFL = {"linear": 0.7, "nonlinear": 0.7, "fv2": 0.45}

# bench_nearshore.py --quick, one thread, idle machine (2026-12-14)
NEARSHORE_PARTICLE_STEPS_PER_S = {2: 1.29e6, 3: 3.4e5}
NEARSHORE_BYTES_PER_PARTICLE = 252        # the larger of 2D (252, neighbour list on) and 3D (180)
NEARSHORE_CFL = 0.25
NEARSHORE_DT_PRESSURE_FACTOR = 0.2        # dt <= factor * dp / sqrt(g H), see nearshore.eisph
NEARSHORE_PARALLEL_EFFICIENCY = 0.82     # bench_scaling.py, 3D 230 k particles, 1 -> 2 ranks
RANK_TARGET_WALL_S = 3600.0               # `sojo plan` sizes ranks_for_1h for an hour's run
SMOOTHING_FACTOR = 1.4                    # h = factor * spacing
WALL_LAYERS = 3

# the loads stage of `sojo run plant` (scikit-fem, order 2, 12 k dofs, one building; 2026-12-14)
FEM_WALL_S_PER_BUILDING = 5.4
