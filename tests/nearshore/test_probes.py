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
    """One layer of wall particles on the plane x = 1 (a building's west face), pressure p
    and load pressure p (what the face force sums)."""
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
    parts = FakeParticles(allpos, kind=np.ones(3 * n), pressure=np.full(3 * n, p), face=face,
                          load_pressure=np.full(3 * n, p))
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
    parts.load_pressure[: parts.n] = p
    parts.pressure[: parts.n] = 3 * p          # the wall particles' own p_w is not the load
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
                        face=parts.view("face")[mask], load_pressure=parts.view("load_pressure")[mask])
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
    parts.load_pressure[: parts.n] = 1000.0 + 500.0 * rng.random(parts.n)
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


# ------------------------------------------------------------------ issue 15: what a sensor reads
def _one_sided_cloud(dim, dx=0.02, layers=4, width=0.2):
    """Fluid on the lattice in x > 0 only (a wall face at x = 0), cell centres dx/2 off it."""
    axes = [np.arange(dx / 2, layers * dx, dx)] + [np.arange(dx / 2, width, dx)] * (dim - 1)
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, dim)
    return grid


def _unclamped_fit(pos, p, x, h):
    """The first-order MLS fit of the module docstring, by numpy, without the clamp; and the
    range of the pressures in its support."""
    r = np.linalg.norm(pos - x, axis=1) / h
    w = np.where(r < 2, (1 - r / 2) ** 4 * (2 * r + 1), 0.0)
    B = np.column_stack([np.ones(len(pos)), (pos - x) / h])
    c = np.linalg.solve((B * w[:, None]).T @ B, (B * w[:, None]).T @ p)
    return c[0], p[w > 0].min(), p[w > 0].max()


@pytest.mark.parametrize("dim", [2, 3])
def test_wall_probe_never_reads_outside_the_pressures_it_interpolates(dim):
    """An impact's pressure on one side of a wall, peaked at the face and decaying into the
    water over a spacing, with particle noise: the linear fit, extrapolating to the face,
    leaves the range of its data (checked here by numpy); the probe's reading is clamped
    into [min, max] of the particles in its support."""
    dx, h = 0.02, 0.028
    pos = _one_sided_cloud(dim, dx)
    rng = np.random.default_rng(7)
    at = np.array([0.0] + [0.1] * (dim - 1))
    hits = 0
    for trial in range(20):
        p = 8000.0 * np.exp(-pos[:, 0] / dx) + 300.0 * rng.random(len(pos))
        fit, lo, hi = _unclamped_fit(pos, p, at, h)
        parts = FakeParticles(pos, pressure=p, mass=np.full(len(pos), RHO * dx ** dim))
        probes = Probes([{"name": "P1", "kind": "pressure", "at": at.tolist()}], parts, dx, h)
        probes.sample(parts, 0.0)
        got = probes.pressure[0, 0]
        assert lo <= got <= hi
        assert probes.pressure_support_min[0, 0] == lo and probes.pressure_support_max[0, 0] == hi
        if not lo <= fit <= hi:
            hits += 1
            assert got == pytest.approx(min(max(fit, lo), hi), rel=1e-9)
        else:
            assert got == pytest.approx(fit, rel=1e-9)
    assert hits >= 10, hits           # the clamp did act: the fit alone leaves the range


@pytest.mark.parametrize("dim", [2, 3])
def test_wall_probe_reads_hydrostatic_exactly_and_half_a_spacing_into_the_water(dim):
    """p = rho g (H - z) + b x (hydrostatic plus a gradient normal to the wall, x into the
    water): the fit is exact for a linear field, and here its face value lies within the
    range of its support (the hydrostatic spread over 2h in z exceeds b dx/2), so the clamp
    leaves it alone: the face and the fluid-side reading (dx/2 along the normal) are exact."""
    dx, h, H, b = 0.02, 0.028, 0.5, 2000.0
    pos = _one_sided_cloud(dim, dx, layers=6, width=0.4)
    z = pos[:, -1]
    exact = lambda x, zz: RHO * G * (H - zz) + b * x
    parts = FakeParticles(pos, pressure=exact(pos[:, 0], z), mass=np.full(len(pos), RHO * dx ** dim))
    mid = [0.2] * (dim - 2)
    zp = 0.2
    plain = Probes([{"name": "flat", "kind": "pressure", "at": [0.0] + mid + [zp], "normal": [1.0] + [0.0] * (dim - 1)}],
                   parts, dx, h)
    plain.sample(parts, 0.0)
    side = plain.pressure_fluid_side[0, 0]
    assert side == pytest.approx(exact(0.5 * dx, zp), rel=1e-9)
    assert plain.pressure[0, 0] == pytest.approx(exact(0.0, zp), rel=1e-9)
    # no normal gradient (b = 0): the face value is the hydrostatic one, to round-off
    parts.pressure[: parts.n] = exact(0.0, z)
    hyd = Probes([{"name": "h", "kind": "pressure", "at": [0.0] + mid + [zp]}], parts, dx, h)
    hyd.sample(parts, 0.0)
    assert hyd.pressure[0, 0] == pytest.approx(RHO * G * (H - zp), rel=1e-9)
    assert np.isnan(hyd.pressure_fluid_side[0, 0])     # no normal, no fluid-side reading


def test_sensor_bandwidth_is_a_first_order_low_pass_exact_for_any_step_sequence(tmp_path):
    """A step from 1 kPa to 2 kPa at t = 0, read through bandwidth_hz = f_c at uneven
    steps: the reading is 2 - exp(-t / tau) kPa, tau = 1 / (2 pi f_c), exactly (the sensor
    sees the raw value held over each step); the raw series is kept beside it."""
    tank = _hydrostatic_tank(2)
    fc = 20.0
    tau = 1.0 / (2 * np.pi * fc)
    specs = [{"name": "s", "kind": "pressure", "at": [0.2, 0.2], "bandwidth_hz": fc},
             {"name": "raw", "kind": "pressure", "at": [0.2, 0.2]}]
    probes = Probes(specs, tank, 0.02, 0.026)
    tank.pressure[: tank.n] = 1000.0
    probes.sample(tank, 0.0)
    tank.pressure[: tank.n] = 2000.0
    ts = np.cumsum(np.random.default_rng(2).uniform(1e-4, 4e-3, 60))
    for t in ts:
        probes.sample(tank, t)
    got = probes.pressure[1: probes.count, 0]
    want = 2000.0 - 1000.0 * np.exp(-(ts - ts[0]) / tau) * np.exp(-ts[0] / tau)
    assert got == pytest.approx(want, rel=1e-9)
    assert probes.pressure_unfiltered[1: probes.count, 0] == pytest.approx(np.full(len(ts), 2000.0))
    assert probes.pressure[1: probes.count, 1] == pytest.approx(np.full(len(ts), 2000.0))
    # restart: the filter's state is the last reading, carried by state()
    other = Probes(specs, tank, 0.02, 0.026)
    other.load_state(probes.state())
    other.sample(tank, ts[-1] + 0.01)
    probes.sample(tank, ts[-1] + 0.01)
    assert other.pressure[other.count - 1, 0] == probes.pressure[probes.count - 1, 0]
    with xr.open_dataset(probes.write(tmp_path / "probes.nc")) as ds:
        assert ds["bandwidth_hz"].values[0] == fc and np.isnan(ds["bandwidth_hz"].values[1])
        assert ds["pressure_unfiltered"].dims == ("time", "probe")
    with pytest.raises(ValueError, match="'s'.*bandwidth_hz"):
        Probes([{"name": "s", "kind": "pressure", "at": [0.2, 0.2], "bandwidth_hz": -1.0}], tank, 0.02, 0.026)
    with pytest.raises(ValueError, match="'s'.*normal"):
        Probes([{"name": "s", "kind": "pressure", "at": [0.2, 0.2], "normal": [0.0, 0.0]}], tank, 0.02, 0.026)


def test_pressure_probe_inside_a_solid_or_outside_the_domain_is_refused_with_its_name():
    from nearshore.probe_sites import check_probe_sites, wall_normal_at
    from nearshore.walls import terrain_height
    box = {"min": [0.6635, 0.2955, 0.0], "max": [0.8245, 0.6985, 0.161]}
    b1 = {"name": "B1", "min": [1.4, 0.2, 0.0], "max": [1.85, 0.6, 0.3], "wall": 0.075,
          "openings": [{"face": "east", "min": [1.775, 0.34, 0.0], "max": [1.85, 0.46, 0.2]}],
          "inner_walls": [{"min": [1.6, 0.275, 0.0], "max": [1.65, 0.525, 0.225]}]}
    geo = dict(dim=3, domain_min=[0, 0, 0], domain_max=[3.22, 1.0, 1.0], obstacles=[box],
               buildings=[b1], terrain=None)
    ok = [[0.8245, 0.471, 0.021],        # Kleefsman's P1: on the box face
          [1.84, 0.4, 0.05],             # in the door
          [1.5, 0.4, 0.05],              # in the room
          [1.85, 0.25, 0.1]]             # on the outer face
    check_probe_sites([{"name": f"ok{k}", "at": a} for k, a in enumerate(ok)], **geo)
    for name, at, what in (("in_box", [0.7, 0.4, 0.1], "obstacle 0"),
                           ("in_wall", [1.83, 0.25, 0.1], "building B1 .wall"),
                           ("in_roof", [1.5, 0.4, 0.29], "building B1 .wall"),
                           ("in_partition", [1.62, 0.4, 0.1], "inner wall 0"),
                           ("outside", [3.3, 0.4, 0.1], "outside the nearshore domain")):
        with pytest.raises(ValueError, match=f"'{name}'.*{what}"):
            check_probe_sites([{"name": name, "kind": "pressure", "at": at}], **geo)
    slope = terrain_height({"slope": 0.1, "shore_x": 2.0}, 3)
    with pytest.raises(ValueError, match="'buried'.*terrain"):
        check_probe_sites([{"name": "buried", "at": [0.5, 0.5, 0.1]}], **{**geo, "obstacles": [],
                                                                         "buildings": [], "terrain": slope})
    with pytest.raises(ValueError, match="'far'.*outside"):
        check_probe_sites([{"name": "far", "kind": "water_level", "at": [5.0, 0.5]}], **geo)
    # the normal of the nearest face: P1 is on the box face, 0.021 m above the floor
    kw = dict(geo, open_faces=("top",), within=0.02)
    assert wall_normal_at([0.8245, 0.471, 0.021], **kw) == pytest.approx([1.0, 0.0, 0.0])
    assert wall_normal_at([0.8, 0.5, 0.161], **kw) == pytest.approx([0.0, 0.0, 1.0])   # box top
    assert wall_normal_at([1.775, 0.3, 0.1], **kw) == pytest.approx([-1.0, 0.0, 0.0])  # room side
    assert wall_normal_at([1.86, 0.4, 0.05], **kw) is None      # in front of the door: no wall
    assert wall_normal_at([2.0, 0.5, 0.0], **kw) == pytest.approx([0.0, 0.0, 1.0])     # floor
    assert wall_normal_at([2.0, 0.5, 0.5], **kw) is None


def test_face_force_from_the_fluid_side_on_a_building_in_water_at_rest():
    """2D tank, a building with 3 dx walls and a door (z < 0.1 m) in its west wall, still
    water H = 0.2 m west of it and in its room, dry east of it; run 0.2 s, sampled with the
    solver over the last 0.1 s. Exact per unit width: west outer and inner faces (wet over
    0.1 < z < 0.2) 1/2 rho g (0.1 m)^2 = 49.05 N/m each, east inner 1/2 rho g H^2 =
    196.2 N/m, east outer 0. The room's water reaches the west wall's outer layers through
    its 3 dx thickness and the east wall from inside: only the fluid in front of a face
    counts for it (without that clause the west outer face read 58 N/m, the dry east one
    -4 N/m). Measured: force_fluid 48.1, 50.0, 196.7, 0 -- the west faces within 2 %
    (the lintel's edge rows are a tenth of their wet height), the east within 0.3 %."""
    from nearshore.eisph import EISPH, EISPHParams
    from nearshore.setup import build_particles
    dx, H = 0.01, 0.2
    b = {"name": "B1", "min": [0.25, 0.0], "max": [0.35, 0.3], "wall": 0.03,
         "openings": [{"face": "west", "min": [0.25, 0.0], "max": [0.28, 0.1]}]}
    P = build_particles(2, dx, [0.0, 0.0], [0.6, 0.35], fluid=[{"min": [0.0, 0.0], "max": [0.32, H]}],
                        buildings=[b])
    s = EISPH(P, EISPHParams(2, dx))
    names = ["B1.west.outer", "B1.west.inner", "B1.east.inner", "B1.east.outer"]
    probes = Probes([{"name": f, "kind": "force", "building": "B1", "face": f} for f in names],
                    P, dx, s.h)
    while s.time < 0.2:
        s.step()
        if s.time > 0.1:
            probes.sample(P, s.time, solver=s)
    c = probes.count
    ff = probes.force_fluid[:c].mean(axis=0)
    fw = probes.force[:c].mean(axis=0)
    low, high = 0.5 * RHO * G * 0.1 ** 2, 0.5 * RHO * G * H ** 2
    assert ff[:2] == pytest.approx([low, low], rel=0.03), ff
    assert ff[2] == pytest.approx(high, rel=0.01), ff
    assert ff[3] == 0.0 and fw[3] == 0.0
    assert fw[:3] == pytest.approx(ff[:3], rel=0.05), (fw, ff)
    # the vectors: the west outer face is pushed towards +x, the inner ones away from the room
    v = probes.force_fluid_vector[c - 1, :, 0]
    assert v[0] > 0 and v[1] < 0 and v[2] > 0


def test_fluid_side_force_on_two_ranks_with_ghosts_is_what_one_process_reads():
    """Each rank holds its own particles and, after them, the other's as ghosts (rows
    [n, rows)): every (fluid, wall) pair is counted by its fluid particle's owner, so the
    reduced force_fluid is the single-process one, the surface band's p_s included."""
    import threading
    pytest.importorskip("mpi4py")
    from nearshore.setup import build_particles
    dx = 0.05
    parts = build_particles(2, dx, [0.0, 0.0], [2.0, 1.0], fluid=[{"min": [0.0, 0.0], "max": [1.5, 0.6]}],
                            buildings=[{"name": "B1", "min": [1.2, 0.0], "max": [1.8, 0.7], "wall": 4 * dx}])
    rng = np.random.default_rng(5)
    n = parts.n
    parts.pressure[:n] = 1000.0 + 500.0 * rng.random(n)
    parts.density[:n] = 1000.0 - 80.0 * rng.random(n)      # some below 0.95 rho0: a band
    specs = [{"name": "W", "kind": "force", "building": "B1", "face": "west"},
             {"name": "Wi", "kind": "force", "building": "B1", "face": "B1.west.inner"}]
    one = Probes(specs, parts, dx, 1.4 * dx)
    one.sample(parts, 0.0)
    assert np.all(np.abs(one.force_fluid[0]) > 0)
    split = parts.view("position")[:, 0] < 1.25           # between the west wall's first two layers
    shared = ([None, None], threading.Barrier(2))
    probes = [Probes(specs, parts, dx, 1.4 * dx) for _ in range(2)]
    subsets = []
    for mine in (split, ~split):
        order = np.concatenate([np.flatnonzero(mine), np.flatnonzero(~mine)])
        sub = _subset(parts, order)
        subsets.append((sub, int(mine.sum())))
    errors = []

    def run(r):
        try:
            sub, own = subsets[r]
            rows = sub.n
            sub.n = own
            probes[r].sample(sub, 0.0, _ThreadComm(r, shared), rows=rows)
        except Exception as e:
            errors.append(e)
            shared[1].abort()

    threads = [threading.Thread(target=run, args=(r,)) for r in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors, errors
    for r in range(2):
        assert probes[r].force_fluid[0] == pytest.approx(one.force_fluid[0], rel=1e-10)
        assert probes[r].force[0] == pytest.approx(one.force[0], rel=1e-12)
