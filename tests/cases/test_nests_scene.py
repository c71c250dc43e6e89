"""[[offshore.nests]] in a scene: refusals that name the key, `sojo plan` sizing each level and
warning about edges, a nested run's outputs (offshore_<name>.nc of offshore.nc's form, the
levels in summary.json and the report, gauges on the finest level), and the hand-over's coast
check reading the finest grid."""
import copy
import json

import pytest

from cases.bundled import resolve
from cases.pipeline import run_scene
from cases.planner import make_plan
from cases.scene import _thaw, load_scene, parse_scene
from cases.validation import SceneError

SCENE = {
    "scene": {"name": "nested_bay", "duration": 40.0,
              "outputs": ["snapshots", "maxima", "gauges", "inundation", "report"]},
    "offshore": {
        "grid": {"dx": 20.0, "extent": [-100.0, 1000.0, 0.0, 400.0]},
        "bathymetry": {"profile": "plane_beach", "depth": 20.0, "slope": 0.05, "shore_x": 0.0},
        "source": {"type": "gaussian", "amplitude": 0.5, "x0": 500.0, "y0": 200.0,
                   "radius": 60.0},
        "scheme": "fv2", "snapshot_every": 20.0,
        "boundaries": {"west": "wall", "east": "open", "south": "open", "north": "open"},
        "gauges": [{"name": "sea", "x": 700.0, "y": 200.0},
                   {"name": "beach", "x": 20.0, "y": 200.0}],
        "nests": [{"name": "bay", "extent": [-100.0, 320.0, 80.0, 320.0], "ratio": 3}],
    },
}


def _scene(**nest_changes):
    d = copy.deepcopy(SCENE)
    d["offshore"]["nests"][0].update(nest_changes)
    return d


@pytest.mark.parametrize("change, key, words", [
    ({"ratio": 2.5}, "ratio", ["integer"]),
    ({"ratio": 3.0}, "ratio", ["integer"]),
    ({"extent": [-100.0, 1200.0, 80.0, 320.0]}, "extent", ["leaves its parent"]),
    ({"extent": [-100.0, 320.0, 20.0, 320.0]}, "extent", ["south edge", "3 parent cells"]),
    ({"parent": "nowhere"}, "parent", ["another nest"]),
    ({"colour": "red"}, "colour", ["unknown key"]),
])
def test_bad_nests_are_refused_naming_the_nest_and_the_key(change, key, words):
    with pytest.raises(SceneError) as err:
        parse_scene(_scene(**change))
    msg = str(err.value)
    assert msg.startswith("[offshore.nests[0]] " + key), msg
    for w in words:
        assert w in msg


def test_overlapping_siblings_and_the_leapfrog_schemes_are_refused():
    d = copy.deepcopy(SCENE)
    d["offshore"]["nests"].append({"name": "b", "extent": [300.0, 500.0, 100.0, 300.0]})
    with pytest.raises(SceneError, match=r"\[offshore.nests\[1\]\] extent = .*sibling 'bay'"):
        parse_scene(d)
    d = copy.deepcopy(SCENE)
    d["offshore"]["scheme"] = "nonlinear"
    with pytest.raises(SceneError, match=r"\[offshore\] scheme = 'nonlinear': nests run scheme "
                                         r"'fv2' only"):
        parse_scene(d)


def test_plan_sizes_every_level_and_warns_where_an_edge_crosses_the_coast():
    plan = make_plan(parse_scene(SCENE))
    st = plan.offshore.estimate
    names = [lv.name for lv in st.levels]
    assert names == ["base", "bay"]
    bay = st.levels[1]
    assert bay.dx == pytest.approx(20.0 / 3) and bay.cells == 66 * 39
    assert bay.steps == st.levels[0].steps * bay.steps_per_parent_step
    assert st.cells == sum(lv.cells for lv in st.levels)
    # its south and north edges run from the wall across the beach onto the sea
    assert "nest 'bay': its south edge crosses the coast" in plan.offshore.warning
    lines = "\n".join(plan.lines())
    assert "level bay" in lines and "step(s) per parent step" in lines
    # a nest out at sea, in water of one depth: nothing to warn about
    deep = parse_scene(_scene(extent=[560.0, 880.0, 100.0, 300.0]))
    assert make_plan(deep).offshore.warning is None


def test_a_nested_run_writes_each_level_in_the_form_of_offshore_nc(tmp_path):
    import xarray as xr

    scene = parse_scene(SCENE, tmp_path / "nested_bay.toml")
    out = tmp_path / "out"
    summary = run_scene(scene, out, progress=False)
    from cases.contract import problems
    assert problems(out) == []              # the project's own check of DESIGN section 3
    st = summary["stages"]["offshore"]
    assert abs(st["mass_error"]) < 1e-12
    assert [lv["name"] for lv in st["levels"]] == ["base", "bay"]
    assert st["gauge_levels"] == {"sea": "base", "beach": "bay"}
    with xr.open_dataset(out / "offshore.nc") as base, \
            xr.open_dataset(out / "offshore_bay.nc") as nest:
        assert set(nest.data_vars) == set(base.data_vars)
        for v in base.data_vars:
            assert nest[v].dims == base[v].dims
        assert (nest["time"].values == base["time"].values).all()
        assert float(nest["x"].diff("x")[0]) == pytest.approx(20.0 / 3)
        # the wave reached the beach inside the nest: arrival times and maxima there
        assert float(nest["arrival_time"].min()) > 0
        assert float(nest["eta_max"].max()) > 0.01
    data = json.loads((out / "summary.json").read_text())
    assert data["stages"]["offshore"]["levels"][1]["output"] == "offshore_bay.nc"
    report = (out / "report.md").read_text()
    assert "Offshore levels (nested grids, two-way)" in report and "offshore_bay.nc" in report


def test_the_coast_check_reads_the_finest_nest_over_the_site():
    # the plant's nearshore stands on the seawall and the platform; nests down to 1.85 m that
    # take the site's own DEM hold them, so the offshore grid now sees that coast
    from cases.coast import coast_mismatch
    plant = load_scene(resolve("plant"))
    base = coast_mismatch(plant)
    assert base["max_rise_m"] > 3.0 and base["offshore_dx"] == 50.0
    d = _thaw(plant.raw)                     # plain dicts from the frozen raw scene
    d["offshore"]["nests"] = [
        {"name": "n17", "extent": [-500.0, 1500.0, -600.0, 600.0]},
        {"name": "n6", "parent": "n17", "extent": [-200.0, 400.0, -200.0, 200.0]},
        {"name": "site", "parent": "n6", "extent": [-75.0, 98.0, -36.0, 36.0],
         "bathymetry": {"file": "plant_site.nc", "variable": "z"}}]
    nested = parse_scene(d, plant.path)
    m = coast_mismatch(nested)
    assert m["offshore_dx"] == pytest.approx(50.0 / 27)
    # the crest is held now; what is left is the seawall's vertical seaward face (+3 m down to
    # -0.4 m at x = 10 m), which falls between two 1.85 m nodes
    assert m["max_rise_m"] < 0.5 * base["max_rise_m"]
    assert 9.0 < m["at"][0] <= 10.0
    # and the buildings now stand on the +2 m platform the nest holds: main is 14 - 2 m tall
    assert dict(m["buildings"])["main"] == pytest.approx(12.0)
    # the buildings are not in that DEM: still named
    assert [n for n, _ in m["buildings"]] == ["main", "turbine", "pump_house"]
