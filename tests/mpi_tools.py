"""The mpiexec the tests launch: the one installed beside this python (the mpich wheel's),
else the one on PATH; ``needs_mpiexec`` skips a test where there is neither."""
import shutil
import sys
from pathlib import Path

import pytest


def mpiexec():
    here = Path(sys.executable).parent / "mpiexec"
    return str(here) if here.exists() else shutil.which("mpiexec")


needs_mpiexec = pytest.mark.skipif(mpiexec() is None,
                                   reason="optional tool mpiexec not found next to python or on PATH")
