"""The netCDF writers' files against CF-1.11 (IOOS compliance checker, no high-priority
finding), written directly by each writer on small data; the bundled scenes' run outputs are
checked the same way in test_bundled_scenes.py. Also: one time convention everywhere, and
what a reader of the files sees."""
import json

import numpy as np
import pytest
import xarray as xr

from tests import cf_check

T = np.array([0.0, 0.5, 1.25])


def _offshore_files(out):
    from offshore.output import write_gauges, write_offshore
    x, y = np.linspace(0.0, 90.0, 10), np.linspace(0.0, 40.0, 5)
    X, Y = np.meshgrid(x, y)
    eta = np.stack([0.01 * np.sin(X / 10 + t) * np.cos(Y / 7) for t in T])
    write_offshore(out / "offshore.nc", x, y, T, eta, eta.max(axis=0), np.where(X < 50, 0.1 * X, np.nan),
                   -5.0 + 0.1 * X, {"scene": "demo"})
    write_gauges(out / "gauges.nc", ["a", "b"], T, eta[:, 0, :2], eta[:, 0, :2], eta[:, 0, :2],
                 xs=[1.0, 2.0], ys=[3.0, 4.0])


def _coupling_files(out):
    from coupling.boundary import write_boundary
    from coupling.loads import write_loads
    write_boundary(out / "boundary.nc", T, np.full((3, 4), 0.1), np.zeros((3, 4)), np.zeros((3, 4)),
                   np.zeros((3, 4)), np.full(4, 2.0), np.arange(4.0), np.arange(4.0))
    write_loads(out / "loads.nc", ["B1.west.outer", "B1.east.outer"], T, np.ones((3, 2)),
                np.ones((3, 2)), [1.0, 1.0], [1.0, 1.0], 1e-6, 2e5, [1.0, 0.0, 0.0])


def _probes_file(out):
    from nearshore.probes import Probes
    from nearshore.setup import build_particles
    P = build_particles(2, 0.02, [0.0, 0.0], [0.4, 0.3], fluid=[{"min": [0.0, 0.0], "max": [0.4, 0.1]}])
    pr = Probes([{"name": "p", "kind": "pressure", "at": [0.2, 0.02]},
                 {"name": "w", "kind": "water_level", "at": [0.2]}], P, 0.02, 0.028)
    for t in T:
        pr.sample(P, t)
    pr.write(out / "probes.nc")


def _inundation_file(out):
    """inundation.nc of a coupled scene: offshore maxima, and the site raster's variables
    (site_max_depth(y_site, x_site), ...) as the plant scene writes them."""
    from cases.bundled import bundled_scenes
    from cases.inundation import write_inundation
    from cases.scene import load_scene
    plant = load_scene(bundled_scenes()["plant"])
    x, y = np.linspace(-500.0, 500.0, 11), np.linspace(-300.0, 300.0, 7)
    z = np.broadcast_to(-0.01 * x, (7, 11)).copy()
    xs, ys = np.linspace(-40.0, 40.0, 9), np.linspace(-30.0, 30.0, 5)
    zs = np.broadcast_to(1.0 - 0.02 * xs, (5, 9)).copy()
    from cases.stage_context import MaximaMap, StageContext
    context = StageContext(
        offshore=MaximaMap(x, y, z, np.full((7, 11), 0.5), np.full((7, 11), 1.0)),
        nearshore_inundation=MaximaMap(xs, ys, zs, np.full((5, 9), 0.2), np.full((5, 9), 2.0)))
    write_inundation(plant, out, context)


@pytest.mark.parametrize("write", [_offshore_files, _coupling_files, _probes_file, _inundation_file])
def test_each_writer_passes_cf_1_11_with_no_high_priority_finding(write, tmp_path):
    cs = cf_check.checker()
    write(tmp_path)
    files = sorted(tmp_path.glob("*.nc"))
    assert files
    for path in files:
        assert cf_check.high_priority_findings(path, cs) == [], path.name
        with xr.open_dataset(path, decode_times=False) as ds:
            assert ds.attrs["Conventions"] == "CF-1.11" and "sojo" in ds.attrs["history"]
            if "time" in ds.coords:
                assert ds["time"].attrs["units"] == "seconds since 1970-01-01 00:00:00"
                np.testing.assert_array_equal(ds["time"].values, T)


def test_the_checker_finds_what_cf_forbids(tmp_path):
    """The check can fail: the files as sojo wrote them before (time in "s", coordinates with
    a _FillValue and no names) give high-priority findings."""
    cs = cf_check.checker()
    xr.Dataset({"max_depth": (("y", "x"), np.zeros((2, 3)), {"units": "m"})},
               coords={"x": ("x", [0.0, 1.0, 2.0], {"units": "m"}), "y": ("y", [0.0, 1.0], {"units": "m"}),
                       "time": ("time", [0.0, 1.0], {"units": "s", "standard_name": "time"})}
               ).to_netcdf(tmp_path / "old.nc")
    found = "\n".join(cf_check.high_priority_findings(tmp_path / "old.nc", cs))
    assert "_FillValue" in found and "time" in found


def test_one_time_convention_in_every_package():
    """nearshore cannot import offshore: its copy of the CF time attributes must be the same."""
    from nearshore import cf as near
    from offshore import output as off
    assert near.TIME_ATTRS == off.TIME_ATTRS and near.TIME_UNITS == off.TIME_UNITS


def test_what_a_user_reads_from_a_file_and_the_contract_checks(tmp_path):
    """Plain xarray decodes "seconds since 1970-01-01" to datetimes that start at the epoch;
    decode_times=False (or subtracting the first time) gives the seconds; the folder passes the
    project's contract check and the DESIGN.md checker's t = 0 test, which decodes times."""
    _offshore_files(tmp_path)
    with xr.open_dataset(tmp_path / "offshore.nc") as ds:
        assert ds["time"].values[0] == np.datetime64("1970-01-01T00:00:00")
        assert ds["time"].values.astype("datetime64[ns]").astype(float)[0] == 0.0
        assert ((ds["time"] - ds["time"][0]) / np.timedelta64(1, "s")).values.tolist() == T.tolist()
    (tmp_path / "summary.json").write_text(json.dumps(
        {"scene": "demo", "stages": {"offshore": {"ran": True, "wall_s": 0, "steps": 1, "cells": 50}}}))
    from cases.contract import problems
    assert problems(tmp_path) == []
