"""Numba kernels of the face-force probes (``nearshore.probes``): the plane of a face's wet
layer, its extent and the sum of the load pressure over its wall particles; and the faces
a force probe's spec names.

**Force on a building face**: ``particles.face`` indexes ``particles.faces``; a face's tag
covers the outer (or inner) half of the wall thickness, several layers for a thick wall,
so only its wet layer counts: the plane ``r . n = s`` with s the largest ``r_j . n`` over
the tagged particles (n the face's normal, pointing out of the wall into the water), and
in it every wall particle of the same building within dx/2 of the plane and within one
dx of the tagged particles' extent. The last clause matters at the face's edges: the
tagging gives each edge particle to one face only (the nearest plane), so the tagged
layer alone misses one row per shared edge (a 0.8 m x 0.7 m face at dx = 0.05 m read
19 % low); an edge particle stands for dx^2 of both faces it bounds. Each wet-layer
particle stands for ``area_per_particle`` of the face (dx^2; dx per unit width in
2D), and::

    F_n = sum_j p_load,j A_j             (scalar, positive when the water pushes on the face)
    F   = - sum_j p_load,j A_j n         (vector on the building; n the face's outward normal)

with p_load the wall particle's load pressure (``Particles.load_pressure``: the fluid's
pressure carried to the wall surface r_w + n dx/2, >= 0; pressure.wall_extrapolate), not
the wall particle's own p_w: p_w is the value the fluid's pressure gradient needs, which
at an impact is up to 12x the fluid's pressure beside it (issue 15; a 2D column onto a
building: the impulse of sum p_w A is 1.54x the fluid's momentum loss, of sum p_load A
1.04x).

A spec's ``face`` is the side (``"west"``) or the full face name (``"B1.west.outer"``);
a side selects the outer face(s) of that side when the building has outer and inner ones.
"""
from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, inline="always")
def _along(position, j, normals, f):
    s = 0.0
    for c in range(position.shape[1]):
        s += position[j, c] * normals[f, c]
    return s


@njit(cache=True)
def _face_planes(face, position, n, normals, targets, top):
    """Pass 1: the plane of each face's wet layer, top = max r_j . n_f over its tagged particles."""
    top[:] = -np.inf
    for t in range(targets.shape[0]):
        f = targets[t]
        for j in range(n):
            if face[j] == f:
                top[t] = max(top[t], _along(position, j, normals, f))


@njit(cache=True)
def _face_extents(face, position, n, normals, targets, half_dx, top, lo, hi):
    """Pass 2: the extent [lo, hi] of the tagged particles in that plane."""
    lo[:] = np.inf
    hi[:] = -np.inf
    for t in range(targets.shape[0]):
        f = targets[t]
        for j in range(n):
            if face[j] == f and _along(position, j, normals, f) >= top[t] - half_dx:
                for c in range(position.shape[1]):
                    lo[t, c] = min(lo[t, c], position[j, c])
                    hi[t, c] = max(hi[t, c], position[j, c])


@njit(cache=True)
def _face_pressure_sums(face, position, pressure, n, normals, building_of, targets, half_dx,
                        top, lo, hi, out):
    """Pass 3: out[t] = sum of p_j (the load pressure) over every wall particle of the same building in the
    plane and within one dx of the extent -- the edge rows that the tagging gave to the
    neighbouring face belong to this face too."""
    dim = position.shape[1]
    nf = normals.shape[0]
    reach = 2.0 * half_dx * (1.0 + 1e-6)
    out[:] = 0.0
    for t in range(targets.shape[0]):
        f = targets[t]
        b = building_of[f]
        for j in range(n):
            g = face[j]
            if g < 0 or g >= nf or building_of[g] != b:
                continue
            if abs(_along(position, j, normals, f) - top[t]) > half_dx:
                continue
            inside = True
            for c in range(dim):
                if position[j, c] < lo[t, c] - reach or position[j, c] > hi[t, c] + reach:
                    inside = False
            if inside:
                # max(p, 0): a gauge pressure below the air's is no load (the load
                # pressure is >= 0 already; kept for callers that pass p_w)
                out[t] += max(pressure[j], 0.0)


def _resolve_faces(spec, faces):
    """Indices into ``faces`` that make up the spec's face."""
    building, face = spec.get("building"), spec.get("face")
    if not building or not face:
        raise ValueError(f"probe '{spec.get('name')}': a force probe needs 'building' and 'face', "
                         f"got building={building!r}, face={face!r}")
    exact = [i for i, f in enumerate(faces) if f.get("name") == face and f.get("building") == building]
    if exact:
        return exact
    side = [i for i, f in enumerate(faces) if f.get("building") == building and f.get("side") == face]
    outer = [i for i in side if str(faces[i].get("name", "")).endswith(".outer")]
    found = outer or side
    if not found:
        known = sorted({f"{f.get('building')}.{f.get('side')}" for f in faces})
        raise ValueError(f"probe '{spec.get('name')}': no face '{face}' on building '{building}'; "
                         f"known faces: {known}")
    return found
