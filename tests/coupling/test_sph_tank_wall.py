"""A wall holding back an SPH tank at rest: the wall-particle pressures integrate to the
hydrostatic force 1/2 rho g b h^2 within 2%, and the FEM response to them matches the one
under the exact hydrostatic pressure (issue 6)."""
import numpy as np
import pytest

from cases.checks.fem import B_REF, L_REF, check_wall_from_particles
from nearshore.eisph import EISPH, EISPHParams
from nearshore.particles import WALL
from nearshore.setup import build_particles

RHO, G = 1000.0, 9.81


@pytest.fixture(scope="module")
def settled_tank():
    """3D tank [0, 0.3] x [0, 0.2] x [0, 0.3], still water h = 0.2 m, run 0.3 s from the
    hydrostatic start (EISPH's wall particles take the Adami-extrapolated fluid pressure)."""
    dx, h = 0.02, 0.2
    P = build_particles(3, dx, [0.0, 0.0, 0.0], [0.3, 0.2, 0.3],
                        fluid=[{"min": [0.0, 0.0, 0.0], "max": [0.3, 0.2, h]}])
    s = EISPH(P, EISPHParams(3, dx))
    while s.time < 0.3:
        s.step()
    n = P.n
    pos, p, kind = P.position[:n], P.pressure[:n], P.kind[:n]
    # the first wall layer behind the east face x = 0.3, within the tank's breadth
    east = (kind == WALL) & (np.abs(pos[:, 0] - (0.3 + 0.5 * dx)) < 1e-9) \
        & (pos[:, 1] > 0) & (pos[:, 1] < 0.2) & (pos[:, 2] > 0)
    # loads use p+ = max(p, 0): wall particles above the waterline hold the negative mirror
    # pressure of the free surface (nearshore.eisph), which is no load (nearshore.probes)
    return dx, h, pos[east], np.maximum(p[east], 0.0)


def test_sph_wall_pressure_integrates_to_the_hydrostatic_force(settled_tank):
    dx, h, pts, p = settled_tank
    force = float(p.sum() * dx * dx)
    exact = 0.5 * RHO * G * 0.2 * h ** 2
    assert abs(force / exact - 1.0) < 0.02, (force, exact)


def test_fem_response_to_sph_wall_pressure_matches_exact_hydrostatic_load(settled_tank):
    dx, h, pts, p = settled_tank
    # map the tank wall onto the reference strip's wet face x = 0 (y in [0, b], z in [0, L])
    scale_y, scale_z = B_REF / 0.2, 1.0
    assert L_REF >= h
    strip = np.column_stack([np.full(len(pts), -0.5 * dx), pts[:, 1] * scale_y, pts[:, 2] * scale_z])
    # fill the strip above the tank's top with dry (p = 0) points so the interpolation sees air
    zs = np.arange(0.3 + 0.5 * dx, L_REF, dx)
    ys = np.unique(strip[:, 1])
    Y, Z = np.meshgrid(ys, zs, indexing="ij")
    dry = np.column_stack([np.full(Y.size, -0.5 * dx), Y.ravel(), Z.ravel()])
    res = check_wall_from_particles(np.vstack([strip, dry]), np.concatenate([p, np.zeros(len(dry))]),
                                    h=h, rho=RHO, g=G)
    assert res["passed"], res
