"""benchmarks/seed_site.toml, the scene at the seed's size (issue 16): it loads, nothing refuses
it (scene checks, the plan, 100 MPI ranks), and the planner's particle count of it, made on a
coarse lattice and scaled back, agrees with the run's builder counted on a finer one.

Fast (a few seconds): the scene is planned at its own 0.30 m spacing (the planner counts it at
~4.7 m) and the count comparison runs at 0.9 m, the coarsest spacing its 0.9 m walls allow.
"""
import importlib.util
import pathlib

import pytest

from cases.pipeline import mpi_refusal
from cases.planner import make_plan, nearshore_estimate
from cases.counts import built_counts
from cases.stage_nearshore import mpi_layout

ROOT = pathlib.Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def seed_site():
    spec = importlib.util.spec_from_file_location("seed_site", ROOT / "benchmarks" / "seed_site.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def folder(seed_site, tmp_path_factory):
    d = tmp_path_factory.mktemp("seed_site")
    seed_site.scene_file(d)
    return d


def test_the_scene_loads_and_nothing_refuses_it(seed_site, folder):
    scene = seed_site.load(folder)
    near = scene.nearshore
    assert near.spacing == 0.3
    assert [b - a for a, b in zip(near.domain_min, near.domain_max)][:2] == [537.0, 326.0]
    assert {b.name for b in near.buildings} == {"main", "turbine", "pump_house", "admin"}
    main = next(b for b in near.buildings if b.name == "main")
    assert len(main.inner_walls) >= 4 and len(main.openings) >= 3
    plan = make_plan(scene)
    for stage in ("offshore", "nearshore", "loads"):
        assert plan.runs(stage), plan.stages[stage]
    # no thin-wall warning on the loaded building at 0.30 m (1.2 m walls = 4 particles)
    assert plan.loads.warning is None
    # the seed's 100 domains: not refused, and a 10 x 10 grid of near-square pieces
    assert mpi_refusal(scene, plan, None, 100) is None
    assert mpi_layout(scene, 100) == (10, 10)
    # the planner's sizing: millions of particles, a cluster's worth of ranks
    st = plan.nearshore.estimate
    assert 5e6 < st.particles < 5e7
    assert st.ranks_for_1h > 10


def test_planner_counts_within_a_stated_factor_of_the_builder(seed_site, folder):
    """The planner counts a large site on a lattice of at most 120 k points (here ~4.5 m) and
    scales fluid by f^3, walls by f^2; the builder at ~1.9 m (a 1 M-point lattice), scaled
    the same way, is the closer count. Walls (terrain, side walls, buildings: the bulk) must
    agree within 10 %; the fluid, the beach's wedge only 1-4 coarse particles deep, within a
    factor of 2.5 either way (counted at 0.9 m itself it is 88 k; the coarse counts range
    over 45-98 k with the counting spacing, the lattice's staircase on a 1:25 bed)."""
    scene = seed_site.load(folder, ["nearshore.spacing=0.9"])
    plan = nearshore_estimate(scene)
    assert plan.counted_at_spacing > 3.0
    built = built_counts(scene, max_points=1_000_000)
    assert built["spacing"] < 2.5
    assert plan.wall_particles == pytest.approx(built["wall"], rel=0.10)
    total = built["wall"] + built["fluid"]
    assert plan.particles == pytest.approx(total, rel=0.10)
    ratio = plan.fluid_particles / built["fluid"]
    assert 1 / 2.5 < ratio < 2.5
