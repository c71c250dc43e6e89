"""Checkpoint/restart: a resumed run is bit-identical to an uninterrupted one."""
import h5py
import numpy as np
import pytest

from nearshore.checkpoint import capture, load_checkpoint, restore, save_checkpoint
from nearshore.eisph import EISPH
from nearshore.model import run_nearshore
from nearshore.particles import Particles
from tests.nearshore.test_model import dam_break_2d, params

N = 24          # steps; the reorder by cell (every 20 steps) falls in the second half


def _same(a, b):
    for name in ("position", "velocity", "pressure", "density", "id", "kind"):
        assert np.array_equal(a.view(name), b.view(name)), name


def test_solver_restarted_from_a_checkpoint_continues_bit_for_bit(tmp_path):
    straight = EISPH(dam_break_2d(), params())
    for _ in range(N):
        straight.step()

    first = EISPH(dam_break_2d(), params())
    for _ in range(N // 2):
        first.step()
    save_checkpoint(tmp_path / "c.h5", first.p, first, time=first.time, step=first.step_count)
    del first
    snap = load_checkpoint(tmp_path / "c.h5")
    resumed = EISPH(snap["particles"], params())
    restore(snap, resumed)
    for _ in range(N - N // 2):
        resumed.step()
    _same(straight.p, resumed.p)
    assert resumed.time == straight.time and resumed.step_count == N


def _xdmf_times(folder):
    import xml.etree.ElementTree as ET
    root = ET.parse(folder / "particles.xdmf").getroot()
    return [float(g.find("Time").get("Value")) for g in root.iter("Grid") if g.find("Time") is not None]


def test_run_loop_resumed_from_its_checkpoint_equals_the_uninterrupted_run(tmp_path):
    probes = [{"name": "toe", "kind": "water_level", "at": [0.05]}]
    every = 0.01               # snapshots at 0, 0.01, ...: some before the checkpoint, some after
    whole = run_nearshore(dam_break_2d(), params(), duration=1.0, probes=probes, max_steps=N,
                          out_dir=tmp_path / "whole", snapshot_every=every, progress=False)
    split = tmp_path / "split"
    part = run_nearshore(dam_break_2d(), params(), duration=1.0, probes=probes, max_steps=N // 2,
                         out_dir=split, snapshot_every=every, checkpoint_every=N // 2,
                         progress=False)
    assert part.steps == N // 2
    rest = run_nearshore(None, params(), duration=1.0, probes=probes, out_dir=split,
                         snapshot_every=every, restart=split / "checkpoint.h5",
                         max_steps=N - N // 2, progress=False)
    _same(whole.particles, rest.particles)
    assert rest.time == whole.time
    # the books and the probe history continue across the restart
    assert rest.steps == whole.steps == N
    assert rest.particle_steps == whole.particle_steps
    assert np.array_equal(rest.dt_per_step, whole.dt_per_step)
    assert np.array_equal(rest.probes.time[: rest.probes.count], whole.probes.time[: whole.probes.count])
    assert np.array_equal(rest.probes.water_level[: rest.probes.count],
                          whole.probes.water_level[: whole.probes.count])
    # the snapshot list too: the times before the checkpoint and those after, in the books,
    # the XDMF index and the step files (the same particles as the uninterrupted run's)
    t_ckpt = part.time
    assert whole.snapshot_times[0] == 0.0
    assert any(t < t_ckpt for t in whole.snapshot_times) and any(t > t_ckpt for t in whole.snapshot_times)
    assert rest.snapshot_times == whole.snapshot_times
    assert _xdmf_times(split) == _xdmf_times(tmp_path / "whole") == whole.snapshot_times
    names = sorted(f.name for f in (tmp_path / "whole" / "particles").glob("step_*.h5"))
    assert names == sorted(f.name for f in (split / "particles").glob("step_*.h5"))
    assert len(names) == len(whole.snapshot_times)
    for name in names:
        with h5py.File(tmp_path / "whole" / "particles" / name) as a, \
                h5py.File(split / "particles" / name) as b:
            assert np.array_equal(a["position"][:], b["position"][:]), name
            assert a.attrs["time"] == b.attrs["time"]


def test_checkpoint_round_trips_nested_state_rng_and_extra_parts(tmp_path):
    rng = np.random.default_rng(1234)
    rng.random(7)

    class Buffer:                         # an inflow buffer-like stateful part
        def __init__(self):
            self.s = {"released": 3, "phase": 0.25, "queue": np.arange(5.0), "name": "west",
                      "pairs": [("a", 1), ("b", 2)], "nested": {"k": np.int64(2**40), "none": None},
                      "flag": True}

        def state(self):
            return self.s

        def load_state(self, d):
            self.s = d

    parts = dam_break_2d()
    parts.faces = [{"name": "B1.west.outer", "building": "B1", "side": "west",
                    "normal": [-1.0, 0.0], "area_per_particle": 0.02}]
    buf = Buffer()
    save_checkpoint(tmp_path / "x.h5", parts, None, {"inflow": buf}, time=1.5, step=42, rng=rng)
    expect = rng.random(3)
    snap = load_checkpoint(tmp_path / "x.h5")
    assert snap["time"] == 1.5 and snap["step"] == 42 and snap["solver"] is None
    assert isinstance(snap["particles"], Particles)
    _same(parts, snap["particles"])
    assert snap["particles"].faces == parts.faces and snap["particles"].next_id == parts.next_id
    other, rng2 = Buffer(), np.random.default_rng(0)
    restore(snap, extra={"inflow": other}, rng=rng2)
    assert np.array_equal(rng2.random(3), expect)        # PCG64's 128-bit state survives
    s = other.s
    assert s["released"] == 3 and s["phase"] == 0.25 and s["name"] == "west" and s["flag"] is True
    assert np.array_equal(s["queue"], np.arange(5.0))
    assert s["pairs"] == [["a", 1], ["b", 2]] and s["nested"] == {"k": 2**40, "none": None}
    assert not list(tmp_path.glob("*.part"))


def test_bad_checkpoint_use_is_refused_with_the_name(tmp_path):
    with pytest.raises(ValueError, match="path"):
        load_checkpoint(tmp_path / "missing.h5")
    snap = capture(dam_break_2d())
    with pytest.raises(ValueError, match="inflow"):
        restore(snap, extra={"inflow": object()})
    with pytest.raises(ValueError, match="state"):
        save_checkpoint(tmp_path / "y.h5", dam_break_2d(), None, {"bad": object()})


@pytest.mark.slow
def test_full_size_restart_is_bit_identical():
    from cases.checks.nearshore import validate_restart
    r = validate_restart()
    assert r["passed"], r
