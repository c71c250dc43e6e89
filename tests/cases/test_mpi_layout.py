"""The slice grid a run takes on N ranks when the scene names none is the one `sojo plan
--ranks N` predicts: pieces of the domain's plan as close to square as N allows (the halo is
the smallest for a piece's volume), slices along x in 2D."""
import numpy as np
import pytest

from cases.bundled import resolve as bundled_path
from cases.scene import load_scene
from cases.stage_nearshore import mpi_layout


@pytest.mark.parametrize("ranks, expected", [(1, (1, 1)), (2, (2, 1)), (4, (4, 1)), (8, (4, 2)),
                                             (16, (8, 2)), (64, (16, 4))])
def test_default_slice_grid_of_a_long_tank_has_the_squarest_pieces(ranks, expected):
    # dam_break_3d's tank is 3.22 m x 1 m: 64 pieces of 3.22/16 x 1/4 = 0.20 x 0.25 m
    scene = load_scene(bundled_path("dam_break_3d"))
    assert mpi_layout(scene, ranks) == expected


def test_the_plans_predicted_layout_is_the_runs(capsys):
    from cases.scaling import predict_ranks
    scene = load_scene(bundled_path("dam_break_3d")).with_values(**{"nearshore.spacing": 0.08})
    lines = predict_ranks(scene, 8)
    nx, ny = mpi_layout(scene, 8)
    assert f"slice grid on 8 ranks ({nx} x {ny})" in lines[0] and (nx, ny) == (4, 2)


def test_a_2d_scene_is_sliced_along_x_and_a_named_decomposition_is_kept():
    two = load_scene(bundled_path("dam_break_2d"))
    assert mpi_layout(two, 4) == (4, 1)
    named = load_scene(bundled_path("dam_break_3d")).with_values(
        **{"nearshore.decomposition.nx": 1, "nearshore.decomposition.ny": 2})
    assert mpi_layout(named, 2) == (1, 2)


def test_the_plans_pieces_share_the_particles_and_count_the_halo_and_the_start_solve():
    """cases.scaling.rank_plan: the pieces' owned particles add up to the planned set, a
    piece of a 4 x 1 slice grid of dam_break_3d's tank receives ghosts from a 4 dp band on
    each side it shares (an outer piece one side, an inner piece two), and the memory is
    the import baseline + the particles' bytes (+ the start's linear solve on one rank)."""
    from cases import costs
    from cases.plan_time import converged_start_estimate
    from cases.planner import nearshore_estimate
    from cases.scaling import rank_plan
    scene = load_scene(bundled_path("dam_break_3d")).with_values(**{"nearshore.spacing": 0.06})
    n = nearshore_estimate(scene).particles
    one, four = rank_plan(scene, 1), rank_plan(scene, 4)
    assert one["owned"].sum() == pytest.approx(n, rel=1e-9)
    assert four["owned"].sum() == pytest.approx(n, rel=1e-9)
    # the count balancer's first grid has equal counts; the time balancer's weighs walls
    # less than fluid, so the piece with the column of water holds more particles
    counted = rank_plan(scene.with_values(**{"nearshore.decomposition.balance": "count"}), 4)
    assert counted["owned"].max() <= 1.1 * n / 4 < four["owned"].max()
    assert one["ghosts"].tolist() == [0.0]
    outer, inner = four["ghosts"][[0, 3]], four["ghosts"][[1, 2]]
    # an inner piece has two neighbours: about twice an outer piece's band
    assert 1.6 < inner.mean() / outer.mean() < 2.4
    B = costs.RUN_BYTES_PER_PARTICLE
    # rank 0 also writes probes.nc (dam_break_3d has probes)
    assert "probes" in scene.outputs
    solve = converged_start_estimate(scene, 1)
    # rank 0 also solves the start's system for all ranks (nearshore.ppe)
    assert four["memory_mb"] == pytest.approx(
        costs.RUN_BASELINE_MB + (four["owned"] + four["ghosts"]) * B / 1e6
        + (costs.NETCDF_MB + solve["unknowns"] * costs.START_SOLVE_BYTES_PER_UNKNOWN[3] / 1e6)
        * (np.arange(4) == 0), rel=1e-12)
    assert solve["method"] == "linear solve" and four["start_solve"] == "linear solve"
    assert one["memory_mb"][0] == pytest.approx(
        costs.RUN_BASELINE_MB + costs.NETCDF_MB + n * B / 1e6
        + solve["unknowns"] * costs.START_SOLVE_BYTES_PER_UNKNOWN[3] / 1e6, rel=1e-9)
