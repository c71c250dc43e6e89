"""The nearshore model's inundation map: running maxima of depth and speed on the site raster."""
import numpy as np
import pytest

from cases.bundled import bundled_scenes
from cases.scene import load_scene
from cases.site_inundation import SiteInundation, on_offshore_nodes
from coupling.site import Frame
from nearshore.particles import Particles


def _plant():
    return load_scene(bundled_scenes()["plant"]).nearshore


def test_depth_is_the_top_particle_over_the_ground_and_the_maximum_over_time_is_kept():
    near = _plant()
    s = SiteInundation(near, every=1)
    dx = near.spacing
    P = Particles(3)
    # a column of water three particles deep over the site at (-20, 0), then a lower one
    i = int((-20.0 - s.lo[0]) // s.cell)
    j = int((0.0 - s.lo[1]) // s.cell)
    ground = s.z[j, i]
    x, y = s.x[i], s.y[j]
    col = np.array([[x, y, ground + (k + 0.5) * dx] for k in range(3)])
    P.add(col, velocity=np.array([1.5, 0.0, 0.0]), kind=0, mass=1.0)
    s(0.0, P, None)
    P.position[:P.n, 2] -= dx            # the water falls by a particle: the maximum stays
    P.velocity[:P.n, 0] = 0.5
    s(1.0, P, None)
    r = s.result()
    assert r.max_depth[j, i] == pytest.approx(3 * dx)
    assert r.max_speed[j, i] == pytest.approx(1.5)
    assert np.count_nonzero(r.max_depth) == 1
    # the terrain is the DEM: the seawall crest (+3 m at x = 8) is in the raster's ground
    assert r.z.max() >= 2.0


def test_site_maxima_land_on_the_offshore_nodes_their_cells_fall_on():
    from cases.stage_context import MaximaMap
    site = MaximaMap(np.array([1.0, 3.0, 49.0]), np.array([0.0]), np.zeros((1, 3)),
                     np.array([[0.5, 1.2, 0.7]]), np.array([[1.0, 2.0, 3.0]]))
    x_off, y_off = np.array([-50.0, 0.0, 50.0, 100.0]), np.array([-50.0, 0.0, 50.0])
    mask, d, s = on_offshore_nodes(site, Frame((10.0, 0.0)), x_off, y_off)
    # cells at x = 11, 13 fall on the node x = 0; x = 59 on x = 50
    assert mask[1, 1] and mask[1, 2] and mask.sum() == 2
    assert d[1, 1] == 1.2 and s[1, 1] == 2.0 and d[1, 2] == 0.7
