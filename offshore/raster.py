"""landlab's ``RasterModelGrid``, built without its row-by-row flattening of the patches' links.

landlab 2.11 builds a raster's patches as a regular (n_patches, 4) array and then hands it to
``flatten_jagged_array``, which concatenates it one row at a time and counts every row's
length in Python: 1.8 s of the 2.6 s a 1000 x 1000 grid takes (cProfile of ``sojo run`` on
the 10^6-cell hump, benchmarks/bench_pipeline.py). For a regular array the flat data are the
array itself and the offsets a stride, so ``raster_grid`` lends landlab that reading of it
while the grid is built; every other input goes to landlab's own function, and the grid is
landlab's, array for array (tests/offshore/test_raster.py).
"""
from __future__ import annotations

import contextlib

import numpy as np


def flatten_regular(jagged, dtype=None, *, fallback):
    """``flatten_jagged_array`` for a 2D array of rows of one length m: (data, offset) with
    data = the rows one after the other and offset_k = k m; anything else goes to
    ``fallback``."""
    if isinstance(jagged, np.ndarray) and jagged.ndim == 2:
        n, m = jagged.shape
        return jagged.reshape(-1).astype(dtype=dtype), np.arange(n + 1, dtype=int) * m
    return fallback(jagged, dtype=dtype)


@contextlib.contextmanager
def _regular_patches():
    try:
        from landlab.graph import ugrid
        landlab_flatten = ugrid.flatten_jagged_array
    except (ImportError, AttributeError):    # a landlab that builds its graph otherwise
        yield
        return
    ugrid.flatten_jagged_array = lambda jagged, dtype=None: flatten_regular(
        jagged, dtype, fallback=landlab_flatten)
    try:
        yield
    finally:
        ugrid.flatten_jagged_array = landlab_flatten


def raster_grid(shape, spacing: float, lower_left=(0.0, 0.0)):
    """``RasterModelGrid(shape, xy_spacing=spacing, xy_of_lower_left=lower_left)``."""
    from landlab import RasterModelGrid
    with _regular_patches():
        return RasterModelGrid(shape, xy_spacing=float(spacing), xy_of_lower_left=lower_left)
