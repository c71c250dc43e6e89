"""Whether numba has a fresh cache of a kernel, read from its cache index the way numba's own
check reads it (``numba.core.caching``), without importing numba: what ``sojo plan`` and the
compile notice know of a cold cache."""
from __future__ import annotations

import pathlib

_ROOT = pathlib.Path(__file__).resolve().parent.parent


def _cache_dir(source) -> pathlib.Path:
    """Where numba keeps the cache of functions defined in ``source``: NUMBA_CACHE_DIR's
    subfolder for the source's folder, else its __pycache__ where writable, else the
    user-wide cache (numba.core.caching's locators, in their order)."""
    import hashlib
    import os
    folder = os.path.dirname(os.path.abspath(source))
    sub = "_".join([os.path.basename(folder), hashlib.sha1(folder.encode()).hexdigest()])
    if os.environ.get("NUMBA_CACHE_DIR"):
        return pathlib.Path(os.environ["NUMBA_CACHE_DIR"]) / sub
    tree = pathlib.Path(folder) / "__pycache__"
    if os.access(tree if tree.exists() else folder, os.W_OK):
        return tree
    base = os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache")
    return pathlib.Path(base) / "numba" / sub


class _AnyObject:
    """Stands in for every numba object in a cache index (the planner never imports numba)."""

    def __init__(self, *args, **kwargs):
        pass

    def __setstate__(self, state):
        pass


def _index_stamp(path):
    """(numba version, source stamp) stored in a numba cache index file (None if unreadable)."""
    import pickle

    class Lenient(pickle.Unpickler):
        def find_class(self, module, name):
            if module.split(".")[0] in ("numba", "llvmlite"):
                return _AnyObject
            return super().find_class(module, name)

    import io
    try:
        with open(path, "rb") as f:
            version = pickle.load(f)
            data = f.read()
        stamp, _ = Lenient(io.BytesIO(data)).load()
        return version, stamp
    except Exception:       # a damaged or foreign index counts as no cache
        return None


def kernel_is_cached(kernel: str, root=None) -> bool:
    """Whether numba has a fresh cache of ``kernel`` ("path/to/module.py:function", relative to
    the project, or to ``root``): an index file of the installed numba whose source stamp
    (the source file's sha256) is the current file's, as numba's own check
    (numba.core.caching._load_index)."""
    import hashlib
    import sys
    from importlib.metadata import version as dist_version
    rel, qualname = kernel.split(":")
    source = (pathlib.Path(root) if root is not None else _ROOT) / rel
    if not source.exists():
        return False
    folder = _cache_dir(source)
    pattern = f"{source.stem}.{qualname}-*.py{sys.version_info[0]}{sys.version_info[1]}*.nbi"
    try:
        numba_version = dist_version("numba")
    except Exception:
        return False
    digest = None
    for index in sorted(folder.glob(pattern)) if folder.exists() else ():
        got = _index_stamp(index)
        if got is None or got[0] != numba_version:
            continue
        if digest is None:
            digest = hashlib.sha256(source.read_bytes()).digest()
        if got[1] == digest:
            return True
    return False
