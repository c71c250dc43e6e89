"""What loads a wall: the fluid's pressure at the wall surface (Particles.load_pressure), checked
against the momentum the fluid gives the wall and against hydrostatics.

The second route is the fluid side: the corrector gives fluid i the pressure force
-(m_i/(rho0 M)) sum_j V_j (p_i + p_j) grad_i W_ij (symmetric_rho0), so the wall particles of
a face receive the reaction sum_i (m_i/(rho0 M)) V_j (p_i + p_j) grad_i W_ij -- computed
here in numpy, independently of the solver's loops.
"""
import numpy as np
import pytest
from scipy.spatial import cKDTree

from nearshore.eisph import EISPH, EISPHParams
from nearshore.kernels import dw_k
from nearshore.particles import FLUID, WALL
from nearshore.setup import build_particles
from nearshore.wallforce import free_flags

from .wall_tools import sample_between, wall_forces

DX = 0.02
RHO0, G = 1000.0, 9.81


def _pair_force_x(s, wall_rows):
    """x-force of the fluid on the given wall particles (the fluid's momentum loss)."""
    P = s.p
    n = P.n
    x, p, m, k = P.position[:n], P.pressure[:n], P.mass[:n], P.kind[:n]
    fl = np.flatnonzero(k == FLUID)
    tree = cKDTree(x[fl])
    total = 0.0
    for j in wall_rows:
        nb = tree.query_ball_point(x[j], 2 * s.h)
        if not nb:
            continue
        i = fl[nb]
        e = x[i] - x[j]
        r = np.linalg.norm(e, axis=1)
        dw = np.array([dw_k(rr, s.h, s.kid, 2) for rr in r])
        total += float(((m[i] / RHO0 / s.lattice_m) * (m[j] / RHO0) * dw / r * e[:, 0]
                        * (p[j] + p[i])).sum())
    return total


def _run(fluid, building, t_end, **prm):
    P = build_particles(2, DX, [0, 0], [1.0, 0.6], fluid=[fluid], buildings=[building],
                        hydrostatic=not prm)
    s = EISPH(P, EISPHParams(2, DX, **prm))
    faces = [i for i, f in enumerate(P.faces) if f["name"].startswith("B1.west")]
    rows = []
    while s.time < t_end:
        s.step()
        n = P.n
        wall = np.flatnonzero((P.kind[:n] == WALL) & np.isin(P.face[:n], faces))
        xw = P.position[wall, 0]
        wet = wall[xw < xw.min() + 0.5 * DX]            # the layer facing the water
        rows.append((s.time, P.load_pressure[wet].sum() * DX,
                     np.maximum(P.pressure[wet], 0.0).sum() * DX, _pair_force_x(s, wall)))
    return np.array(rows).T


def test_wall_load_of_a_tank_at_rest_is_hydrostatic_and_the_fluids_reaction():
    """Water 0.2 m deep against a building's west face: 1/2 rho0 g H^2 = 196.2 N/m."""
    t, load, _, fluid = _run({"min": [0, 0], "max": [0.3, 0.2]},
                             {"name": "B1", "min": [0.3, 0.0], "max": [0.5, 0.3], "wall": 0.06},
                             0.3)
    exact = 0.5 * RHO0 * G * 0.2 ** 2
    assert load[-1] == pytest.approx(exact, rel=0.015)       # measured +0.7 %
    assert load[-1] == pytest.approx(fluid[-1], rel=0.05)    # measured +4.4 % (fluid -3.6 %)


def test_wall_load_of_a_surge_impact_is_the_momentum_the_fluid_loses():
    """A column a = 0.2 m collapses onto a 0.2 m high building 0.3 m away: the impulse of
    the face load over 1 s equals the fluid's momentum loss to the face (measured 1.1 %
    at dx = 0.02, 3.8 % at 0.01), where the wall particles' own pressure -- the value
    across the wall that stops the first layer within a step -- is 1.9x it."""
    t, load, p_wall, fluid = _run({"min": [0, 0], "max": [0.2, 0.4]},
                                  {"name": "B1", "min": [0.5, 0.0], "max": [0.7, 0.2],
                                   "wall": 0.06}, 1.0, start_pressure="converged")
    dt = np.diff(t, prepend=0.0)
    impulse_load, impulse_fluid = np.sum(load * dt), np.sum(fluid * dt)
    assert impulse_fluid > 100.0                                 # the surge did hit the face
    assert impulse_load == pytest.approx(impulse_fluid, rel=0.05)
    assert np.sum(p_wall * dt) > 1.5 * impulse_fluid


def test_a_thin_walls_load_reads_the_water_on_its_own_side():
    """A wall 2 dx thick (the support 2h = 2.8 dx reaches through it) between water 0.3 m
    and 0.1 m deep: each face's load pressure is its own side's water.  With the other
    side's water in the sum the low side read 1.3-2.1x its hydrostatic pressure."""
    dx = 0.01
    P = build_particles(2, dx, [0, 0], [0.6, 0.45],
                        fluid=[{"min": [0, 0], "max": [0.29, 0.3]},
                               {"min": [0.31, 0], "max": [0.6, 0.1]}],
                        obstacles=[{"min": [0.29, 0.0], "max": [0.31, 0.4]}])
    s = EISPH(P, EISPHParams(2, dx))
    while s.time < 0.2:
        s.step()
    n = P.n
    x, kind = P.position[:n], P.kind[:n]
    low = (x[:, 1] > 0.02) & (x[:, 1] < 0.08)
    wall = (kind == WALL) & (x[:, 0] > 0.28) & (x[:, 0] < 0.32) & low
    right = wall & (P.normal[:n, 0] > 0)
    z = x[right, 1]
    assert right.sum() >= 5
    np.testing.assert_allclose(P.load_pressure[:n][right], RHO0 * G * (0.1 - z), rtol=0.05)
    # the deep side: the load is the water beside the wall (that water itself sits below
    # hydrostatic next to a wall this thin, a finding of the README), not a mix of both sides
    left = wall & (P.normal[:n, 0] < 0)
    beside = (kind == FLUID) & (x[:, 0] > 0.28) & (x[:, 0] < 0.29) & low
    p_beside = np.interp(x[left, 1], x[beside, 1][np.argsort(x[beside, 1])],
                         P.pressure[:n][beside][np.argsort(x[beside, 1])])
    # carried half a spacing (to the fluid's first layer, dx/2 from the face: same z)
    np.testing.assert_allclose(P.load_pressure[:n][left], p_beside, rtol=0.05)


@pytest.mark.xfail(strict=True, reason="issue 15, a finding: where water flows around a "
                   "building the load pressure gives 0.58 of the momentum the water loses to "
                   "the face; the stopping is carried by the wall particles' p_w, which the "
                   "lagged fluid pressure beside them does not reach (README, What a wall feels)")
def test_face_force_of_water_flowing_around_a_building_is_the_momentum_it_loses():
    """A column 0.2 x 0.4 x 0.4 m runs onto a building half the channel's width (3D,
    dx = 0.025, 1 s): the impulse of the west face's load, sum p_load A, against the pair
    forces of the fluid on the face (probes' force and force_fluid).  A full-width building
    (no flow around it) gives 1.02 (benchmark in the README), a door in it 0.95."""
    from nearshore.probes import Probes
    dx, width = 0.025, 0.4
    P = build_particles(3, dx, [0, 0, 0], [1.0, width, 0.6],
                        fluid=[{"min": [0, 0, 0], "max": [0.2, width, 0.4]}],
                        buildings=[{"name": "B1", "min": [0.5, 0.1, 0.0], "max": [0.7, 0.3, 0.2],
                                    "wall": 3 * dx}], hydrostatic=False)
    s = EISPH(P, EISPHParams(3, dx, start_pressure="converged"))
    probes = Probes([{"name": "w", "kind": "force", "building": "B1", "face": "west"}], P, dx, s.h)
    while s.time < 1.0:
        s.step()
        probes.sample(P, s.time, solver=s)
    c = probes.count
    dt = np.diff(probes.time[:c], prepend=0.0)
    wall, fluid = np.sum(probes.force[:c, 0] * dt), np.sum(probes.force_fluid[:c, 0] * dt)
    assert fluid > 10.0                     # the surge did load the face
    assert wall == pytest.approx(fluid, rel=0.05)


def _layer_on_a_floor(layers):
    """A 2D layer at rest, ``layers`` spacings deep on a 0.4 m floor (dx = 0.01), over
    0.2-0.4 s: (sum of the walls' pair forces on the fluid, up; the floor's load pressure
    sum p_load dx), each over the layer's weight M g."""
    dx, length = 0.01, 0.4
    depth = layers * dx
    P = build_particles(2, dx, [0, 0], [length, depth + 0.1],
                        fluid=[{"min": [0, 0], "max": [length, depth]}])
    s = EISPH(P, EISPHParams(2, dx))

    def read():
        n = P.n
        x, kind = P.position[:n], P.kind[:n]
        free = np.zeros(n, np.int8)
        free_flags(P.kind, P.density, n, 0.95 * RHO0, 1, free)
        up = -wall_forces(s, P.position, free, [(None, 0, 0, 0)])[0, 1]     # every wall
        weight = P.mass[:n][kind == FLUID].sum() * G
        floor = (kind == WALL) & (np.abs(x[:, 1] + 0.5 * dx) < 1e-9) & (x[:, 0] > 0) & \
                (x[:, 0] < length)
        return up / weight, P.load_pressure[:n][floor].sum() * dx / weight

    rows = sample_between(s, 0.2, 0.4, read)
    return np.mean(rows, axis=0)


@pytest.mark.parametrize("layers", [3, 10])
def test_a_layer_at_rest_weighs_on_its_floor_by_the_load_pressure(layers):
    """The floor's load pressure carries the layer's weight M g: measured 1.017 (3 spacings
    deep), 1.005 (10); the pair forces carry it once the layer is deeper than the surface
    band (10 spacings: 1.003); the band's shortfall is the xfail below."""
    pair, load = _layer_on_a_floor(layers)
    assert load == pytest.approx(1.0, abs=0.025)
    if layers >= 5:
        assert pair == pytest.approx(1.0, abs=0.01)


@pytest.mark.xfail(strict=True, reason="issue 15, a finding: in a layer no deeper than the surface "
                   "band (2h = 2.8 dx) the band's ghost terms (c_ij = p_j + p_s,i, not equal and "
                   "opposite) carry part of its weight, which then loads no wall: the walls' pair "
                   "forces give 0.80 / 0.70 / 0.98 M g at 2 / 3 / 4 spacings, 1.00 from 5 on")
def test_the_pair_forces_carry_a_thin_layers_weight():
    pair, _ = _layer_on_a_floor(3)
    assert pair == pytest.approx(1.0, abs=0.05)
