"""The planner's estimates (cases/costs.py's constants through cases.planner) against the
quantities the solvers really have -- counts, time steps and bytes, not wall times (those
belong to the benchmarks): the offshore cells and first time step of every bundled scene,
the nearshore particle counts and first time step, memory per particle and per cell."""
import functools
import gc
import tracemalloc

import numpy as np
import pytest

from cases import costs
from cases.bundled import bundled_scenes
from cases.planner import nearshore_estimate, offshore_estimate
from cases.scene import load_scene

OFFSHORE = sorted(n for n in bundled_scenes() if load_scene(bundled_scenes()[n]).offshore)
NEARSHORE = {"dam_break_2d": {}, "dam_break_3d": {"nearshore.spacing": 0.08}}


def _scene(name, **values):
    return load_scene(bundled_scenes()[name]).with_values(**values)


@functools.lru_cache(maxsize=None)
def _solver(name):
    """The offshore solver as `sojo run` builds it, on the scene's initial state."""
    from cases.stage_offshore import build_offshore
    return build_offshore(_scene(name))[0]


def test_the_planner_uses_the_solvers_own_constants():
    """The planner cannot import the solvers (sojo plan loads no kernels), so costs.py keeps
    copies: they must be the solvers' values."""
    from nearshore.eisph import C_PRESSURE, EISPHParams
    from offshore.shallow_water import DEFAULT_CFL
    prm = EISPHParams(2, 0.01)
    assert costs.SMOOTHING_FACTOR == prm.h_factor
    assert costs.NEARSHORE_CFL == prm.cfl
    # EISPH's pressure limit dt = C_p h / sqrt(g H) = C_p h_factor dx / sqrt(g H)
    assert costs.NEARSHORE_DT_PRESSURE_FACTOR == pytest.approx(C_PRESSURE * prm.h_factor, rel=1e-12)
    assert DEFAULT_CFL is __import__("offshore.cfl").cfl.DEFAULT_CFL


@pytest.mark.parametrize("name", OFFSHORE)
def test_offshore_cells_are_the_grids_nodes(name):
    """Every level's grid: the base and, in a nested scene, each nest (their sum the total)."""
    est, sw = offshore_estimate(_scene(name)), _solver(name)
    grids = [lev.sw.grid for lev in sw.levels] if hasattr(sw, "levels") else [sw.grid]
    assert est.cells == sum(g.number_of_nodes for g in grids)
    if est.levels:
        assert [lv.cells for lv in est.levels] == [g.number_of_nodes for g in grids]


@pytest.mark.parametrize("name", [n for n in OFFSHORE if n != "dam_break_1d"])
def test_offshore_time_step_is_the_solvers_first_step(name):
    """The planned dt against ShallowWater.calc_time_step() on the initial state: the same
    CFL limit, within 10 % (the planner's wave speed adds the source amplitude to the depth)."""
    assert offshore_estimate(_scene(name)).dt == pytest.approx(_solver(name).calc_time_step(),
                                                                  rel=0.10)


def test_offshore_memory_per_cell_covers_what_the_solver_holds():
    """OFFSHORE_BYTES_PER_CELL against the Python/numpy allocations of building okada_coast's
    grid, initial condition and solver and taking three steps (tracemalloc peak; compile and
    cache loading done before): measured 476 bytes a cell (plant: 506)."""
    from cases.stage_offshore import build_offshore
    sc = _scene("okada_coast")
    sw = build_offshore(sc)[0]
    sw.run_one_step(sw.calc_time_step())
    del sw
    gc.collect()
    tracemalloc.start()
    try:
        sw = build_offshore(sc)[0]
        for _ in range(3):
            sw.run_one_step(sw.calc_time_step())
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    per_cell = peak / offshore_estimate(sc).cells
    assert 0.7 * costs.OFFSHORE_BYTES_PER_CELL <= per_cell <= costs.OFFSHORE_BYTES_PER_CELL, per_cell


def _built(name):
    from cases.stage_nearshore import particle_setup
    from nearshore.eisph import EISPH
    sc = _scene(name, **NEARSHORE[name])
    P, prm = particle_setup(sc)
    return sc, P, EISPH(P, prm)


@pytest.mark.parametrize("name", sorted(NEARSHORE))
def test_nearshore_fluid_particles_and_first_time_step_are_the_solvers(name):
    """The planned fluid particle count against the particles the stage builds (within 5 %:
    the lattice rounds each block to whole spacings; measured 800/800 and 1319/1365), and the
    planned dt against EISPH.stable_dt() at t = 0 (water at rest: the pressure limit), within
    5 % (the planner's H leaves out the solver's one spacing)."""
    from nearshore.particles import FLUID
    sc, P, s = _built(name)
    est = nearshore_estimate(sc)
    assert est.fluid_particles == pytest.approx(P.count(FLUID), rel=0.05)
    dt, which = s.stable_dt()
    assert which == "pressure"
    assert est.dt == pytest.approx(dt, rel=0.05)


@pytest.mark.parametrize("name", ["dam_break_2d", "dam_break_3d"])
def test_nearshore_wall_particles_are_the_solvers(name):
    """The planned wall particles against those built, within 25 %: dam_break_2d by the
    planner's area formula of the closed faces, WALL_LAYERS deep (719 planned, 728 built; it
    planned 1079 while it counted the open top), dam_break_3d (a box in the tank) on the
    builder (6481 and 6481)."""
    from nearshore.particles import WALL
    sc, P, _ = _built(name)
    assert nearshore_estimate(sc).wall_particles == pytest.approx(P.count(WALL), rel=0.25)


@pytest.mark.parametrize("name", sorted(NEARSHORE))
def test_nearshore_memory_per_particle_covers_what_the_solver_holds(name):
    """NEARSHORE_BYTES_PER_PARTICLE (the larger of 2D and 3D) against the bytes of one step's
    particle arrays, work arrays, search grids and neighbour list (as benchmarks/
    bench_nearshore.py counts them): measured 266 (2D) and 321 (3D), list on."""
    sc, P, s = _built(name)
    s.prm.start_pressure = "given"       # one cheap step is enough to size every array
    s.step()
    per = s.bytes_per_particle()
    assert 0.6 * costs.NEARSHORE_BYTES_PER_PARTICLE <= per <= costs.NEARSHORE_BYTES_PER_PARTICLE, per
    assert np.isfinite(per)
