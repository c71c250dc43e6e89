"""A sloping bed's wall pressure pushes water along the bed only as the water's depth does
(pressure.wall_extrapolate, floor_wall).

Adami's extrapolation adds the hydrostatic increment rho0 g.(r_w - r_f) in every direction.
Along a bed that is right for still water, whose surface is level, and wrong for a film,
whose surface follows the bed: on a slope the walls downslope of a film particle got
rho0 g sin(b) s more pressure than those upslope, a push up the beach. A lone particle
launched up the coupled_beach bed (1:19.85, terrain-following walls, no bed stress)
decelerated at 0.645 g sin b cos b inviscid (dx = 0.01 m; 0.66 and, at 0.005 m, 0.72 with
water's viscosity), and coupled_beach's tip particle ran up 0.151 m, 34 % past Synolakis'
law, alone, with no neighbour within 4 dx for its last 3 s. Floors now take the increment
along their normal only. The set-up is ``cases.checks.nearshore.lone_particle_on_a_beach``
(``sojo validate slope_block_2d slope_block_3d``).
"""
import pytest

from cases.checks.nearshore import lone_particle_on_a_beach


@pytest.mark.parametrize("dim", [2, 3])
def test_a_lone_particle_slides_up_a_frictionless_beach_like_a_block_on_an_incline(dim):
    """u_x(t) of the particle, fitted after the first 0.1 s, against the frictionless
    block's du/dt = g sin b cos b, inviscid (nu = 0): measured 1.001 of it at dx = 0.01 m,
    u0 = 1 m/s, in 2D (0.645 before) and 1.0007 in 3D (0.569 before); 1.000 at 0.005 and
    0.0025 m in 2D. With water's nu = 1e-6 the no-slip walls' laminar shear adds ~nu u / dx^2
    (1.017, 1.065, 1.24 of it at 0.01, 0.005, 0.0025 m; on a flat floor -0.011, -0.045,
    -0.17 m/s^2 at 1 m/s)."""
    r = lone_particle_on_a_beach(dim, spacing=0.01, u0=1.0)
    assert r["t_end"] > 1.0                          # it slid for most of the 2 s it can
    assert 0.0 < r["gap_min"] and r["gap_max"] < r["spacing"]   # on the bed, not in or off it
    assert abs(r["decel_ratio"] - 1.0) < 0.01, r
