"""Each rank builds and holds only its piece (issue 16).

``nearshore.setup.build_particles_on_ranks`` builds on every rank only the lattice of its
slice-grid piece (grown by the wall layers' and normals' margin) and keeps its columns'
particles: on 1, 2 and 4 ranks (and a 2 x 2 grid) the union is ``build_particles``'s whole
set bit for bit -- every field and every id -- with no rank holding another's particle, and
each rank's rows are the rows ``distribute`` keeps of the whole set on the same grid, in the
same order. The arrays are sized to the piece: the owned particles plus the ghosts of the
first sleeve with 5 % to spare (``distribute``'s compaction gives the same), not the whole
set's capacity (what ``Particles.remove`` used to leave on every rank). With expanding
walls and an inflow buffer (the plant's set-up) the candidates, the walls made, the rows
and the buffer's set-up from the pieces are the whole set's bit for bit.
"""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from nearshore.particles import Particles
from nearshore.walls import box3
from tests.mpi_tools import mpiexec, needs_mpiexec

SCRIPT = Path(__file__).parent / "mpi_scripts" / "piece_setup.py"






def _run(ranks, *args, timeout=240):
    env = dict(os.environ, NUMBA_NUM_THREADS="1", OMP_NUM_THREADS="1")
    cmd = [mpiexec(), "-n", str(ranks), sys.executable, str(SCRIPT)] + [str(a) for a in args]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env)
    assert p.returncode == 0, p.stdout + p.stderr
    lines = [ln for ln in p.stdout.splitlines() if ln.startswith("RESULT ")]
    assert len(lines) == 1, p.stdout
    return json.loads(lines[0][7:])


def _check_same_set(r, ranks):
    assert r["n"] == r["n_serial"] == r["unique"] > 3000
    assert r["ids_equal"], "the pieces' ids are not the whole set's"
    assert all(r["fields_equal"].values()), r["max_diff"]
    assert r["next_id"] == [r["next_id_serial"]] * ranks
    assert r["all_owned"] and r["faces"] == [r["faces_serial"]] * ranks
    assert r["distribute_same"], "a piece's rows differ from what distribute keeps"


@pytest.mark.mpi
@needs_mpiexec
@pytest.mark.parametrize("ranks, layout", [(1, ()), (2, ()), (4, ()), (4, (2, 2))])
def test_pieces_on_1_2_4_ranks_are_the_whole_set_bit_for_bit(ranks, layout):
    # still water over a following slope, an obstacle and a building with a door: terrain,
    # DEM and building normals, face tags; 4,268 particles
    r = _run(ranks, "site", *layout)
    _check_same_set(r, ranks)


@pytest.mark.mpi
@needs_mpiexec
def test_each_rank_holds_arrays_of_its_piece_only():
    r = _run(4, "tank")
    _check_same_set(r, 4)
    n = r["n"]
    for own, cap, cap_d in zip(r["counts"], r["capacity"], r["distribute_capacity"]):
        assert own <= cap <= 2 * own + 64 < n, (own, cap, n)
        assert cap_d == cap     # distribute's compaction sizes the whole set's share alike
    assert sum(r["capacity"]) < 1.75 * n       # the whole set on every rank: 4 n


@pytest.mark.mpi
@needs_mpiexec
@pytest.mark.parametrize("ranks, layout", [(1, ()), (2, ()), (4, ()), (4, (2, 2))])
def test_expanding_walls_and_inflow_buffer_from_pieces_are_the_whole_sets(ranks, layout):
    # the site with expanding walls (B1 made up front, then the walls the water comes near)
    # and an inflow buffer at its +x face, set up on pieces: the candidates (gathered from
    # the pieces' walls), the walls made and their ids, every rank's rows and the buffer's
    # set-up (its strip's mass, depth and discharge sums in the whole set's order) are the
    # whole-set route's bit for bit; the candidates the ranks own, united, are the whole list
    r = _run(ranks, "expanding", *layout)
    assert r["candidates"] > 3000 and 0 < r["made"] < r["candidates"] and r["n"] > r["made"]
    assert r["walls_same"], "the candidates or the walls made differ from the whole set's"
    # no rank holds the whole list: its piece's candidates and a band (measured on 4 ranks:
    # 1,406-2,134 of 4,128 in 4 x 1, 1,283-2,254 in 2 x 2)
    assert len(r["held"]) == ranks and sum(r["held"]) >= r["candidates"]
    if ranks == 4:
        assert max(r["held"]) < 0.6 * r["candidates"], r["held"]
    assert r["rows_same"], "a piece's rows differ from what distribute keeps of the whole set"
    assert r["buffer_same"] and r["usum_nonzero"] and r["buffer_mass_start"] > 0


def test_every_scene_builds_pieces_on_several_ranks():
    from cases.bundled import bundled_scenes
    from cases.scene import load_scene
    from cases.stage_nearshore import builds_pieces
    for name in ("plant", "flood_building", "coupled_beach"):
        scene = load_scene(bundled_scenes()[name])
        assert builds_pieces(scene, 4) and not builds_pieces(scene, 1), name


def test_compact_shrinks_to_the_count_and_keeps_the_rows():
    P = Particles(2, capacity=1000)
    P.add(np.c_[np.arange(10.0), np.zeros(10)], mass=1.0)
    P.remove(np.arange(10) % 2 == 0)
    P.compact(8)
    assert P.capacity == 8 and P.position.shape == (8, 2) and P.id.shape == (8,)
    assert np.array_equal(P.id[:P.n], [1, 3, 5, 7, 9])
    P.compact()
    assert P.capacity == 5
    P.add(np.zeros((3, 2)), mass=1.0)          # grows again by doubling
    assert P.capacity == 10 and P.id[P.n - 1] == 12


def test_box_filter_is_the_uniform_filter_and_local():
    from scipy import ndimage
    a = np.random.default_rng(1).random((9, 8, 7))
    assert np.allclose(box3(a), ndimage.uniform_filter(a, size=3, mode="nearest"), rtol=0, atol=1e-15)
    # a sub-box two points in from each cut gives the whole array's values, bit for bit
    assert np.array_equal(box3(a[1:8, 2:7])[1:-1, 1:-1], box3(a)[2:7, 3:6])
