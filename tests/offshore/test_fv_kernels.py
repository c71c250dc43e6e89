"""The fused fv2 row-sweep kernel (``offshore.fv.stage``) against a straightforward reference.

The reference is the scheme written pass by pass, as the solver computed it before the kernels
were fused: ghost cells filled into padded primitive arrays, every x- and y-face flux stored in
full face arrays, the draining factors of every cell, then the update, Manning friction and the
grid fields each in their own sweep.  The fused kernel does exactly the same floating-point
operations in another order of cells, so after many SSP-RK2 steps of a dam break over a wet/dry
bowl with an island the states, fields, boundary outflow and CFL rate must agree bit for bit,
for every boundary kind, with Manning friction, for both limiters and for several row chunks
(the chunks of different threads, run here in one).
"""

import math

import numpy as np
import pytest
from landlab import RasterModelGrid
from numba import njit

from offshore import fv
from offshore.cfl import DEFAULT_CFL
from offshore.shallow_water import ShallowWater

G = fv.G
WALL, OPEN, SERIES = fv.WALL, fv.OPEN, fv.SERIES

# ---------------------------------------------------------------- reference, pass by pass
@njit(inline="always")
def _slope(a_m, a_0, a_p, theta):
    """Generalised minmod slope of a cell from its left, own and right values."""
    d_m = a_0 - a_m
    d_p = a_p - a_0
    if d_m * d_p <= 0.0:
        return 0.0
    d_c = 0.5 * (d_m + d_p)
    if d_m > 0.0:
        return min(theta * d_m, d_c, theta * d_p)
    return max(theta * d_m, d_c, theta * d_p)


@njit(inline="always")
def _velocity(h, q, h_dry):
    """Desingularised velocity q/h (Kurganov & Petrova 2007 form), 0 in dry cells."""
    if h <= h_dry:
        return 0.0
    h2 = h * h
    return 2.0 * h * q / (h2 + max(h2, h_dry * h_dry))


@njit(inline="always")
def _face_flux(hL, eL, unL, utL, hR, eR, unR, utR, g):
    """Hydrostatic reconstruction + HLL at one face, normal pointing L -> R.

    Returns the mass flux, the normal-momentum flux seen by the left and by the right cell (the
    Audusse corrections included) and the tangential-momentum flux.
    """
    zs = max(eL - hL, eR - hR)
    hLs = max(0.0, eL - zs)
    hRs = max(0.0, eR - zs)
    corrL = 0.5 * g * (hL * hL - hLs * hLs)
    corrR = 0.5 * g * (hR * hR - hRs * hRs)
    if hLs <= 0.0 and hRs <= 0.0:
        return 0.0, corrL, corrR, 0.0
    cL = math.sqrt(g * hLs)
    cR = math.sqrt(g * hRs)
    if hLs <= 0.0:
        unL = 0.0
        sL = unR - 2.0 * cR
        sR = unR + cR
    elif hRs <= 0.0:
        unR = 0.0
        sL = unL - cL
        sR = unL + 2.0 * cL
    else:
        sL = min(unL - cL, unR - cR)
        sR = max(unL + cL, unR + cR)
    qL = hLs * unL
    qR = hRs * unR
    fL = qL * unL + 0.5 * g * hLs * hLs
    fR = qR * unR + 0.5 * g * hRs * hRs
    if sL >= 0.0:
        fh = qL
        fu = fL
    elif sR <= 0.0:
        fh = qR
        fu = fR
    else:
        inv = 1.0 / (sR - sL)
        fh = (sR * qL - sL * qR + sL * sR * (hRs - hLs)) * inv
        fu = (sR * fL - sL * fR + sL * sR * (qR - qL)) * inv
    ft = fh * utL if fh > 0.0 else fh * utR
    return fh, fu + corrL, fu + corrR, ft


@njit
def fill_ghosts(h, eta, u, v, z, kinds, bh, bu, bv):
    """Fill the two ghost layers of h, eta, u, v (and not z, filled once by ``pad_bed``).

    ``kinds[side]`` for side 0 west, 1 east, 2 south, 3 north; ``bh, bu, bv`` (4, max(nx, ny)) the
    prescribed series values along each side (used where the side is SERIES).
    """
    ny = h.shape[0] - 2 * G
    nx = h.shape[1] - 2 * G
    for side in range(4):
        kind = kinds[side]
        n = ny if side < 2 else nx
        for k in range(n):
            for layer in range(G):
                # (jg, ig): ghost cell; (jm, im): its mirror; (je, ie): edge cell
                if side == 0:
                    jg = jm = je = G + k
                    ig = G - 1 - layer
                    im = G + layer
                    ie = G
                elif side == 1:
                    jg = jm = je = G + k
                    ig = G + nx + layer
                    im = G + nx - 1 - layer
                    ie = G + nx - 1
                elif side == 2:
                    ig = im = ie = G + k
                    jg = G - 1 - layer
                    jm = G + layer
                    je = G
                else:
                    ig = im = ie = G + k
                    jg = G + ny + layer
                    jm = G + ny - 1 - layer
                    je = G + ny - 1
                if kind == WALL:
                    h[jg, ig] = h[jm, im]
                    eta[jg, ig] = eta[jm, im]
                    if side < 2:
                        u[jg, ig] = -u[jm, im]
                        v[jg, ig] = v[jm, im]
                    else:
                        u[jg, ig] = u[jm, im]
                        v[jg, ig] = -v[jm, im]
                elif kind == OPEN:
                    h[jg, ig] = h[je, ie]
                    eta[jg, ig] = eta[je, ie]
                    u[jg, ig] = u[je, ie]
                    v[jg, ig] = v[je, ie]
                else:
                    hb = max(bh[side, k], 0.0)
                    h[jg, ig] = hb
                    eta[jg, ig] = hb + z[jg, ig]
                    u[jg, ig] = bu[side, k]
                    v[jg, ig] = bv[side, k]


@njit
def fluxes(h, eta, u, v, g, theta, fxh, fxuL, fxuR, fxv, fyh, fyvL, fyvR, fyu, buf):
    """Face fluxes of one stage (see the module docstring).

    x-faces (ny, nx + 1): face f lies between interior cells f - 1 and f; y-faces likewise.
    Each cell's centred bed source is folded into the normal-momentum flux of one of its own
    faces (west face as seen from the cell for x, north face for y), written by the same loop
    iteration, so the update needs no source arrays.  ``buf`` (nchunks, 5, nx) is work space
    of the y-sweep (nchunks >= the thread count keeps every thread busy).
    """
    ny = h.shape[0] - 2 * G
    nx = h.shape[1] - 2 * G
    # x-direction, one row per iteration; the east-face state of the previous cell is carried.
    for j in range(ny):
        J = j + G
        I = G - 1
        s = _slope(h[J, I - 1], h[J, I], h[J, I + 1], theta)
        hE_p = h[J, I] + 0.5 * s
        s = _slope(eta[J, I - 1], eta[J, I], eta[J, I + 1], theta)
        eE_p = eta[J, I] + 0.5 * s
        s = _slope(u[J, I - 1], u[J, I], u[J, I + 1], theta)
        uE_p = u[J, I] + 0.5 * s
        s = _slope(v[J, I - 1], v[J, I], v[J, I + 1], theta)
        vE_p = v[J, I] + 0.5 * s
        for f in range(nx + 1):
            I = G + f
            sh = _slope(h[J, I - 1], h[J, I], h[J, I + 1], theta)
            se = _slope(eta[J, I - 1], eta[J, I], eta[J, I + 1], theta)
            su = _slope(u[J, I - 1], u[J, I], u[J, I + 1], theta)
            sv = _slope(v[J, I - 1], v[J, I], v[J, I + 1], theta)
            hW = h[J, I] - 0.5 * sh
            eW = eta[J, I] - 0.5 * se
            fh, fuL, fuR, ft = _face_flux(hE_p, eE_p, uE_p, vE_p, hW, eW,
                                          u[J, I] - 0.5 * su, v[J, I] - 0.5 * sv, g)
            fxh[j, f] = fh
            fxuL[j, f] = fuL
            fxuR[j, f] = fuR
            fxv[j, f] = ft
            hE_p = h[J, I] + 0.5 * sh
            eE_p = eta[J, I] + 0.5 * se
            uE_p = u[J, I] + 0.5 * su
            vE_p = v[J, I] + 0.5 * sv
            if f < nx:
                # plus the centred source of cell f: z_W - z_E = (eW - hW) - (eE - hE)
                fxuR[j, f] = fuR + 0.5 * g * (hW + hE_p) * ((eW - hW) - (eE_p - hE_p))
    # y-direction: chunks of face rows in parallel, rows in sequence inside a chunk so that each
    # cell is reconstructed once; ``buf[c]`` carries the north-face state (h, eta, v, u) and the
    # centred y-source of the cell below the current face row.  The cell below a face owns its
    # source, folded into that face's fyvL.
    nchunks = buf.shape[0]
    for c in range(nchunks):
        f0 = c * (ny + 1) // nchunks
        f1 = (c + 1) * (ny + 1) // nchunks
        Jm = G + f0 - 1
        for i in range(nx):
            I = G + i
            sh = _slope(h[Jm - 1, I], h[Jm, I], h[Jm + 1, I], theta)
            se = _slope(eta[Jm - 1, I], eta[Jm, I], eta[Jm + 1, I], theta)
            hN = h[Jm, I] + 0.5 * sh
            eN = eta[Jm, I] + 0.5 * se
            hS = h[Jm, I] - 0.5 * sh
            eS = eta[Jm, I] - 0.5 * se
            buf[c, 0, i] = hN
            buf[c, 1, i] = eN
            buf[c, 2, i] = v[Jm, I] + 0.5 * _slope(v[Jm - 1, I], v[Jm, I], v[Jm + 1, I], theta)
            buf[c, 3, i] = u[Jm, I] + 0.5 * _slope(u[Jm - 1, I], u[Jm, I], u[Jm + 1, I], theta)
            buf[c, 4, i] = (0.5 * g * (hS + hN) * ((eS - hS) - (eN - hN))) if f0 > 0 else 0.0
        for f in range(f0, f1):
            Jp = G + f
            for i in range(nx):
                I = G + i
                sh = _slope(h[Jp - 1, I], h[Jp, I], h[Jp + 1, I], theta)
                se = _slope(eta[Jp - 1, I], eta[Jp, I], eta[Jp + 1, I], theta)
                su = _slope(u[Jp - 1, I], u[Jp, I], u[Jp + 1, I], theta)
                sv = _slope(v[Jp - 1, I], v[Jp, I], v[Jp + 1, I], theta)
                hS = h[Jp, I] - 0.5 * sh
                eS = eta[Jp, I] - 0.5 * se
                fh, fvL, fvR, ft = _face_flux(buf[c, 0, i], buf[c, 1, i], buf[c, 2, i],
                                              buf[c, 3, i], hS, eS,
                                              v[Jp, I] - 0.5 * sv, u[Jp, I] - 0.5 * su, g)
                fyh[f, i] = fh
                fyvL[f, i] = fvL - buf[c, 4, i]
                fyvR[f, i] = fvR
                fyu[f, i] = ft
                hN = h[Jp, I] + 0.5 * sh
                eN = eta[Jp, I] + 0.5 * se
                buf[c, 0, i] = hN
                buf[c, 1, i] = eN
                buf[c, 2, i] = v[Jp, I] + 0.5 * sv
                buf[c, 3, i] = u[Jp, I] + 0.5 * su
                buf[c, 4, i] = 0.5 * g * (hS + hN) * ((eS - hS) - (eN - hN))


@njit(inline="always")
def _donor(f, r_left, r_right):
    """Draining factor of the cell a face flux f leaves from."""
    return r_left if f > 0.0 else r_right


@njit
def drain_factors(h, fxh, fyh, dt, dx, dy, r):
    """Per-cell factor r = min(1, h / (dt * outflow)) (Bollermann et al. 2013 draining time step).

    Scaling every face's mass flux by its donor cell's r keeps h >= 0 exactly whatever the local
    wave speeds at wet/dry fronts, and conserves mass (each face flux is shared by its two cells).
    ``r`` is (ny + 2, nx + 2) with a border of ones for the cells outside the domain.
    """
    ny = h.shape[0] - 2 * G
    nx = h.shape[1] - 2 * G
    for j in range(ny):
        for i in range(nx):
            out = dt * ((max(fxh[j, i + 1], 0.0) - min(fxh[j, i], 0.0)) / dx
                        + (max(fyh[j + 1, i], 0.0) - min(fyh[j, i], 0.0)) / dy)
            hh = h[j + G, i + G]
            r[j + 1, i + 1] = hh / out if out > hh else 1.0


@njit
def update(h0, qx0, qy0, h, qx, qy, hout, qxout, qyout, a0, a1, dt, dx, dy, r,
           fxh, fxuL, fxuR, fxv, fyh, fyvL, fyvR, fyu, z, h_dry, eta, u, v, prims):
    """out = a0 U0 + a1 (U + dt L(U)) on the interior (a0 = 0, a1 = 1: Euler; 1/2, 1/2: Heun),
    and, if ``prims``, the primitives eta, u, v of ``out`` for the next stage (the fluxes are
    already computed; the last stage leaves them to ``store``).

    Mass and transverse-momentum fluxes are scaled by the donor's draining factor ``r``
    (``drain_factors``).  Returns the boundary outflow rate (m^3/s) of this stage.
    """
    ny = h.shape[0] - 2 * G
    nx = h.shape[1] - 2 * G
    rdx = dt / dx
    rdy = dt / dy
    for j in range(ny):
        J = j + G
        for i in range(nx):
            I = i + G
            rc = r[j + 1, i + 1]
            kE = _donor(fxh[j, i + 1], rc, r[j + 1, i + 2])
            kW = _donor(fxh[j, i], r[j + 1, i], rc)
            kN = _donor(fyh[j + 1, i], rc, r[j + 2, i + 1])
            kS = _donor(fyh[j, i], r[j, i + 1], rc)
            dh = (-rdx * (kE * fxh[j, i + 1] - kW * fxh[j, i])
                  - rdy * (kN * fyh[j + 1, i] - kS * fyh[j, i]))
            dqx = (-rdx * (fxuL[j, i + 1] - fxuR[j, i])
                   - rdy * (kN * fyu[j + 1, i] - kS * fyu[j, i]))
            dqy = (-rdx * (kE * fxv[j, i + 1] - kW * fxv[j, i])
                   - rdy * (fyvL[j + 1, i] - fyvR[j, i]))
            hn = a0 * h0[J, I] + a1 * (h[J, I] + dh)
            if hn <= 0.0:
                # only round-off can reach here: the draining factors keep h >= 0
                hn = 0.0
                qxn = 0.0
                qyn = 0.0
            else:
                qxn = a0 * qx0[J, I] + a1 * (qx[J, I] + dqx)
                qyn = a0 * qy0[J, I] + a1 * (qy[J, I] + dqy)
            hout[J, I] = hn
            qxout[J, I] = qxn
            qyout[J, I] = qyn
            if prims:
                eta[J, I] = hn + z[J, I]
                u[J, I] = _velocity(hn, qxn, h_dry)
                v[J, I] = _velocity(hn, qyn, h_dry)
    out = 0.0
    for j in range(ny):
        out += (_donor(fxh[j, nx], r[j + 1, nx], 1.0) * fxh[j, nx]
                - _donor(fxh[j, 0], 1.0, r[j + 1, 1]) * fxh[j, 0]) * dy
    for i in range(nx):
        out += (_donor(fyh[ny, i], r[ny, i + 1], 1.0) * fyh[ny, i]
                - _donor(fyh[0, i], 1.0, r[1, i + 1]) * fyh[0, i]) * dx
    return out


@njit
def friction(h, qx, qy, dt, g, n2, h_dry):
    """Semi-implicit Manning friction q <- q / (1 + dt g n^2 |u| h^(-4/3)) (n2 = n^2)."""
    ny = h.shape[0] - 2 * G
    nx = h.shape[1] - 2 * G
    for j in range(G, G + ny):
        for i in range(G, G + nx):
            hh = h[j, i]
            if hh <= h_dry:
                qx[j, i] = 0.0
                qy[j, i] = 0.0
                continue
            speed = math.sqrt(qx[j, i] ** 2 + qy[j, i] ** 2) / hh
            c = 1.0 + dt * g * n2 * speed / hh ** (4.0 / 3.0)
            qx[j, i] /= c
            qy[j, i] /= c


@njit
def store(h, qx, qy, z_f, h_dry, g, dx, dy, use_y, rows, h_f, eta_f, u_f, v_f, eta, u, v):
    """Padded conserved state -> grid fields h, eta = h + z, u, v (desingularised), and the
    padded primitives eta, u, v the next step's first stage starts from.

    Returns the CFL rate max((|u| + c)/dx + (|v| + c)/dy) of the stored state (``max_rate``), so
    the next ``calc_time_step`` costs nothing; ``rows`` (ny,) is work space.
    """
    ny = h.shape[0] - 2 * G
    nx = h.shape[1] - 2 * G
    for j in range(ny):
        m = 0.0
        for i in range(nx):
            k = j * nx + i
            hh = h[j + G, i + G]
            uu = _velocity(hh, qx[j + G, i + G], h_dry)
            vv = _velocity(hh, qy[j + G, i + G], h_dry)
            h_f[k] = hh
            eta_f[k] = hh + z_f[k]
            u_f[k] = uu
            v_f[k] = vv
            eta[j + G, i + G] = hh + z_f[k]
            u[j + G, i + G] = uu
            v[j + G, i + G] = vv
            if hh > 0.0:
                c = math.sqrt(g * hh)
                r = (abs(uu) + c) / dx
                if use_y:
                    r += (abs(vv) + c) / dy
                m = max(m, r)
        rows[j] = m
    return rows.max()


class Reference:
    """SSP-RK2 fv2 steps of a ShallowWater's initial state with the pass-by-pass kernels (its
    terms and boundaries read from its scheme object, ``FV2Scheme``)."""

    def __init__(self, sw):
        self.fv2 = sw.stepper
        ny, nx = sw.grid.shape
        shp = (ny + 2 * G, nx + 2 * G)
        self.U0 = [a.copy() for a in self.fv2.U]
        self.U1 = [np.zeros(shp) for _ in range(3)]
        self.prims = [np.zeros(shp) for _ in range(3)]
        self.fx = [np.zeros((ny, nx + 1)) for _ in range(4)]
        self.fy = [np.zeros((ny + 1, nx)) for _ in range(4)]
        self.r = np.ones((ny + 2, nx + 2))
        self.buf = np.zeros((3, 5, nx))
        self.rows = np.zeros(ny)
        self.fields = [np.zeros(ny * nx) for _ in range(4)]
        self.outflow = 0.0
        self.time = 0.0
        self.rate = self._store()

    def _store(self):
        s = self.fv2
        h, qx, qy = self.U0
        return store(h, qx, qy, s.z.ravel(), s.h_dry, s.g, s.dx, s.dy, s.use_y,
                     self.rows, *self.fields, *self.prims)

    def _stage(self, U, t, dt, out, a0):
        s = self.fv2
        h, qx, qy = U
        b = s.boundaries
        b.fill(t)
        fill_ghosts(h, *self.prims, s.zp, b.kinds, b.h, b.u, b.v)
        fluxes(h, *self.prims, s.g, s.theta, *self.fx, *self.fy, self.buf)
        drain_factors(h, self.fx[0], self.fy[0], dt, s.dx, s.dy, self.r)
        return update(*self.U0, h, qx, qy, *out, a0, 1.0 - a0, dt, s.dx, s.dy, self.r,
                      *self.fx, *self.fy, s.zp, s.h_dry, *self.prims, a0 == 0.0)

    def step(self, dt):
        s = self.fv2
        out1 = self._stage(self.U0, self.time, dt, self.U1, 0.0)
        out2 = self._stage(self.U1, self.time + dt, dt, self.U0, 0.5)
        self.outflow += 0.5 * dt * (out1 + out2)
        if s.n2 > 0.0:
            friction(*self.U0, dt, s.g, s.n2, s.h_dry)
        self.time += dt
        self.rate = self._store()


def _grid(ny, nx):
    """Bowl with an island and a wet/dry dam break, moving water, every kind of cell."""
    grid = RasterModelGrid((ny, nx), xy_spacing=(0.5, 0.4))
    x, y = grid.x_of_node, grid.y_of_node
    X, Y = x.max(), y.max()
    rng = np.random.default_rng(3)
    z = -1.0 + 6.4 * ((x / X - 0.5) ** 2 + (y / Y - 0.5) ** 2) + 0.05 * rng.random(x.size)
    z += 1.5 * np.exp(-((x - 0.3 * X) ** 2 + (y - 0.6 * Y) ** 2) / (0.05 * X) ** 2)
    grid.add_field("topographic__elevation", z, at="node")
    eta = np.where(x < 0.4 * X, 0.3, 0.0)
    grid.add_field("surface_water__depth", np.maximum(eta - z, 0.0), at="node")
    grid.add_field("surface_water__x_velocity", 0.1 * np.sin(y), at="node")
    grid.add_field("surface_water__y_velocity", 0.05 * np.cos(x), at="node")
    return grid


def _inflow(t):
    return 0.3 + 0.05 * math.sin(t), 0.2, 0.01


CASES = {
    "walls": dict(),
    "open": dict(boundaries={"west": "open", "north": "open", "east": "open"}),
    "series": dict(boundaries={"west": "series", "east": "open", "south": "series"},
                   boundary_series={"west": _inflow, "south": lambda t: (0.0, 0.0, 0.0)}),
    "manning-minmod": dict(boundaries={"east": "open"}, manning_n=0.03, limiter="minmod"),
}


@pytest.mark.parametrize("nchunks", [1, 3])
@pytest.mark.parametrize("case", list(CASES))
def test_stage_matches_reference_bit_for_bit(case, nchunks):
    ny, nx = 29, 23
    sw = ShallowWater(_grid(ny, nx), scheme="fv2", **CASES[case])
    sw.reload()
    work = fv.work_space(nchunks, nx)
    sw.stepper.work_space = lambda: work  # chunks of 9-10 rows, run in sequence here
    ref = Reference(sw)
    assert sw.stepper.rate == ref.rate
    for _ in range(40):
        dt = sw.calc_time_step()
        assert dt == DEFAULT_CFL["fv2"] / ref.rate
        sw.run_one_step(dt)
        ref.step(dt)
    f = sw.grid.at_node
    names = ("surface_water__depth", "surface_water__x_velocity", "surface_water__y_velocity",
             "water_surface__elevation")
    h_ref, eta_ref, u_ref, v_ref = ref.fields
    for name, want in zip(names, (h_ref, u_ref, v_ref, eta_ref)):
        np.testing.assert_array_equal(f[name], want, err_msg=name)
    inner = (slice(G, -G), slice(G, -G))
    for got, want in zip(sw.stepper.U, ref.U0):
        np.testing.assert_array_equal(got[inner], want[inner])
    assert sw.boundary_outflow == ref.outflow
    assert sw.stepper.rate == ref.rate
    # the run really is wet/dry: dry cells remain, none negative
    h = f["surface_water__depth"]
    assert h.min() == 0.0 and (h == 0.0).mean() > 0.2 and (h > 0.1).any()


def test_chunks_agree_and_conserve_mass():
    """Any split into row chunks (here 1, 2, 5 and one chunk per 2 rows) gives the same state, and
    a walled basin keeps its volume to round-off."""
    ny, nx = 20, 17
    states = []
    for nchunks in (1, 2, 5, 10):
        sw = ShallowWater(_grid(ny, nx), scheme="fv2")
        sw.reload()
        work = fv.work_space(nchunks, nx)
        sw.stepper.work_space = lambda: work
        v0 = sw.volume()
        for _ in range(30):
            sw.run_one_step(sw.calc_time_step())
        assert abs(sw.volume() - v0) <= 1e-12 * v0
        states.append(sw.grid.at_node["surface_water__depth"].copy())
    for s in states[1:]:
        np.testing.assert_array_equal(s, states[0])
