"""The plant's hand-over on the offshore model's own coast.

The bundled plant's books (volume entered against volume through the line) read -24.5 %:
its 50 m offshore cells hold neither the +3 m seawall nor the buildings, so the series on the
line answers for another coast than the SPH site's. This script runs the same scene with the
SPH site made the offshore's coast -- the offshore bed (on its nodes, bilinear between them,
as the offshore grid holds it) written as the site DEM, the buildings and the loads stage
dropped -- and prints both books. Measured (2 cores, ~10 min for both):
-24.51 % and -0.80 %.

    python benchmarks/plant_own_coast.py [--out DIR]
"""
from __future__ import annotations

import argparse
import json
import pathlib
import re
import shutil
import subprocess
import sys
import tempfile

import numpy as np
import xarray as xr

from cases.bundled import resolve
from cases.scene import load_scene
from cases.coast import offshore_bed_held
from coupling.site import Frame


def own_coast_scene(folder: pathlib.Path) -> pathlib.Path:
    """Write the plant scene on the offshore's coast into ``folder``; returns the TOML path."""
    src = resolve("plant")
    here = src.parent
    site = xr.open_dataset(here / "plant_site.nc")
    scene = load_scene(src)
    X, Y = np.meshgrid(site["x"].values, site["y"].values)
    frame = Frame(scene.coupling.origin, scene.coupling.rotation)
    world = frame.to_offshore(np.stack([X.ravel(), Y.ravel()], axis=1))
    z = offshore_bed_held(scene, world).reshape(X.shape)
    text = src.read_text()
    out = site.copy()
    out["z"] = (("y", "x"), z)
    out.to_netcdf(folder / "plant_site.nc")
    shutil.copy(here / "plant_bathymetry.nc", folder / "plant_bathymetry.nc")
    # no buildings, no loads, no force probe on a building
    text = re.sub(r"\[\[nearshore\.buildings\]\].*?(?=\n\[(?!\[nearshore\.buildings))", "", text,
                  flags=re.S)
    text = re.sub(r"\n\[loads\].*?(?=\n\[|\Z)", "\n", text, flags=re.S)
    text = "\n".join(line for line in text.splitlines() if "building =" not in line)
    text = re.sub(r"outputs = \[[^\]]*\]", 'outputs = ["gauges", "boundary", "probes"]', text)
    path = folder / "plant_own_coast.toml"
    path.write_text(text + "\n")
    return path


def books(out: pathlib.Path) -> dict:
    c = json.loads((out / "summary.json").read_text())["coupling"]
    return {k: c[k] for k in ("volume_in_through_line", "volume_entered", "entered_error")}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=None, help="folder for both runs (default: a temporary one)")
    a = ap.parse_args(argv)
    root = pathlib.Path(a.out or tempfile.mkdtemp(prefix="plant_own_coast_"))
    root.mkdir(parents=True, exist_ok=True)
    scene_dir = root / "scene"
    scene_dir.mkdir(exist_ok=True)
    scene = own_coast_scene(scene_dir)
    for name, target in (("bundled plant", "plant"), ("on the offshore's coast", str(scene))):
        out = root / re.sub(r"\W+", "_", name)
        subprocess.run([sys.executable, "-m", "cases.cli", "run", target, "--out", str(out),
                        "--force"], check=True, stderr=subprocess.DEVNULL)
        b = books(out)
        print(f"{name:24s} volume in through the line {b['volume_in_through_line']:9.1f} m3, "
              f"entered {b['volume_entered']:9.1f} m3: {100 * b['entered_error']:+.2f} %")


if __name__ == "__main__":
    main()
