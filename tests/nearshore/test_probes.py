"""Probes against fields made by hand: hydrostatic pressure, a flat water surface, p A on a face."""
import numpy as np
import pytest
import xarray as xr

from nearshore.probes import Probes
from tests.nearshore.test_output import FakeParticles

RHO, G = 1000.0, 9.81


def _hydrostatic_tank(dim, dx=0.02, depth=0.4, width=0.4):
    """Fluid on a lattice, cell centres from dx/2 to depth - dx/2, p = rho g (H - z)."""
    axes = [np.arange(dx / 2, width, dx)] * (dim - 1) + [np.arange(dx / 2, depth, dx)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, dim)
    p = RHO * G * (depth - grid[:, -1])
    return FakeParticles(grid, pressure=p, mass=np.full(len(grid), RHO * dx**dim))


@pytest.mark.parametrize("dim", [2, 3])
def test_interpolated_pressure_is_hydrostatic_within_one_percent(dim):
    dx, depth = 0.02, 0.4
    tank = _hydrostatic_tank(dim, dx, depth)
    h = 1.3 * dx
    zs = [0.011, 0.05, 0.123, 0.2, 0.31, depth - 3 * dx]      # bottom (truncated support) to near the top
    plan = [0.2] if dim == 2 else [0.2, 0.137]
    specs = [{"name": f"p{k}", "kind": "pressure", "at": plan + [z]} for k, z in enumerate(zs)]
    probes = Probes(specs, tank, dx, h)
    probes.sample(tank, 0.0)
    exact = RHO * G * (depth - np.array(zs))
    err = np.abs(probes.pressure[0] - exact) / exact
    assert err.max() < 0.01, err
    # the free surface is the top of the highest particle layer
    assert probes.water_level[0] == pytest.approx(np.full(len(zs), depth), abs=1e-12)


def test_pressure_at_a_dry_point_is_zero_and_water_level_of_dry_ground_is_nan():
    tank = _hydrostatic_tank(2)
    specs = [{"name": "air", "kind": "pressure", "at": [0.2, 0.9]},
             {"name": "dry", "kind": "water_level", "at": [3.0]},
             {"name": "wet", "kind": "water_level", "at": [0.1]}]
    probes = Probes(specs, tank, 0.02, 0.026)
    probes.sample(tank, 0.0)
    assert probes.pressure[0, 0] == 0.0
    assert np.isnan(probes.water_level[0, 1])
    assert np.isnan(probes.pressure[0, 2])                  # a level gauge has no pressure
    assert probes.water_level[0, 2] == pytest.approx(0.4)


def _wall_face(dim, p, dx=0.01, size=(0.3, 0.2)):
    """One layer of wall particles on the plane x = 1 (a building's west face), pressure p."""
    if dim == 3:
        ys, zs = np.meshgrid(np.arange(dx / 2, size[0], dx), np.arange(dx / 2, size[1], dx), indexing="ij")
        pos = np.stack([np.ones(ys.size), ys.ravel(), zs.ravel()], axis=1)
        area, normal = dx * dx, [-1.0, 0.0, 0.0]
    else:
        zs = np.arange(dx / 2, size[1], dx)
        pos = np.stack([np.ones(zs.size), zs], axis=1)
        area, normal = dx, [-1.0, 0.0]
    n = len(pos)
    # the tag covers the outer half of a thick wall: two more layers behind carry it too,
    # with the same (extrapolated) pressure, and must not count
    allpos = np.concatenate([pos, pos + np.eye(dim)[0] * dx, pos + np.eye(dim)[0] * 2 * dx])
    face = np.zeros(3 * n, int)
    parts = FakeParticles(allpos, kind=np.ones(3 * n), pressure=np.full(3 * n, p), face=face)
    parts.faces = [{"name": "B1.west.outer", "building": "B1", "side": "west",
                    "normal": normal, "area_per_particle": area},
                   {"name": "B1.west.inner", "building": "B1", "side": "west",
                    "normal": [-c for c in normal], "area_per_particle": area}]
    return parts


@pytest.mark.parametrize("dim", [2, 3])
def test_force_of_uniform_pressure_on_a_face_is_p_times_area(dim, tmp_path):
    p = 2500.0
    parts = _wall_face(dim, p)
    probes = Probes([{"name": "F", "kind": "force", "building": "B1", "face": "west"},
                     {"name": "g", "kind": "pressure", "at": [0.5] * dim}], parts, 0.01, 0.013)
    probes.sample(parts, 0.0)
    probes.sample(parts, 0.1)
    area = 0.3 * 0.2 if dim == 3 else 0.2            # per unit width in 2D
    assert probes.force[:2, 0] == pytest.approx([p * area] * 2, rel=1e-12)
    # water on the west face pushes the building towards +x
    expect = np.zeros(dim)
    expect[0] = p * area
    assert probes.force_vector[1, 0] == pytest.approx(expect, rel=1e-12)
    path = probes.write(tmp_path / "probes.nc")
    with xr.open_dataset(path) as ds:
        assert ds["force"].dims == ("time", "face")
        assert ds["pressure"].dims == ("time", "probe")
        assert ds["water_level"].dims == ("time", "probe")
        assert list(ds["face"].values) == ["F"] and list(ds["probe"].values) == ["g"]
        assert ds["force"].values[1, 0] == pytest.approx(p * area)
    with xr.open_dataset(path, decode_times=False) as ds:
        assert list(ds["time"].values) == [0.0, 0.1]        # seconds since the start
        assert ds["time"].attrs["units"].startswith("seconds since ")


def test_probe_arrays_grow_past_their_first_capacity_and_restore_from_state():
    tank = _hydrostatic_tank(2)
    probes = Probes([{"name": "w", "kind": "water_level", "at": [0.2]}], tank, 0.02, 0.026, capacity=2)
    for k in range(5):
        probes.sample(tank, 0.1 * k)
    assert probes.count == 5 and probes.time[:5] == pytest.approx(0.1 * np.arange(5))
    other = Probes([{"name": "w", "kind": "water_level", "at": [0.2]}], tank, 0.02, 0.026)
    other.load_state(probes.state())
    other.sample(tank, 0.5)
    assert other.count == 6 and np.all(other.water_level[:6, 0] == pytest.approx(0.4))


def test_bad_probe_specs_are_refused_with_the_name():
    tank = _hydrostatic_tank(2)
    with pytest.raises(ValueError, match="kind"):
        Probes([{"name": "a", "kind": "velocity", "at": [0, 0]}], tank, 0.02, 0.026)
    with pytest.raises(ValueError, match="'a'.*at"):
        Probes([{"name": "a", "kind": "pressure", "at": [0, 0, 0]}], tank, 0.02, 0.026)
    with pytest.raises(ValueError, match="twice"):
        Probes([{"name": "a", "at": [0, 0]}, {"name": "a", "at": [0, 1]}], tank, 0.02, 0.026)
    with pytest.raises(ValueError, match="no face"):
        Probes([{"name": "f", "kind": "force", "building": "B9", "face": "west"}], tank, 0.02, 0.026)
    with pytest.raises(ValueError, match="spacing"):
        Probes([], tank, 0.0, 0.026)


@pytest.mark.parametrize("dim", [2, 3])
def test_force_on_a_generated_building_face_is_p_times_its_area(dim):
    """Walls from nearshore.setup: a building with 4 dx thick walls (two tagged layers per
    face), uniform wall pressure p: the west face carries p times its area, not twice."""
    from nearshore.setup import build_particles
    dx, p = 0.05, 1200.0
    if dim == 3:
        dmin, dmax = [0.0, 0.0, 0.0], [2.0, 1.0, 1.0]
        b = {"name": "B1", "min": [1.0, 0.1, 0.0], "max": [1.8, 0.9, 0.7], "wall": 4 * dx}
        fluid, area = [{"min": [0.0, 0.0, 0.0], "max": [0.5, 1.0, 0.5]}], 0.8 * 0.7
    else:
        dmin, dmax = [0.0, 0.0], [2.0, 1.0]
        b = {"name": "B1", "min": [1.0, 0.0], "max": [1.8, 0.7], "wall": 4 * dx}
        fluid, area = [{"min": [0.0, 0.0], "max": [0.5, 0.5]}], 0.7
    parts = build_particles(dim, dx, dmin, dmax, fluid=fluid, buildings=[b])
    parts.pressure[: parts.n] = p
    probes = Probes([{"name": "west", "kind": "force", "building": "B1", "face": "west"}],
                    parts, dx, 1.3 * dx)
    probes.sample(parts, 0.0)
    assert probes.force[0, 0] == pytest.approx(p * area, rel=1e-9)
    assert probes.force_vector[0, 0, 0] == pytest.approx(p * area, rel=1e-9)   # pushes towards +x


class _ThreadComm:
    """Two 'ranks' as threads: Allreduce as mpi4py does it, over a shared buffer list."""

    def __init__(self, rank, shared):
        self.rank, self.size, self.shared = rank, 2, shared

    def Allreduce(self, send, recv, op):
        from mpi4py import MPI
        bufs, barrier = self.shared
        bufs[self.rank] = np.array(send, copy=True)
        barrier.wait()
        stack = np.stack(bufs)
        fn = stack.sum if op == MPI.SUM else stack.max if op == MPI.MAX else stack.min
        assert op in (MPI.SUM, MPI.MAX, MPI.MIN)
        recv[...] = fn(axis=0)
        barrier.wait()


def _subset(parts, mask):
    sub = FakeParticles(parts.view("position")[mask], kind=parts.view("kind")[mask],
                        pressure=parts.view("pressure")[mask], mass=parts.view("mass")[mask],
                        face=parts.view("face")[mask])
    sub.density[: sub.n] = parts.view("density")[mask]
    sub.faces = parts.faces
    return sub


def test_probes_on_two_ranks_read_what_one_process_reads():
    """Particles split across two ranks through a gauge's support and a building face:
    the reduced sums give the single-process values (to round-off of the sum order)."""
    import threading
    from nearshore.setup import build_particles
    dx = 0.05
    parts = build_particles(2, dx, [0.0, 0.0], [2.0, 1.0], fluid=[{"min": [0.0, 0.0], "max": [1.0, 0.6]}],
                            buildings=[{"name": "B1", "min": [1.2, 0.0], "max": [1.8, 0.7], "wall": 4 * dx}])
    rng = np.random.default_rng(3)
    parts.pressure[: parts.n] = 1000.0 + 500.0 * rng.random(parts.n)
    specs = [{"name": "p", "kind": "pressure", "at": [0.5, 0.1]},
             {"name": "w", "kind": "water_level", "at": [0.5]},
             {"name": "F", "kind": "force", "building": "B1", "face": "roof"}]
    one = Probes(specs, parts, dx, 1.3 * dx)
    one.sample(parts, 0.0)
    cut = parts.view("position")[:, 0] < 0.5            # through the gauge and (x = 1.5) ...
    cut2 = parts.view("position")[:, 0] < 1.5           # ... through the roof
    for split in (cut, cut2):
        shared = ([None, None], threading.Barrier(2))
        probes = [Probes(specs, parts, dx, 1.3 * dx) for _ in range(2)]
        subsets = [_subset(parts, split), _subset(parts, ~split)]
        errors = []

        def run(r):
            try:
                probes[r].sample(subsets[r], 0.0, _ThreadComm(r, shared))
            except Exception as e:          # surface a rank's failure in the test
                errors.append(e)
                shared[1].abort()

        threads = [threading.Thread(target=run, args=(r,)) for r in range(2)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        assert not errors, errors
        for r in range(2):
            assert probes[r].pressure[0, 0] == pytest.approx(one.pressure[0, 0], rel=1e-12)
            assert probes[r].water_level[0, 1] == one.water_level[0, 1]
            assert probes[r].force[0, 0] == pytest.approx(one.force[0, 0], rel=1e-12)
    assert one.force[0, 0] > 0 and one.pressure[0, 0] > 0
