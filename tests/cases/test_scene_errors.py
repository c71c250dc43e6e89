"""A malformed scene is refused before anything runs, with a message naming key, value and what is allowed."""
import copy
import subprocess
import sys

import numpy as np
import pytest

from cases.scene import load_scene, parse_scene, set_dotted
from cases.validation import SceneError

BASE = {
    "scene": {"name": "t", "duration": 10.0, "outputs": ["gauges", "particles", "loads"]},
    "offshore": {
        "grid": {"dx": 0.5, "extent": [-10.0, 60.0, 0.0, 2.0]},
        "bathymetry": {"profile": "plane_beach", "depth": 1.0, "slope": 0.05, "shore_x": 0.0},
        "source": {"type": "solitary", "height": 0.02, "x0": 40.0},
        "scheme": "fv2",
        "boundaries": {"west": "wall", "east": "open", "south": "wall", "north": "wall"},
        "gauges": [{"name": "g1", "x": 15.0, "y": 0.5}],
    },
    "coupling": {"line": {"x": 8.0}},
    "nearshore": {
        "spacing": 0.05,
        "domain": {"min": [-6.0, 0.0, -0.5], "max": [8.0, 1.0, 0.6]},
        "terrain": {"slope": 0.05, "shore_x": 0.0},
        "buildings": [{"name": "B1", "min": [-3.0, 0.3, 0.0], "max": [-2.0, 0.7, 0.45],
                       "wall": 0.1, "openings": [{"face": "east", "min": [-2.0, 0.4, 0.0],
                                                  "max": [-2.0, 0.6, 0.2]}]}],
        "probes": [{"name": "p1", "kind": "pressure", "at": [-3.0, 0.5, 0.17]}],
        "decomposition": {"nx": 2, "ny": 1, "balance_every": 50},
    },
    "loads": {"buildings": ["B1"], "material": {"E": 3.0e10, "nu": 0.2}},
}


def scene_with(**edits):
    data = copy.deepcopy(BASE)
    for key, value in edits.items():
        key = key.replace("__", ".")
        if value is DELETE:
            parts = key.split(".")
            node = data
            for p in parts[:-1]:
                node = node[p]
            del node[parts[-1]]
        else:
            set_dotted(data, key, value)
    return data


DELETE = object()

# (edits, substrings the message must contain)
BAD = [
    ({"offshor": {}}, ["unknown section [offshor]", "did you mean 'offshore'"]),
    ({"scene.durations": 5.0}, ["[scene] durations", "unknown key", "did you mean 'duration'"]),
    ({"scene.duration": DELETE}, ["[scene] duration is missing"]),
    ({"scene.duration": 0.0}, ["[scene] duration = 0", "must be > 0"]),
    ({"scene.duration": -3.0}, ["[scene] duration = -3", "must be > 0"]),
    ({"scene.duration": "10 s"}, ["[scene] duration = '10 s'", "must be a number"]),
    ({"scene.outputs": ["gauges", "movie"]}, ["[scene] outputs", "'movie' is unknown", "allowed:"]),
    ({"scene.outputs": "gauges"}, ["[scene] outputs", "must be a list of strings"]),
    ({"offshore.grid.dx": 0.0}, ["[offshore.grid] dx = 0", "must be > 0"]),
    ({"offshore.grid.dx": -0.1}, ["[offshore.grid] dx = -0.1", "must be > 0"]),
    ({"offshore.grid.dx": True}, ["[offshore.grid] dx = true", "must be a number"]),
    ({"offshore.grid.dx": DELETE}, ["[offshore.grid] dx is missing"]),
    ({"offshore.grid.extent": [60.0, -10.0, 0.0, 2.0]}, ["[offshore.grid] extent", "xmin < xmax"]),
    ({"offshore.grid.extent": [0.0, 1.0, 0.0]}, ["[offshore.grid] extent", "must have 4 numbers"]),
    ({"offshore.grid.dxx": 1.0}, ["[offshore.grid] dxx", "unknown key", "did you mean 'dx'"]),
    ({"offshore.bathymetry.profile": "sloped"}, ["[offshore.bathymetry] profile = 'sloped'",
                                                  "allowed: flat, plane_beach"]),
    ({"offshore.bathymetry.depth": -1.0}, ["[offshore.bathymetry] depth = -1", "must be > 0"]),
    ({"offshore.bathymetry.slope": 0.0}, ["[offshore.bathymetry] slope = 0", "must be > 0"]),
    ({"offshore.bathymetry.slop": 0.1}, ["[offshore.bathymetry] slop", "did you mean 'slope'"]),
    ({"offshore.source.type": "meteor"}, ["[offshore.source] type = 'meteor'", "allowed: okada"]),
    ({"offshore.source.height": -0.1}, ["[offshore.source] height = -0.1", "must be > 0"]),
    ({"offshore.source.x0": 100.0}, ["[offshore.source] x0 = 100", "inside the grid"]),
    ({"offshore.source.height": 2.0}, ["[offshore.source] height = 2", "below the offshore depth"]),
    ({"offshore.source": {"type": "okada", "faults": [{"x": 0.0, "y": 0.0, "depth": 1e3,
                                                       "length": 1e4, "width": 5e3, "strike": 0.0,
                                                       "dip": 10.0, "rake": 90.0}]}},
     ["[offshore.source.faults[0]] slip is missing"]),
    ({"offshore.source": {"type": "okada", "faults": [{"x": 0.0, "y": 0.0, "depth": 1e3,
                                                       "length": 1e4, "width": 5e3, "strike": 0.0,
                                                       "dip": 120.0, "rake": 90.0, "slip": 1.0}]}},
     ["[offshore.source.faults[0]] dip = 120", "must be <= 90"]),
    ({"offshore.source": {"type": "okada", "faults": []}}, ["[offshore.source] faults is missing or empty"]),
    ({"offshore.source": {"type": "gaussian", "amplitude": 1.0, "x0": 1.0, "y0": 1.0, "radius": 0.0}},
     ["[offshore.source] radius = 0", "must be > 0"]),
    ({"offshore.source": {"type": "dam_break", "x0": 0.0, "h_left": -1.0, "h_right": 0.1}},
     ["[offshore.source] h_left = -1", "must be >= 0"]),
    ({"offshore.scheme": "weno5"}, ["[offshore] scheme = 'weno5'", "allowed: linear, nonlinear, fv2"]),
    ({"offshore.manning_n": -0.01}, ["[offshore] manning_n = -0.01", "must be >= 0"]),
    ({"offshore.boundaries.up": "wall"}, ["[offshore.boundaries] up", "unknown side", "west, east"]),
    ({"offshore.boundaries.east": "sponge"}, ["[offshore.boundaries] east = 'sponge'",
                                              "allowed: wall, open"]),
    ({"offshore.gauges": [{"name": "far", "x": 99.0, "y": 0.5}]}, ["gauge 'far'", "outside the grid"]),
    ({"offshore.gauges": [{"x": 1.0, "y": 0.5}]}, ["[offshore.gauges[0]] name is missing"]),
    ({"offshore.gauges": [{"name": "a", "x": 1.0, "y": 0.5}, {"name": "a", "x": 2.0, "y": 0.5}]},
     ["name = 'a'", "must be unique"]),
    ({"offshore.snapshot_every": 0.0}, ["[offshore] snapshot_every = 0", "must be > 0"]),
    ({"offshore.latitude": 95.0}, ["[offshore] latitude = 95", "must be <= 90 degrees"]),
    ({"offshore.latitude": "38N"}, ["[offshore] latitude = '38N'", "must be a number"]),
    ({"offshore.coriolis": "yes"}, ["[offshore] coriolis = 'yes'", "allowed: 'auto'",
                                    "true or false"]),
    ({"offshore.nonlinear_depth": -5.0}, ["[offshore] nonlinear_depth = -5", "must be >= 0 m"]),
    ({"offshore.dispersion": "on"}, ["[offshore] dispersion = 'on'", "allowed: 'auto'",
                                     "true or false"]),
    ({"offshore.dispersion": True}, ["[offshore] dispersion = true", "'fv2' has no dispersive",
                                     "scheme = 'linear' or 'nonlinear'"]),
    ({"nearshore.terrain_walls": "smooth"}, ["[nearshore] terrain_walls = 'smooth'",
                                             "following", "lattice"]),
    ({"offshore.friction_depth": "deep"}, ["[offshore] friction_depth = 'deep'",
                                           "allowed: 'auto', 'everywhere' or a depth"]),
    ({"coupling.line.x": 80.0}, ["[coupling.line] x = 80", "inside the offshore grid"]),
    ({"coupling.line": {"z": 1.0}}, ["[coupling.line] points is missing"]),
    ({"nearshore.spacing": 0.0}, ["[nearshore] spacing = 0", "must be > 0"]),
    ({"nearshore.spacing": 0.5}, ["[nearshore] spacing = 0.5", "too coarse"]),
    ({"nearshore.domain.max": [8.0, 1.0, -1.0]}, ["[nearshore.domain] max", "must exceed min"]),
    ({"nearshore.domain.min": [0.0, 0.0]}, ["[nearshore.domain] min = [0.0, 0.0]", "must have 3 numbers"]),
    ({"nearshore.dimension": 4}, ["[nearshore] dimension = 4", "allowed: 2, 3"]),
    ({"nearshore.buildings": [{"name": "B1", "min": [-3.0, 0.3, 0.0], "max": [-2.0, 0.7, 0.45],
                               "wall": 0.3}]}, ["[nearshore.buildings[0]] wall = 0.3",
                                                "less than half"]),
    ({"nearshore.buildings": [{"name": "B1", "min": [-3.0, 0.3, 0.0], "max": [-2.0, 0.7, 0.45],
                               "wall": 0.1, "openings": [{"face": "up", "min": [0.0, 0.0, 0.0],
                                                          "max": [1.0, 1.0, 1.0]}]}]},
     ["[nearshore.buildings[0].openings[0]] face = 'up'", "allowed: west, east"]),
    ({"nearshore.probes": [{"name": "p", "kind": "velocity", "at": [0.0, 0.5, 0.0]}]},
     ["[nearshore.probes[0]] kind = 'velocity'", "allowed: pressure, water_level, force"]),
    ({"nearshore.probes": [{"name": "f", "kind": "force", "building": "B9", "face": "west"}]},
     ["[nearshore.probes[0]] building = 'B9'", "no such building", "B1"]),
    ({"nearshore.probes": [{"name": "p", "kind": "pressure", "at": [50.0, 0.5, 0.0]}]},
     ["[nearshore.probes[0]] at", "outside the nearshore domain"]),
    ({"nearshore.alpha": -1e-4}, ["[nearshore] alpha = -0.0001", "must be >= 0"]),
    ({"nearshore.sps_cs": 0.8}, ["[nearshore] sps_cs = 0.8", "must be <= 0.5"]),
    ({"nearshore.decomposition.nx": 0}, ["[nearshore.decomposition] nx = 0", "must be >= 1"]),
    ({"nearshore.open": ["sky"]}, ["[nearshore] open", "'sky' is unknown", "west, east"]),
    ({"loads.buildings": ["B7"]}, ["[loads] buildings", "'B7' is not a nearshore building"]),
    ({"loads.material.nu": 0.5}, ["[loads.material] nu = 0.5", "must be < 0.5"]),
    ({"loads.material.E": 0.0}, ["[loads.material] E = 0", "must be > 0"]),
    ({"nearshore": DELETE, "coupling": DELETE}, ["[loads] needs a [nearshore] section"]),
    ({"offshore": DELETE}, ["[coupling] needs both [offshore] and [nearshore]"]),
]


@pytest.mark.parametrize("edits, expect", BAD, ids=[f"bad{i:02d}" for i in range(len(BAD))])
def test_bad_scene_is_refused_with_a_message_naming_key_and_value(edits, expect):
    with pytest.raises(SceneError) as info:
        parse_scene(scene_with(**{k.replace(".", "__"): v for k, v in edits.items()}))
    msg = str(info.value)
    for part in expect:
        assert part in msg, f"message {msg!r} lacks {part!r}"


def _tables(node, path=()):
    """Every table of a scene (sections, inline tables, the tables of arrays) with its path."""
    for key, value in node.items():
        items = [(path + (key,), value)] if isinstance(value, dict) else \
            [(path + (key, i), v) for i, v in enumerate(value) if isinstance(v, dict)] \
            if isinstance(value, list) else []
        for p, table in items:
            yield p, table
            yield from _tables(table, p)


def _header(path):
    out = ""
    for p in path:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else p)
    return f"[{out}]"


TABLES = list(_tables(BASE))


@pytest.mark.parametrize("path", [p for p, _ in TABLES], ids=[_header(p) for p, _ in TABLES])
def test_an_unknown_key_is_refused_in_every_table_of_the_scene(path):
    """Not only the keys the table above happens to list: a misspelt key anywhere in the
    scene (here in each of its 18 tables) is refused, naming the table and the key."""
    data = copy.deepcopy(BASE)
    node = data
    for p in path:
        node = node[p]
    node["zzz_bogus"] = 1.0
    with pytest.raises(SceneError) as info:
        parse_scene(data)
    msg = str(info.value)
    assert f"{_header(path)} zzz_bogus: unknown" in msg, msg
    assert "allowed:" in msg


def test_the_base_scene_is_accepted_and_immutable():
    s = parse_scene(scene_with())
    assert s.offshore.dx == 0.5 and s.nearshore.buildings[0].name == "B1"
    with pytest.raises(Exception):
        s.offshore.dx = 1.0                     # frozen dataclass
    with pytest.raises(TypeError):
        s.offshore.boundaries["west"] = "open"  # read-only mapping


def _dem(path, z, with_nan=False, var="z"):
    import xarray as xr
    x = np.linspace(-20, 70, 10)
    y = np.linspace(-1, 3, 5)
    zz = np.full((5, 10), z, dtype=float)
    if with_nan:
        zz[2, 3] = np.nan
    xr.Dataset({var: (("y", "x"), zz)}, coords={"x": x, "y": y}).to_netcdf(path)


def _case_missing_file(tmp):
    return {"offshore.bathymetry": {"file": "nope.nc", "variable": "z"}}, ["file not found"]


def _case_wrong_variable(tmp):
    _dem(tmp / "dem.nc", -1.0, var="elevation")
    return {"offshore.bathymetry": {"file": "dem.nc", "variable": "z"}}, [
        "dem.nc has no variable 'z'", "elevation"]


def _case_nan_dem(tmp):
    _dem(tmp / "dem.nc", -1.0, with_nan=True)
    return {"offshore.bathymetry": {"file": "dem.nc", "variable": "z"}}, ["NaN"]


def _case_source_file_missing(tmp):
    return {"offshore.source": {"type": "file", "file": "init.nc"}}, ["[offshore.source] file", "file not found"]


def _case_invalid_toml(tmp):
    return "[scene]\nduration = = 3\n", ["invalid TOML"]


FILE_CASES = [_case_missing_file, _case_wrong_variable, _case_nan_dem, _case_source_file_missing,
              _case_invalid_toml]


@pytest.mark.parametrize("case", FILE_CASES, ids=[c.__name__[6:] for c in FILE_CASES])
def test_bad_scene_files_are_refused(case, tmp_path):
    edits, expect = case(tmp_path)
    path = tmp_path / "scene.toml"
    if isinstance(edits, str):
        path.write_text(edits)
    else:
        import tomllib  # noqa: F401  (the writer below emits TOML by hand)
        path.write_text(_to_toml(scene_with(**{k.replace(".", "__"): v for k, v in edits.items()})))
    with pytest.raises(SceneError) as info:
        load_scene(path)
    for part in expect:
        assert part in str(info.value), str(info.value)


def _to_toml(data, prefix=""):
    """A minimal TOML writer for the test scenes (tables, arrays of inline tables, scalars)."""
    def val(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return '"' + v + '"'
        if isinstance(v, dict):
            return "{ " + ", ".join(f"{k} = {val(x)}" for k, x in v.items()) + " }"
        if isinstance(v, (list, tuple)):
            return "[" + ", ".join(val(x) for x in v) + "]"
        return repr(float(v)) if isinstance(v, float) else str(v)
    lines = []
    for section, body in data.items():
        lines.append(f"[{section}]")
        for k, v in body.items():
            lines.append(f"{k} = {val(v)}")
    return "\n".join(lines) + "\n"


def test_cli_prints_the_message_and_no_traceback(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("[scene]\nduration = -1.0\n")
    proc = subprocess.run([sys.executable, "-m", "cases.cli", "plan", str(path)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert "[scene] duration = -1" in proc.stderr and "must be > 0" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_a_mesh_that_cannot_resolve_the_wall_is_refused_before_running():
    data = scene_with(**{"loads__mesh_size": 5.0})
    with pytest.raises(SceneError) as info:
        parse_scene(data)
    assert "[loads] building 'B1' cannot be meshed" in str(info.value)
    assert "wall" in str(info.value)


def test_a_set_key_without_its_section_is_refused_naming_the_section_that_holds_it(tmp_path):
    # `sojo run SCENE --set duration=600`: the key lives in [scene]; it read "unknown
    # section [duration]"
    path = tmp_path / "t.toml"
    path.write_text('[scene]\nname = "t"\nduration = 10.0\n')
    scene = load_scene(path)
    with pytest.raises(SceneError, match=r"'duration': a key is SECTION.KEY.*did you mean "
                                         r"'scene.duration'\?"):
        scene.with_values(duration=600.0)
    with pytest.raises(SceneError, match=r"'spacing': a key is SECTION.KEY") as err:
        scene.with_values(spacing=0.1)
    assert "did you mean" not in str(err.value)
    assert scene.with_values(**{"scene.duration": 600.0}).duration == 600.0
