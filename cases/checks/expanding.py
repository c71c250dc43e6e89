"""The expanding-walls check of ``sojo validate`` (``nearshore.expanding``): a run with walls
made tile by tile as the water comes against the same run with every wall built up front.
The run-up pair is also what tests/nearshore/test_expanding.py asserts on."""
import numpy as np

from nearshore.eisph import EISPHParams
from nearshore.expanding import ExpandingWalls, walls_near_water
from nearshore.model import run_nearshore
from nearshore.particles import FLUID, WALL
from nearshore.setup import build_particles


def run_up_geometry(spacing=0.01):
    """A bore up a 1:5 slope (z_t = 0.2 (1.2 - x)) onto a hollow building (x 0.55-0.70 m,
    wall 0.03 m) in a 1.2 m x 0.5 m tank, and the 0.35 m x 0.15 m column that makes it."""
    geo = dict(dim=2, spacing=spacing, domain_min=[0.0, 0.0], domain_max=[1.2, 0.5],
               terrain={"slope": 0.2, "shore_x": 1.2},
               buildings=[{"name": "B1", "min": [0.55, 0.08], "max": [0.70, 0.30], "wall": 0.03}])
    return geo, [{"min": [0.85, 0.0], "max": [1.2, 0.15]}]


def run_up_pair(spacing=0.01, steps=450, tile=8):
    """The run-up with every wall built up front and with walls made as the water comes.
    Returns (params, full run, grown run, the ExpandingWalls, the nearest missing candidate's
    distance to the fluid after every step)."""
    geo, fluid = run_up_geometry(spacing)
    prm = EISPHParams(dim=2, spacing=spacing)
    full = run_nearshore(build_particles(fluid=fluid, **geo), prm, 1e3, max_steps=steps,
                         progress=False)
    P = build_particles(fluid=fluid, **geo)
    P.remove(P.kind[:P.n] == WALL)          # the fluid alone; walls come tile by tile
    walls = ExpandingWalls.from_geometry(**geo, tile=tile, h_factor=prm.h_factor)
    walls.activate(P)
    gaps = []

    def on_step(t, parts, solver):
        walls(t, parts, solver)
        gaps.append(walls.missing_distance(parts))

    grown = run_nearshore(P, prm, 1e3, max_steps=steps, progress=False, on_step=[on_step])
    return prm, full, grown, walls, np.array(gaps)


def fluid_by_id(P):
    """The fluid's positions and velocities in id order (runs that hold walls at other rows)."""
    n = P.n
    f = P.kind[:n] == FLUID
    o = np.argsort(P.id[:n][f])
    return P.position[:n][f][o], P.velocity[:n][f][o]


def validate_expanding(spacing=0.01, steps=450, tile=8):
    """For ``sojo validate``: the run-up pair (:func:`run_up_pair`). Passes when no fluid
    particle ever came within the support of a missing wall particle, the flow equals the
    full-wall run to 1e-10 m / 1e-8 m/s (order of sums only) and the walls made are <= 1.5 x
    those within the kernel support 2h of the water at the end."""
    k = int(round(steps * 0.01 / spacing))
    prm, full, grown, walls, gaps = run_up_pair(spacing, k, tile)
    xa, va = fluid_by_id(full.particles)
    xb, vb = fluid_by_id(grown.particles)
    needed = walls_near_water(grown.particles, 2 * prm.h)
    out = {"steps": k, "walls_site": int(full.particles.count(WALL)), "walls_made": walls.created,
           "walls_needed": needed, "walls_within_3_5dx": walls_near_water(grown.particles, 3.5 * spacing),
           "ratio": walls.created / max(needed, 1), "min_gap": float(gaps.min()), "support": 2 * prm.h,
           "max_dx": float(np.abs(xa - xb).max()), "max_du": float(np.abs(va - vb).max())}
    out["passed"] = bool(out["min_gap"] > out["support"] and out["max_dx"] <= 1e-10
                         and out["max_du"] <= 1e-8 and out["ratio"] <= 1.5)
    out.update(name="expanding_walls", error=out["ratio"], tolerance=1.5,
               note=f"walls made / within 2h of the water; flow differs by {out['max_dx']:.2g} m")
    return out
