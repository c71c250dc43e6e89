"""What `sojo study` tabulates for a nearshore run (cases.study.scene_quantities): the peak of
each pressure probe beside the water-level depths, read back from probes.nc."""
import numpy as np
import xarray as xr

from cases.bundled import bundled_scenes
from cases.pipeline import run_scene
from cases.scene import load_scene, replace
from cases.study import scene_quantities


def test_study_reads_each_pressure_probes_peak_off_probes_nc(tmp_path):
    scene = load_scene(bundled_scenes()["dam_break_2d"])
    # coarse, and long enough for the surge to reach the far wall's foot (x = 0.595 m)
    scene = replace(scene, duration=0.5, nearshore=replace(scene.nearshore, spacing=0.01))
    run_scene(scene, tmp_path, progress=False)
    q = scene_quantities(scene, tmp_path)
    with xr.open_dataset(tmp_path / "probes.nc") as ds:
        k = ds["probe"].values.tolist().index("wall_base")
        peak = float(np.nanmax(ds["pressure"].values[:, k]))
    assert peak > 100.0                      # the surge loaded the wall's foot
    assert q["pressure_wall_base_Pa"] == peak
    assert "depth_level_mid_m" in q


def test_a_study_of_a_reference_no_run_checks_compares_its_probes(tmp_path):
    """dam_break_3d names reference = "kleefsman", which no run checks itself (its bounds are
    `sojo validate dam_break_3d`'s): `sojo study dam_break_3d` stopped with "the run produced
    no reference check". It now tabulates the probes, as for a scene without a reference."""
    from cases.study import run_study
    # with_values, not replace: the study rebuilds each variant from the scene's own keys
    scene = load_scene(bundled_scenes()["dam_break_3d"]).with_values(
        **{"scene.duration": 0.05, "scene.outputs": ["probes"], "nearshore.spacing": 0.1})
    rows = run_study(scene, [("nearshore.shifting", [False, True])], tmp_path / "study")
    assert [r["nearshore.shifting"] for r in rows] == [False, True]
    assert all("depth_H_reservoir_m" in r and "pressure_P1_Pa" in r for r in rows)
    assert "change_vs_finest" in rows[0]
    assert (tmp_path / "study" / "study.csv").exists()
