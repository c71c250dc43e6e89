"""Every bundled scene runs end to end through `sojo run`; its outputs pass the contract check
(cases.contract, DESIGN.md section 3) and every netCDF file it wrote passes the IOOS
compliance checker's CF-1.11 suite with no high-priority finding (tests/cf_check.py).

Scenes too large for CI run at a coarser resolution (the override is named per scene);
the others run exactly as shipped.
"""
import json
import subprocess
import sys

import pytest

from cases.bundled import bundled_scenes
from cases.contract import problems as contract_problems
from cases.pipeline import run_scene
from cases.scene import load_scene
from tests import cf_check

# scene -> overrides that keep CI fast (the full scene runs in `sojo run NAME`)
COARSER = {
    "dam_break_3d": {"nearshore.spacing": 0.08, "scene.duration": 0.3},
    "coupled_beach": {"nearshore.spacing": 0.02},
    # the SPH window ~562-620 s (the default starts at 1 m, ~557 s, and runs to 640 s): the
    # default run floods the main building from ~585 s (README, the flagship); with the 8 m
    # wave this window passes in 142 s (pytest -m slow -k plant, 2026-12-23)
    "plant": {"coupling.threshold": 1.5, "scene.duration": 620.0,
              "scene.outputs": ["gauges", "boundary", "particles", "probes", "inundation",
                                "loads"]},
    "flood_building": {"nearshore.spacing": 0.05, "scene.duration": 0.4},
    "okada_nested": {"scene.duration": 600.0},
}


# Known failing reference checks, kept visible (strict: the mark must go once they pass).
# scenes whose reference check is known to fail (the contract is still enforced); none now:
# dam_break_2d's front check asks what Martin & Moyce's data decide (the speed, every point
# after one time shift: 2.0 % at the scene's a/20), tests/nearshore/test_dam_break.py
KNOWN_FAILING: dict[str, str] = {}


# the plant end to end is ~5 min of CI's 30 (its SPH window to 620 s): slow, run by
# `pytest -m slow` and `sojo run plant`; its offshore-only and Coriolis runs stay in
# tests/cases/test_effects.py
@pytest.mark.parametrize("name", [pytest.param(n, marks=pytest.mark.slow) if n == "plant" else n
                                  for n in sorted(bundled_scenes())])
def test_bundled_scene_runs_and_meets_the_contract(name, tmp_path):
    scene = load_scene(bundled_scenes()[name])
    if name in COARSER:
        scene = scene.with_values(**COARSER[name])
    out = tmp_path / name
    summary = run_scene(scene, out, progress=False)
    assert contract_problems(out) == []
    data = json.loads((out / "summary.json").read_text())
    assert data["scene"] == scene.name
    ran = [k for k, v in data["stages"].items() if v["ran"]]
    assert ran, "a bundled scene must run at least one stage"
    for k in ran:
        assert data["stages"][k]["steps"] > 0
    # CF-1.11 with no high-priority finding (skips, saying so, without compliance-checker)
    written = sorted(out.glob("*.nc"))
    assert written, "every bundled scene writes netCDF output"
    cs = cf_check.checker()
    findings = [f for path in written for f in cf_check.high_priority_findings(path, cs)]
    assert findings == [], "\n".join(findings)
    failed = [c for c in summary["checks"].values() if not c["passed"]]
    if name in KNOWN_FAILING:
        # the contract above is still enforced; the known miss must still be a miss
        assert failed, f"{name}: its reference check passes now; drop it from KNOWN_FAILING"
        pytest.xfail(KNOWN_FAILING[name])
    assert not failed, failed


def test_run_refuses_a_non_empty_folder_unless_forced(tmp_path):
    (tmp_path / "old.txt").write_text("x")
    proc = subprocess.run([sys.executable, "-m", "cases.cli", "run", "dam_break_1d", "--out",
                           str(tmp_path), "--quiet"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2 and "not empty" in proc.stderr and "--force" in proc.stderr
    proc = subprocess.run([sys.executable, "-m", "cases.cli", "run", "dam_break_1d", "--out",
                           str(tmp_path), "--quiet", "--force"], capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "offshore.nc").exists() and not list(tmp_path.glob("*.part"))


def test_sojo_cases_lists_every_bundled_scene():
    proc = subprocess.run([sys.executable, "-m", "cases.cli", "cases"], capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0
    for name in bundled_scenes():
        assert name in proc.stdout
