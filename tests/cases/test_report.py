"""The run report (cases/report.py): every figure whose source output exists is drawn, the HTML
is self-contained, and a real headless browser decodes every image.

Two output folders are used: a real pipeline run of the bundled `okada_coast` scene (offshore
only), and a synthetic folder holding every file of DESIGN.md section 3, written here with
xarray and h5py, for a coupled 3D scene with buildings (and a 2D one), whose contents are
known by construction: the particles inside a building, the growth exponent of the time per
step, which checks pass.

The browser check needs Debian's `chromium` package (binary /usr/bin/chromium); without a
chromium binary it is skipped. SOJO_CHROMIUM may name another binary.
"""
from __future__ import annotations

import base64
import io
import os
import pathlib
import re
import shutil
import subprocess

import numpy as np
import pytest

from cases.report import FIGURE_DIR, write_report
from cases.scene import parse_scene

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
DP = 0.5                    # particle spacing of the synthetic scene (m)
B1_MIN, B1_MAX, WALL = (-10.0, 10.0, 0.0), (-4.0, 20.0, 3.0), 0.5


# -- synthetic output folders -------------------------------------------------------------------
def coupled_scene(dim: int = 3):
    if dim == 2:
        data = {"scene": {"name": "slice2d", "description": "2D bore into a hollow building",
                          "duration": 4.0, "outputs": ["particles", "probes", "report"]},
                "nearshore": {"dimension": 2, "spacing": 0.05, "domain": {"min": [0.0, 0.0],
                                                                          "max": [4.0, 1.0]},
                              "fluid": [{"min": [3.0, 0.0], "max": [4.0, 0.6]}],
                              "buildings": [{"name": "H", "min": [1.0, 0.0], "max": [2.0, 0.6],
                                             "wall": 0.1}]}}
        return parse_scene(data)
    data = {
        "scene": {"name": "synthetic_site", "description": "synthetic coupled site with buildings",
                  "duration": 60.0,
                  "outputs": ["maxima", "gauges", "boundary", "particles", "probes", "inundation",
                              "loads", "report"]},
        "offshore": {"grid": {"dx": 1.0, "extent": [-20.0, 100.0, 0.0, 40.0]},
                     "bathymetry": {"profile": "plane_beach", "depth": 5.0, "slope": 0.05},
                     "source": {"type": "solitary", "height": 0.5, "x0": 80.0},
                     "gauges": [{"name": "g1", "x": 50.0, "y": 20.0}]},
        "coupling": {"line": {"x": 10.0}},
        "nearshore": {"spacing": DP,
                      "domain": {"min": [-20.0, 0.0, -1.0], "max": [10.0, 40.0, 3.0]},
                      "terrain": {"slope": 0.05, "shore_x": 0.0},
                      "buildings": [{"name": "B1", "min": list(B1_MIN), "max": list(B1_MAX),
                                     "wall": WALL,
                                     "openings": [{"face": "east", "min": [-4.5, 13.0, 0.0],
                                                   "max": [-4.0, 16.0, 2.0]}],
                                     "inner_walls": [{"min": [-7.25, 10.5, 0.0],
                                                      "max": [-6.75, 19.5, 2.5]}]},
                                    {"name": "B2", "min": [-16.0, 28.0, 0.0],
                                     "max": [-13.0, 32.0, 2.0], "wall": 0.5}]},
        "loads": {"buildings": ["B1"], "material": {"E": 3e10, "nu": 0.2}},
    }
    return parse_scene(data)


def _ds(vars_, coords, path):
    import xarray as xr
    xr.Dataset(vars_, coords=coords).to_netcdf(path, engine="netcdf4")


def inside_b1(pos):
    # inside the side walls and under the roof, from the base up: a building has no floor
    # of its own (the ground is its floor), so water at the ground inside it counts
    lo, hi = np.array(B1_MIN) + WALL, np.array(B1_MAX) - WALL
    lo[-1] = B1_MIN[-1]
    return np.all((pos > lo) & (pos < hi), axis=1)


def write_particles(out: pathlib.Path, dim: int, nsteps: int = 5) -> list[int]:
    """Water advancing towards -x, entering building B1; returns fluid counts inside B1."""
    import h5py
    (out / "particles").mkdir()
    rng = np.random.default_rng(1)
    inside = []
    for k in range(nsteps):
        t = 2.0 * k
        if dim == 3:
            g = np.mgrid[-20:10:DP, 0:40:DP, 0:1.5:DP].reshape(3, -1).T + DP / 2
            front = 10.0 - 6.0 * k
            fluid = g[g[:, 0] > front]
            wall = np.array([[x, y, 0.0] for x in np.arange(-10, -4, DP) for y in (10.0, 20.0)])
        else:
            g = np.mgrid[0:4:0.05, 0:0.5:0.05].reshape(2, -1).T + 0.025
            fluid = g[g[:, 0] > 3.0 - 0.6 * k]
            wall = np.array([[x, 0.0] for x in np.arange(0, 4, 0.05)])
        pos = np.concatenate([fluid, wall])
        kind = np.concatenate([np.zeros(len(fluid), np.int8), np.ones(len(wall), np.int8)])
        vel = rng.normal(0, 1, pos.shape) * (kind == 0)[:, None]
        inside.append(int(inside_b1(fluid).sum()) if dim == 3 else 0)
        with h5py.File(out / "particles" / f"step_{k:06d}.h5", "w") as h:
            h.attrs["time"] = t
            h.create_dataset("position", data=pos.astype(np.float32))
            h.create_dataset("velocity", data=vel.astype(np.float32))
            h.create_dataset("kind", data=kind)
            h.create_dataset("id", data=np.arange(len(pos), dtype=np.int64))
    return inside


def synthetic_run(out: pathlib.Path) -> tuple[dict, list[int]]:
    """Every §3 output of a coupled 3D run, and the summary the pipeline would pass."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    x, y = np.arange(-20.0, 100.5, 1.0), np.arange(0.0, 40.5, 1.0)
    X, Y = np.meshgrid(x, y)
    z = np.where(X < 100, 0.05 * -X, -5.0).clip(-5.0, None)
    eta_max = np.where(z < 1.0, 0.5 * np.exp(-((X - 60) / 30) ** 2) + 0.1, np.nan)
    t = np.linspace(0, 60, 61)
    _ds({"eta_max": (("y", "x"), eta_max), "z": (("y", "x"), z),
         "arrival_time": (("y", "x"), X / 7.0),
         "eta": (("time", "y", "x"), np.zeros((2,) + z.shape))},
        {"x": x, "y": y, "time": [0.0, 60.0]}, out / "offshore.nc")
    _ds({"eta": (("time", "gauge"), 0.3 * np.sin(t / 5)[:, None]),
         "u": (("time", "gauge"), 0.1 * np.cos(t / 5)[:, None]),
         "v": (("time", "gauge"), np.zeros((61, 1)))},
        {"time": t, "gauge": np.array(["g1"], dtype=object), "x": ("gauge", [50.0]),
         "y": ("gauge", [20.0])}, out / "gauges.nc")
    pts = np.arange(0.0, 40.5, 1.0)
    h = 0.5 + 0.3 * np.sin(t / 8)[:, None] + 0 * pts
    _ds({"h": (("time", "point"), h), "u": (("time", "point"), 0.2 * h),
         "v": (("time", "point"), 0 * h), "x": (("point",), 10.0 + 0 * pts),
         "y": (("point",), pts)}, {"time": t}, out / "boundary.nc")
    land = z > 0
    depth = np.where(land, np.clip(1.0 - 0.05 * (20 + X), 0, None), np.nan)
    _ds({"max_depth": (("y", "x"), depth), "max_speed": (("y", "x"), depth * 2),
         "model": (("y", "x"), np.ones(z.shape, np.int8)), "z": (("y", "x"), z)},
        {"x": x, "y": y}, out / "inundation.nc")
    inside = write_particles(out, 3)
    faces = ["B1.west.outer", "B1.east.outer", "B1.east.inner", "B1.roof.outer"]
    tf = np.linspace(0, 8, 200)
    F = np.stack([1e4 * np.sin(tf / 3) ** 2 * (k + 1) for k in range(3)] + [0 * tf], axis=1)
    F[100, 1] += 5e4                          # a spike: the raw peak lies above the quasi-static
    _ds({"force": (("time", "face"), F),
         "pressure": (("time", "probe"), 1e3 * np.sin(tf)[:, None]),
         "water_level": (("time", "probe"), np.full((200, 1), np.nan))},
        {"time": tf, "face": np.array(faces, dtype=object),
         "probe": np.array(["p1"], dtype=object)}, out / "probes.nc")
    _ds({"quasi_static": (("face",), F.max(axis=0) * 0.9), "raw_peak": (("face",), F.max(axis=0)),
         "force": (("time", "face"), F)}, {"time": tf, "face": np.array(faces, dtype=object)},
        out / "loads.nc")
    fig, ax = plt.subplots(figsize=(16, 8))                     # 1600 px: scaled down to embed
    ax.imshow(np.random.default_rng(0).random((20, 40)), cmap="jet")
    ax.set_title("deformed B1 (synthetic)")
    fig.savefig(out / "structure_B1.png", dpi=100)
    plt.close(fig)
    N = np.linspace(1e4, 5e4, 300)
    tps = 2e-6 * N ** 0.7
    summary = {
        "scene": "synthetic_site", "outputs": [], "checks": {
            "synolakis_runup": {"quantity": "relative error of run-up", "reference": "Synolakis",
                                "error": 0.02, "tolerance": 0.05, "passed": True},
            "mass_in_equals_mass_added": {"quantity": "relative mass error", "error": 0.3,
                                          "tolerance": 0.01}},
        "stages": {"loads": {"ran": True, "wall_s": 1.5, "steps": 1, "buildings": {
                       "B1": {"t_star": 6.1, "displacement_max_m": 1.2e-4,
                              "von_mises_max_pa": 3.4e5, "reaction_n": [1.0e4, 0.0, -2.0e3]}}},
                   "offshore": {"ran": True, "wall_s": 3.2, "cells": 4961, "steps": 812,
                                "dt_min": 0.051, "dt_max": 0.06, "mass_error": 1e-15},
                   "nearshore": {"ran": True, "wall_s": 40.0, "steps": 300, "particles_max": 50000,
                                 "particle_steps": 9e6, "dt_min": 1e-3, "dt_max": 2e-3,
                                 "mass_error": 0.0, "time_per_step": tps.tolist(),
                                 "particles": N.astype(int).tolist()}},
        "effects": {"coriolis": {"on": False, "reason": "domain L = 120 m << Rossby radius"},
                    "friction": {"on": True, "reason": "manning_n = 0.025"}},
        "coupling": {"volume_through_line": 120.5, "volume_entered": 118.0, "volume_left": 2.1,
                     "particles_created": 12000},
    }
    return summary, inside


# -- helpers ------------------------------------------------------------------------------------
def images(html: str) -> list[str]:
    return re.findall(r'<img[^>]*\bsrc="([^"]*)"', html)


def assert_self_contained(html: str) -> int:
    srcs = images(html)
    for s in srcs:
        assert s.startswith("data:image/png;base64,"), s[:60]
        png = base64.b64decode(s.split(",", 1)[1], validate=True)
        assert png[:8] == PNG_MAGIC
        from PIL import Image
        with Image.open(io.BytesIO(png)) as im:
            im.verify()
    # no external resource: no src/href to http(s) or a file, no <link>
    assert not re.search(r'(src|href)="(?!data:|#)', html)
    assert "<link" not in html
    return len(srcs)


def chromium() -> str | None:
    for name in (os.environ.get("SOJO_CHROMIUM"), "chromium", "chromium-browser",
                 "google-chrome", "google-chrome-stable"):
        if name and shutil.which(name):
            return shutil.which(name)
    return None


def browser_load(html_path: pathlib.Path, tmp: pathlib.Path):
    """(DOM after load, chromium's stderr, screenshot path) from headless chromium."""
    exe = chromium()
    common = [exe, "--headless", "--no-sandbox", "--disable-gpu", f"--user-data-dir={tmp / 'prof'}",
              "--window-size=1200,3000", "--run-all-compositor-stages-before-draw",
              "--virtual-time-budget=5000", "--disable-dev-shm-usage"]
    url = html_path.resolve().as_uri()
    dom = subprocess.run(common + ["--dump-dom", url], capture_output=True, text=True, timeout=90)
    shot = tmp / "report_screenshot.png"
    subprocess.run(common + [f"--screenshot={shot}", url], capture_output=True, timeout=90)
    keep = os.environ.get("SOJO_REPORT_SCREENSHOT")
    if keep and shot.exists():
        shutil.copy(shot, keep)
    return dom.stdout, dom.stderr, shot


# -- tests --------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    out = tmp_path_factory.mktemp("synthetic_run")
    summary, inside = synthetic_run(out)
    md, html = write_report(coupled_scene(3), out, summary)
    return out, md, html, inside


@pytest.fixture(scope="module")
def okada(tmp_path_factory):
    from cases.bundled import bundled_scenes
    from cases.pipeline import run_scene
    from cases.scene import load_scene
    scene = load_scene(bundled_scenes()["okada_coast"])
    # a coarser grid (4 km) keeps the run a few seconds; the report reads whatever it wrote
    scene = scene.with_values(**{"scene.outputs": list(scene.outputs) + ["report"],
                                 "offshore.grid.dx": 4000.0})
    out = tmp_path_factory.mktemp("okada_run")
    summary = run_scene(scene, out, force=True, progress=False)
    return out, summary


def test_report_draws_every_figure_whose_source_output_exists(synthetic):
    out, md, html, _ = synthetic
    text = html.read_text()
    n = assert_self_contained(text)
    keys = {p.stem for p in (out / FIGURE_DIR).glob("*.png")}
    assert keys == {"eta_max", "gauges", "boundary", "inundation", "snapshots", "forces", "probes",
                    "structure_B1", "time_per_step"}
    assert n == len(keys)
    assert "could not be drawn" not in text
    assert html.stat().st_size < 3e6
    assert not list(out.glob("*.part")) and not list((out / FIGURE_DIR).glob("*.part"))
    mdtext = md.read_text()
    for k in keys:
        assert f"({FIGURE_DIR}/{k}.png)" in mdtext


def test_header_lists_stages_effects_coupling_books_and_check_verdicts(synthetic):
    _, md, html, _ = synthetic
    text = md.read_text()
    for needle in ("| offshore | ran |", "| nearshore | ran |", "| loads | ran |",
                   "| coriolis | off | domain L = 120 m << Rossby radius |",
                   "| volume through line | 120.5 |", "| volume entered | 118 |",
                   "| volume left | 2.1 |", "| 0.001 – 0.002 |"):
        assert needle in text, needle
    # error <= tolerance decides the verdict when the check gives none
    assert re.search(r"\| synolakis_runup \|.*\| 0.02 \| 0.05 \| PASS \|", text)
    assert re.search(r"\| mass_in_equals_mass_added \|.*\| 0.3 \| 0.01 \| FAIL \|", text)
    assert '<td class="fail">FAIL</td>' in html.read_text()


def test_water_volume_inside_building_counts_the_fluid_particles_in_its_inner_box(synthetic):
    """V = N dp^3 with N the fluid particles in (min + wall, max - wall), known by construction."""
    _, md, _, inside = synthetic
    rows = re.findall(r"\| B1 \| ([\d.e+-]+) \| ([\d,]+) \| ([\d.e+-]+) \|", md.read_text())
    assert len(rows) == 4                       # four of the five saved times are shown
    times = [float(r[0]) for r in rows]
    assert times == [0.0, 2.0, 6.0, 8.0]
    for (t, n, vol) in rows:
        n_exact = inside[int(round(float(t) / 2.0))]
        assert int(n.replace(",", "")) == n_exact
        assert float(vol) == pytest.approx(n_exact * DP ** 3, rel=1e-3)
    assert inside[-1] > 0 and inside[0] == 0      # the water did reach the building
    # below the read cap the snapshots are read whole and the counts are exact
    assert "Subsampled" not in md.read_text() and "estimated" not in md.read_text()


def test_time_per_step_growth_exponent_is_fitted_from_the_summary(synthetic):
    """t_step = c N^0.7 exactly, so the least-squares exponent of log t on log N is 0.700."""
    _, md, _, _ = synthetic
    m = re.search(r"growth exponent b = ([\d.]+)", md.read_text())
    assert m and float(m.group(1)) == pytest.approx(0.7, abs=1e-3)


def test_large_stage_png_is_scaled_down_before_embedding(synthetic):
    from PIL import Image
    out, _, _, _ = synthetic
    with Image.open(out / FIGURE_DIR / "structure_B1.png") as im:
        assert im.width == 1000
    with Image.open(out / "structure_B1.png") as im:
        assert im.width == 1600


def test_2d_scene_gets_a_side_view_and_no_missing_source_figures(tmp_path):
    write_particles(tmp_path, 2)
    summary = {"stages": {"nearshore": {"ran": True, "steps": 10}}, "effects": {}, "checks": {}}
    md, html = write_report(coupled_scene(2), tmp_path, summary)
    assert {p.stem for p in (tmp_path / FIGURE_DIR).glob("*.png")} == {"snapshots"}
    assert "side view (x-z)" in md.read_text()
    assert assert_self_contained(html.read_text()) == 1


def test_pipeline_writes_the_report_of_a_real_offshore_run(okada):
    out, summary = okada
    html = (out / "report.html").read_text()
    assert (out / "report.md").exists()
    assert assert_self_contained(html) == 3        # eta_max, gauges, inundation
    assert {p.stem for p in (out / FIGURE_DIR).glob("*.png")} == {"eta_max", "gauges", "inundation"}
    md = (out / "report.md").read_text()
    st = summary["stages"]["offshore"]
    assert f"| offshore | ran | – | {st['wall_s']:.4g} | {st['cells']:,} |" in md
    assert "| nearshore | skipped | the scene has no [nearshore] section |" in md


def test_bad_arguments_are_refused_with_the_parameter_named(tmp_path):
    with pytest.raises(ValueError, match="out_dir="):
        write_report(coupled_scene(2), tmp_path / "missing", {})
    with pytest.raises(ValueError, match="summary="):
        write_report(coupled_scene(2), tmp_path, [1, 2])


@pytest.mark.skipif(chromium() is None, reason="no chromium binary found (Debian: apt-get install "
                    "-y chromium, binary /usr/bin/chromium; or set SOJO_CHROMIUM)")
def test_every_figure_loads_in_a_real_headless_browser(synthetic, tmp_path):
    """The browser decodes every data-URI image to the width its PNG header states."""
    out, _, html, _ = synthetic
    srcs = images(html.read_text())
    widths = [int.from_bytes(base64.b64decode(s.split(",", 1)[1])[16:20], "big") for s in srcs]
    dom, err, shot = browser_load(html, tmp_path)
    m = re.search(r'<body[^>]*data-loaded="(\d+)/(\d+)"', dom)
    assert m, "the report's load script did not run; chromium said: " + err[-800:]
    assert (int(m.group(1)), int(m.group(2))) == (len(srcs), len(srcs))
    w = re.search(r'data-natural-widths="([\d,]*)"', dom)
    assert [int(v) for v in w.group(1).split(",")] == widths
    assert min(widths) > 0
    assert shot.exists() and shot.read_bytes()[:8] == PNG_MAGIC


def test_a_broken_output_file_becomes_a_warning_not_a_lost_report(tmp_path):
    write_particles(tmp_path, 2)
    (tmp_path / "gauges.nc").write_bytes(b"not a netCDF file")
    summary = {"stages": {}}
    md, html = write_report(coupled_scene(2), tmp_path, summary)
    assert summary["report"]["figures"] == 1
    assert summary["report"]["warnings"][0].startswith("Offshore: gauges: could not be drawn")
    text = md.read_text()
    assert "## Warnings" in text and "Offshore: gauges: could not be drawn" in text
    assert {p.stem for p in (tmp_path / FIGURE_DIR).glob("*.png")} == {"snapshots"}
    assert assert_self_contained(html.read_text()) == 1


def test_snapshot_reader_reads_a_strided_subsample_of_at_most_the_cap(tmp_path, monkeypatch):
    """Three ranks' pieces of one saved time (one empty): every k-th particle of each, k the
    smallest stride that keeps the frame within the cap; only position, kind and velocity
    are touched, and no read returns more rows than the cap."""
    import h5py

    from cases.snapshots import _read_particles
    sizes, cap = (30_000, 20_001, 0), 1000
    paths, whole = [], []
    for r, n in enumerate(sizes):
        pos = np.arange(3 * n, dtype=np.float32).reshape(n, 3)
        whole.append(pos)
        paths.append(tmp_path / f"step_000000_r{r:04d}.h5")
        with h5py.File(paths[-1], "w") as h:
            h.attrs["time"] = 3.5
            h.create_dataset("position", data=pos)
            h.create_dataset("velocity", data=-pos)
            h.create_dataset("kind", data=(np.arange(n) % 2).astype(np.int8))
            h.create_dataset("pressure", data=np.ones(n, np.float32))
    reads = []
    real = h5py.Dataset.__getitem__

    def counting(self, key):
        data = real(self, key)
        reads.append((self.name, len(data)))
        return data
    monkeypatch.setattr(h5py.Dataset, "__getitem__", counting)
    frame = _read_particles(paths, cap=cap)
    k = 51                      # ceil(50001 / 1000); 589 + 393 + 0 = 982 rows
    assert (frame.stride, frame.total, frame.time) == (k, sum(sizes), 3.5)
    assert len(frame.position) == len(frame.kind) == len(frame.velocity) <= cap
    np.testing.assert_array_equal(frame.position, np.concatenate([p[::k] for p in whole]))
    np.testing.assert_array_equal(frame.kind, np.concatenate([np.arange(n)[::k] % 2 for n in sizes]))
    assert {name for name, _ in reads} == {"/position", "/kind", "/velocity"}
    for name in ("/position", "/kind", "/velocity"):
        assert sum(n for nm, n in reads if nm == name) <= cap


def test_snapshot_caption_and_building_table_say_the_frames_were_subsampled(tmp_path, monkeypatch):
    """(Read whole, below the cap, they say nothing of it: see the synthetic run's test.)"""
    from cases import report_nearshore, snapshots
    write_particles(tmp_path, 2, nsteps=1)      # 200 fluid + 80 wall particles
    monkeypatch.setattr(snapshots, "READ_CAP", 100)
    fig, table = report_nearshore._fig_snapshots(coupled_scene(2), tmp_path, {})
    assert "Subsampled on reading (at most 100 particles per saved time)" in fig.caption
    assert "1 in 3 of 280 at t = 0 s" in fig.caption
    assert "estimates" in fig.caption
    assert table.title == "Water inside buildings (estimated from a subsample)"


def test_building_outlines_follow_the_coupling_frame_rotation():
    """x_off = origin + R(theta) x_near: at theta = 90 deg, (x, y) -> (x0 - y, y0 + x)."""
    import dataclasses

    from cases.report_figures import _building_outlines
    scene = coupled_scene(3)
    scene = dataclasses.replace(scene, coupling=dataclasses.replace(
        scene.coupling, origin=(100.0, 5.0), rotation=90.0))
    (name, near), = [o for o in _building_outlines(scene, "near") if o[0] == "B1"]
    (_, off), = [o for o in _building_outlines(scene, "off") if o[0] == "B1"]
    np.testing.assert_allclose(off[:, 0], 100.0 - near[:, 1], atol=1e-12)
    np.testing.assert_allclose(off[:, 1], 5.0 + near[:, 0], atol=1e-12)
    assert near[0].tolist() == [B1_MIN[0], B1_MIN[1]]
