"""The expanding-walls check of ``sojo validate`` (``nearshore.expanding``): a run with walls
made tile by tile as the water comes against the same run with every wall built up front."""
import numpy as np

from nearshore.eisph import EISPHParams
from nearshore.expanding import ExpandingWalls, walls_near_water
from nearshore.model import run_nearshore
from nearshore.particles import FLUID, WALL
from nearshore.setup import build_particles


def validate_expanding(spacing=0.01, steps=450, tile=8):
    """For ``sojo validate``: the run-up case of tests/nearshore/test_expanding.py (bore up a
    1:5 slope onto a building) with walls made tile by tile against all walls up front.
    Passes when no fluid particle ever came within the support of a missing wall particle,
    the flow equals the full-wall run to 1e-10 m / 1e-8 m/s (order of sums only) and the
    walls made are <= 1.5 x those within the kernel support 2h of the water at the end."""
    s = spacing / 0.01
    geo = dict(dim=2, spacing=spacing, domain_min=[0.0, 0.0], domain_max=[1.2, 0.5],
               terrain={"slope": 0.2, "shore_x": 1.2},
               buildings=[{"name": "B1", "min": [0.55, 0.08], "max": [0.70, 0.30], "wall": 0.03}])
    fluid = [{"min": [0.85, 0.0], "max": [1.2, 0.15]}]
    prm = EISPHParams(dim=2, spacing=spacing)
    k = int(round(steps / s))
    full = run_nearshore(build_particles(fluid=fluid, **geo), prm, 1e3, max_steps=k, progress=False)
    P = build_particles(fluid=fluid, **geo)
    P.remove(P.kind[:P.n] == WALL)
    walls = ExpandingWalls.from_geometry(**geo, tile=tile, h_factor=prm.h_factor)
    walls.activate(P)
    gaps = []

    def cb(t, parts, solver):
        walls(t, parts, solver)
        gaps.append(walls.missing_distance(parts))

    grown = run_nearshore(P, prm, 1e3, max_steps=k, progress=False, on_step=[cb])

    def fluid_by_id(Q):
        f = Q.kind[:Q.n] == FLUID
        o = np.argsort(Q.id[:Q.n][f])
        return Q.position[:Q.n][f][o], Q.velocity[:Q.n][f][o]
    xa, va = fluid_by_id(full.particles)
    xb, vb = fluid_by_id(grown.particles)
    needed = walls_near_water(grown.particles, 2 * prm.h)
    out = {"steps": k, "walls_site": int(full.particles.count(WALL)), "walls_made": walls.created,
           "walls_needed": needed, "walls_within_3_5dx": walls_near_water(grown.particles, 3.5 * spacing),
           "ratio": walls.created / max(needed, 1), "min_gap": float(min(gaps)), "support": 2 * prm.h,
           "max_dx": float(np.abs(xa - xb).max()), "max_du": float(np.abs(va - vb).max())}
    out["passed"] = bool(out["min_gap"] > out["support"] and out["max_dx"] <= 1e-10
                         and out["max_du"] <= 1e-8 and out["ratio"] <= 1.5)
    out.update(name="expanding_walls", error=out["ratio"], tolerance=1.5,
               note=f"walls made / within 2h of the water; flow differs by {out['max_dx']:.2g} m")
    return out
