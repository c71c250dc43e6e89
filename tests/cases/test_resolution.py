"""cases.resolution: the water inside a building as the report and the study count it, and
how far from converged a run is by its scene's shipped spacing study."""
import shutil

import h5py
import numpy as np
import pytest

from cases import resolution as R
from cases.bundled import bundled_scenes
from cases.scene import load_scene


def _write_step(folder, step, t, inside, outside, walls_inside, rng):
    """A saved time of flood_building with ``inside`` fluid particles in B1's inner box
    (x 0.475..0.775, y 0.275..0.525, z 0..0.225: min + wall .. max - wall, from its base up)."""
    lo, hi = np.array([0.475, 0.275, 0.0]), np.array([0.775, 0.525, 0.225])
    pin = lo + (hi - lo) * rng.uniform(0.01, 0.99, size=(inside + walls_inside, 3))
    pout = np.column_stack([rng.uniform(1.0, 1.5, outside), rng.uniform(0, 0.8, outside),
                            rng.uniform(0, 0.2, outside)])
    kind = np.r_[np.zeros(inside, np.int8), np.ones(walls_inside, np.int8),
                 np.zeros(outside, np.int8)]
    folder.mkdir(parents=True, exist_ok=True)
    with h5py.File(folder / f"step_{step:06d}.h5", "w") as f:
        f["position"] = np.vstack([pin, pout])
        f["velocity"] = np.zeros((kind.size, 3))
        f["kind"] = kind
        f.attrs["time"] = t


def test_water_inside_a_building_is_its_fluid_particles_volume_over_the_inner_floor(tmp_path):
    scene = load_scene(bundled_scenes()["flood_building"])
    rng = np.random.default_rng(1)
    _write_step(tmp_path / "particles", 0, 0.1, 240, 100, 50, rng)
    _write_step(tmp_path / "particles", 10, 0.2, 480, 30, 50, rng)
    _write_step(tmp_path / "particles", 20, 0.3, 300, 200, 50, rng)
    got = R.water_inside(scene, tmp_path)["B1"]
    # 480 particles of (0.025 m)^3 over the floor: the inner box 0.30 x 0.25 m less the inner
    # wall's 0.05 x 0.25 m, 480 * 1.5625e-5 / 0.0625
    assert got["particles"] == 480 and got["t"] == 0.2
    assert got["volume"] == pytest.approx(7.5e-3, rel=1e-12)
    assert got["depth_m"] == pytest.approx(0.12, rel=1e-12)


def _study_rows():
    # inside_B1_m: 13.6 % from 1.5 to the finest, 2.3 % between the two finest: not converged
    # force: 1 % and 1 %: converged
    # eta_max_G_m: an offshore gauge, the same in every row: not reached by the knob
    return [{"nearshore.spacing": 1.5, "wall_s": 10.0, "inside_B1_m": 1.0, "force_F_N": 101.0,
             "eta_max_G_m": 3.4},
            {"nearshore.spacing": 1.25, "wall_s": 20.0, "inside_B1_m": 0.9, "force_F_N": 99.0,
             "eta_max_G_m": 3.4},
            {"nearshore.spacing": 1.0, "wall_s": 40.0, "inside_B1_m": 0.88, "force_F_N": 100.0,
             "eta_max_G_m": 3.4}]


def test_convergence_is_the_change_to_the_finest_spacing_and_between_the_two_finest():
    conv = {c["quantity"]: c for c in R.convergence(_study_rows(), 1.5)}
    inside = conv["inside_B1_m"]
    assert inside["here"] == 1.0 and inside["finest"] == 0.88 and inside["second"] == 0.9
    assert inside["change_here"] == pytest.approx(0.12 / 0.88, rel=1e-12)
    assert inside["change_last"] == pytest.approx(0.02 / 0.88, rel=1e-12)
    assert inside["converged"] is False
    force = conv["force_F_N"]
    assert force["change_here"] == pytest.approx(0.01) and force["change_last"] == pytest.approx(0.01)
    assert force["converged"] is True
    assert set(conv) == {"inside_B1_m", "force_F_N", "eta_max_G_m"}    # wall time is not one
    gauge = conv["eta_max_G_m"]
    assert gauge["affected"] is False and gauge["converged"] is False and gauge["change_here"] == 0
    # at the finest spacing itself: the change between the two finest still decides
    rows = _study_rows()
    rows[1]["force_F_N"] = 90.0
    at_finest = {c["quantity"]: c for c in R.convergence(rows, 1.0)}
    assert at_finest["force_F_N"]["change_here"] == 0.0
    assert at_finest["force_F_N"]["converged"] is False
    # a spacing the study has not: only the two finest decide
    off = {c["quantity"]: c for c in R.convergence(_study_rows(), 0.7)}
    assert off["inside_B1_m"]["here"] is None and off["force_F_N"]["converged"] is True


def test_the_report_says_how_far_from_converged_by_the_scenes_shipped_study(tmp_path):
    from cases.report_nearshore import _resolution
    shutil.copy(bundled_scenes()["flood_building"], tmp_path / "fb.toml")
    rows = _study_rows()
    for r in rows:
        r["nearshore.spacing"] /= 60.0          # 0.025, 0.0208, 0.0167
    lines = ["# sojo study fb --vary nearshore.spacing=0.025,0.02083,0.01667",
             ",".join(rows[0])] + [",".join(repr(v) for v in r.values()) for r in rows]
    (tmp_path / "fb_study.csv").write_text("\n".join(lines) + "\n")
    scene = load_scene(tmp_path / "fb.toml")
    out = tmp_path / "out"
    _write_step(out / "particles", 0, 0.2, 480, 30, 0, np.random.default_rng(2))
    summary = {"stages": {"nearshore": {"dt_min": 1e-4, "dt_max": 2e-4},
                          "loads": {"buildings": {"B1": {"h_max_front_m": 0.15}}}}}
    items = _resolution(scene, out, summary)
    own = dict(items[0].rows)
    assert own["particle spacing dp (m)"] == "0.025"
    assert own["water inside B1 at its fullest (t = 0.2 s)"].startswith("mean depth 0.12 m = 4.8 dp")
    assert own["flow depth in front of B1 at most"] == "0.15 m = 6 dp"
    table = {r[0]: r for r in items[1].rows}
    assert "fb_study.csv" in items[1].title and "sojo study fb" in items[1].title
    assert table["inside_B1_m"][3] == "13.6 %" and table["inside_B1_m"][5] == "not converged"
    assert table["force_F_N"][5] == "converged"
    assert table["eta_max_G_m"][5] == "the same at every spacing"
    verdict = items[2].rows[0][0]
    assert verdict.startswith("1 of the 2 quantities the spacing moves are within 5 %")
    assert "(1 more are the same at every spacing)" in verdict
    assert "inside_B1_m: this run 0.12, the study 1): they differ" in verdict   # other settings


def test_the_report_without_a_study_says_one_run_cannot_measure_its_own_error(tmp_path):
    from cases.report_nearshore import _resolution
    scene = load_scene(bundled_scenes()["flood_building"])
    _write_step(tmp_path / "particles", 0, 0.2, 10, 10, 0, np.random.default_rng(3))
    items = _resolution(scene, tmp_path, {})
    text = items[-1].rows[0][0]
    assert "cannot measure its own error" in text
    assert "sojo study flood_building --vary nearshore.spacing=0.025,0.02,0.0163" in text


def test_the_plant_ships_a_spacing_study_at_its_default_spacing():
    """cases/scenes/plant_study.csv (package data): the report of `sojo run plant` reads it;
    its spacings include the default's, so the report sets this run against its own row."""
    scene = load_scene(bundled_scenes()["plant"])
    path = R.study_file(scene)
    assert path is not None and path.name == "plant_study.csv"
    how, rows = R.read_study(path)
    assert how.startswith("sojo study plant --vary nearshore.spacing=")
    spacings = sorted(r["nearshore.spacing"] for r in rows)
    assert scene.nearshore.spacing in spacings and len(spacings) >= 3
    conv = {c["quantity"]: c for c in R.convergence(rows, scene.nearshore.spacing)}
    assert conv["inside_main_m"]["here"] > 0.3      # the default floods the main building
