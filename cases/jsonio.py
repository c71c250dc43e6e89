"""JSON for summary.json and the stage records: numpy scalars and arrays, paths."""
import pathlib

import numpy as np


def jsonable(v):
    if isinstance(v, (np.floating, np.integer, np.bool_)):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, pathlib.Path):
        return str(v)
    raise TypeError(f"not JSON serialisable: {type(v).__name__}")
