"""The slice grid a run takes on N ranks when the scene names none is the one `sojo plan
--ranks N` predicts: pieces of the domain's plan as close to square as N allows (the halo is
the smallest for a piece's volume), slices along x in 2D."""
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
