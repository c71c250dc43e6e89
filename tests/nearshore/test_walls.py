"""Wall particles from geometry: layers, faces, openings; no fluid particle crosses a wall."""
import math

import numpy as np
import pytest

from nearshore.eisph import EISPH, EISPHParams
from nearshore.particles import FLUID, WALL
from nearshore.setup import build_particles
from nearshore.walls import Lattice, site_lattice, terrain_height

from .wall_tools import sample_between

RHO0, G = 1000.0, 9.81


def test_domain_walls_have_three_layers_and_top_is_open():
    dx = 0.1
    P = build_particles(2, dx, [0, 0], [1.0, 1.0], fluid=[{"min": [0, 0], "max": [1, 0.5]}])
    w = P.kind[: P.n] == WALL
    xw = P.position[: P.n][w]
    assert np.isclose(xw[:, 1].min(), -0.25) and np.isclose(xw[:, 0].min(), -0.25)
    assert xw[:, 1].max() < 1.0 + 1e-9          # no lid
    n = P.normal[: P.n][w]
    bottom = (xw[:, 1] < 0) & (xw[:, 0] > 0.2) & (xw[:, 0] < 0.8)
    assert np.allclose(n[bottom], [0, 1], atol=1e-6)


def test_building_faces_are_tagged_and_openings_are_empty():
    dx = 0.02
    b = {"name": "B1", "min": [0.4, 0.2, 0.0], "max": [0.8, 0.6, 0.3], "wall": 0.04,
         "openings": [{"face": "west", "min": [0.4, 0.35, 0.0], "max": [0.44, 0.45, 0.2]}]}
    lat = Lattice(3, dx, [0, 0, 0], [1, 1, 0.5])
    lat.add_building(b)
    names = [f["name"] for f in lat.faces]
    assert "B1.west.outer" in names and "B1.roof.inner" in names
    p = lat.points
    door = (p[:, 0] > 0.4) & (p[:, 0] < 0.44) & (p[:, 1] > 0.36) & (p[:, 1] < 0.44) & (p[:, 2] < 0.19)
    assert door.any() and not lat.solid[door].any()
    west = lat.solid & (p[:, 0] < 0.42) & (p[:, 1] > 0.25) & (p[:, 1] < 0.3)
    tags = {lat.faces[i]["name"] for i in lat.face[west]}
    assert tags == {"B1.west.outer"}
    inner = lat.solid & (p[:, 0] > 0.42) & (p[:, 0] < 0.44) & (p[:, 1] > 0.25) & (p[:, 1] < 0.3) \
        & (p[:, 2] < 0.25)
    assert {lat.faces[i]["name"] for i in lat.face[inner]} == {"B1.west.inner"}
    i = names.index("B1.west.outer")
    assert lat.faces[i]["normal"] == [-1.0, 0.0, 0.0]


def test_a_wall_one_layer_thick_is_tagged_on_its_outer_face():
    """A 1.5 m wall at 1.4 m spacing holds one lattice layer, 1.3 m from the outer plane:
    it is the outer face (the flood outside loads it), not the inner one by position."""
    dx = 1.4
    b = {"name": "main", "min": [-40.0, -12.0, 2.0], "max": [-16.0, 12.0, 14.0], "wall": 1.5}
    lat = Lattice(3, dx, [-60.0, -25.0, -5.0], [90.0, 25.0, 12.0])
    lat.add_building(b)
    p = lat.points
    east = lat.solid & (p[:, 0] > -17.5) & (p[:, 0] < -16.0) & (np.abs(p[:, 1]) < 10) & (p[:, 2] < 13)
    assert np.unique(np.round(p[east, 0], 6)).size == 1          # one layer across
    assert {lat.faces[i]["name"] for i in lat.face[east]} == {"main.east.outer"}


def test_a_wall_one_layer_thick_has_its_faces_normal():
    """The plant's main building at 1.5 m spacing: its 1.5 m walls are one lattice layer
    across, where the signed distance is the same on both sides and its gradient runs along
    the wall (the east face read (0.03, 0.13, 0.99) and (0.45, 0.89, 0)). Away from the
    edges every face point carries its face's normal; the edges keep the diagonal one."""
    dx = 1.5
    b = {"name": "main", "min": [-40.0, -12.0, 2.0], "max": [-16.0, 12.0, 14.0], "wall": 1.5}
    lat = Lattice(3, dx, [-60.0, -25.0, -5.0], [90.0, 25.0, 12.0])
    lat.add_building(b)
    nrm, p = lat.normals(), lat.points
    names = [f["name"] for f in lat.faces]
    mid = lat.solid & (np.abs(p[:, 1]) < 10.0) & (p[:, 2] > 3.0) & (p[:, 2] < 12.0)
    for side, axis, sign in (("east", 0, 1.0), ("west", 0, -1.0)):
        on = mid & (lat.face == names.index(f"main.{side}.outer"))
        assert on.sum() >= 40
        want = np.zeros(3)
        want[axis] = sign
        np.testing.assert_allclose(nrm[on], np.broadcast_to(want, (int(on.sum()), 3)), atol=1e-12)
    roof = lat.solid & (lat.face == names.index("main.roof.outer")) & (np.abs(p[:, 1]) < 10.0) \
        & (p[:, 0] > -38.0) & (p[:, 0] < -18.0)
    np.testing.assert_allclose(nrm[roof], np.broadcast_to([0.0, 0.0, 1.0], (int(roof.sum()), 3)),
                               atol=1e-12)
    edge = lat.solid & (lat.face >= 0) & (np.abs(p[:, 0] + 17.25) < 1e-9) & (p[:, 2] > 13.0) \
        & (np.abs(p[:, 1]) < 10.0)
    assert edge.any() and np.all(np.abs(nrm[edge, 0]) > 0.5) and np.all(nrm[edge, 2] > 0.5)


def test_water_against_a_wall_one_layer_thick_loads_it_and_stays_out():
    """2D: still water 0.2 m deep (10 layers) against a building whose wall is one spacing
    thick, the room dry, 0.15-0.3 s: the outer face's load, sum p_load dx over its wet
    layer, against 1/2 rho0 g H^2, and the water that got past the face. Measured: 0.794
    and 5 particles (a wall 1.5 or 3 spacings thick: 0.998 / 1.003 and none); with the
    normals along the wall it was 0.218 and 34. What one layer still misses is the thin
    wall's known limit: the support reaches through it into the dry room."""
    dx, depth = 0.02, 0.2
    P = build_particles(2, dx, [0, 0], [1.0, 0.4], fluid=[{"min": [0, 0], "max": [0.4, depth]}],
                        buildings=[{"name": "B1", "min": [0.4, 0.0], "max": [0.8, 0.3],
                                    "wall": dx}])
    s = EISPH(P, EISPHParams(2, dx))
    face_id = [f["name"] for f in P.faces].index("B1.west.outer")

    def load():
        n = P.n
        face = (P.kind[:n] == WALL) & (P.face[:n] == face_id)
        xf = P.position[:n][face]
        wet = xf[:, 0] < xf[:, 0].min() + 0.5 * dx
        return P.load_pressure[:n][face][wet].sum() * dx

    loads = sample_between(s, 0.15, 0.3, load)
    n = P.n
    past = (P.kind[:n] == FLUID) & (P.position[:n, 0] > 0.4)
    assert np.mean(loads) > 0.75 * 0.5 * RHO0 * G * depth ** 2
    assert past.sum() <= 10


def test_terrain_slope_and_dem_give_the_same_walls():
    dx = 0.05
    x = np.linspace(-2, 3, 101)                 # covers the lattice and its wall layers
    a = Lattice(2, dx, [-1, -0.5], [2, 0.5])
    a.add_terrain({"slope": 0.2, "shore_x": 0.513})
    b = Lattice(2, dx, [-1, -0.5], [2, 0.5])
    b.add_terrain({"x": x, "z": 0.2 * (0.513 - x)})
    assert np.array_equal(a.solid, b.solid)


def test_column_collapse_into_a_building_with_a_door_floods_its_room_without_leaks():
    dx = 0.01
    bld = {"name": "B1", "min": [0.45, 0.0], "max": [0.65, 0.15], "wall": 0.03,
           "openings": [{"face": "west", "min": [0.45, 0.0], "max": [0.48, 0.08]}]}
    P = build_particles(2, dx, [0, 0], [0.8, 0.4], fluid=[{"min": [0, 0], "max": [0.2, 0.3]}],
                        buildings=[bld])
    s = EISPH(P, EISPHParams(2, dx))
    while s.time < 0.45:
        s.step()
    f = P.kind[: P.n] == FLUID
    x = P.position[: P.n][f]
    in_room = (x[:, 0] > 0.48) & (x[:, 0] < 0.62) & (x[:, 1] < 0.12)
    assert in_room.sum() > 20
    in_wall = ((x[:, 0] > 0.45) & (x[:, 0] < 0.48) & (x[:, 1] > 0.085) & (x[:, 1] < 0.15)) | \
              ((x[:, 0] > 0.62) & (x[:, 0] < 0.65) & (x[:, 1] < 0.15))
    assert not in_wall.any()
    assert x[:, 1].min() > 0.0 and x[:, 0].min() > 0.0 and x[:, 0].max() < 0.8


def _terrain_columns(lat, wall):
    """{plan x: sorted z of the terrain's wall particles} of a 2D lattice."""
    cols = {}
    for (x, z) in lat.points[wall & lat.terrain_solid]:
        cols.setdefault(round(x, 9), []).append(z)
    return {x: np.sort(z) for x, z in cols.items()}


def test_terrain_following_walls_put_the_top_layer_half_a_spacing_under_the_bed():
    """On a 1:5 slope the staircase's top wall layer stands 0 .. dx below the bed; the
    following walls' top layer lies exactly dx/2 under z_t(x) in every column of the domain,
    the layers below it dx apart, and the water's first lattice point dx/2 over the bed."""
    dx = 0.05
    terrain = {"slope": 0.2, "shore_x": 0.513}
    z_t = terrain_height(terrain, 2)
    lat = site_lattice(2, dx, [-1, -0.5], [2, 0.5], terrain=terrain, terrain_walls="following")
    wall = lat.wall_mask()
    inside_cols = {x: z for x, z in _terrain_columns(lat, wall).items() if -1 <= x <= 2}
    assert len(inside_cols) == 60
    for x, z in inside_cols.items():
        zt = float(z_t(np.array([[x]]))[0])
        if zt < -0.5:            # under the floor: the floor's own walls
            continue
        assert abs(z[-1] - (zt - 0.5 * dx)) < 1e-12
        assert np.allclose(np.diff(z), dx, atol=1e-12)
    free = lat.inside & ~lat.solid
    x, z = lat.points[free].T
    first = np.array([z[x == xc].min() for xc in np.unique(x)])
    zt = z_t(np.unique(x)[:, None])
    above = zt > -0.5
    assert np.allclose(first[above] - zt[above], 0.5 * dx, atol=1e-12)
    stair = site_lattice(2, dx, [-1, -0.5], [2, 0.5], terrain=terrain, terrain_walls="lattice")
    gap = [z[-1] for x, z in _terrain_columns(stair, stair.wall_mask()).items() if -1 <= x <= 2]
    assert np.ptp(np.array(gap) - (0.2 * (0.513 - np.array(
        [x for x in _terrain_columns(stair, stair.wall_mask()) if -1 <= x <= 2])))) > 0.8 * dx


def test_terrain_following_walls_carry_the_dem_normal():
    """The normal of a terrain wall particle is (-dz_t/dx, 1)/|.| of the slope, not the
    staircase's; building walls keep their own."""
    dx = 0.05
    lat = site_lattice(2, dx, [-1, -0.5], [2, 0.5], terrain={"slope": 0.2, "shore_x": 0.513},
                       buildings=[{"name": "B", "min": [-0.9, 0.2], "max": [-0.5, 0.45],
                                   "wall": 0.1}], terrain_walls="following")
    wall = lat.wall_mask()
    n = lat.normals()
    ter = wall & lat.terrain_solid & (lat.face < 0) & lat.inside
    expect = np.array([0.2, 1.0]) / math.hypot(0.2, 1.0)
    assert np.allclose(n[ter], expect, atol=1e-9)
    assert np.all(np.abs(n[wall & (lat.face >= 0)] - expect).max(axis=1) > 1e-3)


def test_terrain_walls_choice_is_checked():
    with pytest.raises(ValueError, match="terrain_walls"):
        site_lattice(2, 0.05, [-1, -0.5], [2, 0.5], terrain={"slope": 0.2}, terrain_walls="smooth")
