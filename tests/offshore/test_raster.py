"""offshore.raster: landlab's RasterModelGrid built without its row-by-row flattening of the
patches' links is landlab's grid, array for array, and leaves landlab as it found it."""
import numpy as np
import pytest
from landlab import RasterModelGrid
from landlab.graph import ugrid
from landlab.utils.jaggedarray import flatten_jagged_array

from offshore.raster import flatten_regular, raster_grid


def test_flatten_regular_is_landlabs_flattening_of_a_regular_array():
    rows = np.arange(24).reshape(6, 4)[::-1]           # not in order, as patches' links are not
    data, offset = flatten_regular(rows, int, fallback=None)
    want_data, want_offset = flatten_jagged_array(rows, dtype=int)
    np.testing.assert_array_equal(data, want_data)
    np.testing.assert_array_equal(offset, want_offset)
    assert data.dtype == want_data.dtype and offset.dtype == want_offset.dtype


def test_flatten_regular_leaves_jagged_input_to_landlab():
    jagged = [[1, 2], [], [3, 4, 5]]
    data, offset = flatten_regular(jagged, int, fallback=flatten_jagged_array)
    np.testing.assert_array_equal(data, [1, 2, 3, 4, 5])
    np.testing.assert_array_equal(offset, [0, 2, 2, 5])


@pytest.mark.parametrize("shape", [(3, 3), (3, 7), (40, 25)])
def test_raster_grid_is_landlabs_grid(shape):
    mine = raster_grid(shape, 2.5, (-10.0, 4.0))
    theirs = RasterModelGrid(shape, xy_spacing=2.5, xy_of_lower_left=(-10.0, 4.0))
    for name in theirs.ds.data_vars:
        np.testing.assert_array_equal(mine.ds[name].values, theirs.ds[name].values, err_msg=name)
    for name in ("links_at_patch", "nodes_at_patch", "patches_at_link", "patches_at_node",
                 "links_at_node", "link_dirs_at_node", "faces_at_cell", "status_at_node",
                 "x_of_node", "y_of_node"):
        np.testing.assert_array_equal(getattr(mine, name), getattr(theirs, name), err_msg=name)
    assert ugrid.flatten_jagged_array is flatten_jagged_array     # landlab's own again
