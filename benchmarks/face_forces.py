"""Face forces from the wall particles (probes.nc ``force``) against the same forces from the
fluid side (``force_fluid``), and what the pressure probes' clamp did (issue 15).

    python benchmarks/face_forces.py tank [--dim 2] [--dx 0.01]
        still water H = 0.2 m in a 0.3 m tank, run 0.3 s from the hydrostatic start: the east
        wall's force_fluid and force (mean over 0.15-0.3 s) against 1/2 rho g b H^2
    python benchmarks/face_forces.py ratio OUT/probes.nc [--window 0.5,0.8]
        per face: impulse, peak and quasi-static load (running median, 0.05 s) of force and
        force_fluid and their ratio, and the ratio of their means over the window
    python benchmarks/face_forces.py probes OUT/probes.nc [--window 0.5,0.8]
        per pressure probe: samples wet, samples where the clamp acted (reading at a bound of
        its support), peak and window mean of the reading, the fluid-side reading and
        Shepard's average

Kleefsman's box as faces: ``sojo run benchmarks/dam_break_3d_box_faces.toml --out OUT``
(the bundled dam_break_3d with the box as a solid building, the same particles).
"""
from __future__ import annotations

import argparse
import math

import numpy as np

RHO, G = 1000.0, 9.81


def tank(dim=2, dx=0.01, depth=0.2, width=0.3, t_end=0.3):
    from nearshore.eisph import EISPH, EISPHParams
    from nearshore.neighbours import CellList
    from nearshore.particles import WALL
    from nearshore.setup import build_particles
    from nearshore.wallforce import face_fluid_forces, free_flags, solver_forms
    lo = [0.0] * dim
    hi = [width] + [0.2] * (dim - 2) + [0.3]
    P = build_particles(dim, dx, lo, hi, fluid=[{"min": lo, "max": hi[:-1] + [depth]}])
    s = EISPH(P, EISPHParams(dim, dx))
    form, free_form, code, thr = solver_forms(s)
    nrm = np.zeros((1, dim))
    nrm[0, 0] = -1.0
    tlo, thi = np.zeros((1, dim)), np.zeros((1, dim))
    tlo[0, 1:] = 0.5 * dx
    thi[0, 1:] = np.array(hi[1:]) - 0.5 * dx
    cl = CellList(dim, s.h)
    ff, fw = [], []
    while s.time < t_end:
        s.step()
        if s.time < 0.5 * t_end:
            continue
        n = P.n
        free = np.zeros(n, np.int8)
        free_flags(P.kind, P.density, n, thr * RHO, code, free)
        cl.build(P.position, n)
        out = np.zeros((1, dim))
        face_fluid_forces(P.position, P.pressure, P.mass, P.density, P.kind, free, n, dim, cl.lo,
                          cl.inv_cs, cl.nc, 2, cl.cell_start, cl.sorted_idx, s.h, s.kid, RHO,
                          1.0 / s.lattice_m, form, free_form, np.zeros(n, np.int64),
                          np.zeros(1, np.int64), nrm, np.array([-(width + 0.5 * dx)]), tlo, thi,
                          0.5 * dx, dx, out)
        ff.append(out[0, 0])
        pos, kind = P.position[:n], P.kind[:n]
        wet = (kind == WALL) & (np.abs(pos[:, 0] - (width + 0.5 * dx)) < 1e-9) & (pos[:, -1] > 0)
        for c in range(1, dim - 1):
            wet &= (pos[:, c] > 0) & (pos[:, c] < hi[c])
        fw.append(np.maximum(P.pressure[:n][wet], 0.0).sum() * dx ** (dim - 1))
    b = 1.0 if dim == 2 else hi[1]
    exact = 0.5 * RHO * G * b * depth ** 2
    F, Ff = float(np.mean(fw)), float(np.mean(ff))
    unit = "N/m" if dim == 2 else "N"
    print(f"tank {dim}D dx = {dx} m, H = {depth} m ({depth / dx:.0f} layers), mean over "
          f"{0.5 * t_end:g}-{t_end:g} s: exact 1/2 rho g b H^2 = {exact:.4g} {unit}")
    print(f"  force_fluid = {Ff:.4g} ({Ff / exact:.4f} of exact), force = {F:.4g} "
          f"({F / exact:.4f}), force/force_fluid = {F / Ff:.4f}")


def ratio(path, window=None):
    import xarray as xr

    from coupling.loads import quasi_static_load
    with xr.open_dataset(path, decode_times=False) as ds:
        t = ds["time"].values.astype(float)
        faces = [str(f) for f in ds["face"].values]
        F, Ff = ds["force"].values, ds["force_fluid"].values
    print(f"{path}: {t.size} samples, t = {t[0]:.3g}..{t[-1]:.3g} s; F = force (wall particles), "
          "Ff = force_fluid (fluid side), N; ratio = F / Ff")
    head = f"{'face':18s} {'impulse F':>10s} {'Ff':>9s} {'ratio':>6s} {'peak F':>9s} {'Ff':>9s} " \
           f"{'ratio':>6s} {'q-s F':>9s} {'Ff':>9s} {'ratio':>6s}"
    if window:
        head += f"   mean {window[0]:g}-{window[1]:g} s: F, Ff, ratio"
    print(head)
    for k, f in enumerate(faces):
        a, b = np.trapezoid(F[:, k], t), np.trapezoid(Ff[:, k], t)
        if a == 0 and b == 0:
            continue
        qa = quasi_static_load(t, F[:, k], 0.05)["quasi_static"]
        qb = quasi_static_load(t, Ff[:, k], 0.05)["quasi_static"]
        pa, pb = F[:, k].max(), Ff[:, k].max()
        r = lambda x, y: x / y if y else math.nan
        line = (f"{f:18s} {a:10.4g} {b:9.4g} {r(a, b):6.3g} {pa:9.4g} {pb:9.4g} {r(pa, pb):6.3g} "
                f"{qa:9.4g} {qb:9.4g} {r(qa, qb):6.3g}")
        if window:
            m = (t >= window[0]) & (t <= window[1])
            ma, mb = F[m, k].mean(), Ff[m, k].mean()
            line += f"   {ma:9.4g} {mb:9.4g} {r(ma, mb):6.3g}"
        print(line)


def probes(path, window=None):
    import xarray as xr
    with xr.open_dataset(path, decode_times=False) as ds:
        t = ds["time"].values.astype(float)
        for k, name in enumerate(str(n) for n in ds["probe"].values):
            if str(ds["probe_kind"].values[k]) != "pressure":
                continue
            p = ds["pressure"].values[:, k]
            lo, hi = ds["pressure_support_min"].values[:, k], ds["pressure_support_max"].values[:, k]
            side = ds["pressure_fluid_side"].values[:, k]
            shep = ds["pressure_shepard"].values[:, k]
            wet = np.isfinite(lo)
            at = wet & ((p == lo) | (p == hi))
            print(f"{name}: {wet.sum()} wet samples of {t.size}, clamp acted in {at.sum()} "
                  f"(reading at its support's min {int((wet & (p == lo)).sum())}, max "
                  f"{int((wet & (p == hi)).sum())}); reading in [{np.nanmin(p[wet]):.4g}, "
                  f"{np.nanmax(p):.4g}] Pa")
            j = int(np.nanargmax(p))
            print(f"  peak {p[j]:.4g} Pa at t = {t[j]:.4g} s; peaks of the fluid side "
                  f"{np.nanmax(side):.4g}, Shepard {np.nanmax(shep):.4g}")
            if window:
                m = (t >= window[0]) & (t <= window[1])
                print(f"  mean {window[0]:g}-{window[1]:g} s: reading {np.nanmean(p[m]):.4g}, "
                      f"fluid side {np.nanmean(side[m]):.4g}, Shepard {np.nanmean(shep[m]):.4g} Pa")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="what", required=True)
    a = sub.add_parser("tank")
    a.add_argument("--dim", type=int, default=2)
    a.add_argument("--dx", type=float, default=0.01)
    for name in ("ratio", "probes"):
        b = sub.add_parser(name)
        b.add_argument("path")
        b.add_argument("--window", default=None, help="t0,t1 (s)")
    args = ap.parse_args(argv)
    if args.what == "tank":
        tank(args.dim, args.dx)
        return
    window = [float(v) for v in args.window.split(",")] if args.window else None
    (ratio if args.what == "ratio" else probes)(args.path, window)


if __name__ == "__main__":
    main()
