"""The sojo CLI as a user meets it: plan, study, validate, and the planner's choices."""
import csv
import math
import subprocess
import sys


from cases.bundled import bundled_scenes
from cases.planner import make_plan
from cases.scene import load_scene


def sojo(*args, timeout=600):
    return subprocess.run([sys.executable, "-m", "cases.cli", *args], capture_output=True,
                          text=True, timeout=timeout)


def test_plan_lists_stages_effects_counts_and_estimates():
    proc = sojo("plan", "okada_coast")
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout
    for text in ("[run ] offshore", "[skip] nearshore", "the scene has no [nearshore] section",
                 "cells", "steps", "memory_mb", "estimated_wall_s", "kajiura_filter",
                 "coriolis", "dispersion", "nonlinearity", "friction", "estimated wall time"):
        assert text in out, text


def test_planner_skips_stages_no_requested_output_needs():
    scene = load_scene(bundled_scenes()["flood_building"])
    assert make_plan(scene).runs("nearshore") and make_plan(scene).runs("loads")
    no_loads = scene.with_values(**{"scene.outputs": ["particles"]})
    plan = make_plan(no_loads)
    assert plan.runs("nearshore") and not plan.runs("loads")
    assert "'loads' is not among scene.outputs" in plan.loads.reason


def test_planner_reports_friction_and_linearity_by_the_scene_settings():
    scene = load_scene(bundled_scenes()["okada_coast"])
    assert not make_plan(scene).effects["friction"].on
    rough = scene.with_values(**{"offshore.manning_n": 0.025, "offshore.scheme": "linear"})
    eff = make_plan(rough).effects
    assert eff["friction"].on and not eff["nonlinearity"].on


def test_study_writes_table_and_loglog_plot_with_error_falling_with_dx(tmp_path):
    proc = sojo("study", "dam_break_1d", "--vary", "offshore.grid.dx=0.5,0.25", "--out",
                str(tmp_path / "st"))
    assert proc.returncode == 0, proc.stderr
    rows = list(csv.DictReader(open(tmp_path / "st" / "study.csv")))
    assert [float(r["offshore.grid.dx"]) for r in rows] == [0.5, 0.25]
    err = [float(r["error"]) for r in rows]
    # against Stoker's exact solution, whose bore and rarefaction kinks make every consistent
    # scheme converge at first order in L1: halving dx halves the error (measured order
    # 1.03 for 0.5 -> 0.25 m, 1.06 for 0.25 -> 0.125 m)
    order = math.log2(err[0] / err[1])
    assert 0.8 <= order <= 1.5, (err, order)
    assert (tmp_path / "st" / "study.png").stat().st_size > 1000


def test_study_refuses_a_bad_value_before_running(tmp_path):
    proc = sojo("study", "dam_break_1d", "--vary", "offshore.grid.dx=0.5,-1", "--out",
                str(tmp_path / "st"))
    assert proc.returncode == 2 and "[offshore.grid] dx = -1" in proc.stderr
    assert not (tmp_path / "st").exists()


def test_validate_prints_a_table_with_measured_errors():
    proc = sojo("validate", "okada", "equilibrium")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "okada" in proc.stdout and "PASS" in proc.stdout and "all checks passed" in proc.stdout


def test_validate_list_names_every_check_with_its_reference_and_runs_none():
    from cases.validate import CHECKS
    proc = sojo("validate", "--list", timeout=60)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert [ln.split()[0] for ln in lines] == list(CHECKS)
    assert "Okada (1985) Table 2" in lines[0] and "PASS" not in proc.stdout


def test_a_reader_that_leaves_early_ends_the_listing_quietly():
    # `sojo cases | head -1`: the pipe closes after one line
    proc = subprocess.run(f"{sys.executable} -m cases.cli cases | head -1", shell=True,
                          capture_output=True, text=True, timeout=60)
    assert proc.stdout.startswith("name") and proc.stderr == "", proc.stderr


def test_unknown_scene_name_is_refused_with_suggestion():
    proc = sojo("plan", "okada_cost")
    assert proc.returncode == 2 and "did you mean 'okada_coast'" in proc.stderr


def test_a_folder_named_like_a_bundled_scene_does_not_hide_the_scene(tmp_path):
    # `sojo run plant --out plant`, then `sojo plan plant` in the same place: the folder of
    # outputs is not a scene file (it raised IsADirectoryError from deep inside load_scene)
    (tmp_path / "dam_break_1d").mkdir()
    (tmp_path / "outputs").mkdir()
    run = dict(capture_output=True, text=True, timeout=120, cwd=tmp_path)
    proc = subprocess.run([sys.executable, "-m", "cases.cli", "plan", "dam_break_1d"], **run)
    assert proc.returncode == 0 and "Traceback" not in proc.stderr, proc.stderr
    proc = subprocess.run([sys.executable, "-m", "cases.cli", "plan", "outputs"], **run)
    assert proc.returncode == 2 and "'outputs' is a folder, not a scene file" in proc.stderr, \
        proc.stderr


def test_plan_with_ranks_predicts_the_balance_without_running():
    proc = sojo("plan", "dam_break_3d", "--ranks", "4", "--set", "nearshore.spacing=0.08")
    assert proc.returncode == 0, proc.stderr
    assert "slice grid on 4 ranks" in proc.stdout and "time balancer" in proc.stdout
    # the time balancer's predicted imbalance is below equal-count pieces' (per-class costs)
    eq = float(proc.stdout.split("equal particle counts: imbalance ")[1].split(" %")[0])
    tb = float(proc.stdout.split("time balancer (secant), 20 rounds: imbalance ")[1].split(" %")[0])
    tm = float(proc.stdout.split("time balancer (cost map, the default), 20 rounds: imbalance ")[1]
               .split(" %")[0])
    assert tb < eq and tm < eq


def test_fem_study_shows_second_order_elements_beat_locking_first_order(tmp_path):
    proc = sojo("study", "fem", "--vary", "order=1,2", "--vary", "size=0.25,0.125", "--out",
                str(tmp_path / "fem"))
    assert proc.returncode == 0, proc.stderr
    rows = list(csv.DictReader(open(tmp_path / "fem" / "study.csv")))
    err = {(int(r["order"]), float(r["size"])): abs(float(r["error"])) for r in rows}
    assert err[(2, 0.125)] < 0.02 < err[(1, 0.125)]     # Hex1 locks in bending
    assert (tmp_path / "fem" / "study.png").exists()


def test_study_without_reference_tabulates_gauge_maxima_against_the_finest_run(tmp_path):
    """A scene with no exact answer is studied by its named quantities; the run with the most
    work (here the finer grid) is the yardstick, so its own change_vs_finest is 0."""
    proc = sojo("study", "okada_coast", "--vary", "offshore.grid.dx=8000,4000", "--set",
                "scene.duration=900", "--out", str(tmp_path / "st"))
    assert proc.returncode == 0, proc.stderr
    rows = list(csv.DictReader(open(tmp_path / "st" / "study.csv")))
    assert [float(r["offshore.grid.dx"]) for r in rows] == [8000, 4000]
    assert "eta_max_shelf_m" in rows[0]
    assert float(rows[1]["change_vs_finest"]) == 0.0 and float(rows[0]["change_vs_finest"]) > 0
    assert float(rows[1]["work"]) > float(rows[0]["work"])
    assert (tmp_path / "st" / "study.png").stat().st_size > 1000


def test_set_reads_values_as_toml_booleans_numbers_lists_and_bare_words():
    """--set KEY=VALUE takes VALUE as TOML (true, 0.3, [..]); a bare word stays a string, so
    offshore.scheme=nonlinear and offshore.dispersion=true both reach the scene's checks."""
    proc = sojo("plan", "okada_coast", "--set", "offshore.scheme=nonlinear", "--set",
                "offshore.dispersion=true", "--set", "offshore.coriolis=false", "--set",
                "scene.outputs=[\"gauges\"]", "--set", "offshore.latitude=10")
    assert proc.returncode == 0, proc.stderr
    assert "[on ] dispersion    dispersion = true" in proc.stdout
    assert "[off] coriolis      coriolis = false" in proc.stdout
    bad = sojo("plan", "okada_coast", "--set", "offshore.dispersion=true")
    assert bad.returncode != 0 and "'fv2' has no dispersive form" in bad.stderr
