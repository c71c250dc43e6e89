"""Reference checks of the structural model (``sojo validate``; ``fem_study`` for ``sojo study``).

Every check returns {"name", "error", "tolerance", "passed", "wall_s", ...}.

Cantilever wall strip: a wall of height L (z), thickness t (x) and breadth b (y), clamped
at z = 0, free at z = L, pressed on its face x = 0. The faces y = 0 and y = b are rollers
(u_y = 0), so the strip is in plane strain and Euler-Bernoulli theory holds with
E' = E / (1 - nu^2) and I = t^3 / 12 per unit breadth:
    uniform q:                     w_tip = q L^4 / (8 E' I)
    hydrostatic q(z) = q0 (1 - z/L): w_tip = q0 L^4 / (30 E' I)
The 3D solid also shears: Timoshenko adds w_s / w_b = 0.8 (1 + nu) (t/L)^2 (0.26% at
t/L = 1/20, nu = 0.3) for the uniform load, well inside the 2% tolerance.

Clamped square plate (Timoshenko & Woinowsky-Krieger, table 35): side a, thickness t,
all edge faces clamped, uniform q on the top: w_max = 0.00126 q a^4 / D,
D = E t^3 / (12 (1 - nu^2)) (the coefficient is 0.001265 to four figures). At a/t = 50
transverse shear adds about 18.5 (t/a)^2 = 0.74% (first-order shear deformation theory of
the clamped plate: 0.1499 vs 0.1265 at a/t = 10), so the 3D answer lies 0.4% to 1.2%
above Timoshenko's rounded value; the 2% tolerance leaves under 1% for discretisation.
"""
from __future__ import annotations

import time

import numpy as np

from coupling.structure import solve_static
from coupling.structure_mesh import box_mesh, building_mesh

E_REF, NU_REF = 1.0e9, 0.3
L_REF, T_REF, B_REF = 1.0, 0.05, 0.1

__all__ = ["cantilever_strip", "check_cantilever_uniform", "check_cantilever_hydrostatic",
           "check_clamped_plate", "check_equilibrium", "check_hydrostatic_wall_reaction",
           "check_wall_from_particles", "hydrostatic_wall_particles",
           "check_locking", "fem_study", "plot_fem_study", "run_all"]


def _row(name, error, tol, t0, **extra):
    extra = {k: float(v) if isinstance(v, (float, np.floating)) else v for k, v in extra.items()}
    return {"name": name, "error": float(error), "tolerance": float(tol),
            "passed": bool(abs(error) <= tol), "wall_s": time.perf_counter() - t0, **extra}


def cantilever_strip(load="uniform", order=2, size=None, through=None, q=1.0e3, E=E_REF, nu=NU_REF,
                     L=L_REF, t=T_REF, b=B_REF):
    """Tip deflection of the plane-strain wall strip against beam theory.
    Returns (relative error, dofs, result)."""
    mesh = box_mesh([0, 0, 0], [t, b, L], size=size, through=through, order=order)
    if load == "uniform":
        p, coef = (lambda x, y, z: q + 0 * x), 1 / 8
    elif load == "hydrostatic":
        p, coef = (lambda x, y, z: q * (1 - z / L)), 1 / 30
    else:
        raise ValueError(f"load = {load!r}: allowed 'uniform', 'hydrostatic'")
    res = solve_static(mesh, E, nu, lambda x, y, z: np.abs(x) < 1e-12, p, order=order,
                       roller=[(1, 0.0), (1, b)])
    Ep, I = E / (1 - nu ** 2), t ** 3 / 12
    w_beam = coef * q * L ** 4 / (Ep * I)
    top = np.abs(mesh.p[2] - L) < 1e-12
    w = res.displacement[0, top].mean()
    return w / w_beam - 1.0, res.dofs, res


def check_cantilever_uniform(size=None, order=2):
    """Uniform pressure, default mesh (8 Hex2 along L, 1 through t): tip vs q L^4/(8 E' I)."""
    t0 = time.perf_counter()
    err, dofs, _ = cantilever_strip("uniform", order, size)
    return _row("fem_cantilever_uniform", err, 0.02, t0, dofs=dofs)


def check_cantilever_hydrostatic(size=None, order=2):
    """Triangular pressure q0 (1 - z/L): tip vs q0 L^4 / (30 E' I)."""
    t0 = time.perf_counter()
    err, dofs, _ = cantilever_strip("hydrostatic", order, size)
    return _row("fem_cantilever_hydrostatic", err, 0.02, t0, dofs=dofs)


def check_clamped_plate(a_over_t=50.0, size=1.0 / 16, order=2, q=1.0e3, E=E_REF, nu=NU_REF):
    """Clamped square plate (a = 1) under uniform q: centre deflection vs 0.00126 q a^4 / D.
    One quarter [0, a/2]^2 is solved (clamped at x = 0 and y = 0, symmetry rollers u_x = 0
    at x = a/2 and u_y = 0 at y = a/2); ``size`` is the element size of the full plate."""
    t0 = time.perf_counter()
    a, th = 1.0, 1.0 / a_over_t
    mesh = box_mesh([0, 0, 0], [a / 2, a / 2, th], size=size, order=order)
    tol = 1e-12
    edge = lambda x, y, z: (np.abs(x) < tol) | (np.abs(y) < tol)
    res = solve_static(mesh, E, nu, lambda x, y, z: np.abs(z - th) < tol, lambda x, y, z: q + 0 * x,
                       order=order, fixed=edge, roller=[(0, a / 2), (1, a / 2)])
    D = E * th ** 3 / (12 * (1 - nu ** 2))
    c = (np.abs(mesh.p[0] - a / 2) < tol) & (np.abs(mesh.p[1] - a / 2) < tol)
    w = -res.displacement[2, c].mean()
    err = w / (0.00126 * q * a ** 4 / D) - 1.0
    return _row("fem_clamped_plate", err, 0.02, t0, dofs=res.dofs)


def check_equilibrium(size=None, order=2):
    """A building with an opening and an inner wall under a non-uniform pressure on two
    faces: |R + F_applied| / |F_applied| <= 1e-8 (R = sum of K u - f at the fixed DOFs)."""
    t0 = time.perf_counter()
    mesh = building_mesh([0, 0, 0], [0.4, 0.4, 0.3], 0.02,
                         openings=[{"face": "west", "min": [0, 0.15, 0.05], "max": [0, 0.25, 0.2]}],
                         inner_walls=[{"min": [0.19, 0.02, 0.0], "max": [0.21, 0.38, 0.28]}],
                         size=size, order=order)
    res = solve_static(mesh, 3.0e10, 0.2, ["west", "south"],
                       lambda x, y, z: 1.0e4 * np.maximum(0.25 - z, 0) * (1 + y), order=order)
    F = np.linalg.norm(res.applied)
    err = np.linalg.norm(res.reactions + res.applied) / F
    return _row("fem_equilibrium", err, 1e-8, t0, dofs=res.dofs, applied_N=F)


def check_hydrostatic_wall_reaction(rho=1000.0, g=9.81, order=2):
    """The strip holding back still water of depth h = L/2 (a grid line, so the kink of
    p = rho g (h - z)+ is exact for the quadrature): horizontal base reaction vs
    1/2 rho g b h^2, relative, to 1e-8."""
    t0 = time.perf_counter()
    L, t, b = L_REF, T_REF, B_REF
    h = 0.5 * L
    mesh = box_mesh([0, 0, 0], [t, b, L], order=order, breaks={2: [h]})
    res = solve_static(mesh, 3.0e10, 0.2, lambda x, y, z: np.abs(x) < 1e-12,
                       lambda x, y, z: rho * g * np.maximum(h - z, 0.0), order=order,
                       roller=[(1, 0.0), (1, b)])
    exact = 0.5 * rho * g * b * h ** 2
    err = (-res.reactions[0]) / exact - 1.0
    return _row("fem_hydrostatic_wall_reaction", err, 1e-8, t0, dofs=res.dofs, exact_N=exact)


def hydrostatic_wall_particles(h=0.5 * L_REF, spacing=0.01, rho=1000.0, g=9.81, b=B_REF, L=L_REF):
    """A layer of wall particles just behind the strip's wet face x = 0 (at x = -spacing/2,
    on a lattice of ``spacing``), carrying the still-water pressure rho g (h - z)+: the
    stand-in for an SPH tank at rest. Returns (points (N, 3), pressure (N,))."""
    ys = (np.arange(int(round(b / spacing))) + 0.5) * spacing
    zs = (np.arange(int(round(L / spacing))) + 0.5) * spacing
    Y, Z = np.meshgrid(ys, zs, indexing="ij")
    pts = np.column_stack([np.full(Y.size, -0.5 * spacing), Y.ravel(), Z.ravel()])
    return pts, rho * g * np.maximum(h - pts[:, 2], 0.0)


def check_wall_from_particles(points=None, pressure=None, h=0.5 * L_REF, rho=1000.0, g=9.81, tol=0.02):
    """A wall strip (x in [0, t], y in [0, b], z in [0, L]) holding back still water of depth
    h, loaded through wall-particle pressures (``points``, ``pressure``: from an SPH tank at
    rest; default: ``hydrostatic_wall_particles``). Checks (1) the face force integrated
    from the interpolated particle pressures against 1/2 rho g b h^2 and (2) the FEM tip
    deflection under that load against the one under the exact hydrostatic pressure; the
    error reported is the larger of the two relative differences."""
    from coupling.loads import particle_pressure
    from coupling.structure import face_loads
    t0 = time.perf_counter()
    L, t, b = L_REF, T_REF, B_REF
    if points is None:
        points, pressure = hydrostatic_wall_particles(h, rho=rho, g=g)
    p_sph = particle_pressure(points, pressure, k=4)
    p_exact = lambda x, y, z: rho * g * np.maximum(h - z, 0.0)
    mesh = box_mesh([0, 0, 0], [t, b, L], breaks={2: [h]})
    exact = 0.5 * rho * g * b * h ** 2
    F = face_loads(mesh, p_sph, ["west"])["west"]["force"]
    err_force = F / exact - 1.0
    top = np.abs(mesh.p[2] - L) < 1e-12
    w = []
    for p in (p_sph, p_exact):
        res = solve_static(mesh, 3.0e10, 0.2, "west", p, roller=[(1, 0.0), (1, b)])
        w.append(res.displacement[0, top].mean())
    err_w = w[0] / w[1] - 1.0
    err = max(abs(err_force), abs(err_w))
    return _row("fem_wall_from_particles", err, tol, t0, error_force=err_force,
                error_deflection=err_w, force_N=F, exact_N=exact)


def check_locking(size=None):
    """First-order hexahedra (2 through the thickness, full 2x2x2 integration) lock in
    bending: at the same mesh their cantilever error must be > 10x the Hex2 error."""
    t0 = time.perf_counter()
    e1, _, _ = cantilever_strip("uniform", 1, size)
    e2, _, _ = cantilever_strip("uniform", 2, size)
    ratio = abs(e1) / max(abs(e2), 1e-300)
    row = _row("fem_locking_order1", 0.0, 0.0, t0, error_order1=e1, error_order2=e2, ratio=ratio)
    row.update(error=float(1.0 / ratio), tolerance=0.1, passed=bool(ratio > 10.0))
    return row


def fem_study(orders=(1, 2), sizes=(1 / 4, 1 / 8, 1 / 16, 1 / 32), load="uniform"):
    """Error against cost for the cantilever strip: rows {order, size, dofs, error, wall_s}."""
    rows = []
    for order in orders:
        for size in sizes:
            t0 = time.perf_counter()
            err, dofs, _ = cantilever_strip(load, order, size)
            rows.append({"order": int(order), "size": float(size), "dofs": int(dofs),
                         "error": float(err), "wall_s": time.perf_counter() - t0})
    return rows


def plot_fem_study(rows, path_png):
    """Error against wall time (log-log), one line per element order, for ``sojo study``."""
    import os
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6, 4.5))
    for order in sorted({r["order"] for r in rows}):
        rs = [r for r in rows if r["order"] == order]
        ax.loglog([r["wall_s"] for r in rs], [abs(r["error"]) for r in rs], "o-",
                  label=f"Hex{order}" + (" (locks)" if order == 1 else ""))
        for r in rs:
            ax.annotate(f"{r['dofs']}", (r["wall_s"], abs(r["error"])), fontsize=7)
    ax.axhline(0.02, color="k", ls=":", lw=0.8, label="2% tolerance")
    ax.set_xlabel("wall time (s)"); ax.set_ylabel("|tip deflection error| vs beam theory")
    ax.set_title("cantilever wall strip: error against cost (labels: DOFs)")
    ax.legend()
    part = os.fspath(path_png) + ".part"
    fig.savefig(part, dpi=110, format="png")
    plt.close(fig)
    os.replace(part, os.fspath(path_png))
    return os.fspath(path_png)


def run_all():
    """All structural checks at their full settings, for ``sojo validate``."""
    return [check_cantilever_uniform(), check_cantilever_hydrostatic(), check_clamped_plate(size=1.0 / 32),
            check_equilibrium(), check_hydrostatic_wall_reaction(), check_wall_from_particles(),
            check_locking()]


if __name__ == "__main__":
    for r in run_all():
        print(r)
    for r in fem_study():
        print(r)
