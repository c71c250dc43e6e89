r"""Where the terms of the shallow-water equations matter: the criteria behind the switches.

A tsunami of amplitude a0 leaves a source of length scale 2 pi / k0 at still depth h0.  Shoaling
without reflection keeps its energy flux E c ~ a^2 sqrt(h) and its frequency w = k0 sqrt(g h0),
so at depth h (Green's law)

    a(h) = a0 (h0 / h)^(1/4),     u(h) = a c / h,     c = sqrt(g h),     k(h) = w / c.

Each term is measured against the wave's inertia M_t ~ w M (equal, in a progressive long wave,
to the pressure gradient g h eta_x ~ g h k a):

- advection and the depth change in the fluxes: (u . grad) M / M_t ~ u / c = a / h, so

      a(h) / h > eps_nl   <=>   h < h_nl = (a0 h0^(1/4) / eps_nl)^(4/5);

- Manning friction g n^2 |u| M / h^(7/3) against w M:

      g n^2 a(h) c / (w h^(7/3)) = g n^2 a0 / (k0 h0^(1/4)) h^(-25/12) > eps_f
      <=>   h < h_f = (g n^2 a0 / (eps_f k0 h0^(1/4)))^(12/25)

  (with k(h) from the conserved frequency, not k0 at every depth: the wave shortens as it
  shoals, which brings friction in later than k0 alone would say);

- rotation, f-plane, f = 2 Omega sin(latitude): it turns a flow in 1 / f and confines it within
  the Rossby radius R = sqrt(g H) / |f|; over a domain of size L it matters when L / R > eps_c.

- frequency dispersion: Airy's phase speed c(k) = sqrt(g tanh(kH) / k) against the long-wave
  sqrt(g H): it matters when 1 - sqrt(tanh(kH) / kH) > eps_d at the source's k0 and the deepest
  H (the linear Boussinesq term of ``offshore.dispersion`` then runs).

eps = 0.01 for the first two (a 1 % term), 0.1 for rotation (the planner's long-standing rule),
0.02 for dispersion (a 2 % phase speed error: 2 % of the travel time to the coast).
"""

from __future__ import annotations

import math

G = 9.81
OMEGA = 7.2921e-5          # rad/s, Earth's rotation (one turn per sidereal day)
EPS_NONLINEAR = 0.01
EPS_FRICTION = 0.01
EPS_CORIOLIS = 0.1
EPS_DISPERSION = 0.02

__all__ = ["coriolis_parameter", "rossby_radius", "green_amplitude", "nonlinear_depth",
           "friction_depth", "EPS_NONLINEAR", "EPS_FRICTION", "EPS_CORIOLIS", "EPS_DISPERSION", "OMEGA"]


def coriolis_parameter(latitude: float) -> float:
    """f = 2 Omega sin(latitude) (s^-1), latitude in degrees (negative south)."""
    return 2.0 * OMEGA * math.sin(math.radians(latitude))


def rossby_radius(depth: float, f: float, g: float = G) -> float:
    """R = sqrt(g H) / |f| (m); infinite on the equator (f = 0)."""
    return math.inf if f == 0.0 else math.sqrt(g * max(depth, 0.0)) / abs(f)


def green_amplitude(a0: float, h0: float, h: float) -> float:
    """a(h) = a0 (h0 / h)^(1/4) (Green's law)."""
    return a0 * (h0 / h) ** 0.25


def nonlinear_depth(a0: float, h0: float, eps: float = EPS_NONLINEAR) -> float:
    """h_nl = (a0 h0^(1/4) / eps)^(4/5): a(h)/h > eps shallower than it (h_nl >= h0 when
    a0/h0 > eps already at the source); inf (nonlinear everywhere) when a0 or h0 is unknown."""
    if not (math.isfinite(a0) and math.isfinite(h0)) or h0 <= 0:
        return math.inf
    return (abs(a0) * h0 ** 0.25 / eps) ** 0.8


def friction_depth(a0: float, h0: float, k0: float, manning_n: float, g: float = G,
                   eps: float = EPS_FRICTION) -> float:
    """h_f = (g n^2 a0 / (eps k0 h0^(1/4)))^(12/25): friction above eps of the inertia shallower
    than it; 0 without friction (n = 0), inf when a0, h0 or k0 are unknown (friction
    everywhere, as without regions)."""
    if manning_n <= 0.0:
        return 0.0
    if not (math.isfinite(a0) and math.isfinite(h0) and math.isfinite(k0)) or h0 <= 0 or k0 <= 0:
        return math.inf
    return (g * manning_n ** 2 * abs(a0) / (eps * k0 * h0 ** 0.25)) ** (12.0 / 25.0)


def dispersion_matters(depth, wavelength, tol=EPS_DISPERSION):
    """Whether the phase speed of a wave of this length at this depth departs from the long-wave
    sqrt(g d) by tol or more: phase_error = 1 - sqrt(tanh(k d)/(k d)), k = 2 pi/wavelength
    (Airy's c/c0; the planner's criterion, ``offshore.effects``).  Returns
    (phase_error >= tol, phase_error)."""
    if not (depth > 0.0 and wavelength > 0.0):
        raise ValueError(f"depth = {depth!r}, wavelength = {wavelength!r}: both must be > 0")
    kd = 2.0 * math.pi * depth / wavelength
    err = 1.0 - math.sqrt(math.tanh(kd) / kd)
    return err >= tol, err
