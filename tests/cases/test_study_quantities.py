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
