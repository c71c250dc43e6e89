"""A 3D surge onto a building: the west face's force by the two routes -- the wall particles'
load pressure (probes.nc ``force``, sum p_load A) and the pair forces of the fluid on the face
(``force_fluid``, the momentum the water loses to it) -- and, split by where it lands, the
pair force against the wall particles' own p_w.

    python benchmarks/face_force_surge.py                       # full-width building
    python benchmarks/face_force_surge.py --building-width 0.5  # water flows around it
    python benchmarks/face_force_surge.py --door                # a door in the west face
    python benchmarks/face_force_surge.py --wall-layers 1.5     # a wall 1.5 spacings thick
    python benchmarks/face_force_surge.py --building-width 0.5 --pressure-cfl 0.05  # dt / 2
    python benchmarks/face_force_surge.py --building-width 0.5 --strips   # across the face

``--strips``: the west face cut into strips one spacing wide across the flow (y), each
strip's load-pressure impulse (its wet layer, sum p_load dx^2 dt) beside its pair forces
(nearshore.wallforce.face_fluid_forces with the strip as the target's extent), and the pair
forces again with every wall particle holding its load pressure in place of p_w: how much
of the pair forces is the walls' p_w above the fluid's own pressure.

Tank 1.0 x W x 0.6 m (W = 0.2, or 0.4 with --building-width < 1), a column 0.2 m long and
0.4 m high at x = 0, a building 0.2 m high from x = 0.5 to 0.7, run 1 s, converged start.
"""
from __future__ import annotations

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), os.pardir))

from nearshore.eisph import EISPH, EISPHParams  # noqa: E402
from nearshore.particles import WALL  # noqa: E402
from nearshore.probes import Probes  # noqa: E402
from nearshore.setup import build_particles  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dx", type=float, default=0.02)
    ap.add_argument("--building-width", type=float, default=1.0,
                    help="building width over the channel's (1: wall to wall)")
    ap.add_argument("--door", action="store_true")
    ap.add_argument("--wall-layers", type=float, default=3.0)
    ap.add_argument("--t-end", type=float, default=1.0)
    ap.add_argument("--strips", action="store_true", help="the west face strip by strip in y")
    ap.add_argument("--pressure-cfl", type=float, default=None,
                    help="C_p of dt = C_p h / sqrt(g H) (EISPHParams.pressure_cfl; default 0.1)")
    a = ap.parse_args(argv)
    dx = a.dx
    W = 0.2 if a.building_width >= 1 else 0.4
    y0, y1 = 0.5 * W * (1 - a.building_width), 0.5 * W * (1 + a.building_width)
    b = {"name": "B1", "min": [0.5, y0, 0.0], "max": [0.7, y1, 0.2], "wall": a.wall_layers * dx}
    if a.door:
        c = 0.5 * (y0 + y1)
        b["openings"] = [{"face": "west", "min": [0.5, c - 0.2 * (y1 - y0), 0.0],
                          "max": [0.5 + a.wall_layers * dx, c + 0.2 * (y1 - y0), 0.12]}]
    P = build_particles(3, dx, [0, 0, 0], [1.0, W, 0.6],
                        fluid=[{"min": [0, 0, 0], "max": [0.2, W, 0.4]}], buildings=[b],
                        hydrostatic=False)
    extra = {} if a.pressure_cfl is None else {"pressure_cfl": a.pressure_cfl}
    s = EISPH(P, EISPHParams(3, dx, start_pressure="converged", **extra))
    pr = Probes([{"name": "w", "kind": "force", "building": "B1", "face": "west"}], P, dx, s.h)
    b1 = [i for i, f in enumerate(P.faces) if f["name"].startswith("B1.")]
    pw = 0.0
    st = Strips(np.arange(y0, y1 + 1e-9, dx), pr) if a.strips else None
    while s.time < a.t_end:
        s.step()
        pr.sample(P, s.time, solver=s)
        n = P.n
        x = P.position[:n]
        wet = (P.kind[:n] == WALL) & np.isin(P.face[:n], b1) & \
              (np.abs(x[:, 0] - (0.5 + 0.5 * dx)) < 0.5 * dx) & \
              (x[:, 1] > y0 - dx) & (x[:, 1] < y1 + dx)
        pw += np.maximum(P.pressure[:n][wet], 0.0).sum() * dx * dx * s.last_dt
        if st is not None:
            st.add(P, s, wet, dx)
    c = pr.count
    dt = np.diff(pr.time[:c], prepend=0.0)
    iw, i_f = np.sum(pr.force[:c, 0] * dt), np.sum(pr.force_fluid[:c, 0] * dt)
    print(f"C_p {s.prm.pressure_cfl:g}, {pr.count} steps, dx {dx}, building "
          f"{a.building_width:g} of the channel, door {a.door}, wall {a.wall_layers:g} dx, "
          f"{a.t_end} s: west face impulse: load pressure {iw:.2f} N s, "
          f"fluid's pair forces {i_f:.2f} N s (ratio {iw / i_f:.3f}), wall particles' own p_w "
          f"{pw:.2f} N s; peak {pr.force[:c, 0].max():.1f} / {pr.force_fluid[:c, 0].max():.1f} N")
    if st is not None:
        st.report()


class Strips:
    """The west face's two routes strip by strip across the flow (module docstring)."""

    def __init__(self, edges, probes):
        self.edges, self.pr = edges, probes
        k = len(edges) - 1
        self.load, self.pair, self.pair_at_load = np.zeros(k), np.zeros(k), np.zeros(k)

    def add(self, P, s, wet, dx):
        pr, n, k = self.pr, P.n, len(self.load)
        # the probe's west face (its first target) cut into the strips, reach 0
        lo = np.repeat(pr._face_lo[:1], k, axis=0)
        hi = np.repeat(pr._face_hi[:1], k, axis=0)
        lo[:, 1], hi[:, 1] = self.edges[:-1] + 1e-9, self.edges[1:] - 1e-9
        targets, top = np.repeat(pr._targets[:1], k), np.repeat(pr._face_top[:1], k)
        wall = P.kind[:n] == WALL
        p_load = P.pressure[:n].copy()
        p_load[wall] = P.load_pressure[:n][wall]
        for p, acc in ((None, self.pair), (p_load, self.pair_at_load)):
            out = np.zeros((k, 3))
            pr.fluid_forces_on(P, n, n, s, targets, top, lo, hi, out, pressure=p, reach=0.0)
            acc += out[:, 0] * s.last_dt
        y = P.position[:n, 1]
        for j in range(k):
            m = wet & (y > self.edges[j]) & (y < self.edges[j + 1])
            self.load[j] += P.load_pressure[:n][m].sum() * dx * dx * s.last_dt

    def report(self):
        print(f"strips (sums: load {self.load.sum():.2f}, pair {self.pair.sum():.2f}, pair with "
              f"the walls at their load pressure {self.pair_at_load.sum():.2f} N s):")
        for k in range(len(self.load)):
            print(f"  y {self.edges[k]:.3f}-{self.edges[k + 1]:.3f}: load {self.load[k]:.3f}  "
                  f"pair {self.pair[k]:.3f}  ratio {self.load[k] / self.pair[k]:.3f}  "
                  f"pair with walls at p_load {self.pair_at_load[k]:.3f}")


if __name__ == "__main__":
    main()
