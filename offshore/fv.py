r"""Numba kernels of the second-order, well-balanced, positivity-preserving finite-volume scheme.

Size (~650 lines): one scheme's kernels -- reconstruction, HLL fluxes, the RK stage with its
boundary ghosts, load and store -- which share their inlined helpers; split, the parts would
only import each other. The Python side is ``offshore.scheme_fv2``.

Equations (conservative form, bed z(x, y) fixed, depth h, momenta q_x = h u, q_y = h v):

    h_t + (h u)_x + (h v)_y = 0
    (h u)_t + (h u^2 + g h^2/2)_x + (h u v)_y = -g h z_x - tau_x
    (h v)_t + (h u v)_x + (h v^2 + g h^2/2)_y = -g h z_y - tau_y

Spatial scheme (unsplit 2D, Audusse, Bouchut, Bristeau, Klein & Perthame 2004, second order):

- MUSCL reconstruction of ``h``, ``eta = h + z``, ``u``, ``v`` with the generalised minmod limiter
  s = minmod(theta a, (a + b)/2, theta b) (theta = 1: minmod, theta = 2: monotonised central);
  the face bed is implied, z_face = eta_face - h_face, so a lake at rest (eta constant) gives
  eta_face = eta exactly.
- Hydrostatic reconstruction at a face: z* = max(z_L, z_R), h*_L = max(0, eta_L - z*),
  h*_R = max(0, eta_R - z*); the numerical flux F(h*_L, u_L; h*_R, u_R) is HLL for mass and normal
  momentum, the tangential momentum is upwinded with the mass flux (HLLC contact for a passive
  transverse velocity).
- The cell on the left of a face sees the normal-momentum flux F + g/2 (h_L^2 - h*_L^2), the cell
  on the right F + g/2 (h_R^2 - h*_R^2), and each cell adds the centred source
  g/2 (h_{i-1/2+} + h_{i+1/2-}) (z_{i-1/2+} - z_{i+1/2-}).  The sum is exactly zero at rest
  (well-balanced) and the scheme keeps h >= 0 for dt (a_x/dx + a_y/dy) <= 1/2; because the
  front speeds (u + 2c on a dry bed) can exceed the cell estimate, mass fluxes are also scaled by
  the donor cell's draining factor (Bollermann et al. 2013), which makes h >= 0 unconditional.

Time: SSP-RK2 (Heun), U1 = U0 + dt L(U0), U2 = (U0 + U1 + dt L(U1))/2, then semi-implicit Manning
friction q <- q / (1 + dt g n^2 |u| / h^(4/3)).

Coriolis (f-plane, q_t = f (q_y, -q_x)) is Strang-split around the RK2 step: the exact solution of
that ODE over dt/2, the rotation q <- R(f dt/2) q (``rotate``), before the step and again at the
end of its last stage.  A rotation changes neither h nor |q|: no energy is added, the lake at rest
stays at rest, and the split is second order.  (Inside the stages an explicit source would gain
(f dt)^4/4 per step under Heun; a rotation per stage would lose 1 - cos(f dt) per step.)

Arrays: the state is held in padded (ny + 4, nx + 4) C-contiguous float64 arrays, two ghost layers
per side (``G = 2``); the bed is padded once by ``pad_bed``.  ``stage`` does a whole RK stage in
one sweep per chunk of rows: the primitives eta, u, v of each row with its ghost cells (wall:
mirror, normal velocity negated; open: zero-gradient copy; series: prescribed h, u, v over the bed
of the edge cell), the x- and y-face fluxes, the draining factors and the update, the faces kept
in a few rows of per-chunk ring buffers (``work_space``, allocated once by the caller).  The row
loops are plain loops over whole rows, with selects instead of branches, so that LLVM vectorises
them; no ``fastmath`` (no reassociation, no FMA contraction), so every result is the same
IEEE-754 arithmetic as the pass-by-pass formulation, to the bit (tests/offshore/test_fv_kernels.py).
Each chunk writes only its own rows, so the prange loop is race-free.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

G = 2  # ghost layers per side
WALL, OPEN, SERIES = 0, 1, 2
NEST = 3  # ghost cells held in the padded state itself (filled by offshore.nesting each stage)


@njit(inline="always", cache=True)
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


@njit(inline="always", cache=True)
def _velocity(h, q, h_dry):
    """Desingularised velocity q/h (Kurganov & Petrova 2007 form), 0 in dry cells."""
    h2 = h * h
    vel = 2.0 * h * q / (h2 + max(h2, h_dry * h_dry))  # a select, not a branch: vectorises
    return 0.0 if h <= h_dry else vel


@njit(inline="always", cache=True)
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


def pad_bed(z2d: np.ndarray, kinds: np.ndarray) -> np.ndarray:
    """Padded bed: mirrored across walls, copied from the edge cell elsewhere (numpy, once)."""
    mode_x = ["symmetric" if kinds[s] == WALL else "edge" for s in (0, 1)]
    mode_y = ["symmetric" if kinds[s] == WALL else "edge" for s in (2, 3)]
    zp = np.pad(z2d, ((0, 0), (G, 0)), mode=mode_x[0])
    zp = np.pad(zp, ((0, 0), (0, G)), mode=mode_x[1])
    zp = np.pad(zp, ((G, 0), (0, 0)), mode=mode_y[0])
    zp = np.pad(zp, ((0, G), (0, 0)), mode=mode_y[1])
    return np.ascontiguousarray(zp, dtype=np.float64)



# Rows of a chunk's work space ``wk[c]``, each nx + 2G long (see ``stage``).  The row loops read
# and write whole rows of it, simple enough for LLVM to vectorise them.
_P = 0            # primitives ring: row 4 * slot + (0 h, 1 eta, 2 u, 3 v), 4 slots (rows p mod 4)
_XR = 16          # x-reconstruction of a row: hW, hE, eW, eE, uW, uE, vW, vE (padded columns)
_X = 24           # x-face ring: row 4 * slot + (0 fxh, 1 fxuL, 2 fxuR, 3 fxv), 2 slots
_S = 32           # south-face state of the row above the y-faces being computed: h, eta, v, u
_NS = 36          # north-face state ring: row 5 * slot + (h, eta, v, u, centred y-source), 2 slots
_Y = 46           # y-face ring: row 4 * slot + (0 fyh, 1 fyvL, 2 fyvR, 3 fyu), 3 slots
_R = 58           # draining-factor ring, 3 slots, entry i + 1 for cell i, ones at both ends
_ONES = 61        # draining factors of the rows outside the domain
_RATE = 62        # CFL rate of each cell of the row just stored
WORK_ROWS = 63


def work_space(nchunks: int, nx: int) -> np.ndarray:
    """Work space of ``stage`` for ``nchunks`` row chunks (allocated once by the caller)."""
    return np.zeros((nchunks, WORK_ROWS, nx + 2 * G))


@njit(inline="always", cache=True)
def _prims_cells(nx, h, qx, qy, z, h_dry, ph, pe, pu, pv):
    """Primitives of the interior cells of one padded row (row views of the states)."""
    for I in range(G, G + nx):
        hh = h[I]
        ph[I] = hh
        pe[I] = hh + z[I]
        pu[I] = _velocity(hh, qx[I], h_dry)
        pv[I] = _velocity(hh, qy[I], h_dry)


@njit(inline="always", cache=True)
def _prims_row(p, h, qx, qy, z, kinds, bh, bu, bv, h_dry, ph, pe, pu, pv):
    """Primitives h, eta = h + z, u, v of padded row p + G (p in [-2, ny + 1]) into row buffers,
    ghost cells included (wall: mirror, normal velocity negated; open: copy of the edge cell;
    series: prescribed h, u, v over the ghost's bed; nest: the padded state's own ghost cells,
    over the padded bed's ghost cells).  Corner ghosts are never read: left out."""
    ny = h.shape[0] - 2 * G
    nx = h.shape[1] - 2 * G
    if 0 <= p < ny:
        J = p + G
        _prims_cells(nx, h[J], qx[J], qy[J], z[J], h_dry, ph, pe, pu, pv)
        for side in range(2):
            kind = kinds[side]
            for layer in range(G):
                if side == 0:
                    ig = G - 1 - layer
                    im = G + layer
                    ie = G
                else:
                    ig = G + nx + layer
                    im = G + nx - 1 - layer
                    ie = G + nx - 1
                if kind == WALL:
                    ph[ig] = ph[im]
                    pe[ig] = pe[im]
                    pu[ig] = -pu[im]
                    pv[ig] = pv[im]
                elif kind == OPEN:
                    ph[ig] = ph[ie]
                    pe[ig] = pe[ie]
                    pu[ig] = pu[ie]
                    pv[ig] = pv[ie]
                elif kind == NEST:
                    hg = h[J, ig]
                    ph[ig] = hg
                    pe[ig] = hg + z[J, ig]
                    pu[ig] = _velocity(hg, qx[J, ig], h_dry)
                    pv[ig] = _velocity(hg, qy[J, ig], h_dry)
                else:
                    hb = max(bh[side, p], 0.0)
                    ph[ig] = hb
                    pe[ig] = hb + z[J, ig]
                    pu[ig] = bu[side, p]
                    pv[ig] = bv[side, p]
        return
    if p < 0:
        side = 2
        layer = -1 - p
        jg = G - 1 - layer
        jm = G + layer
        je = G
    else:
        side = 3
        layer = p - ny
        jg = G + ny + layer
        jm = G + ny - 1 - layer
        je = G + ny - 1
    kind = kinds[side]
    if kind == NEST:
        # the ghost row itself holds the state (over the ghost's bed)
        _prims_cells(nx, h[jg], qx[jg], qy[jg], z[jg], h_dry, ph, pe, pu, pv)
        return
    if kind == SERIES:
        for i in range(nx):
            I = G + i
            hb = max(bh[side, i], 0.0)
            ph[I] = hb
            pe[I] = hb + z[jg, I]
            pu[I] = bu[side, i]
            pv[I] = bv[side, i]
        return
    js = jm if kind == WALL else je
    _prims_cells(nx, h[js], qx[js], qy[js], z[js], h_dry, ph, pe, pu, pv)
    if kind == WALL:
        for I in range(G, G + nx):
            pv[I] = -pv[I]


@njit(inline="always", cache=True)
def _x_faces(nx, ph, pe, pu, pv, g, theta, hW, hE, eW, eE, uW, uE, vW, vE,
             fxh, fxuL, fxuR, fxv):
    """x-face fluxes of one row from its primitives (face f between cells f - 1 and f): first the
    west/east face values of every cell, then the fluxes; each cell's centred x-source is folded
    into the flux its west face sends it (fxuR)."""
    for I in range(G - 1, G + nx + 1):
        s = _slope(ph[I - 1], ph[I], ph[I + 1], theta)
        hW[I] = ph[I] - 0.5 * s
        hE[I] = ph[I] + 0.5 * s
        s = _slope(pe[I - 1], pe[I], pe[I + 1], theta)
        eW[I] = pe[I] - 0.5 * s
        eE[I] = pe[I] + 0.5 * s
    for I in range(G - 1, G + nx + 1):
        s = _slope(pu[I - 1], pu[I], pu[I + 1], theta)
        uW[I] = pu[I] - 0.5 * s
        uE[I] = pu[I] + 0.5 * s
        s = _slope(pv[I - 1], pv[I], pv[I + 1], theta)
        vW[I] = pv[I] - 0.5 * s
        vE[I] = pv[I] + 0.5 * s
    for f in range(nx):
        I = G + f
        fh, fuL, fuR, ft = _face_flux(hE[I - 1], eE[I - 1], uE[I - 1], vE[I - 1],
                                      hW[I], eW[I], uW[I], vW[I], g)
        fxh[f] = fh
        fxuL[f] = fuL
        fxv[f] = ft
        # plus the centred source of cell f: z_W - z_E = (eW - hW) - (eE - hE)
        fxuR[f] = fuR + 0.5 * g * (hW[I] + hE[I]) * ((eW[I] - hW[I]) - (eE[I] - hE[I]))
    I = G + nx
    fh, fuL, fuR, ft = _face_flux(hE[I - 1], eE[I - 1], uE[I - 1], vE[I - 1],
                                  hW[I], eW[I], uW[I], vW[I], g)
    fxh[nx] = fh
    fxuL[nx] = fuL
    fxuR[nx] = fuR
    fxv[nx] = ft


@njit(inline="always", cache=True)
def _y_state(nx, pmh, pme, pmu, pmv, p0h, p0e, p0u, p0v, pph, ppe, ppu, ppv, g, theta,
             sh_, se_, sv_, su_, nh, ne, nv, nu, ns):
    """South- and north-face values (h, eta, v, u) of a row (primitives p0, pm below, pp above),
    and its centred y-source 0.5 g (h_S + h_N) (z_S - z_N), z_face = eta_face - h_face."""
    for i in range(nx):
        I = G + i
        s = _slope(pmh[I], p0h[I], pph[I], theta)
        hS = p0h[I] - 0.5 * s
        hN = p0h[I] + 0.5 * s
        s = _slope(pme[I], p0e[I], ppe[I], theta)
        eS = p0e[I] - 0.5 * s
        eN = p0e[I] + 0.5 * s
        sh_[i] = hS
        se_[i] = eS
        nh[i] = hN
        ne[i] = eN
        ns[i] = 0.5 * g * (hS + hN) * ((eS - hS) - (eN - hN))
    for i in range(nx):
        I = G + i
        s = _slope(pmv[I], p0v[I], ppv[I], theta)
        sv_[i] = p0v[I] - 0.5 * s
        nv[i] = p0v[I] + 0.5 * s
        s = _slope(pmu[I], p0u[I], ppu[I], theta)
        su_[i] = p0u[I] - 0.5 * s
        nu[i] = p0u[I] + 0.5 * s


@njit(inline="always", cache=True)
def _y_faces(nx, nh, ne, nv, nu, ns, sh_, se_, sv_, su_, g, fyh, fyvL, fyvR, fyu):
    """y-face fluxes between the north faces of the row below (with its centred y-source, owned
    by that cell and folded into fyvL) and the south faces of the row above."""
    for i in range(nx):
        fh, fvL, fvR, ft = _face_flux(nh[i], ne[i], nv[i], nu[i], sh_[i], se_[i], sv_[i], su_[i],
                                      g)
        fyh[i] = fh
        fyvL[i] = fvL - ns[i]
        fyvR[i] = fvR
        fyu[i] = ft


@njit(inline="always", cache=True)
def _drain_row(nx, ph, fxh, fys, fyn, dt, dx, dy, r):
    """Draining factors r = min(1, h / (dt * outflow)) of one row (Bollermann et al. 2013): scaling
    every face's mass flux by its donor cell's r keeps h >= 0 exactly whatever the local wave
    speeds at wet/dry fronts, and conserves mass (each face flux is shared by its two cells)."""
    r[0] = 1.0
    r[nx + 1] = 1.0
    for i in range(nx):
        out = dt * ((max(fxh[i + 1], 0.0) - min(fxh[i], 0.0)) / dx
                    + (max(fyn[i], 0.0) - min(fys[i], 0.0)) / dy)
        hh = ph[G + i]
        r[i + 1] = hh / out if out > hh else 1.0


@njit(inline="always", cache=True)
def _donor(f, r_left, r_right):
    """Draining factor of the cell a face flux f leaves from."""
    return r_left if f > 0.0 else r_right


@njit(inline="always", cache=True)
def _update_row(nx, J, h0, qx0, qy0, h, qx, qy, hout, qxout, qyout, a0, a1, rdx, rdy, rs, rc, rn,
                fxh, fxuL, fxuR, fxv, fyhS, fyvRS, fyuS, fyhN, fyvLN, fyuN):
    """a0 U0 + a1 (U + dt L(U)) of one row (padded rows of the states); mass and transverse-
    momentum fluxes scaled by the donor's draining factor."""
    for i in range(nx):
        I = i + G
        r0 = rc[i + 1]
        kE = _donor(fxh[i + 1], r0, rc[i + 2])
        kW = _donor(fxh[i], rc[i], r0)
        kN = _donor(fyhN[i], r0, rn[i + 1])
        kS = _donor(fyhS[i], rs[i + 1], r0)
        dh = (-rdx * (kE * fxh[i + 1] - kW * fxh[i])
              - rdy * (kN * fyhN[i] - kS * fyhS[i]))
        dqx = (-rdx * (fxuL[i + 1] - fxuR[i])
               - rdy * (kN * fyuN[i] - kS * fyuS[i]))
        dqy = (-rdx * (kE * fxv[i + 1] - kW * fxv[i])
               - rdy * (fyvLN[i] - fyvRS[i]))
        hn = a0 * h0[I] + a1 * (h[I] + dh)
        qxn = a0 * qx0[I] + a1 * (qx[I] + dqx)
        qyn = a0 * qy0[I] + a1 * (qy[I] + dqy)
        # only round-off can make hn <= 0: the draining factors keep h >= 0
        wet = hn > 0.0
        hout[I] = hn if wet else 0.0
        qxout[I] = qxn if wet else 0.0
        qyout[I] = qyn if wet else 0.0


@njit(parallel=True, cache=True)
def rotate(qx, qy, c, s):
    """q <- R q on the interior of the padded momenta, R = [[c, s], [-s, c]] (c = cos(f tau),
    s = sin(f tau)): the exact solution over tau of q_t = f (q_y, -q_x)."""
    ny = qx.shape[0] - 2 * G
    nx = qx.shape[1] - 2 * G
    for j in prange(G, G + ny):
        for I in range(G, G + nx):
            a = qx[j, I]
            b = qy[j, I]
            qx[j, I] = c * a + s * b
            qy[j, I] = c * b - s * a


@njit(inline="always", cache=True)
def _store_row(nx, j, h, qx, qy, z, dt, g, n2, h_dry, dx, dy, use_y, h_f, eta_f, u_f, v_f, rate,
               rot_c, rot_s):
    """Last stage, one row: Manning friction (if n2 > 0), the Coriolis half rotation (if
    rot_s != 0; friction scales q, so the two commute), the grid fields, the row's CFL rate."""
    if rot_s != 0.0:
        for I in range(G, G + nx):
            a = qx[I]
            b = qy[I]
            qx[I] = rot_c * a + rot_s * b
            qy[I] = rot_c * b - rot_s * a
    if n2 > 0.0:
        for I in range(G, G + nx):
            hh = h[I]
            if hh <= h_dry:
                qx[I] = 0.0
                qy[I] = 0.0
            else:
                speed = math.sqrt(qx[I] ** 2 + qy[I] ** 2) / hh
                cf = 1.0 + dt * g * n2 * speed / hh ** (4.0 / 3.0)
                qx[I] /= cf
                qy[I] /= cf
    k0 = j * nx
    for i in range(nx):
        I = i + G
        hh = h[I]
        uu = _velocity(hh, qx[I], h_dry)
        vv = _velocity(hh, qy[I], h_dry)
        h_f[k0 + i] = hh
        eta_f[k0 + i] = hh + z[I]
        u_f[k0 + i] = uu
        v_f[k0 + i] = vv
        cw = math.sqrt(g * hh)
        r = (abs(uu) + cw) / dx
        if use_y:
            r += (abs(vv) + cw) / dy
        rate[i] = r if hh > 0.0 else 0.0
    m = 0.0
    for i in range(nx):
        m = max(m, rate[i])
    return m


@njit(inline="always", cache=True)
def _prims(p, h, qx, qy, z, kinds, bh, bu, bv, h_dry, wk, c):
    w = _P + 4 * ((p + 4) % 4)
    _prims_row(p, h, qx, qy, z, kinds, bh, bu, bv, h_dry,
               wk[c, w], wk[c, w + 1], wk[c, w + 2], wk[c, w + 3])


@njit(inline="always", cache=True)
def _y_row_state(p, wk, c, g, theta):
    """South state (into _S) and north state (into NS slot p mod 2) of row p (rows p - 1 .. p + 1
    in the primitives ring)."""
    wm = _P + 4 * ((p + 3) % 4)
    w0 = _P + 4 * ((p + 4) % 4)
    wp = _P + 4 * ((p + 5) % 4)
    wn = _NS + 5 * ((p + 2) % 2)
    _y_state(wk.shape[2] - 2 * G, wk[c, wm], wk[c, wm + 1], wk[c, wm + 2], wk[c, wm + 3],
             wk[c, w0], wk[c, w0 + 1], wk[c, w0 + 2], wk[c, w0 + 3],
             wk[c, wp], wk[c, wp + 1], wk[c, wp + 2], wk[c, wp + 3], g, theta,
             wk[c, _S], wk[c, _S + 1], wk[c, _S + 2], wk[c, _S + 3],
             wk[c, wn], wk[c, wn + 1], wk[c, wn + 2], wk[c, wn + 3], wk[c, wn + 4])


@njit(inline="always", cache=True)
def _y_face_row(f, wk, c, g):
    """y-faces f (between rows f - 1 and f): NS slot of row f - 1 against _S of row f."""
    wn = _NS + 5 * ((f + 1) % 2)
    wy = _Y + 4 * (f % 3)
    _y_faces(wk.shape[2] - 2 * G, wk[c, wn], wk[c, wn + 1], wk[c, wn + 2], wk[c, wn + 3],
             wk[c, wn + 4], wk[c, _S], wk[c, _S + 1], wk[c, _S + 2], wk[c, _S + 3], g,
             wk[c, wy], wk[c, wy + 1], wk[c, wy + 2], wk[c, wy + 3])


@njit(inline="always", cache=True)
def _record_row(j, ny, nx, rec, w, fxh, fys, fyn, rs, rc, rn, fx_rec, fy_rec):
    """Row j's donor-scaled mass fluxes times w into the face records (``stage``'s ``rec``):
    its x-faces, the y-faces south of it and, on the last row, north of it.  Each row is owned
    by one chunk, so the writes are race-free."""
    if rec == 1:
        for f in range(nx + 1):
            fx_rec[j, f] = 0.0
        for i in range(nx):
            fy_rec[j, i] = 0.0
        if j == ny - 1:
            for i in range(nx):
                fy_rec[ny, i] = 0.0
    for f in range(nx + 1):
        fx = fxh[f]
        fx_rec[j, f] += w * (_donor(fx, rc[f], rc[f + 1]) * fx)
    for i in range(nx):
        fy = fys[i]
        fy_rec[j, i] += w * (_donor(fy, rs[i + 1], rc[i + 1]) * fy)
    if j == ny - 1:
        for i in range(nx):
            fy = fyn[i]
            fy_rec[ny, i] += w * (_donor(fy, rc[i + 1], rn[i + 1]) * fy)


@njit(parallel=True, cache=True)
def stage(h0, qx0, qy0, h, qx, qy, hout, qxout, qyout, z, kinds, bh, bu, bv, a0, a1, dt, dx, dy,
          g, theta, h_dry, final, n2, use_y, h_f, eta_f, u_f, v_f, rows, outx, out_s, out_n, wk,
          rot_c, rot_s, rec, rec_w, fx_rec, fy_rec):
    """One SSP-RK stage: out = a0 U0 + a1 (U + dt L(U)) on the interior (a0 = 0, a1 = 1: Euler;
    1/2, 1/2: Heun), all in one sweep over the rows.

    Each of the ``wk.shape[0]`` chunks of rows is swept from south to north by one thread: row k's
    primitives (ghosts filled on the fly from ``kinds``, ``bh, bu, bv``), its x-face fluxes, the
    y-face fluxes above it, its draining factors, then the update of row k - 1, whose faces and
    neighbours' draining factors are then all known.  Faces live in small ring buffers of
    ``wk[c]`` (``work_space``), so only the states go through memory.  A chunk recomputes the
    faces of the rows next to it, so chunks are independent and the loop is race-free (the state
    U read for the fluxes is never the one written; U0 is only read at the cell written).

    ``final``: also apply semi-implicit Manning friction q <- q / (1 + dt g n^2 |u| h^(-4/3))
    (n2 = n^2, if > 0) and write the grid fields h, eta = h + z, u, v (desingularised), and the
    CFL rate max((|u| + c)/dx + (|v| + c)/dy) of each row into ``rows`` (ny,); ``rot_c``,
    ``rot_s``: the Coriolis half rotation of the momenta applied before the fields (``rotate``).
    Returns (boundary outflow rate (m^3/s) of this stage, CFL rate or 0 if not ``final``);
    ``outx`` (ny,), ``out_s``, ``out_n`` (nx,) are work space that keep its summation order fixed.

    ``rec`` (0: off, 1: write, 2: add): the mass flux of every face as the update used it (the
    donor's draining factor applied), times ``rec_w``, into ``fx_rec`` (ny, nx + 1; face f of row j
    between cells f - 1 and f) and ``fy_rec`` (ny + 1, nx; face j of column i between rows j - 1
    and j): with rec_w = dt/2 for both Heun stages, write then add, they hold int F dt of the step
    per unit face length (m^2), what the nested grids' refluxing needs (``offshore.nesting``).
    """
    ny = h.shape[0] - 2 * G
    nx = h.shape[1] - 2 * G
    rdx = dt / dx
    rdy = dt / dy
    nch = wk.shape[0]
    for c in prange(nch):
        j0 = c * ny // nch
        j1 = (c + 1) * ny // nch
        for i in range(nx + 2):
            wk[c, _ONES, i] = 1.0
        k_lo = max(j0 - 1, 0)
        k_hi = min(j1, ny - 1)
        # primitives of rows k_lo - 2 .. k_lo + 1, north state of row k_lo - 1, y-faces k_lo
        for p in range(k_lo - 2, k_lo + 2):
            _prims(p, h, qx, qy, z, kinds, bh, bu, bv, h_dry, wk, c)
        _y_row_state(k_lo - 1, wk, c, g, theta)
        if k_lo == 0:
            # the cell below face 0 is a ghost: no source
            wn = _NS + 5 * ((k_lo + 1) % 2) + 4
            for i in range(nx):
                wk[c, wn, i] = 0.0
        _y_row_state(k_lo, wk, c, g, theta)
        _y_face_row(k_lo, wk, c, g)
        for k in range(k_lo, k_hi + 2):
            if k <= k_hi:
                # primitives of row k + 2, y-faces k + 1, x-faces and draining factors of row k
                _prims(k + 2, h, qx, qy, z, kinds, bh, bu, bv, h_dry, wk, c)
                _y_row_state(k + 1, wk, c, g, theta)
                _y_face_row(k + 1, wk, c, g)
                w0 = _P + 4 * (k % 4)
                wx = _X + 4 * (k % 2)
                _x_faces(nx, wk[c, w0], wk[c, w0 + 1], wk[c, w0 + 2], wk[c, w0 + 3], g, theta,
                         wk[c, _XR], wk[c, _XR + 1], wk[c, _XR + 2], wk[c, _XR + 3],
                         wk[c, _XR + 4], wk[c, _XR + 5], wk[c, _XR + 6], wk[c, _XR + 7],
                         wk[c, wx], wk[c, wx + 1], wk[c, wx + 2], wk[c, wx + 3])
                _drain_row(nx, wk[c, w0], wk[c, wx], wk[c, _Y + 4 * (k % 3)],
                           wk[c, _Y + 4 * ((k + 1) % 3)], dt, dx, dy, wk[c, _R + k % 3])
            j = k - 1
            if j < j0 or j >= j1:
                continue
            # update of row j: its x-faces, y-faces j and j + 1, draining factors j - 1 .. j + 1
            wx = _X + 4 * (j % 2)
            ws = _Y + 4 * (j % 3)
            wn = _Y + 4 * ((j + 1) % 3)
            fxh = wk[c, wx]
            rs = wk[c, _ONES] if j == 0 else wk[c, _R + (j - 1) % 3]
            rc = wk[c, _R + j % 3]
            rn = wk[c, _ONES] if j == ny - 1 else wk[c, _R + (j + 1) % 3]
            J = j + G
            _update_row(nx, J, h0[J], qx0[J], qy0[J], h[J], qx[J], qy[J], hout[J], qxout[J],
                        qyout[J], a0, a1, rdx, rdy, rs, rc, rn, fxh, wk[c, wx + 1],
                        wk[c, wx + 2], wk[c, wx + 3], wk[c, ws], wk[c, ws + 2], wk[c, ws + 3],
                        wk[c, wn], wk[c, wn + 1], wk[c, wn + 3])
            if rec != 0:
                _record_row(j, ny, nx, rec, rec_w, fxh, wk[c, ws], wk[c, wn], rs, rc, rn,
                            fx_rec, fy_rec)
            if final:
                rows[j] = _store_row(nx, j, hout[J], qxout[J], qyout[J], z[J], dt, g, n2, h_dry,
                                     dx, dy, use_y, h_f, eta_f, u_f, v_f, wk[c, _RATE],
                                     rot_c, rot_s)
            # boundary outflow of the row's faces on the domain's edges
            outx[j] = (_donor(fxh[nx], rc[nx], 1.0) * fxh[nx]
                       - _donor(fxh[0], 1.0, rc[1]) * fxh[0]) * dy
            if j == 0:
                fys = wk[c, ws]
                for i in range(nx):
                    out_s[i] = _donor(fys[i], 1.0, rc[i + 1]) * fys[i]
            if j == ny - 1:
                fyn = wk[c, wn]
                for i in range(nx):
                    out_n[i] = _donor(fyn[i], rc[i + 1], 1.0) * fyn[i]
    out = 0.0
    for j in range(ny):
        out += outx[j]
    for i in range(nx):
        out += (out_n[i] - out_s[i]) * dx
    return out, (rows.max() if final else 0.0)


@njit(parallel=True, cache=True)
def max_rate(h, u, v, g, dx, dy, use_y):
    """max over cells of (|u| + c)/dx + (|v| + c)/dy (the y term only if use_y), c = sqrt(g h)."""
    ny = h.shape[0] - 2 * G
    nx = h.shape[1] - 2 * G
    rows = np.zeros(ny)
    for j in prange(ny):
        m = 0.0
        for i in range(nx):
            hh = h[j + G, i + G]
            if hh <= 0.0:
                continue
            c = math.sqrt(g * hh)
            r = (abs(u[j + G, i + G]) + c) / dx
            if use_y:
                r += (abs(v[j + G, i + G]) + c) / dy
            m = max(m, r)
        rows[j] = m
    return rows.max()


@njit(parallel=True, cache=True)
def load(h_f, u_f, v_f, h, qx, qy):
    """Grid fields (flat, row-major ny x nx) -> padded conserved state."""
    ny = h.shape[0] - 2 * G
    nx = h.shape[1] - 2 * G
    for j in prange(ny):
        for i in range(nx):
            k = j * nx + i
            hh = max(h_f[k], 0.0)
            h[j + G, i + G] = hh
            qx[j + G, i + G] = hh * u_f[k]
            qy[j + G, i + G] = hh * v_f[k]


@njit(parallel=True, cache=True)
def store(h, qx, qy, z_f, h_dry, g, dx, dy, use_y, rows, h_f, eta_f, u_f, v_f):
    """Padded conserved state -> grid fields h, eta = h + z, u, v (desingularised).

    Returns the CFL rate max((|u| + c)/dx + (|v| + c)/dy) of the stored state (``max_rate``), so
    the next ``calc_time_step`` costs nothing; ``rows`` (ny,) is work space.  (After a step the
    last ``stage`` has done this already.)
    """
    ny = h.shape[0] - 2 * G
    nx = h.shape[1] - 2 * G
    for j in prange(ny):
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
            if hh > 0.0:
                c = math.sqrt(g * hh)
                r = (abs(uu) + c) / dx
                if use_y:
                    r += (abs(vv) + c) / dy
                m = max(m, r)
        rows[j] = m
    return rows.max()
