"""The output folder and its disk, checked before anything runs.

An --out that cannot take the files (a file in its place or above it, a folder this user
may not write) is refused with exit status 2 and a message naming the folder, before any
stage starts (no summary.json, no offshore.nc). `sojo plan` adds up the bytes the planned
outputs take (cases.planner.output_bytes) and says when the disk has less room."""
import os
import pathlib
import shutil
import subprocess
import sys
import tempfile

import pytest

from cases.bundled import bundled_scenes
from cases.planner import disk_room, make_plan, output_bytes
from cases.scene import load_scene


def sojo(*args, prefix=(), timeout=300, **env_extra):
    env = dict(os.environ, NUMBA_NUM_THREADS="1", **env_extra)
    return subprocess.run([*prefix, sys.executable, "-m", "cases.cli", *args],
                          capture_output=True, text=True, timeout=timeout, env=env)


def test_a_file_in_place_of_the_output_folder_is_refused_before_running(tmp_path):
    f = tmp_path / "taken"
    f.write_text("not a folder")
    p = sojo("run", "dam_break_1d", "--out", str(f), "--quiet")
    assert p.returncode == 2 and "exists and is not a folder" in p.stderr, p.stderr
    assert "Traceback" not in p.stderr
    below = sojo("run", "dam_break_1d", "--out", str(f / "sub"), "--quiet")
    assert below.returncode == 2 and "cannot create the folder" in below.stderr, below.stderr
    assert f.read_text() == "not a folder"


def _unprivileged():
    """A command prefix that runs as a user who cannot write a mode-555 folder: none when
    this is not root; `setpriv` to nobody when it is (root writes anywhere)."""
    if os.geteuid() != 0:
        return ()
    setpriv = shutil.which("setpriv")
    if setpriv is None:
        pytest.skip("running as root without setpriv: a read-only folder is writable to root")
    prefix = (setpriv, "--reuid=65534", "--regid=65534", "--clear-groups")
    # nobody must be able to read this environment and checkout (a venv under a private
    # mktemp folder is not: .ci/run opens its parent)
    probe = subprocess.run([*prefix, sys.executable, "-c", "import numpy, cases.cli"],
                           capture_output=True, text=True, timeout=120)
    if probe.returncode != 0:
        pytest.skip("the unprivileged user (nobody) cannot read this Python environment or "
                    f"checkout: {probe.stderr.strip().splitlines()[-1:]}")
    return prefix


def test_a_read_only_output_folder_is_refused_before_running():
    prefix = _unprivileged()
    # not under pytest's tmp_path: its parents are private to this user
    base = pathlib.Path(tempfile.mkdtemp(prefix="sojo_ro_"))
    base.chmod(0o755)
    ro = base / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    cache = base / "numba_cache"        # the other user's numba cache (it may not write ours)
    cache.mkdir()
    cache.chmod(0o777)
    try:
        p = sojo("run", "dam_break_1d", "--out", str(ro), "--quiet", prefix=prefix,
                 NUMBA_CACHE_DIR=str(cache))
        assert p.returncode == 2, p.stdout + p.stderr
        assert f"--out {ro}: cannot write into the folder" in p.stderr, p.stderr
        assert "Traceback" not in p.stderr
        assert list(ro.iterdir()) == []          # nothing ran, nothing written
    finally:
        ro.chmod(0o755)
        shutil.rmtree(base, ignore_errors=True)


def test_plan_adds_up_the_outputs_and_says_when_the_disk_lacks_room(tmp_path):
    scene = load_scene(bundled_scenes()["dam_break_1d"])
    plan = make_plan(scene)
    files = output_bytes(scene, plan)
    cells, snaps = scene.offshore.cells, 6          # snapshot_every = 1 s over 5 s: 0..5
    assert files["offshore.nc"] == cells * (snaps * 4 + 3 * 4)
    assert files["gauges.nc"] == plan.offshore.estimate.steps * 2 * 3 * 8
    free, warn = disk_room(tmp_path / "not" / "yet", 1.0)
    assert free > 1 and warn is None
    free, warn = disk_room(tmp_path, 2 * free)
    assert warn is not None and "MB free" in warn
    # a snapshot every 1e-12 s: ~5e12 snapshots of 1203 cells, more than any disk holds
    p = sojo("plan", "dam_break_1d", "--set", "offshore.snapshot_every=1e-12", "--out",
             str(tmp_path / "o"))
    assert p.returncode == 0, p.stderr
    assert "warning: the disk at" in p.stdout and "the planned outputs need" in p.stdout
    ok = sojo("plan", "dam_break_1d", "--out", str(tmp_path / "o"))
    assert "outputs: about" in ok.stdout and "warning: the disk" not in ok.stdout
