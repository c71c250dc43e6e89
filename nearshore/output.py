"""Particle snapshots: one HDF5 file per step (and rank) plus an XDMF 3 index for ParaView.

Layout (DESIGN.md §3)::

    OUT/particles/step_NNNNNN.h5          one process
    OUT/particles/step_NNNNNN_rRRRR.h5    several ranks, one file per rank and step
    OUT/particles.xdmf                    temporal collection of all written steps

Each step file holds the datasets ``position`` (N x dim), ``velocity`` (N x dim),
``pressure``, ``density``, ``kind`` (int8: 0 fluid, 1 wall, 2 inflow buffer,
3 outflow buffer), ``id`` (int64), ``rank`` (int32) -- any subset the caller selects, with
``position`` always written -- and ``connectivity`` (int32, 0..N-1, gzip-compressed to a
few bytes): the Xdmf3 reader of ParaView builds its vertex cells from the topology's
data and makes none when a Polyvertex topology has no DataItem, so the points would
load without cells and vanish in the Surface representation. The simulated time is the
root attribute ``time`` (float64 so that times of close snapshots stay distinct).
Floating-point fields go to disk as float32 by default (``dtype="float64"`` keeps full
precision; checkpoints use :mod:`nearshore.checkpoint`, not these files).

2D runs (points ``[x, z]``) are written with ``GeometryType="XY"``: ParaView's Xdmf3
reader (``vtkXdmf3DataSet::CopyShape``) accepts XY and pads the third coordinate with
zero, so no padded copy is stored; in ParaView the plot's y axis is the vertical z.

Every step file is written to ``NAME.part`` first and then moved over ``NAME`` with
:func:`os.replace`, so a reader (or a crash) never sees half a file. ``particles.xdmf`` is
written that way when it is (re)started, and then each step is appended in place
(:class:`XdmfWriter`): rewriting it whole would cost O(steps) bytes per snapshot.
"""
from __future__ import annotations

import os
import pathlib
import xml.etree.ElementTree as ET

import h5py
import numpy as np

DEFAULT_FIELDS = ("position", "velocity", "pressure", "density", "kind", "id", "rank")

# dtype on disk of each non-float field; float fields take the writer's dtype
_INT_FIELDS = {"kind": np.int8, "id": np.int64, "rank": np.int32, "face": np.int32}
_VECTOR_FIELDS = ("position", "velocity")
_KNOWN_FIELDS = ("position", "velocity", "pressure", "density", "mass", "kind", "id", "rank", "face",
                 "load_pressure")
_FLOAT_DTYPES = {"float32": np.float32, "float64": np.float64}


def _check_fields(fields):
    fields = tuple(fields)
    bad = [f for f in fields if f not in _KNOWN_FIELDS]
    if bad:
        raise ValueError(f"fields: unknown field(s) {bad}; allowed: {list(_KNOWN_FIELDS)}")
    if "position" not in fields:
        raise ValueError(f"fields={list(fields)}: 'position' must be included (it is the geometry)")
    if len(set(fields)) != len(fields):
        raise ValueError(f"fields={list(fields)}: a field is named twice")
    return fields


def _check_dtype(dtype):
    key = np.dtype(dtype).name if not isinstance(dtype, str) else dtype
    if key not in _FLOAT_DTYPES:
        raise ValueError(f"dtype={dtype!r}: allowed are 'float32' and 'float64'")
    return _FLOAT_DTYPES[key]


def disk_dtype(field, dtype="float32"):
    """The numpy dtype a field is stored with on disk."""
    if field in _INT_FIELDS:
        return np.dtype(_INT_FIELDS[field])
    return np.dtype(_check_dtype(dtype))


def step_filename(step, rank=0, nranks=1):
    """``step_NNNNNN.h5`` on one process, ``step_NNNNNN_rRRRR.h5`` with several ranks."""
    if step < 0:
        raise ValueError(f"step={step}: must be >= 0")
    if nranks < 1 or not 0 <= rank < nranks:
        raise ValueError(f"rank={rank}, nranks={nranks}: need 0 <= rank < nranks")
    if nranks == 1:
        return f"step_{step:06d}.h5"
    return f"step_{step:06d}_r{rank:04d}.h5"


def _field_data(particles, name, rank):
    n = int(particles.n)
    if name == "rank":
        return np.full(n, rank, dtype=np.int32)
    view = getattr(particles, "view", None)
    if view is not None:
        return view(name)
    return getattr(particles, name)[:n]


def write_step(path, particles, time, fields=DEFAULT_FIELDS, dtype="float32", rank=0):
    """Write one particle snapshot to ``path`` (an ``.h5`` file) atomically.

    Returns the number of particles written.
    """
    fields = _check_fields(fields)
    fdtype = _check_dtype(dtype)
    if not np.isfinite(time):
        raise ValueError(f"time={time}: must be finite")
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    part = path.with_name(path.name + ".part")
    n = int(particles.n)
    with h5py.File(part, "w") as h:
        h.attrs["time"] = np.float64(time)
        h.attrs["dim"] = np.int32(particles.dim)
        h.attrs["rank"] = np.int32(rank)
        for name in fields:
            data = _field_data(particles, name, rank)
            target = disk_dtype(name, fdtype)
            h.create_dataset(name, data=np.ascontiguousarray(data, dtype=target))
        # vertex cells for ParaView; a range compresses to almost nothing
        conn = np.arange(n, dtype=np.int32)
        if n > 0:
            h.create_dataset("connectivity", data=conn, compression="gzip", compression_opts=1,
                             shuffle=True, chunks=(min(n, 1 << 16),))
        else:
            h.create_dataset("connectivity", data=conn)
    os.replace(part, path)
    return n


def _number_type(dt):
    dt = np.dtype(dt)
    if dt.kind == "f":
        return "Float", dt.itemsize
    if dt.kind == "i":
        return ("Char" if dt.itemsize == 1 else "Int"), dt.itemsize
    if dt.kind == "u":
        return ("UChar" if dt.itemsize == 1 else "UInt"), dt.itemsize
    raise ValueError(f"dtype {dt} has no XDMF number type")


def _data_item(parent, shape, dt, ref):
    number_type, precision = _number_type(dt)
    item = ET.SubElement(parent, "DataItem", Dimensions=" ".join(str(s) for s in shape),
                         NumberType=number_type, Precision=str(precision), Format="HDF")
    item.text = ref
    return item


# The index is HEAD, one fragment per step, TAIL. Appending a step overwrites the fixed TAIL
# with the step's fragment and the TAIL again, so the file stays a complete document after
# every snapshot and each snapshot costs O(1) bytes, not a rewrite of all earlier steps.
# The indentation is the one ET.indent gives the whole tree (steps at level 3), so the
# bytes are those of rendering the whole tree at once.
_STEP_LEVEL = 3
_INDENT = "  "
_HEAD = ('<?xml version="1.0" ?>\n<!DOCTYPE Xdmf SYSTEM "Xdmf.dtd" []>\n<Xdmf Version="3.0">\n'
         '  <Domain>\n'
         '    <Grid Name="particles" GridType="Collection" CollectionType="Temporal">\n')
_TAIL = "    </Grid>\n  </Domain>\n</Xdmf>\n"
_TAIL_BYTES = _TAIL.encode("utf-8")


class XdmfWriter:
    """Keeps the list of written steps and appends each new one to ``out_dir/particles.xdmf``.

    The index is one temporal collection; each step is a spatial collection of the
    per-rank pieces, so ParaView shows one data set per time whatever the rank count.
    Empty pieces (a rank without particles) are left out: the reader skips attributes of
    grids without points but still chokes on zero-sized HDF5 references.

    The first step after construction or :meth:`load_state` rewrites the whole file from
    ``steps`` (so a restart drops the steps written after its checkpoint); later steps are
    appended in place. The file is then not replaced atomically: a crash inside the one
    write of a step can leave a broken tail, which the next restart rewrites.
    """

    def __init__(self, out_dir, dim, fields=DEFAULT_FIELDS, dtype="float32"):
        if dim not in (2, 3):
            raise ValueError(f"dim={dim}: must be 2 or 3")
        self.out_dir = pathlib.Path(out_dir)
        self.dim = int(dim)
        self.fields = _check_fields(fields)
        self.dtype = _check_dtype(dtype)
        self.steps = []     # (time, [(relative file, count), ...])
        self._size = None   # bytes of the file as this writer last left it; None: not written yet

    @property
    def path(self):
        return self.out_dir / "particles.xdmf"

    def add(self, time, pieces):
        """Record one step: ``pieces`` = [(file relative to out_dir, particle count), ...]."""
        pieces = [(str(f), int(c)) for f, c in pieces]
        if self.steps and time < self.steps[-1][0]:
            raise ValueError(f"time={time}: before the last written step {self.steps[-1][0]}")
        self.steps.append((float(time), pieces))
        if self._size is None or not self._append(self._step_xml(len(self.steps) - 1)):
            self.write()

    def state(self):
        return {"steps": [(t, list(p)) for t, p in self.steps]}

    def load_state(self, state):
        self.steps = [(float(t), [(str(f), int(c)) for f, c in p]) for t, p in state["steps"]]
        # the file on disk may hold steps past the checkpoint: the next add rewrites it
        self._size = None

    def _step_element(self, k):
        time, pieces = self.steps[k]
        geometry_type = "XYZ" if self.dim == 3 else "XY"
        step = ET.Element("Grid", Name=f"step_{k:06d}", GridType="Collection",
                          CollectionType="Spatial")
        ET.SubElement(step, "Time", Value=repr(time))
        for file, count in pieces:
            if count == 0:
                continue
            piece = ET.SubElement(step, "Grid", Name=pathlib.Path(file).stem, GridType="Uniform")
            topo = ET.SubElement(piece, "Topology", TopologyType="Polyvertex",
                                 NumberOfElements=str(count), NodesPerElement="1")
            _data_item(topo, (count,), np.int32, f"{file}:/connectivity")
            geom = ET.SubElement(piece, "Geometry", GeometryType=geometry_type)
            _data_item(geom, (count, self.dim), self.dtype, f"{file}:/position")
            for name in self.fields:
                if name == "position":
                    continue
                vector = name in _VECTOR_FIELDS
                att = ET.SubElement(piece, "Attribute", Name=name, Center="Node",
                                    AttributeType="Vector" if vector else "Scalar")
                shape = (count, self.dim) if vector else (count,)
                _data_item(att, shape, disk_dtype(name, self.dtype), f"{file}:/{name}")
        return step

    def _step_xml(self, k):
        """Step k's <Grid> as it sits in the whole document: indented, one line after it."""
        step = self._step_element(k)
        ET.indent(step, space=_INDENT, level=_STEP_LEVEL)
        return _INDENT * _STEP_LEVEL + ET.tostring(step, encoding="unicode") + "\n"

    def to_xml(self):
        return _HEAD + "".join(self._step_xml(k) for k in range(len(self.steps))) + _TAIL

    def write(self):
        """Rewrite the whole index from ``steps`` (atomically, through ``.part``)."""
        self.out_dir.mkdir(parents=True, exist_ok=True)
        data = self.to_xml().encode("utf-8")
        part = self.path.with_name(self.path.name + ".part")
        part.write_bytes(data)
        os.replace(part, self.path)
        self._size = len(data)

    def _append(self, fragment):
        """Write ``fragment`` over the tail and the tail after it; False when the file is not
        the one this writer left (never written, restarted, or changed by someone else)."""
        if self._size is None:
            return False
        data = fragment.encode("utf-8") + _TAIL_BYTES
        try:
            with open(self.path, "r+b") as f:
                if os.fstat(f.fileno()).st_size != self._size:
                    return False
                f.seek(self._size - len(_TAIL_BYTES))
                # fragment + tail is longer than the old tail: nothing of it is left to cut
                f.write(data)
        except FileNotFoundError:
            return False
        self._size += len(data) - len(_TAIL_BYTES)
        return True


class SnapshotWriter:
    """Writes ``particles/step_NNNNNN[_rRRRR].h5`` and keeps ``particles.xdmf`` current.

    On one process ``write(particles, time)`` does both. With MPI each rank calls
    ``write`` with its own particles and the counts are gathered on rank 0, which alone
    writes the index (``comm`` is any object with ``rank``/``size``/``gather``, e.g. an
    mpi4py communicator).
    """

    def __init__(self, out_dir, dim, fields=DEFAULT_FIELDS, dtype="float32", comm=None):
        self.out_dir = pathlib.Path(out_dir)
        self.fields = _check_fields(fields)
        self.dtype = dtype
        self.comm = comm
        self.rank = 0 if comm is None else int(comm.rank)
        self.nranks = 1 if comm is None else int(comm.size)
        self.xdmf = XdmfWriter(out_dir, dim, fields, dtype)
        self.count = 0      # number of steps written

    def write(self, particles, time):
        name = step_filename(self.count, self.rank, self.nranks)
        rel = f"particles/{name}"
        n = write_step(self.out_dir / rel, particles, time, self.fields, self.dtype, self.rank)
        if self.comm is None:
            pieces = [(rel, n)]
        else:
            counts = self.comm.gather(n, root=0)
            pieces = None if counts is None else [
                (f"particles/{step_filename(self.count, r, self.nranks)}", c)
                for r, c in enumerate(counts)]
        if self.rank == 0:
            self.xdmf.add(time, pieces)
        self.count += 1
        return self.out_dir / rel

    def state(self):
        return {"count": self.count, "xdmf": self.xdmf.state()}

    def load_state(self, state):
        self.count = int(state["count"])
        self.xdmf.load_state(state["xdmf"])
