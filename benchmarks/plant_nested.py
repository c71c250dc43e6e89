"""The plant on nested offshore grids down to 1.85 m at the site: its hand-over deficit.

The bundled plant's books (volume entered against volume in through the line) read -24.5 %: its
50 m offshore cells hold neither the +3 m seawall nor the buildings, so the series on the line
answers for another coast than the SPH site's (``benchmarks/plant_own_coast.py``: on the
offshore's own coast, -0.8 %).  This script runs the same scene with nested offshore grids
(``[[offshore.nests]]``, ratio 3: 50 -> 16.7 -> 5.6 -> 1.85 m) whose finest level covers the
SPH domain and the coupling line and takes a 1 m site DEM: the ground of
``cases/scenes/plant_dems.py`` (seawall and platform) and, unless ``--no-buildings``, the
buildings as solid blocks up to their roofs.  It prints the coupling books and the offshore
levels.

    python benchmarks/plant_nested.py [--out DIR] [--no-buildings] [--sph-box]
                                      [--offshore-only] [--set KEY=VALUE ...]
                                      [--vary KEY=V1,V2,... ...]

``--sph-box`` also puts the SPH domain's closed faces (its west, south and north walls) into that
DEM, so the offshore grid holds the box the SPH water is held in; ``--offshore-only`` runs the
offshore stage alone (the levels, no SPH); ``--set`` passes
overrides to ``sojo run`` (e.g. ``nearshore.spacing=1.25``); ``--vary`` runs ``sojo study`` on
the nested scene instead (``--vary offshore.grid.dx=100,75,50``: every level's cells scale with
the base's, so the finest nest's cell is 3.70, 2.78, 1.85 m), into DIR/study.
"""
from __future__ import annotations

import argparse
import json
import pathlib
import shutil
import subprocess
import sys
import tempfile

import numpy as np
import xarray as xr

from cases.bundled import resolve
from cases.scene import load_scene

sys.path.insert(0, str(resolve("plant").parent))
import plant_dems  # noqa: E402  (the bundled scene's own DEM generator)

NESTS = """
# nested offshore grids toward the site (benchmarks/plant_nested.py): 16.7, 5.6, 1.85 m
[[offshore.nests]]
name = "n17"
extent = [-500.0, 1500.0, -600.0, 600.0]
[[offshore.nests]]
name = "n6"
parent = "n17"
extent = [-200.0, 400.0, -200.0, 200.0]
[[offshore.nests]]
name = "site"
parent = "n6"
extent = [-75.0, 98.0, -36.0, 36.0]
bathymetry = { file = "plant_site_nest.nc", variable = "z" }
"""


def site_dem(scene, buildings: bool, sph_box: bool = False) -> xr.Dataset:
    """The finest nest's DEM: plant_dems.bed (seawall, platform) on 1 m over x [-100, 120],
    y [-60, 60]; with ``buildings``, each nearshore building raised to its roof as a solid block
    (offshore frame = nearshore frame here: origin (0, 0), no rotation); with ``sph_box``, the
    SPH domain's closed faces (west, south, north) as 4 m thick walls up to its top, so that
    the offshore grid holds the box the SPH water is held in."""
    c = scene.coupling
    if tuple(c.origin) != (0.0, 0.0) or c.rotation != 0.0:
        raise ValueError("the plant's nearshore frame is the offshore one; this script assumes it")
    x = np.arange(-100.0, 121.0, 1.0)
    y = np.arange(-60.0, 61.0, 1.0)
    X, Y = np.meshgrid(x, y)
    z = plant_dems.bed(X, Y, seawall=True)
    if sph_box:
        near = scene.nearshore
        (x0, y0, _), (x1, y1, top) = near.domain_min, near.domain_max
        west = (X >= x0 - 4.0) & (X < x0) & (Y >= y0 - 4.0) & (Y <= y1 + 4.0)
        sides = (X >= x0 - 4.0) & (X <= x1) & (((Y >= y0 - 4.0) & (Y < y0)) |
                                               ((Y > y1) & (Y <= y1 + 4.0)))
        z = np.where(west | sides, np.maximum(z, top), z)
    if buildings:
        for b in scene.nearshore.buildings:
            inside = (X >= b.min[0]) & (X <= b.max[0]) & (Y >= b.min[1]) & (Y <= b.max[1])
            z = np.where(inside, np.maximum(z, b.max[2]), z)
    return xr.Dataset({"z": (("y", "x"), z, {"units": "m", "long_name": "bed elevation"})},
                      coords={"x": ("x", x, {"units": "m"}), "y": ("y", y, {"units": "m"})},
                      attrs={"title": "plant site for the finest offshore nest",
                             "source": "benchmarks/plant_nested.py"})


def nested_scene(folder: pathlib.Path, buildings: bool = True, offshore_only: bool = False,
                 sph_box: bool = False) -> pathlib.Path:
    """Write the plant scene with its nests and site DEM into ``folder``; the TOML path."""
    src = resolve("plant")
    here = src.parent
    scene = load_scene(src)
    site_dem(scene, buildings, sph_box).to_netcdf(folder / "plant_site_nest.nc")
    for f in ("plant_bathymetry.nc", "plant_site.nc"):
        shutil.copy(here / f, folder / f)
    text = src.read_text()
    if offshore_only:
        text = text.replace('outputs = ["snapshots", "maxima", "gauges", "boundary", "particles", '
                            '"probes", "inundation", "loads", "report"]',
                            'outputs = ["snapshots", "maxima", "gauges", "boundary"]')
    path = folder / "plant_nested.toml"
    path.write_text(text + NESTS)
    return path


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=None, help="output folder (default: a temporary one)")
    ap.add_argument("--no-buildings", action="store_true",
                    help="the site DEM without the buildings (seawall and platform only)")
    ap.add_argument("--offshore-only", action="store_true", help="run the offshore stage alone")
    ap.add_argument("--sph-box", action="store_true",
                    help="put the SPH domain's closed faces into the site DEM as walls")
    ap.add_argument("--set", action="append", default=[], help="KEY=VALUE for sojo run")
    ap.add_argument("--vary", action="append", default=[],
                    help="KEY=V1,V2,...: a sojo study of the nested scene instead of one run")
    a = ap.parse_args(argv)
    root = pathlib.Path(a.out or tempfile.mkdtemp(prefix="plant_nested_"))
    root.mkdir(parents=True, exist_ok=True)
    scene_dir = root / "scene"
    scene_dir.mkdir(exist_ok=True)
    path = nested_scene(scene_dir, buildings=not a.no_buildings, offshore_only=a.offshore_only,
                        sph_box=a.sph_box)
    if a.vary:
        cmd = [sys.executable, "-m", "cases.cli", "study", str(path), "--out", str(root / "study"),
               "--force"]
        for kv in a.set:
            cmd += ["--set", kv]
        for kv in a.vary:
            cmd += ["--vary", kv]
        subprocess.run(cmd, check=True)
        return
    out = root / "run"
    cmd = [sys.executable, "-m", "cases.cli", "run", str(path), "--out", str(out), "--force"]
    for kv in a.set:
        cmd += ["--set", kv]
    subprocess.run(cmd, check=True)
    s = json.loads((out / "summary.json").read_text())
    off = s["stages"]["offshore"]
    print(f"offshore: {off['wall_s']:.1f} s, mass error {off['mass_error']:.2g}")
    for lv in off.get("levels", []):
        print(f"  {lv['name']:5s} dx {lv['dx']:7.3g} m  {lv['cells']:7d} cells  {lv['steps']:6d} "
              f"steps  {lv['wall_s']:7.1f} s  eta_max {lv['eta_max_m']}")
    c = s.get("coupling")
    if c:
        print(f"hand-over: volume in through the line {c['volume_in_through_line']:.1f} m3, "
              f"entered {c['volume_entered']:.1f} m3: {100 * c['entered_error']:+.2f} %; "
              f"net balance {100 * c['balance_error']:+.2f} %")


if __name__ == "__main__":
    main()
