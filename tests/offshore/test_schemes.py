"""ShallowWater's scheme objects (offshore.schemes): each scheme name builds its own class, the
component goes through it (time step, step, volume, fields), an unknown name is refused naming
the allowed ones, the refusals of dispersion and regions follow each class's flags, and a nest
sets up its fv2 scheme through the scheme's public attributes."""
import numpy as np
import pytest

from offshore import fv
from offshore.bathymetry import make_grid
from offshore.scheme_fv2 import FV2Scheme
from offshore.scheme_leapfrog import LinearScheme, NonlinearScheme
from offshore.schemes import SCHEME_CLASSES
from offshore.shallow_water import SCHEMES, ShallowWater


def _grid():
    grid = make_grid((0.0, 4.0, 0.0, 3.0), 0.25, {"profile": "flat", "depth": 1.0})
    x, y = grid.x_of_node, grid.y_of_node
    grid.add_field("surface_water__depth", 1.0 + 0.05 * np.exp(-((x - 2) ** 2 + (y - 1.5) ** 2)),
                   at="node")
    return grid


def test_each_scheme_name_builds_its_own_scheme_object():
    assert SCHEMES == ("linear", "nonlinear", "fv2")
    assert SCHEME_CLASSES == {"linear": LinearScheme, "nonlinear": NonlinearScheme,
                              "fv2": FV2Scheme}
    for name in SCHEMES:
        sw = ShallowWater(_grid(), scheme=name)
        assert type(sw.stepper) is SCHEME_CLASSES[name]
        assert sw.stepper.name == sw.scheme == name


def test_an_unknown_scheme_is_refused_naming_it_and_the_allowed_ones():
    with pytest.raises(ValueError) as err:
        ShallowWater(_grid(), scheme="upwind")
    assert str(err.value) == "scheme = 'upwind': unknown; allowed: ['linear', 'nonlinear', 'fv2']"


@pytest.mark.parametrize("name", SCHEMES)
def test_dispersion_and_regions_are_refused_exactly_where_the_scheme_lacks_them(name):
    kind = SCHEME_CLASSES[name]
    assert kind.dispersive_form == (name != "fv2") and kind.has_regions == (name == "nonlinear")
    for kw, has, word in (({"dispersion": True}, kind.dispersive_form, "dispersion"),
                          ({"nonlinear_depth": 5.0}, kind.has_regions, "nonlinear_depth"),
                          ({"friction_depth": 5.0}, kind.has_regions, "friction_depth")):
        if has:
            ShallowWater(_grid(), scheme=name, **kw)
        else:
            with pytest.raises(ValueError, match=word):
                ShallowWater(_grid(), scheme=name, **kw)


@pytest.mark.parametrize("name", SCHEMES)
def test_the_component_steps_through_its_scheme_object(name):
    """dt = cfl / the scheme's CFL rate, the volume is its depth's, the outflow its step's."""
    sides = {"east": "open", "west": "open"}
    sw = ShallowWater(_grid(), scheme=name, boundaries=sides, cfl=0.4)
    st = sw.stepper
    dt = sw.calc_time_step()
    assert dt == 0.4 / st.cfl_rate()
    v0 = sw.volume()
    assert v0 == float(st.depth.sum()) * 0.25 * 0.25
    assert st.boundaries.sides == {"west": "open", "east": "open", "south": "wall",
                                   "north": "wall"}
    for _ in range(30):
        before = sw.boundary_outflow
        sw.run_one_step(sw.calc_time_step())
        assert sw.boundary_outflow != before           # the hump leaves through the open ends
    # the fields the component hands out are those its scheme writes; what left is its steps'
    assert all(a is b for a, b in zip(sw.node_fields(), st.fields))
    assert abs(sw.volume() + sw.boundary_outflow - v0) <= 1e-12 * v0


def test_a_nest_sets_its_fv2_scheme_up_through_its_public_attributes():
    from offshore.nest_build import build_nested
    from offshore.nest_layout import base_geometry, nest_layout

    ext = (0.0, 20.0, 0.0, 20.0)
    grid = make_grid(ext, 1.0, {"profile": "flat", "depth": 1.0})
    lv = nest_layout(base_geometry(ext, 1.0), [{"name": "a", "extent": [6.0, 12.0, 6.0, 12.0]}])
    hier = build_nested(grid, lv, scheme="fv2")
    base, nest = hier.levels
    assert list(nest.sw.stepper.boundaries.kinds) == [fv.NEST] * 4
    assert nest.sw.stepper.before_stage == nest._fill and base.sw.stepper.before_stage is None
    ny, nx = nest.geometry.ny, nest.geometry.nx
    fx, fy = nest.sw.stepper.flux_records
    assert fx.shape == (ny, nx + 1) and fy.shape == (ny + 1, nx)
    assert nest.sw.ghost_bed.shape == nest.sw.stepper.zp.shape == (ny + 2 * fv.G, nx + 2 * fv.G)
    hier.run_one_step(hier.calc_time_step())
    assert nest.sw.time == base.sw.time > 0.0
