"""The contract's own example scene (DESIGN.md section 3, copied here verbatim: a coupling
line at the nearshore domain's +x face and no `nearshore.open`) plans and runs.

The face at the coupling line is the inflow face by definition, so it is open without
being listed; what the hand-over needs of the sections together (the domain on the
offshore grid, the line on the +x face, a wet line) is checked when the scene is read,
by `sojo plan` too, and a scene that breaks it is refused there with exit status 2."""
import json
import os
import subprocess
import sys

import pytest

from cases.scene import load_scene
from cases.validation import SceneError

DESIGN_EXAMPLE = """\
[scene]
name = "solitary_beach"
duration = 30.0                 # s of physical time
outputs = ["gauges", "inundation", "loads"]   # what the user wants; the planner works back
[offshore]
grid = { dx = 0.05, extent = [-10.0, 60.0, 0.0, 1.0] }     # m; xmin, xmax, ymin, ymax
bathymetry = { profile = "plane_beach", depth = 1.0, slope = 0.0503, shore_x = 0.0 }   # or { file = "dem.nc", variable = "z" }
source = { type = "solitary", height = 0.0185, x0 = 40.0 }  # or okada / gaussian / dam_break / file
scheme = "fv2"                  # or "linear", "nonlinear"
manning_n = 0.0
boundaries = { west = "wall", east = "open", south = "wall", north = "wall" }
gauges = [ { name = "g1", x = 15.0, y = 0.5 } ]
[coupling]
line = { x = 8.0 }              # where offshore hands over to nearshore
[nearshore]
spacing = 0.01                  # m, particle diameter
domain = { min = [-6.0, 0.0, -0.5], max = [8.0, 1.0, 0.6] }
terrain = { slope = 0.0503, shore_x = 0.0 }
buildings = [ { name = "B1", min = [-3.0, 0.3, 0.15], max = [-2.6, 0.7, 0.45], wall = 0.02, openings = [] } ]
alpha = 0.0002
decomposition = { nx = 2, ny = 1, balance_every = 50 }
probes = [ { name = "p1", kind = "pressure", at = [-2.99, 0.5, 0.17] } ]
[loads]
buildings = ["B1"]
material = { E = 3.0e10, nu = 0.2 }
"""

# 0.1 m particles (4 over the line's 0.40 m still depth), so B1's wall is one spacing thick
# (0.02 m walls are refused below one spacing); 5.5 s: the solitary wave's front (|eta| >
# 1e-3 m, 18 m ahead of its crest) reaches the line at ~4.9 s
COARSE = ["--set", "nearshore.spacing=0.1", "--set",
          'nearshore.buildings=[{name="B1", min=[-3.0, 0.3, 0.15], max=[-2.6, 0.7, 0.45], '
          'wall=0.1, openings=[]}]', "--set", "scene.duration=5.5"]


def sojo(*args, timeout=900):
    env = dict(os.environ, NUMBA_NUM_THREADS="1")
    return subprocess.run([sys.executable, "-m", "cases.cli", *args], capture_output=True,
                          text=True, timeout=timeout, env=env)


@pytest.fixture
def example(tmp_path):
    path = tmp_path / "design_example.toml"
    path.write_text(DESIGN_EXAMPLE)
    return path


def test_the_design_example_plans_with_its_coupling_face_open(example):
    scene = load_scene(example)
    assert "east" in scene.nearshore.open and "top" in scene.nearshore.open
    p = sojo("plan", str(example))
    assert p.returncode == 0, p.stderr
    assert "[run ] offshore" in p.stdout and "[run ] nearshore" in p.stdout
    assert "[run ] loads" in p.stdout


def test_the_design_example_runs_every_stage(example, tmp_path):
    out = tmp_path / "out"
    p = sojo("run", str(example), *COARSE, "--out", str(out), "--quiet")
    assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-4000:]
    assert "HandoverError" not in p.stderr and "Traceback" not in p.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert [k for k, v in summary["stages"].items() if v["ran"]] == ["offshore", "nearshore", "loads"]
    assert summary["stages"]["nearshore"]["steps"] > 0
    start = summary["coupling"]["start_time"]
    assert 0.0 < start < 5.5
    # the planner's start: the solitary wave's front (|eta| > threshold, acosh(sqrt(H/thr))/k
    # ahead of its crest) carried to the line at the long-wave speed; the run starts one
    # series sample before the threshold is crossed
    from cases.cli import _scene
    from cases.planner import make_plan
    planned = make_plan(_scene(str(example), [a for a in COARSE if a != "--set"]))
    assert planned.nearshore.estimate.estimated_start_s == pytest.approx(start, rel=0.15)
    # the front's tail only: 0.6 s of a 1e-3 m rise moves less than one spacing of water in
    assert summary["coupling"]["volume_through_line"] > 0
    for name in ("gauges.nc", "boundary.nc", "inundation.nc", "loads.nc"):
        assert (out / name).stat().st_size > 0, name


@pytest.mark.parametrize("change, message", [
    # the line 1 m inside the nearshore domain, not on its +x face
    ({"coupling.line": {"x": 7.0}}, "must lie on the nearshore model's seaward face"),
    # the nearshore domain shifted off the offshore grid's y extent
    ({"coupling.origin": [0.0, 0.5]}, "the whole nearshore domain must lie on the grid"),
    # the line (and the face) on land: the beach's shoreline is x = 0
    ({"coupling.line": {"x": -1.0}, "nearshore.domain": {"min": [-6.0, 0.0, -0.5],
                                                         "max": [-1.0, 1.0, 0.6]}},
     "is dry where it meets the nearshore model"),
])
def test_a_handover_that_cannot_work_is_refused_when_the_scene_is_read(example, change, message):
    with pytest.raises(SceneError, match=message):
        load_scene(example).with_values(**change)
    sets = [a for k, v in change.items() for a in ("--set", f"{k}={_toml(v)}")]
    p = sojo("plan", str(example), *sets)
    assert p.returncode == 2 and message in p.stderr and "Traceback" not in p.stderr


def _toml(v):
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {_toml(x)}" for k, x in v.items()) + "}"
    return json.dumps(v)
