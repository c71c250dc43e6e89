"""The planner's real time: which numba kernels a run loads from the cache and which it
compiles, as numba itself decides (its index files: numba version and the source's sha256),
and what a run says before a stage that must compile."""
import os
import subprocess
import sys

import pytest

from cases.bundled import bundled_scenes
from cases.kernel_cache import kernel_is_cached
from cases.plan_time import compile_notice, time_estimate
from cases.planner import make_plan, nearshore_estimate
from cases.scene import load_scene

KERNEL = '''
from numba import njit


@njit(cache=True)
def twice(x):
    return 2.0 * x
'''

CALL = """
import sys
sys.path.insert(0, sys.argv[1])
import kern
kern.twice(1.5)
print(sum(kern.twice.stats.cache_hits.values()), sum(kern.twice.stats.cache_misses.values()))
"""


def _call(tmp_path, cache):
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache))
    p = subprocess.run([sys.executable, "-c", CALL, str(tmp_path)], env=env, capture_output=True,
                       text=True, check=True, timeout=300)
    hits, misses = (int(v) for v in p.stdout.split())
    return hits, misses


def test_the_planner_reads_the_kernel_cache_as_numba_does(tmp_path, monkeypatch):
    cache = tmp_path / "cache"
    (tmp_path / "kern.py").write_text(KERNEL)
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(cache))
    assert not kernel_is_cached("kern.py:twice", root=tmp_path)
    assert _call(tmp_path, cache) == (0, 1)                 # numba compiles: cold
    assert kernel_is_cached("kern.py:twice", root=tmp_path)
    assert _call(tmp_path, cache) == (1, 0)                 # numba loads: warm
    # an edited module: numba's stamp (the source's hash) no longer matches
    (tmp_path / "kern.py").write_text(KERNEL + "\n# edited\n")
    assert not kernel_is_cached("kern.py:twice", root=tmp_path)
    assert _call(tmp_path, cache) == (0, 1)
    assert kernel_is_cached("kern.py:twice", root=tmp_path)
    # a damaged index is no cache (numba recompiles over it)
    for index in (cache).rglob("kern.twice-*.nbi"):
        index.write_bytes(b"\x80\x05garbage")
    assert not kernel_is_cached("kern.py:twice", root=tmp_path)


def test_a_cold_cache_is_planned_and_announced_as_compiling(tmp_path, monkeypatch):
    scene = load_scene(bundled_scenes()["dam_break_1d"])
    plan = make_plan(scene)
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "empty"))
    cold = time_estimate(scene, plan)
    assert cold["cold"] and len(cold["cold_kernels"]) == cold["kernels"] > 0
    assert cold["compile_s"] > 0 and cold["load_s"] == 0
    note = compile_notice(scene, plan, "offshore")
    assert note.startswith(f"compiling the offshore stage's numba kernels ({cold['kernels']} of them")
    assert "once" in note
    assert compile_notice(scene, plan, "nearshore") is None        # no nearshore stage here
    # the run takes no progress bar then, and says why in summary.json
    from cases.pipeline import _compile_first
    summary = {}
    assert _compile_first(scene, plan, "offshore", True, summary) is False
    assert summary["compiled"]["offshore"] == note
    p = subprocess.run([sys.executable, "-m", "cases.cli", "plan", "dam_break_1d"],
                       env=dict(os.environ), capture_output=True, text=True, timeout=120)
    assert f"compiling {cold['kernels']} of {cold['kernels']} numba kernels (cold cache" in p.stdout


def test_the_estimate_adds_up_its_parts():
    scene = load_scene(bundled_scenes()["dam_break_2d"])
    t = time_estimate(scene, make_plan(scene))
    parts = (t["startup_s"] + t["kernels_s"] + t["stages_s"] + t["converged_start_s"]
             + t["figures_s"])
    assert t["total_s"] == pytest.approx(parts, rel=1e-12)
    # a released column: on one rank its start is a linear solve over every particle
    assert t["converged_start_method"] == "linear solve"
    assert t["converged_start_unknowns"] == nearshore_estimate(scene).particles > 0


def test_every_kernel_the_planner_names_is_defined_where_it_says():
    # costs.py names kernels by "path:function" (their cache files and compile times): a
    # kernel moved to another module must be renamed there too, or the compile notice and
    # the planner's time count it as never cached
    import pathlib
    import re

    from cases import costs
    root = pathlib.Path(costs.__file__).resolve().parents[1]
    named = {k for ks in costs.STAGE_KERNELS.values() for k in ks} | set(costs.KERNEL_COMPILE_S)
    missing = []
    for k in sorted(named):
        rel, fn = k.split(":")
        src = root / rel
        if not src.exists() or not re.search(rf"^def {fn}\(", src.read_text(), re.M):
            missing.append(k)
    assert named and not missing, missing
