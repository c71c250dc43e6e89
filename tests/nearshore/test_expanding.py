"""Expanding slice grid: wall particles made only where the water comes, same flow as all walls.

Run-up case (2D, x-z): a 0.35 m x 0.15 m water column at the east wall of a 1.2 m tank
collapses into a bore that runs up a 1:5 slope (z_t = 0.2 (1.2 - x)) and hits a hollow
building (x 0.55-0.70 m, wall 0.03 m) standing on it; spacing 0.01 m, 450 steps (0.46 s).

Measured with the solver of this writing (h = 1.4 dx; numbers move a little as it changes):
1. The invariant: after every step the nearest wall candidate not yet made is farther than
   the kernel support 2h from every fluid particle (measured >= 0.038 m after the step's
   activation, >= 0.037 m just before it; support 0.028 m),
   so no fluid particle ever sees a missing wall particle.
2. Hence the flow equals the run with all walls built up front, except for the order of
   the kernel sums (the wall particles sit at other indices): fluid matched by id, measured
   max |dx| = 9e-13 m and max |du| = 3e-11 m/s after 450 steps (7e-14 / 2.5e-12 with the
   tile-wise activation of before); asserted 1e-10 m and 1e-8 m/s (a missing wall particle changes the flow at
   1e-4 m within a few steps).
3. Memory follows the water: a candidate is made when a fluid particle comes within
   2h + skin (skin = dx) of it: 239 of 729 site wall particles made, against 161 within the
   kernel support 2h of the water at the end: ratio 1.48 <= 1.5. (Making whole 8 dx tiles
   whose box came within the margin, the first form, made 273: 1.70; 1 dx tiles 246: 1.53.)
   The floor is near 1.5: the lattice gives a wetted bed ceil(2h/dx) = 3 wall layers at
   1, 2 and 3 dx from the nearest fluid lattice point; only the first two lie within
   2h = 2.8 dx, but the margin reaches the third for any skin > 0.2 dx. Measured with
   smaller skins (not safe in general: the skin must exceed one step's travel, which the
   CFL limit bounds by about cfl h = 0.35 dx): 0.35 dx 1.43, 0.2 dx 1.34, 0.1 dx 1.14 (all
   with the flow identical); 0.05 dx 1.11 but a fluid particle came within 2.74 dx < 2h of a
   missing candidate and the flow differed by 3e-5 m -- which the flow check catches.
"""
import numpy as np
import pytest

from cases.checks.expanding import fluid_by_id, run_up_pair
from nearshore.balance_round import covered_box
from nearshore.expanding import ExpandingWalls, walls_near_water
from nearshore.particles import WALL

DX = 0.01
STEPS = 450


@pytest.fixture(scope="module")
def runs():
    return run_up_pair(DX, STEPS, tile=8)


def test_no_fluid_particle_ever_sees_a_missing_wall_particle(runs):
    prm, _, _, walls, gaps = runs
    assert gaps.shape == (STEPS,)
    assert gaps.min() > 2.0 * prm.h
    assert walls.created < walls.candidates       # the dry part of the site was never built


def test_run_up_with_walls_made_on_demand_equals_the_run_with_all_walls(runs):
    _, full, grown, _, _ = runs
    xa, va = fluid_by_id(full.particles)
    xb, vb = fluid_by_id(grown.particles)
    assert xa.shape == xb.shape
    assert xa[:, 0].min() < 0.71                  # the bore reached the building
    assert np.abs(xa - xb).max() <= 1e-10
    assert np.abs(va - vb).max() <= 1e-8
    assert abs(full.time - grown.time) <= 1e-12
    assert full.mass_end == grown.mass_end


def test_wall_particles_made_follow_the_wetted_area(runs):
    prm, full, grown, walls, _ = runs
    assert grown.particles.count(WALL) == walls.created
    needed = walls_near_water(grown.particles, 2.0 * prm.h)      # within the kernel support
    assert needed == walls_near_water(full.particles, 2.0 * prm.h)
    print(f"walls made {walls.created} of {walls.candidates}, within 2h of the water at the end "
          f"{needed}: ratio {walls.created / needed:.3f}")
    assert walls.created <= 1.5 * needed
    lo, hi = covered_box(grown.particles, walls.margin)
    assert lo[0] < 0.71 and hi[0] > 1.2


def test_bad_tile_is_refused():
    with pytest.raises(ValueError, match="tile"):
        ExpandingWalls(np.zeros((1, 2)), [0], np.zeros((1, 2)), DX, 2.6 * DX, tile=0)


def _mpiexec():
    import shutil
    import sys
    from pathlib import Path
    here = Path(sys.executable).parent / "mpiexec"
    return str(here) if here.exists() else shutil.which("mpiexec")


@pytest.mark.mpi
@pytest.mark.skipif(_mpiexec() is None, reason="optional tool mpiexec not found next to python or on PATH")
@pytest.mark.parametrize("mode", ["balanced", "crossing"])
def test_walls_made_on_demand_over_two_ranks_give_the_one_process_flow(mode):
    """Tile marks OR-ed over the ranks, each rank makes the walls it owns, holding only its
    piece's candidates and a band around it: the same walls and the full-wall
    single-process flow (measured max |dx| 1e-14 m after 300 steps, the same walls made as
    on one process). "balanced": the count balancer moves the cut every 50 steps, so the
    candidates are handed on; "crossing": a fixed cut at x = 0.75 the water runs over from
    rank 1 onto rank 0's dry slope, where only rank 1's band sees the walls it needs first
    (a band of 0.3 supports gives max |dx| 1.5e-7 m there: walls made a step late)."""
    import json
    import os
    import subprocess
    import sys
    from pathlib import Path
    script = Path(__file__).parent / "mpi_scripts" / "expanding_ranks.py"
    env = dict(os.environ, NUMBA_NUM_THREADS="1", OMP_NUM_THREADS="1")
    args = ["300"] + (["crossing"] if mode == "crossing" else [])
    p = subprocess.run([_mpiexec(), "-n", "2", sys.executable, str(script)] + args,
                       capture_output=True, text=True, timeout=90, env=env)
    assert p.returncode == 0, p.stdout + p.stderr
    r = json.loads([ln for ln in p.stdout.splitlines() if ln.startswith("RESULT ")][0][7:])
    assert r["same_ids"]
    assert r["min_gap"] > r["support"]
    assert r["max_dx"] <= 1e-10 and r["max_du"] <= 1e-8
    assert r["walls_made"] < r["walls_site"]
    assert r["time_diff"] <= 1e-12
    # no rank holds the site's candidates: each its piece's and a band, handed on when the
    # balancer moved the bounds (cut at the start, then at its rounds); every candidate
    # owned by exactly one rank at the end (measured: 539 and 217 held of 729, 6 cuts;
    # crossing 455 and 304, one cut)
    assert r["owned_once"] and r["owned"] == r["walls_site"]
    assert max(r["held"]) < 0.8 * r["walls_site"]
    assert min(r["cuts"]) >= 3 if mode == "balanced" else r["cuts"] == [1, 1]
    if mode == "crossing":
        assert r["walls_built"] > 0      # rank 0 made walls: the water crossed the cut
