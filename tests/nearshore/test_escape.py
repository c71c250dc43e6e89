"""Fluid that leaves the domain box is removed and booked as outflow, not left to fall (issue 17).

The tank: still water 0.1 m deep in a 0.2 m x 0.2 m box (open top, spacing 0.01 m, 200 fluid
particles), hydrostatic at the start, so the water alone steps at the pressure limit
dt = 0.1 h / sqrt(g (H + dx)) = 1.41e-3 s (H = 0.09 m, the fluid's extent). The margin is
(3 wall layers + 1) dx = 0.04 m (nearshore.escape).
"""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from nearshore.eisph import EISPHParams
from nearshore.escape import Escape, escape_margin
from nearshore.model import run_nearshore
from nearshore.particles import FLUID, WALL, Particles
from nearshore.setup import build_particles
from tests.mpi_tools import mpiexec, needs_mpiexec

DX = 0.01
M = 1000.0 * DX ** 2


def tank(*strays):
    """The still-water tank; each stray (position, velocity) is one more fluid particle."""
    P = build_particles(2, DX, [0.0, 0.0], [0.2, 0.2], fluid=[{"min": [0.0, 0.0], "max": [0.2, 0.1]}])
    for x, u in strays:
        P.add(np.array([x], float), velocity=np.array([u], float), kind=FLUID, mass=M)
    return P


def params():
    return EISPHParams(dim=2, spacing=DX)


def test_particle_leaving_the_domain_is_removed_and_booked_as_outflow():
    # a splash over the side: thrown at (5, 6) m/s from the air 6 spacings over the
    # surface (beyond the kernel's reach of the water and, on its way, of the east wall's
    # top), it flies over the east wall; 4 dx beyond it the splash is taken out, booked on
    # the open top it went over. While it flies it sets the CFL step (0.25 h / 7.8 m/s);
    # once it is gone the water steps as without it
    ref = run_nearshore(tank(), params(), 1e3, max_steps=90, progress=False)
    P = tank(((0.1, 0.16), (5.0, 6.0)))
    stray = int(P.id[P.n - 1])
    res = run_nearshore(P, params(), 1e3, max_steps=90, progress=False)
    Q = res.particles
    assert stray not in Q.id[:Q.n] and Q.n == ref.particles.n
    assert np.all(Q.position[:Q.n, 0][Q.kind[:Q.n] == FLUID] < 0.2)
    e = res.escaped
    assert e["particles"] == 1 and e["mass"] == pytest.approx(M, rel=1e-15)
    assert e["faces"]["top"] == {"open": True, "particles": 1, "mass": pytest.approx(M)}
    assert e["outflow"]["particles"] == 1 and e["leaked"]["particles"] == 0
    assert e["margin_m"] == pytest.approx(4 * DX)
    # the mass balance closes: fluid at the end + removed = fluid at the start
    assert abs(res.mass_end + e["mass"] - res.mass_start) <= 1e-13 * res.mass_start
    assert abs(res.mass_error) <= 1e-13
    assert res.summary()["escaped"] == e
    json.dumps(res.summary())                       # summary.json takes it as it is
    # while it flew the CFL step was its; once gone the water's pressure step again
    assert res.dt_per_step[0] == pytest.approx(0.25 * params().h / np.hypot(5.0, 6.0), rel=1e-3)
    assert res.dt_limit_counts["pressure"] >= 20
    assert res.dt_per_step[-1] == pytest.approx(ref.dt_per_step[-1], rel=1e-3)
    assert res.solver.fluid_height() == pytest.approx(0.09, abs=0.1 * DX)


def test_a_splash_over_the_open_top_is_kept_while_it_flies_and_falls_back():
    # thrown straight up at 2 m/s it peaks 0.2 m over the top (0.2 m) and falls back into
    # the tank 0.43 s later: over the top, in flight, it has not left the model
    P = tank(((0.1, 0.15), (0.0, 2.0)))
    stray = int(P.id[P.n - 1])
    res = run_nearshore(P, params(), 0.1, progress=False)
    Q = res.particles
    i = np.flatnonzero(Q.id[:Q.n] == stray)
    assert i.size == 1 and Q.position[i[0], 1] > 0.2 + res.escaped["margin_m"]
    assert res.escaped["particles"] == 0 and res.mass_error == 0.0


def test_pressure_time_step_does_not_collapse_under_a_stray_particle_far_below_the_domain():
    # the particle: 136 m under the floor. Its height would make H = 136 m and the
    # pressure step sqrt(136/0.1) = 37x smaller, and the search grid 10^4 cells tall.
    # It goes before the first step (booked as leaked through the closed bottom), and the
    # run is the run without it, bit for bit
    ref = run_nearshore(tank(), params(), 1e3, max_steps=10, progress=False)
    res = run_nearshore(tank(((0.1, -136.0), (0.0, 0.0))), params(), 1e3, max_steps=10,
                        progress=False)
    assert np.array_equal(res.dt_per_step, ref.dt_per_step)
    assert res.dt_limit_counts == {"pressure": 10}
    assert res.dt_per_step.min() >= 0.1 * params().h / np.sqrt(9.81 * (0.09 + 2 * DX))
    for name in ("position", "velocity", "pressure"):
        assert np.array_equal(res.particles.view(name), ref.particles.view(name)), name
    e = res.escaped
    assert e["faces"]["bottom"] == {"open": False, "particles": 1, "mass": pytest.approx(M)}
    assert e["leaked"]["particles"] == 1 and e["outflow"]["particles"] == 0
    assert abs(res.mass_end + e["mass"] - res.mass_start) <= 1e-13 * res.mass_start
    assert res.solver.grid.nc[1] < 40              # the grid spans the tank, not 136 m


def test_only_fluid_beyond_the_wall_layers_and_a_spacing_leaves_and_is_booked_on_the_face_it_crossed():
    # box [0, 1] x [0, 1], open top and east, margin (3 + 1) dx = 0.04 m
    P = Particles(2, rho0=1000.0)
    P.domain = {"min": [0.0, 0.0], "max": [1.0, 1.0], "open": ["top", "east"]}
    pts = [[0.5, 1.5],       # over the open top: a splash in flight, it falls back: stays
           [-0.041, 0.5],    # through the closed west wall's layers: leaked
           [-0.03, 0.5],     # pressed into the west wall's layers: the wall pushes it back
           [1.01, -0.2],     # over the open east edge, then fell below the floor level: east
           [0.5, -0.5],      # under the floor: leaked through the bottom
           [-0.1, 1.05]]     # over the west wall's top and down behind it: out over the top
    P.add(np.array(pts), kind=FLUID, mass=[1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    P.add(np.array([[0.5, -0.5]]), kind=WALL, mass=7.0)        # walls are never taken out
    esc = Escape.of(P, DX)
    assert esc.margin == pytest.approx(escape_margin(DX)) == pytest.approx(0.04)
    assert esc(P) == 4
    assert np.allclose(P.mass[:P.n], [1.0, 3.0, 7.0])
    b = esc.books()
    assert {f: (v["particles"], v["mass"]) for f, v in b["faces"].items()} == \
        {"west": (1, 2.0), "east": (1, 4.0), "bottom": (1, 5.0), "top": (1, 6.0)}
    assert b["outflow"] == {"particles": 2, "mass": 10.0}
    assert b["leaked"] == {"particles": 2, "mass": 7.0}
    assert esc(P) == 0 and esc.books() == b          # nothing left to take: books unchanged
    # without gravity nothing brings a splash back: over the top it has left too
    assert Escape.of(P, DX, g=0.0)(P) == 1
    # a hand-built set without a box has no escape
    assert Escape.of(Particles(2), DX) is None


def test_escape_books_survive_a_restart_bit_for_bit(tmp_path):
    # 90 steps straight against 70, a checkpoint, and 20 resumed: the splash leaves in the
    # first part (step ~62), its books come back from the checkpoint
    def build():
        return tank(((0.1, 0.16), (5.0, 6.0)))

    whole = run_nearshore(build(), params(), 1e3, max_steps=90, progress=False)
    run_nearshore(build(), params(), 1e3, max_steps=70, out_dir=tmp_path, checkpoint_every=70,
                  progress=False)
    rest = run_nearshore(None, params(), 1e3, max_steps=20, out_dir=tmp_path,
                         restart=tmp_path / "checkpoint.h5", progress=False)
    assert rest.escaped == whole.escaped and whole.escaped["particles"] == 1
    assert rest.mass_error == whole.mass_error
    assert np.array_equal(rest.particles.view("position"), whole.particles.view("position"))


SCRIPT = Path(__file__).parent / "mpi_scripts" / "escape_ranks.py"


@pytest.mark.mpi
@needs_mpiexec
def test_fluid_leaving_the_domain_on_two_ranks_is_removed_and_booked_as_on_one():
    env = dict(os.environ, NUMBA_NUM_THREADS="1", OMP_NUM_THREADS="1")
    p = subprocess.run([mpiexec(), "-n", "2", sys.executable, str(SCRIPT), "80"],
                       capture_output=True, text=True, timeout=120, env=env)
    assert p.returncode == 0, p.stdout + p.stderr
    line = [ln for ln in p.stdout.splitlines() if ln.startswith("RESULT ")]
    assert len(line) == 1, p.stdout
    r = json.loads(line[0][7:])
    e = r["escaped"]
    assert r["ranks"] == 2 and r["n"] == r["n0"] - 2
    assert e["particles"] == 2 and e["faces"]["top"]["particles"] == 1
    assert e["faces"]["bottom"]["particles"] == 1 and e["mass"] == pytest.approx(2 * M)
    assert e == r["escaped_ref"]                    # the same books as on one process
    assert abs(r["mass"] + e["mass"] - r["mass0"]) <= 1e-13 * r["mass0"]
    assert r["same_fluid_ids"] and r["max_dx"] <= 1e-13 and r["max_ddt"] <= 1e-15
