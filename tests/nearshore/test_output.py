"""Particle snapshots: the XDMF index must describe exactly what the HDF5 files hold."""
import json
import subprocess
import sys
import xml.etree.ElementTree as ET

import h5py
import numpy as np
import pytest

from nearshore.output import SnapshotWriter, XdmfWriter, step_filename, write_step

class FakeParticles:
    """Stand-in with the attribute names of nearshore.particles.Particles."""

    def __init__(self, position, kind=None, pressure=None, velocity=None, mass=None, face=None,
                 load_pressure=None):
        position = np.asarray(position, dtype=np.float64)
        self.n, self.dim = position.shape
        self.capacity = self.n + 5          # arrays longer than n, as in the real store
        pad = lambda a, dt: np.concatenate([np.asarray(a, dt), np.zeros((5,) + np.shape(a)[1:], dt)])
        self.position = pad(position, np.float64)
        self.velocity = pad(np.zeros_like(position) if velocity is None else velocity, np.float64)
        self.pressure = pad(np.zeros(self.n) if pressure is None else pressure, np.float64)
        self.density = pad(np.full(self.n, 1000.0), np.float64)
        self.mass = pad(np.ones(self.n) if mass is None else mass, np.float64)
        self.kind = pad(np.zeros(self.n) if kind is None else kind, np.int8)
        self.id = pad(np.arange(self.n), np.int64)
        self.face = pad(np.full(self.n, -1) if face is None else face, np.int32)
        self.load_pressure = pad(np.zeros(self.n) if load_pressure is None else load_pressure,
                                 np.float64)
        self.faces = []

    def view(self, name):
        return getattr(self, name)[: self.n]


def _random_particles(n, dim, seed=0):
    rng = np.random.default_rng(seed)
    p = FakeParticles(rng.random((n, dim)), kind=rng.integers(0, 4, n))
    p.velocity[:n] = rng.standard_normal((n, dim))
    p.pressure[:n] = rng.random(n) * 1e4
    return p


def _check_xdmf_against_hdf5(out):
    """Every DataItem's Dimensions and NumberType/Precision match the HDF5 dataset it names."""
    root = ET.parse(out / "particles.xdmf").getroot()
    assert root.tag == "Xdmf" and root.get("Version") == "3.0"
    series = root.find("Domain/Grid")
    assert series.get("GridType") == "Collection" and series.get("CollectionType") == "Temporal"
    kinds = {("f", 4): ("Float", "4"), ("f", 8): ("Float", "8"), ("i", 1): ("Char", "1"),
             ("i", 4): ("Int", "4"), ("i", 8): ("Int", "8")}
    checked = 0
    times = []
    for step in series.findall("Grid"):
        assert step.get("CollectionType") == "Spatial"
        times.append(float(step.find("Time").get("Value")))
        for piece in step.findall("Grid"):
            topo = piece.find("Topology")
            assert topo.get("TopologyType") == "Polyvertex"
            n = int(topo.get("NumberOfElements"))
            for item in piece.iter("DataItem"):
                file, dset = item.text.strip().split(":")
                with h5py.File(out / file, "r") as h:
                    d = h[dset]
                    assert tuple(int(s) for s in item.get("Dimensions").split()) == d.shape
                    assert d.shape[0] == n
                    want = kinds[(d.dtype.kind, d.dtype.itemsize)]
                    assert (item.get("NumberType"), item.get("Precision")) == want, (dset, d.dtype)
                    if dset == "/connectivity":
                        assert np.array_equal(d[:], np.arange(n))
                checked += 1
    assert times == sorted(times)
    return checked, times


@pytest.mark.parametrize("dim", [2, 3])
def test_xdmf_describes_the_hdf5_snapshots_exactly(tmp_path, dim):
    writer = SnapshotWriter(tmp_path, dim)
    for k, n in enumerate([7, 11, 3]):
        writer.write(_random_particles(n, dim, seed=k), time=0.1 * k)
    checked, times = _check_xdmf_against_hdf5(tmp_path)
    assert checked == 3 * 8                 # connectivity + geometry + 6 attributes per step
    assert times == pytest.approx([0.0, 0.1, 0.2])
    geom = ET.parse(tmp_path / "particles.xdmf").getroot().find(".//Geometry")
    assert geom.get("GeometryType") == ("XY" if dim == 2 else "XYZ")
    with h5py.File(tmp_path / "particles" / "step_000001.h5", "r") as h:
        assert h.attrs["time"] == pytest.approx(0.1)
        assert h["position"].dtype == np.float32 and h["position"].shape == (11, dim)
        assert h["kind"].dtype == np.int8 and h["id"].dtype == np.int64
        assert np.all(h["rank"][:] == 0)
    assert not list(tmp_path.rglob("*.part"))


def test_snapshot_values_round_to_float32_and_float64_is_exact(tmp_path):
    p = _random_particles(20, 3, seed=4)
    write_step(tmp_path / "a.h5", p, 1.5)
    write_step(tmp_path / "b.h5", p, 1.5, fields=("position", "pressure", "mass"), dtype="float64")
    with h5py.File(tmp_path / "a.h5", "r") as a, h5py.File(tmp_path / "b.h5", "r") as b:
        assert np.array_equal(a["position"][:], p.view("position").astype(np.float32))
        assert np.array_equal(a["kind"][:], p.view("kind"))
        assert np.array_equal(b["pressure"][:], p.view("pressure"))
        assert np.array_equal(b["mass"][:], p.view("mass"))
        assert "velocity" not in b and "position" in b


def test_several_ranks_give_one_file_per_rank_and_one_dataset_per_step(tmp_path):
    """Two ranks' pieces make one spatial collection; an empty rank is left out."""
    w = XdmfWriter(tmp_path, 3)
    for step, counts in enumerate([(5, 4), (0, 9)]):
        pieces = []
        for r, n in enumerate(counts):
            name = f"particles/{step_filename(step, r, 2)}"
            assert write_step(tmp_path / name, _random_particles(n, 3, seed=r), 0.5 * step, rank=r) == n
            pieces.append((name, n))
        w.add(0.5 * step, pieces)
    assert (tmp_path / "particles" / "step_000001_r0001.h5").exists()
    _check_xdmf_against_hdf5(tmp_path)
    steps = ET.parse(tmp_path / "particles.xdmf").getroot().findall("Domain/Grid/Grid")
    assert [len(s.findall("Grid")) for s in steps] == [2, 1]
    with h5py.File(tmp_path / "particles" / "step_000000_r0001.h5", "r") as h:
        assert np.all(h["rank"][:] == 1)


def test_written_folder_passes_the_contract_check(tmp_path):
    w = SnapshotWriter(tmp_path, 2)
    w.write(_random_particles(10, 2), 0.0)
    summary = {"scene": "t", "stages": {"nearshore": {"ran": True, "wall_s": 0, "steps": 1,
                                                     "particles_max": 10, "particle_steps": 10}}}
    (tmp_path / "summary.json").write_text(json.dumps(summary))
    r = subprocess.run([sys.executable, "-m", "cases.contract", str(tmp_path)], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    # the check can fail: a step file without its time attribute
    step = next((tmp_path / "particles").glob("*.h5"))
    with h5py.File(step, "a") as h:
        del h.attrs["time"]
    r = subprocess.run([sys.executable, "-m", "cases.contract", str(tmp_path)], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 1 and "root attribute 'time' is missing" in r.stdout


def test_bad_output_parameters_are_refused_with_the_name():
    p = _random_particles(3, 2)
    with pytest.raises(ValueError, match="fields"):
        write_step("/tmp/never.h5", p, 0.0, fields=("velocity",))
    with pytest.raises(ValueError, match="fields"):
        write_step("/tmp/never.h5", p, 0.0, fields=("position", "colour"))
    with pytest.raises(ValueError, match="dtype"):
        write_step("/tmp/never.h5", p, 0.0, dtype="float16")
    with pytest.raises(ValueError, match="dim"):
        XdmfWriter("/tmp", 4)


def test_vtk_xdmf_reader_reads_the_snapshots_back(tmp_path):
    """VTK's XDMF reader (ParaView's 'XDMF Reader'; pip install vtk) sees every step, one
    vertex cell per particle and the HDF5 values; 2D XY geometry comes back with z = 0.
    Skipped where vtk is not installed (it is not a dependency)."""
    xdmf = pytest.importorskip("vtkmodules.vtkIOXdmf2",
                               reason="optional tool vtk (ParaView's XDMF reader) is not installed")
    from vtkmodules.util.numpy_support import vtk_to_numpy
    for dim in (2, 3):
        out = tmp_path / f"d{dim}"
        w = SnapshotWriter(out, dim)
        parts = [_random_particles(5 + k, dim, seed=k) for k in range(3)]
        for k, p in enumerate(parts):
            w.write(p, 0.1 * k)
        r = xdmf.vtkXdmfReader()
        r.SetFileName(str(out / "particles.xdmf"))
        r.UpdateInformation()
        for k, p in enumerate(parts):
            r.UpdateTimeStep(0.1 * k)
            block = r.GetOutputDataObject(0).GetBlock(0)
            assert block.GetNumberOfPoints() == block.GetNumberOfCells() == p.n
            x = vtk_to_numpy(block.GetPoints().GetData())
            assert np.array_equal(x[:, :dim], p.view("position").astype(np.float32))
            if dim == 2:
                assert np.all(x[:, 2] == 0)
            kind = vtk_to_numpy(block.GetPointData().GetArray("kind"))
            assert np.array_equal(kind, p.view("kind"))
