"""The nearshore stage's mass error in a coupled run is a conservation check.

The inflow buffer's books (``mass_created``, ``mass_removed``, ``mass_lost``) count buffer
particles (kind 2) made and destroyed; they balance the fluid + buffer mass, not the fluid's
alone (the rows are made as buffer, turn fluid later and back again, and the strip's own
content follows the boundary depth). Before the fix the stage set the fluid's change against
them: the plant read -14.2 % (264 -> 475 buffer particles, 211 of its 1485 fluid ones), the
coarse coupled_beach below -2.2 % (20 -> 25 buffer particles, 5 of 232)."""
import glob
import json
import types

import h5py
import numpy as np
import pytest

from cases.bundled import bundled_scenes
from cases.pipeline import run_scene
from cases.scene import load_scene
from cases.stage_nearshore import coupled_mass_error
from coupling.inflow import InflowBuffer
from nearshore.setup import build_particles


def _kind_mass(path, mass):
    with h5py.File(path) as f:
        k = f["kind"][:]
    return mass * np.count_nonzero(k == 0), mass * np.count_nonzero(k == 2)


def test_coupled_beach_mass_error_is_round_off(tmp_path):
    # coupled_beach at 0.02 m to t = 8.5 s (the wave's front in the buffer, 7 s on 2 cores):
    # rows made, buffer turned fluid, the strip 20 -> 25 particles
    dx = 0.02
    scene = load_scene(bundled_scenes()["coupled_beach"]).with_values(
        **{"nearshore.spacing": dx, "scene.duration": 8.5})
    out = tmp_path / "cb"
    run_scene(scene, out, progress=False)
    s = json.loads((out / "summary.json").read_text())
    st, c = s["stages"]["nearshore"], s["coupling"]
    assert c["particles_created"] > 25 and c["particles_turned_fluid"] > 25 and c["particles_lost"] == 0
    assert st["escaped"]["mass"] == 0.0
    # the books balance the fluid + buffer mass to round-off
    assert abs(st["mass_error"]) <= 1e-12, st["mass_error"]
    # the same masses read back from the first and last particle files (every particle
    # weighs rho0 dx^2, per metre of width in 2D)
    m = 1000.0 * dx * dx
    files = sorted(glob.glob(str(out / "particles" / "step_*.h5")))
    f0, b0 = _kind_mass(files[0], m)
    f1, b1 = _kind_mass(files[-1], m)
    assert c["buffer_mass_start"] == pytest.approx(b0, rel=1e-12)
    assert c["buffer_mass_end"] == pytest.approx(b1, rel=1e-12)
    assert st["fluid_mass_end"] == pytest.approx(f1, rel=1e-12)
    assert abs((f1 + b1) - (f0 + b0) - (c["mass_created"] - c["mass_removed"])) <= 1e-12 * (f0 + b0)
    # the strip's content changed: the fluid alone does not balance against the books (the
    # old formula read (f1 - f0 - created + removed) / f0 = -5/232 here)
    assert b1 != pytest.approx(b0)
    old = (f1 - f0 - c["mass_created"] + c["mass_removed"]) / f0
    assert abs(old) > 1e-3 and old == pytest.approx((b0 - b1) / f0, rel=1e-9)


def test_a_leak_under_the_floor_reads_as_the_mass_error():
    # the lost particle stays out of the books (a solver defect, not an outflow): the stage's
    # error is -mass_lost / M_start, and 0 with the loss added back
    dx = 0.01
    P = build_particles(2, dx, [0.0, 0.0], [0.3, 0.2], fluid=[{"min": [0, 0], "max": [0.3, 0.1]}],
                        open=("top", "east"))
    buf = InflowBuffer(P, 0.3, 1.0, dx, lambda t, y: (0.1, -0.2, 0.0), bed=0.0, z_min=0.0,
                       reflection="none")

    def fluid():
        return float(P.mass[: P.n][P.kind[: P.n] == 0].sum())

    res = types.SimpleNamespace(mass_start=fluid(), escaped=None)
    assert buf.buffer_mass_start == pytest.approx(4 * 10 * 1000.0 * dx * dx)   # 4 layers x 10 rows
    i = np.flatnonzero(P.kind[: P.n] == 0)[0]
    P.position[i, 1] = -0.5
    for k in range(1, 8):
        sel = P.kind[: P.n] == 2
        P.position[: P.n][sel] += 0.01 * P.velocity[: P.n][sel]
        buf(0.01 * k, P)
    assert buf.lost == 1 and buf.created > 0 and buf.converted > 0
    res.mass_end = fluid()
    books = {**buf.books(), "buffer_mass_end": buf.buffer_mass(P)}
    m0 = res.mass_start + buf.buffer_mass_start
    assert coupled_mass_error(res, books) == pytest.approx(-buf.mass_lost / m0, rel=1e-9)
    books["mass_removed"] += buf.mass_lost
    assert abs(coupled_mass_error(res, books)) <= 1e-13
