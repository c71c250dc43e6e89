"""particles.xdmf is appended, not rewritten: the same bytes as the whole-file rewrite it
replaced, a complete document after every snapshot, O(1) bytes written per snapshot, and a
restart that continues from the steps of its state."""
import os
import pathlib
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from nearshore.output import _VECTOR_FIELDS, XdmfWriter, disk_dtype, step_filename


def reference_xml(steps, dim, fields, dtype):
    """The index as the former XdmfWriter.to_xml rendered it, whole, for ``steps``."""
    def data_item(parent, shape, dt, ref):
        dt = np.dtype(dt)
        number_type = {"f": "Float", "i": "Char" if dt.itemsize == 1 else "Int"}[dt.kind]
        item = ET.SubElement(parent, "DataItem", Dimensions=" ".join(str(s) for s in shape),
                             NumberType=number_type, Precision=str(dt.itemsize), Format="HDF")
        item.text = ref

    root = ET.Element("Xdmf", Version="3.0")
    domain = ET.SubElement(root, "Domain")
    series = ET.SubElement(domain, "Grid", Name="particles", GridType="Collection",
                           CollectionType="Temporal")
    for k, (time, pieces) in enumerate(steps):
        step = ET.SubElement(series, "Grid", Name=f"step_{k:06d}", GridType="Collection",
                             CollectionType="Spatial")
        ET.SubElement(step, "Time", Value=repr(time))
        for file, count in pieces:
            if count == 0:
                continue
            piece = ET.SubElement(step, "Grid", Name=pathlib.Path(file).stem, GridType="Uniform")
            topo = ET.SubElement(piece, "Topology", TopologyType="Polyvertex",
                                 NumberOfElements=str(count), NodesPerElement="1")
            data_item(topo, (count,), np.int32, f"{file}:/connectivity")
            geom = ET.SubElement(piece, "Geometry", GeometryType="XYZ" if dim == 3 else "XY")
            data_item(geom, (count, dim), dtype, f"{file}:/position")
            for name in fields:
                if name == "position":
                    continue
                vector = name in _VECTOR_FIELDS
                att = ET.SubElement(piece, "Attribute", Name=name, Center="Node",
                                    AttributeType="Vector" if vector else "Scalar")
                data_item(att, (count, dim) if vector else (count,), disk_dtype(name, dtype),
                          f"{file}:/{name}")
    ET.indent(root)
    return ('<?xml version="1.0" ?>\n<!DOCTYPE Xdmf SYSTEM "Xdmf.dtd" []>\n'
            + ET.tostring(root, encoding="unicode") + "\n").encode()


def pieces_of(step, counts):
    nranks = len(counts)
    return [(f"particles/{step_filename(step, r, nranks)}", n) for r, n in enumerate(counts)]


def written_bytes():
    """Bytes this process has handed to write() so far (Linux' per-process I/O counter)."""
    for line in pathlib.Path("/proc/self/io").read_text().splitlines():
        if line.startswith("wchar:"):
            return int(line.split()[1])
    raise AssertionError("/proc/self/io has no wchar line")


needs_proc_io = pytest.mark.skipif(not os.path.exists("/proc/self/io"),
                                   reason="needs Linux' /proc/self/io write counter")


@pytest.mark.parametrize("dim, fields, dtype, counts", [
    (3, ("position", "velocity", "pressure", "density", "kind", "id", "rank"), "float32", [(7,)]),
    (2, ("position", "kind"), "float64", [(5,)]),
    (3, ("position", "velocity", "kind"), "float32", [(5, 4), (0, 9), (3, 0), (2, 2)]),
])
def test_appended_index_has_the_bytes_of_the_whole_rewrite_after_every_snapshot(
        tmp_path, dim, fields, dtype, counts):
    """Serial and two-rank pieces (an empty piece left out); the file is appended in place
    (same inode), not replaced, and parses after each step."""
    w = XdmfWriter(tmp_path, dim, fields, dtype)
    inode = None
    for k in range(9):
        w.add(0.1 * k, pieces_of(k, counts[k % len(counts)]))
        data = w.path.read_bytes()
        assert data == reference_xml(w.steps, dim, fields, dtype), k
        assert len(ET.fromstring(data).findall("Domain/Grid/Grid")) == k + 1
        if inode is not None:
            assert w.path.stat().st_ino == inode, f"step {k}: the index was replaced"
        inode = w.path.stat().st_ino
    assert w.to_xml().encode() == w.path.read_bytes()
    assert not list(tmp_path.glob("*.part"))


@needs_proc_io
def test_bytes_written_per_snapshot_do_not_grow_with_the_number_of_snapshots(tmp_path):
    w = XdmfWriter(tmp_path, 3)
    cost, growth = [], []
    for k in range(200):
        size = w.path.stat().st_size if w.path.exists() else 0
        before = written_bytes()
        w.add(float(k), pieces_of(k, (1000, 1000)))
        cost.append(written_bytes() - before)
        growth.append(w.path.stat().st_size - size)
    # a step costs its own <Grid> and the closing tags, whatever came before it
    assert max(cost[1:]) <= 2 * max(growth)
    assert cost[-1] <= cost[10] + 16
    assert w.path.read_bytes() == reference_xml(w.steps, 3, w.fields, "float32")


@needs_proc_io
def test_restart_from_a_state_with_fewer_steps_drops_the_later_ones_then_appends(tmp_path):
    first = XdmfWriter(tmp_path, 2)
    for k in range(6):
        first.add(0.5 * k, pieces_of(k, (4,)))
        if k == 2:
            kept = first.state()
    assert b"step_000005" in first.path.read_bytes()

    resumed = XdmfWriter(tmp_path, 2)
    resumed.load_state(kept)
    resumed.add(1.25, pieces_of(3, (8,)))       # another step 3 than the first run's
    data = resumed.path.read_bytes()
    assert data == reference_xml(kept["steps"] + [(1.25, pieces_of(3, (8,)))], 2,
                                 resumed.fields, "float32")
    assert b"step_000004" not in data and b"step_000005" not in data
    assert [float(g.find("Time").get("Value")) for g in
            ET.fromstring(data).findall("Domain/Grid/Grid")] == [0.0, 0.5, 1.0, 1.25]
    # after the restart's rewrite, each further step is appended again
    before = written_bytes()
    resumed.add(2.0, pieces_of(4, (8,)))
    cost = written_bytes() - before
    growth = resumed.path.stat().st_size - len(data)
    assert cost <= 2 * growth < len(data)
    assert resumed.path.read_bytes() == reference_xml(resumed.steps, 2, resumed.fields, "float32")


def test_an_index_changed_behind_the_writer_is_rewritten_whole(tmp_path):
    w = XdmfWriter(tmp_path, 3)
    w.add(0.0, pieces_of(0, (3,)))
    w.path.write_text("<Xdmf/>\n")             # e.g. another process or a person
    w.add(1.0, pieces_of(1, (3,)))
    assert w.path.read_bytes() == reference_xml(w.steps, 3, w.fields, "float32")
    w.path.unlink()
    w.add(2.0, pieces_of(2, (3,)))
    assert w.path.read_bytes() == reference_xml(w.steps, 3, w.fields, "float32")
