"""Okada (1985) surface deformation of a rectangular dislocation in an elastic half-space.

Okada, Y. (1985) Surface deformation due to shear and tensile faults in a half-space,
BSSA 75(4), 1135-1154.  Equation numbers below are the paper's.

Okada's frame (used by :func:`okada85`): x along strike, y horizontal and to the left
of strike, z up.  The fault's reference point is the corner of its deep (lower) edge at
x = y = 0, depth d.  The fault spans 0 <= xi' <= L along strike and 0 <= eta' <= W up
dip, so it dips towards -y; dip delta is measured from the horizontal.

With p = y cos(delta) + d sin(delta), q = y sin(delta) - d cos(delta)       (30)
every quantity is f(xi, eta) evaluated in Chinnery's notation                  (24)

    f(xi, eta)|| = f(x, p) - f(x, p - W) - f(x - L, p) + f(x - L, p - W)

with, for each corner, y~ = eta cos(delta) + q sin(delta),
d~ = eta sin(delta) - q cos(delta), R^2 = xi^2 + eta^2 + q^2, X^2 = xi^2 + q^2 and
the elastic constant mu/(lambda + mu) = 1 - 2 nu.  Displacements are (25)-(29),
strains (31)-(36), tilts (37)-(41).  The sign in front of each component is
-U1/(2 pi) (strike slip), -U2/(2 pi) (dip slip) and +U3/(2 pi) (tensile) for both the
displacements and their derivatives, the terms inside carrying the rest.

Singular terms (Okada 1985, p. 1148) are handled as the paper says:
 (i)   q = 0: tan^-1(xi eta / (q R)) is set to 0;
 (ii)  xi = 0: I5 is set to 0;
 (iii) R + eta = 0 (sin(delta) < 0 and xi = q = 0): every term with R + eta in a
       denominator is set to 0 and ln(R + eta) is replaced by -ln(R - eta); the same is
       done for R + xi.
cos(delta) = 0 (vertical faults) uses the limits (29), (35) and (41); a dip within
1e-5 rad of +-90 deg is snapped to it (round-off of the general formulas grows like
eps / cos(delta)^2 there), which also makes q exactly y sin(delta).

:func:`fault_displacement` maps GeoClaw "top center" subfaults in the grid frame
(x east, y north) onto this frame and sums them.
"""
from __future__ import annotations

from collections.abc import Iterable, Mapping

import numpy as np
from numba import njit, prange

__all__ = ["okada85", "fault_displacement", "COMPONENTS"]

COMPONENTS = ("ux", "uy", "uz", "dux_dx", "dux_dy", "duy_dx", "duy_dy", "duz_dx", "duz_dy")

# Relative size below which R + eta (or R + xi) is taken as the singular zero of (iii).
_SING_REL = 1e-12


def _trig(dip_deg: float) -> tuple[float, float]:
    dip = np.deg2rad(dip_deg)
    sd, cd = np.sin(dip), np.cos(dip)
    # The general formulas (28), (34), (40) hold terms of size 1/cos(delta) that cancel:
    # their round-off grows like eps / cos(delta)^2, while using the vertical limits
    # instead errs by O(cos(delta)).  Both are ~1e-5 at |cos(delta)| = eps^(1/3) ~ 6e-6,
    # so dips within 1e-5 rad of +-90 deg use the limits.
    if abs(cd) < 1e-5:
        return float(np.sign(sd)), 0.0
    return float(sd), float(cd)


def _corner(xi, eta, q, sd, cd, a, U1, U2, U3, derivatives=True):
    """The nine bracketed terms of (25)-(27), (31)-(33), (37)-(39) at one corner (xi, eta).

    Returns a list of the nine components already multiplied by their -U/(2 pi) factors
    (only the first three, displacements, when ``derivatives`` is false).
    """
    yt = eta * cd + q * sd
    dt = eta * sd - q * cd
    R2 = xi * xi + eta * eta + q * q
    R = np.sqrt(R2)
    R3 = R2 * R
    X = np.sqrt(xi * xi + q * q)

    sing_eta = (R + eta) <= _SING_REL * R
    sing_xi = (R + xi) <= _SING_REL * R
    Reta = np.where(sing_eta, 1.0, R + eta)
    Rxi = np.where(sing_xi, 1.0, R + xi)
    inv_Reta = np.where(sing_eta, 0.0, 1.0 / Reta)          # 1/(R + eta)
    inv_Rxi = np.where(sing_xi, 0.0, 1.0 / Rxi)             # 1/(R + xi)
    ln_Reta = np.where(sing_eta, -np.log(np.where(sing_eta, R - eta, 1.0)), np.log(Reta))
    if derivatives:
        A_eta = np.where(sing_eta, 0.0, (2 * R + eta) / (R3 * Reta * Reta))   # (36)
        A_xi = np.where(sing_xi, 0.0, (2 * R + xi) / (R3 * Rxi * Rxi))

    q_zero = q == 0.0
    theta = np.where(q_zero, 0.0, np.arctan(xi * eta / np.where(q_zero, 1.0, q * R)))

    Rd = R + dt
    if cd != 0.0:                                            # (28), (34), (40)
        xi_zero = xi == 0.0
        I4 = a / cd * (np.log(Rd) - sd * ln_Reta)
        I5 = np.where(
            xi_zero, 0.0,
            a * 2.0 / cd * np.arctan((eta * (X + q * cd) + X * (R + X) * sd)
                                     / np.where(xi_zero, 1.0, xi * (R + X) * cd)))
        I3 = a * (yt / (cd * Rd) - ln_Reta) + sd / cd * I4
        I1 = a * (-xi / (cd * Rd)) - sd / cd * I5
    else:                                                    # (29), (35), (41)
        I1 = -0.5 * a * xi * q / (Rd * Rd)
        I3 = 0.5 * a * (eta / Rd + yt * q / (Rd * Rd) - ln_Reta)
        I4 = -a * q / Rd
        I5 = -a * xi * sd / Rd
    I2 = -a * ln_Reta - I3
    if derivatives:
        if cd != 0.0:                                        # (34), (40)
            K1 = a * xi / cd * (1.0 / (R * Rd) - sd * inv_Reta / R)
            K3 = a / cd * (q * inv_Reta / R - yt / (R * Rd))
            J1 = a / cd * (xi * xi / (R * Rd * Rd) - 1.0 / Rd) - sd / cd * K3
            J2 = a / cd * xi * yt / (R * Rd * Rd) - sd / cd * K1
        else:                                                # (35), (41)
            K1 = a * xi * q / (R * Rd * Rd)
            K3 = a * sd / Rd * (xi * xi / (R * Rd) - 1.0)
            J1 = 0.5 * a * q / (Rd * Rd) * (2 * xi * xi / (R * Rd) - 1.0)
            J2 = 0.5 * a * xi * sd / (Rd * Rd) * (2 * q * q / (R * Rd) - 1.0)
        K2 = a * (-sd / R + q * cd * inv_Reta / R) - K3
        J3 = -a * xi * inv_Reta / R - J2
        J4 = a * (-cd / R - q * sd * inv_Reta / R) - J1

    out = [0.0] * (9 if derivatives else 3)
    s2, sc = sd * sd, sd * cd
    if U1:
        f = -U1 / (2 * np.pi)
        # eta^2 + q^2 = 0 only on the line of the fault's edge itself (eta = q = 0),
        # where the solution is singular anyway; keep it finite there
        if derivatives:
            eq2 = eta * eta + q * q
            t_xy = np.where(eq2 == 0.0, 0.0, xi ** 3 * dt / (R3 * np.where(eq2 == 0.0, 1.0, eq2)))
        ss = (
            xi * q * inv_Reta / R + theta + I1 * sd,                                   # (25)
            yt * q * inv_Reta / R + q * cd * inv_Reta + I2 * sd,
            dt * q * inv_Reta / R + q * sd * inv_Reta + I4 * sd,
        )
        if derivatives:
            ss += (
                -(xi * xi * q * A_eta - J1 * sd),                                          # (31)
                -(t_xy - (xi ** 3 * A_eta + J2) * sd),
                -(xi * q / R3 * cd + (xi * q * q * A_eta - J2) * sd),
                -(yt * q / R3 * cd + (q ** 3 * A_eta * sd - 2 * q * sd * inv_Reta / R
                                      - (xi * xi + eta * eta) / R3 * cd - J4) * sd),
                -(-xi * q * q * A_eta * cd + (xi * q / R3 - K1) * sd),                     # (37)
                -(dt * q / R3 * cd + (xi * xi * q * A_eta * cd - sd / R + yt * q / R3 - K2) * sd),
            )
        out = [o + f * t for o, t in zip(out, ss)]
    if U2:
        f = -U2 / (2 * np.pi)
        ds = (
            q / R - I3 * sc,                                                           # (26)
            yt * q * inv_Rxi / R + cd * theta - I1 * sc,
            dt * q * inv_Rxi / R + sd * theta - I5 * sc,
        )
        if derivatives:
            ds += (
                -(xi * q / R3 + J3 * sc),                                                  # (32)
                -(yt * q / R3 - sd / R + J1 * sc),
                -(yt * q / R3 + q * cd * inv_Reta / R + J1 * sc),
                -(yt * yt * q * A_xi - (2 * yt * inv_Rxi / R + xi * cd * inv_Reta / R) * sd
                  + J2 * sc),
                -(dt * q / R3 + q * sd * inv_Reta / R + K3 * sc),                          # (38)
                -(yt * dt * q * A_xi - (2 * dt * inv_Rxi / R + xi * sd * inv_Reta / R) * sd
                  + K1 * sc),
            )
        out = [o + f * t for o, t in zip(out, ds)]
    if U3:
        f = U3 / (2 * np.pi)
        tf = (
            q * q * inv_Reta / R - I3 * s2,                                            # (27)
            -dt * q * inv_Rxi / R - sd * (xi * q * inv_Reta / R - theta) - I1 * s2,
            yt * q * inv_Rxi / R + cd * (xi * q * inv_Reta / R - theta) - I5 * s2,
        )
        if derivatives:
            tf += (
                -(xi * q * q * A_eta + J3 * s2),                                           # (33)
                -(-dt * q / R3 - xi * xi * q * A_eta * sd + J1 * s2),
                -(q * q / R3 * cd + q ** 3 * A_eta * sd + J1 * s2),
                -((yt * cd - dt * sd) * q * q * A_xi - q * 2 * sd * cd * inv_Rxi / R
                  - (xi * q * q * A_eta - J2) * s2),
                -(q * q / R3 * sd - q ** 3 * A_eta * cd + K3 * s2),                         # (39)
                -((yt * sd + dt * cd) * q * q * A_xi + xi * q * q * A_eta * sd * cd
                  - (2 * q * inv_Rxi / R - K1) * s2),
            )
        out = [o + f * t for o, t in zip(out, tf)]
    return out


def okada85(x, y, d, dip, L, W, U1, U2, U3, nu=0.25, derivatives=True) -> dict:
    """Surface displacements and their horizontal derivatives, Okada (1985), Okada's frame.

    Parameters
    ----------
    x, y : array_like
        Observation points at the free surface (x along strike, y left of strike), m.
    d : float
        Depth of the fault's reference point (its deep edge), m, > 0.
    dip : float
        Dip delta in degrees, -90 <= dip <= 90 (cos(delta) = 0 handled).
    L, W : float
        Length along strike and width up dip, m, > 0.
    U1, U2, U3 : float
        Strike-slip, dip-slip and tensile dislocation, m.
    nu : float
        Poisson ratio, 0 < nu < 0.5 (mu/(lambda + mu) = 1 - 2 nu).
    derivatives : bool
        Also compute the six derivatives (about 2.5 times the work of ux, uy, uz alone).

    Returns
    -------
    dict with arrays ux, uy, uz, dux_dx, dux_dy, duy_dx, duy_dy, duz_dx, duz_dy
    (shape of the broadcast x, y); only ux, uy, uz without ``derivatives``.
    """
    for name, val in (("d", d), ("L", L), ("W", W)):
        if not np.isfinite(val) or val <= 0:
            raise ValueError(f"okada85: {name} = {val!r}; must be a finite number > 0 (m)")
    if not np.isfinite(dip) or abs(dip) > 90:
        raise ValueError(f"okada85: dip = {dip!r}; must be in [-90, 90] degrees")
    if not (0.0 < nu < 0.5):
        raise ValueError(f"okada85: nu = {nu!r}; Poisson ratio must be in (0, 0.5)")
    sd, cd = _trig(dip)
    if d - W * sd < -1e-9 * max(d, W):
        raise ValueError(f"okada85: the fault's top edge is above the surface "
                         f"(d - W sin(dip) = {d - W * sd:g} m); need d >= W sin(dip)")
    x, y = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
    a = 1.0 - 2.0 * nu
    p = y * cd + d * sd
    q = y * sd - d * cd
    names = COMPONENTS if derivatives else COMPONENTS[:3]
    res = [np.zeros(x.shape) for _ in names]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        for xi, eta, sign in ((x, p, 1.0), (x, p - W, -1.0), (x - L, p, -1.0), (x - L, p - W, 1.0)):
            terms = _corner(xi, eta, q, sd, cd, a, U1, U2, U3, derivatives)
            for r, t in zip(res, terms):
                r += sign * t
    return dict(zip(names, res))


_FAULT_KEYS = ("x", "y", "depth", "length", "width", "strike", "dip", "rake", "slip")


def _check_fault(i: int, f: Mapping) -> dict:
    if not isinstance(f, Mapping):
        raise ValueError(f"faults[{i}] = {f!r}; must be a mapping with keys {', '.join(_FAULT_KEYS)}")
    missing = [k for k in _FAULT_KEYS if k not in f]
    if missing:
        raise ValueError(f"faults[{i}]: missing key(s) {', '.join(missing)}; "
                         f"a fault needs {', '.join(_FAULT_KEYS)}")
    extra = [k for k in f if k not in _FAULT_KEYS]
    if extra:
        raise ValueError(f"faults[{i}]: unknown key(s) {', '.join(map(str, extra))}; "
                         f"allowed: {', '.join(_FAULT_KEYS)}")
    out = {}
    for k in _FAULT_KEYS:
        try:
            v = float(f[k])
        except (TypeError, ValueError):
            raise ValueError(f"faults[{i}].{k} = {f[k]!r}; must be a number") from None
        if not np.isfinite(v):
            raise ValueError(f"faults[{i}].{k} = {v!r}; must be finite")
        out[k] = v
    for k in ("length", "width"):
        if out[k] <= 0:
            raise ValueError(f"faults[{i}].{k} = {out[k]!r}; must be > 0 (m)")
    if out["depth"] < 0:
        raise ValueError(f"faults[{i}].depth = {out['depth']!r}; must be >= 0 (m, positive down)")
    if not (0.0 <= out["dip"] <= 90.0):
        raise ValueError(f"faults[{i}].dip = {out['dip']!r}; must be in [0, 90] degrees")
    return out


@njit(cache=True)
def _corner_disp(xi, eta, q, sd, cd, a, U1, U2):
    """Scalar (25)-(26) with (28)-(29) at one corner: Okada-frame (ux, uy, uz), times -U/(2 pi).

    The same terms and singular cases as the array code in ``_corner`` (which the tests
    hold to Okada's check list); this is its compiled fast path without derivatives.
    """
    yt = eta * cd + q * sd
    dt = eta * sd - q * cd
    R = np.sqrt(xi * xi + eta * eta + q * q)
    X = np.sqrt(xi * xi + q * q)
    if R + eta <= _SING_REL * R:
        inv_Reta = 0.0
        ln_Reta = -np.log(R - eta)
    else:
        inv_Reta = 1.0 / (R + eta)
        ln_Reta = np.log(R + eta)
    inv_Rxi = 0.0 if R + xi <= _SING_REL * R else 1.0 / (R + xi)
    theta = 0.0 if q == 0.0 else np.arctan(xi * eta / (q * R))
    Rd = R + dt
    if cd != 0.0:
        I4 = a / cd * (np.log(Rd) - sd * ln_Reta)
        if xi == 0.0:
            I5 = 0.0
        else:
            I5 = a * 2.0 / cd * np.arctan((eta * (X + q * cd) + X * (R + X) * sd)
                                          / (xi * (R + X) * cd))
        I3 = a * (yt / (cd * Rd) - ln_Reta) + sd / cd * I4
        I1 = a * (-xi / (cd * Rd)) - sd / cd * I5
    else:
        I1 = -0.5 * a * xi * q / (Rd * Rd)
        I3 = 0.5 * a * (eta / Rd + yt * q / (Rd * Rd) - ln_Reta)
        I4 = -a * q / Rd
        I5 = -a * xi * sd / Rd
    I2 = -a * ln_Reta - I3
    f1 = -U1 / (2.0 * np.pi)
    f2 = -U2 / (2.0 * np.pi)
    sc = sd * cd
    ux = (f1 * (xi * q * inv_Reta / R + theta + I1 * sd)
          + f2 * (q / R - I3 * sc))
    uy = (f1 * (yt * q * inv_Reta / R + q * cd * inv_Reta + I2 * sd)
          + f2 * (yt * q * inv_Rxi / R + cd * theta - I1 * sc))
    uz = (f1 * (dt * q * inv_Reta / R + q * sd * inv_Reta + I4 * sd)
          + f2 * (dt * q * inv_Rxi / R + sd * theta - I5 * sc))
    return ux, uy, uz


@njit(parallel=True, cache=True)
def _sum_faults(X, Y, P, a, ux, uy, uz):
    """Gather over subfaults for each point (race free).  P rows:
    x0, y0, s_e, s_n, n_e, n_n, d, sin(dip), cos(dip), L, W, U1, U2 (see fault_displacement)."""
    for i in prange(X.size):
        ae = 0.0
        an = 0.0
        az = 0.0
        for f in range(P.shape[0]):
            rx = X[i] - P[f, 0]
            ry = Y[i] - P[f, 1]
            xo = rx * P[f, 2] + ry * P[f, 3]
            yo = rx * P[f, 4] + ry * P[f, 5]
            d, sd, cd, L, W = P[f, 6], P[f, 7], P[f, 8], P[f, 9], P[f, 10]
            p = yo * cd + d * sd
            q = yo * sd - d * cd
            u1, v1, w1 = _corner_disp(xo, p, q, sd, cd, a, P[f, 11], P[f, 12])
            u2, v2, w2 = _corner_disp(xo, p - W, q, sd, cd, a, P[f, 11], P[f, 12])
            u3, v3, w3 = _corner_disp(xo - L, p, q, sd, cd, a, P[f, 11], P[f, 12])
            u4, v4, w4 = _corner_disp(xo - L, p - W, q, sd, cd, a, P[f, 11], P[f, 12])
            uo = u1 - u2 - u3 + u4
            vo = v1 - v2 - v3 + v4
            ae += uo * P[f, 2] + vo * P[f, 4]
            an += uo * P[f, 3] + vo * P[f, 5]
            az += w1 - w2 - w3 + w4
        ux[i] = ae
        uy[i] = an
        uz[i] = az


def _fault_rows(faults):
    rows = []
    for i, f in enumerate(faults):
        f = _check_fault(i, f)
        phi = np.deg2rad(f["strike"])
        sd, cd = _trig(f["dip"])
        s = (np.sin(phi), np.cos(phi))
        n = (-np.cos(phi), np.sin(phi))
        L, W = f["length"], f["width"]
        rake = np.deg2rad(f["rake"])
        rows.append([f["x"] - 0.5 * L * s[0] - W * cd * n[0],
                     f["y"] - 0.5 * L * s[1] - W * cd * n[1],
                     s[0], s[1], n[0], n[1], f["depth"] + W * sd, sd, cd, L, W,
                     f["slip"] * np.cos(rake), f["slip"] * np.sin(rake), f["dip"]])
    return np.array(rows, dtype=float)


def fault_displacement(X, Y, faults: Iterable[Mapping], poisson: float = 0.25,
                       method: str = "numba"):
    """Surface displacement (ux east, uy north, uz up) of a sum of rectangular subfaults.

    Each subfault follows GeoClaw's "top center" convention (DESIGN.md section 3):
    (x, y) is the surface projection of the midpoint of the top (up-dip) edge, depth is
    that edge's depth (positive down), strike phi is clockwise from north, the fault dips
    to the right of strike, rake lambda and dip delta in degrees, slip in m.

    Mapping onto Okada's frame: with the strike unit vector s = (sin phi, cos phi) and
    n = (-cos phi, sin phi) (to the left of strike), Okada's origin (deep-edge corner at
    the start of the fault) is  P0 = P_top - (L/2) s - W cos(delta) n  at depth
    d = depth + W sin(delta); x_ok = (P - P0).s, y_ok = (P - P0).n;
    U1 = slip cos(lambda), U2 = slip sin(lambda); u_east = ux_ok s_e + uy_ok n_e, etc.

    ``method``: "numba" (compiled, parallel over points) or "numpy" (the array code of
    :func:`okada85`, the reference it is tested against).
    """
    X = np.asarray(X, dtype=float)
    Y = np.asarray(Y, dtype=float)
    X, Y = np.broadcast_arrays(X, Y)
    if not (0.0 < poisson < 0.5):
        raise ValueError(f"poisson = {poisson!r}; Poisson ratio must be in (0, 0.5)")
    if method not in ("numba", "numpy"):
        raise ValueError(f"method = {method!r}; allowed: numba, numpy")
    faults = list(faults)
    if not faults:
        raise ValueError("faults = []; need at least one subfault")
    P = _fault_rows(faults)
    a = 1.0 - 2.0 * poisson
    if method == "numba":
        out = [np.empty(X.size) for _ in range(3)]
        _sum_faults(np.ascontiguousarray(X).reshape(-1), np.ascontiguousarray(Y).reshape(-1),
                    np.ascontiguousarray(P[:, :13]), a, *out)
        return tuple(o.reshape(X.shape) for o in out)
    ux = np.zeros(X.shape)
    uy = np.zeros(X.shape)
    uz = np.zeros(X.shape)
    for row in P:
        x0, y0, se, sn, ne, nn, d, _, _, L, W, U1, U2, dip = row
        rx, ry = X - x0, Y - y0
        r = okada85(rx * se + ry * sn, rx * ne + ry * nn, d, dip, L, W, U1, U2, 0.0,
                    nu=poisson, derivatives=False)
        ux += r["ux"] * se + r["uy"] * ne
        uy += r["ux"] * sn + r["uy"] * nn
        uz += r["uz"]
    return ux, uy, uz
