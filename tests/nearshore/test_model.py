"""The run loop on a tiny 2D dam break: snapshots at the asked times, valid XDMF, books that add up."""
import json

import h5py
import numpy as np
import pytest

from nearshore.eisph import EISPHParams, InstabilityError
from nearshore.model import run_nearshore
from nearshore.setup import build_particles
from cases.contract import problems as contract_problems
from tests.nearshore.test_output import _check_xdmf_against_hdf5

DX = 0.02


def dam_break_2d(dx=DX, a=0.1, tank=(0.4, 0.3)):
    """Column a wide and 2a high at the left of a closed tank (open top), hydrostatic at
    the start; walls as nearshore.setup builds them (a full kernel support thick)."""
    return build_particles(2, dx, [0.0, 0.0], list(tank), fluid=[{"min": [0.0, 0.0], "max": [a, 2 * a]}])


def params(dx=DX, **kw):
    return EISPHParams(dim=2, spacing=dx, **kw)


def test_dam_break_run_writes_snapshots_at_the_asked_times_and_counts_add_up(tmp_path):
    parts = dam_break_2d()
    n0 = parts.n
    probes = [{"name": "toe", "kind": "water_level", "at": [0.05]},
              {"name": "bed", "kind": "pressure", "at": [0.05, 0.011]}]
    res = run_nearshore(parts, params(), duration=0.1, out_dir=tmp_path, snapshot_every=0.04,
                        probes=probes, progress=False)
    # t = 0, 0.04, 0.08 and the end 0.1, each hit exactly
    assert res.snapshot_times == pytest.approx([0.0, 0.04, 0.08, 0.1], abs=1e-15)
    assert res.time == 0.1
    files = sorted((tmp_path / "particles").glob("step_*.h5"))
    assert [f.name for f in files] == [f"step_{k:06d}.h5" for k in range(4)]
    for f, t in zip(files, res.snapshot_times):
        with h5py.File(f, "r") as h:
            assert h.attrs["time"] == t and h["position"].shape == (n0, 2)
    checked, times = _check_xdmf_against_hdf5(tmp_path)
    assert times == pytest.approx(res.snapshot_times)
    # books: no inflow, so n is constant and particle_steps = steps * n
    assert res.steps == len(res.time_per_step) == len(res.particles_per_step) > 0
    assert res.particle_steps == res.steps * n0 == res.particles_per_step.sum()
    assert res.particles_max == n0
    assert res.dt_per_step.sum() == pytest.approx(0.1, rel=1e-12)
    assert res.dt_min == res.dt_per_step.min() and res.dt_max == res.dt_per_step.max()
    assert sum(res.dt_limit_counts.values()) == res.steps
    assert res.mass_error == 0.0                     # particle masses never change in a closed tank
    # probes sampled at t = 0 and after every step
    assert res.probes.count == res.steps + 1
    with h5py.File(tmp_path / "probes.nc", "r") as h:
        assert h["water_level"].shape == (res.steps + 1, 2)
    # the column starts 2a = 0.2 m high: the toe gauge reads its top, the bed gauge rho g H
    assert res.probes.water_level[0, 0] == pytest.approx(0.2, abs=1e-12)
    # the bed gauge under the still column at t = 0 reads rho g (2a - z) (the solver's
    # pressure during the collapse is the EISPH tests' job; here it must only be finite)
    bed = res.probes.pressure[: res.probes.count, 1]
    assert bed[0] == pytest.approx(1000 * 9.81 * (0.2 - 0.011), rel=0.01)
    assert np.all(np.isfinite(bed))
    summary = {"scene": "dam_break_2d", "stages": {"nearshore": res.summary()}}
    (tmp_path / "summary.json").write_text(json.dumps(summary))
    assert contract_problems(tmp_path) == []


def test_on_step_callbacks_see_every_step_in_order():
    seen = []
    res = run_nearshore(dam_break_2d(), params(), duration=0.03, progress=False,
                        on_step=[lambda t, p, s: seen.append((t, p.n, s.step_count))])
    assert len(seen) == res.steps
    assert [s for _, _, s in seen] == list(range(1, res.steps + 1))
    assert seen[-1][0] == 0.03 and all(a[0] < b[0] for a, b in zip(seen, seen[1:]))


class _Exploding:
    """A solver that blows up at its 7th step, as EISPH does when a value runs away."""

    def __init__(self, particles):
        self.p = particles
        self.step_count = 0

    def stable_dt(self):
        return 0.01, "cfl"

    def step(self, dt):
        self.step_count += 1
        if self.step_count == 7:
            raise InstabilityError("EISPH instability at step 7: non-finite velocity at particle id 3",
                                   step=7, particle_id=3, quantity="non-finite velocity")
        self.p.position[: self.p.n, 0] += 1e-3
        return dt

    def state(self):
        return {"step": self.step_count}

    def load_state(self, d):
        self.step_count = int(d["step"])


def test_instability_writes_the_last_good_checkpoint_and_reraises_with_the_diagnosis(tmp_path):
    parts = dam_break_2d()
    x0 = parts.position[: parts.n].copy()
    with pytest.raises(InstabilityError, match="particle id 3.*run stopped at step 7.*last good") as err:
        run_nearshore(parts, params(), duration=1.0, out_dir=tmp_path, solver=_Exploding(parts),
                      keep_every=5, progress=False)
    assert "checkpoint_last_good.h5" in str(err.value)
    assert err.value.last_good == tmp_path / "checkpoint_last_good.h5"
    assert err.value.particle_id == 3 and err.value.quantity == "non-finite velocity"
    from nearshore.checkpoint import load_checkpoint
    snap = load_checkpoint(tmp_path / "checkpoint_last_good.h5")
    assert snap["step"] == 5 and snap["time"] == pytest.approx(0.05)
    assert snap["solver"] == {"step": 5}
    moved = snap["particles"].position[: parts.n, 0] - x0[:, 0]
    assert np.allclose(moved, 5e-3, atol=1e-15)


def test_bad_run_parameters_are_refused_with_the_name():
    parts = dam_break_2d()
    for kw, name in (({"duration": -1.0}, "duration"), ({"duration": 1.0, "snapshot_every": 0.0}, "snapshot_every"),
                     ({"duration": 1.0, "checkpoint_every": 2.5}, "checkpoint_every"),
                     ({"duration": 1.0, "probe_every": 0}, "probe_every")):
        with pytest.raises(ValueError, match=name):
            run_nearshore(parts, params(), progress=False, **kw)


def test_3d_dam_break_run_writes_an_xyz_xdmf_and_conserves_mass(tmp_path):
    parts = build_particles(3, 0.04, [0.0, 0.0, 0.0], [0.4, 0.2, 0.3],
                            fluid=[{"min": [0.0, 0.0, 0.0], "max": [0.12, 0.2, 0.24]}])
    res = run_nearshore(parts, EISPHParams(dim=3, spacing=0.04), duration=0.05, out_dir=tmp_path,
                        snapshot_every=0.025, progress=False)
    assert res.snapshot_times == pytest.approx([0.0, 0.025, 0.05], abs=1e-15)
    assert res.particle_steps == res.steps * parts.n and res.mass_error == 0.0
    _check_xdmf_against_hdf5(tmp_path)
    import xml.etree.ElementTree as ET
    assert ET.parse(tmp_path / "particles.xdmf").find(".//Geometry").get("GeometryType") == "XYZ"


def test_one_run_loop_serves_one_rank_and_many_and_nothing_below_it_imports_it():
    """Issue 16: one run loop (nearshore.model.run_nearshore); the slice-grid machinery and
    the expanding walls it drives do not import it back (the model <-> distributed <->
    expanding cycle is gone), and the second loop is gone."""
    import nearshore.distributed as D
    import nearshore.model as M
    from tests.test_layout import import_graph
    graph = import_graph()
    for name in ("distributed", "expanding", "balance", "exchange", "slicegrid", "eisph"):
        assert "nearshore.model" not in graph[f"nearshore.{name}"], name
    assert not hasattr(D, "run_distributed") and not hasattr(M, "run_distributed")
    # one rank takes the same loop: its result carries the loop's books, no halo
    res = run_nearshore(dam_break_2d(), params(), 1e3, max_steps=3, progress=False)
    assert res.ranks == 1 and res.steps == 3 and res.halo is None and res.round_times is None
    assert res.solver.halo is None


def test_the_spacing_is_stated_once_and_a_solver_at_another_is_refused():
    """Issue 18: the particles' spacing (mass rho0 dx^dim) and EISPHParams.spacing (which sets
    h and the lattice moments) are one quantity; a solver given another is refused, naming
    both, before any step."""
    from nearshore.eisph import EISPH
    parts = dam_break_2d(dx=0.01)
    EISPH(parts, params(dx=0.01))
    with pytest.raises(ValueError, match=r"EISPHParams.spacing = 0.02: the particles were built "
                                         r"at spacing 0.01"):
        EISPH(parts, params(dx=0.02))
    with pytest.raises(ValueError, match="spacing"):
        run_nearshore(dam_break_2d(dx=0.01), params(dx=0.0125), 1.0, progress=False)
