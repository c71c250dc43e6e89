"""The planner's particle count (cases.planner.nearshore_estimate) against the particles the
run's builder makes at the start (cases.stage_nearshore.particle_setup, at the scene's
spacing), for the scenes that are more than a box of water: still water over terrain
(coupled_beach, plant), obstacles and buildings. The box below z = 0 with walls on its whole
outline planned coupled_beach at 32,348 particles against the 7,050 built, 4.6x, and its
wall time at 0.24x the run's (README, the planner against the run)."""
import subprocess
import sys

import pytest

from cases import counts
from cases.bundled import bundled_scenes
from cases.planner import _plain_box, nearshore_estimate
from cases.scene import load_scene

NOT_BOXES = sorted(n for n, path in bundled_scenes().items()
                   if (s := load_scene(path)).nearshore is not None and not _plain_box(s.nearshore))


def _built(scene):
    from nearshore.particles import FLUID, WALL

    from cases.stage_nearshore import particle_setup
    p, _ = particle_setup(scene)
    return p.n, p.count(FLUID), p.count(WALL)


def test_coupled_beachs_planned_particles_are_the_builders():
    """At the scene's spacing (0.005 m): 4,030 fluid and 3,020 wall particles built; within 10 %
    each (the old estimate, 26,000 fluid and 6,348 wall, fails both)."""
    scene = load_scene(bundled_scenes()["coupled_beach"])
    n, fluid, wall = _built(scene)
    est = nearshore_estimate(scene)
    assert est.particles == pytest.approx(n, rel=0.10)
    assert est.fluid_particles == pytest.approx(fluid, rel=0.10)
    assert est.wall_particles == pytest.approx(wall, rel=0.10)


def test_a_large_site_is_counted_coarser_and_scaled_back(monkeypatch):
    """With the plan's lattice capped at 3,000 points the count is made at about 6x the
    spacing (fluid x f^2, walls x f in 2D) and still within 10 % of the fine build (measured
    0.5 % fluid, 3 % walls at 6x)."""
    scene = load_scene(bundled_scenes()["coupled_beach"])
    n, fluid, wall = _built(scene)
    monkeypatch.setattr(counts, "MAX_PLAN_LATTICE", 3_000)
    est = nearshore_estimate(scene)
    assert est.counted_at_spacing >= 4 * scene.nearshore.spacing
    assert est.particles == pytest.approx(n, rel=0.10)
    assert est.fluid_particles == pytest.approx(fluid, rel=0.10)
    assert est.wall_particles == pytest.approx(wall, rel=0.10)


@pytest.mark.parametrize("name", NOT_BOXES)
def test_every_bundled_site_beyond_a_box_is_counted_as_built(name):
    scene = load_scene(bundled_scenes()[name])
    n, _, _ = _built(scene)
    assert nearshore_estimate(scene).particles == pytest.approx(n, rel=0.10)


def test_counting_the_particles_loads_no_kernels_and_no_plotting():
    """`sojo plan` stays a plan: building the particles imports numpy and scipy, not numba,
    the solver's kernels, landlab or matplotlib."""
    code = (
        "import sys\n"
        "from cases.bundled import bundled_scenes\n"
        "from cases.scene import load_scene\n"
        "from cases.planner import nearshore_estimate\n"
        "scene = load_scene(bundled_scenes()['coupled_beach'])\n"
        "before = set(sys.modules)\n"
        "nearshore_estimate(scene)\n"
        "print(' '.join(sorted(set(sys.modules) - before)))\n")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                       timeout=120)
    new = p.stdout.split()
    assert "nearshore.setup" in new
    heavy = [m for m in new if m.split(".")[0] in ("numba", "llvmlite", "landlab", "matplotlib")
             or m in ("nearshore.eisph", "nearshore.pressure", "nearshore.momentum",
                      "nearshore.kernels", "nearshore.neighbours")]
    assert not heavy, heavy
