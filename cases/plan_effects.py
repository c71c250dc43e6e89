"""Which physical effects the offshore run needs, and why: the source's figures (amplitude a0,
its still depth h0, length scale), the terms the solver runs where (``offshore_terms``) and the
planner's decision on each effect with the criterion that decided it (``offshore_effects``).

The criteria themselves live with the solver (``offshore.effects``); this module applies them to
a scene.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from . import costs
from .scene import Scene

G = 9.81


@dataclass(frozen=True)
class Effect:
    """One physical effect's decision: ``on``, the ``reason`` (the scene's setting and what it
    gave), the ``criterion`` that decided it, and the figures behind it (None where an effect
    has no such figure). summary.json's ``effects`` entries are its ``as_dict()``."""
    on: bool
    reason: str
    criterion: str | None = None
    threshold_depth_m: float | None = None
    fraction_cells: float | None = None
    leapfrog_fraction_cells: float | None = None
    coriolis_f: float | None = None
    latitude: float | None = None
    rossby_radius_m: float | None = None
    domain_over_rossby: float | None = None
    estimated_saving_s: float | None = None
    estimated_cost_s: float | None = None

    def as_dict(self) -> dict:
        return {k: v for k, v in asdict(self).items() if v is not None}


# the figures `sojo plan` prints under an effect
EFFECT_FIGURES = ("threshold_depth_m", "fraction_cells", "leapfrog_fraction_cells",
                  "rossby_radius_m", "domain_over_rossby", "coriolis_f", "estimated_saving_s",
                  "estimated_cost_s")


def max_depth(scene: Scene) -> float:
    b = scene.offshore.bathymetry
    if b.kind == "file":
        import xarray as xr
        with xr.open_dataset(b["file"]) as ds:
            return max(float(-ds[b["variable"]].min()), 0.0)
    src = scene.offshore.source
    if src.kind == "dam_break":
        return max(src["h_left"], src["h_right"], b.get("depth") or b.get("h0") or 0.0)
    return float(b.get("depth") or b.get("h0") or 1.0)


def source_amplitude(scene: Scene) -> float:
    s = scene.offshore.source
    if s.kind == "solitary":
        return s["height"]
    if s.kind == "gaussian":
        return abs(s["amplitude"])
    if s.kind == "dam_break":
        return abs(s["h_left"] - s["h_right"])
    if s.kind == "okada":
        return max(f["slip"] for f in s["faults"]) * 0.5   # uplift is at most ~slip/2 for a thrust
    return float("nan")


def source_width(scene: Scene) -> float:
    s = scene.offshore.source
    if s.kind == "okada":
        return min(min(f["width"], f["length"]) for f in s["faults"])
    if s.kind == "gaussian":
        return 2 * s["radius"]
    if s.kind == "solitary":
        d = max_depth(scene)
        return 2 * math.pi / math.sqrt(3 * s["height"] / (4 * d ** 3))   # 2 pi / k
    return float("inf")



def _source_point(scene: Scene) -> tuple[float, float] | None:
    s, (_, _, y0, y1) = scene.offshore.source, scene.offshore.extent
    if s.kind == "okada":
        f = max(s["faults"], key=lambda f: f["slip"])
        return f["x"], f["y"]
    if s.kind == "gaussian":
        return s["x0"], s["y0"]
    if s.kind == "solitary":
        return s["x0"], 0.5 * (y0 + y1)
    return None


def source_depth(scene: Scene) -> float:
    """Still depth h0 under the source (the deepest water when the source has no one point)."""
    pt = _source_point(scene)
    if pt is not None:
        from offshore.bathymetry import bed_at
        z = bed_at(scene.offshore.bathymetry.as_dict(), [pt[0]], [pt[1]],
                   base_dir=str(scene.base_dir))
        if -z[0] > 0:
            return float(-z[0])
    return max_depth(scene)


def _still_depths(scene: Scene, max_points: int = 250_000):
    """Still depths max(0, -z) on the grid's nodes, every s-th node in x and y so that at most
    ``max_points`` are read (the fractions of cells below are those of this sample)."""
    import numpy as np

    from offshore.bathymetry import bed_at
    off = scene.offshore
    ny, nx = off.shape
    step = max(1, math.ceil(math.sqrt(ny * nx / max_points)))
    x0, _, y0, _ = off.extent
    xs = x0 + off.dx * np.arange(0, nx, step)
    ys = y0 + off.dx * np.arange(0, ny, step)
    X, Y = np.meshgrid(xs, ys)
    z = bed_at(off.bathymetry.as_dict(), X.ravel(), Y.ravel(), base_dir=str(scene.base_dir))
    return np.maximum(-z, 0.0)


def _depth_setting(value, auto: float) -> float:
    if value == "auto":
        return auto
    return math.inf if value == "everywhere" else float(value)


def offshore_terms(scene: Scene) -> dict:
    """Which terms the offshore solver runs, and where (criteria: ``offshore.effects``).

    Returns the solver's switches, ``coriolis_f`` (s^-1, 0 = off), ``nonlinear_depth`` h_nl and
    ``friction_depth`` h_f (m, inf = everywhere; applied by the ``nonlinear`` scheme only), and
    the figures behind them: source amplitude a0, its still depth h0, wavenumber k0 = 2 pi /
    (source length scale), the auto thresholds, the fractions of cells under each (land
    included), the Rossby radius."""
    from offshore import effects as fx

    off = scene.offshore
    depth, a0, width = max_depth(scene), source_amplitude(scene), source_width(scene)
    h0 = source_depth(scene)
    k0 = 2 * math.pi / width if math.isfinite(width) and width > 0 else float("nan")
    # fractions over all cells: land cells count as nonlinear (their faces run the wet/dry rule)
    d = _still_depths(scene)

    f = fx.coriolis_parameter(off.latitude)
    x0, x1, y0, y1 = off.extent
    size = max(x1 - x0, y1 - y0)
    rossby = fx.rossby_radius(max(depth, 1e-9), f)
    ratio_c = size / rossby
    cor_on = ratio_c > fx.EPS_CORIOLIS if off.coriolis == "auto" else bool(off.coriolis)

    h_nl_auto = fx.nonlinear_depth(a0, h0)
    h_nl = _depth_setting(off.nonlinear_depth, h_nl_auto)
    h_f_auto = fx.friction_depth(a0, h0, k0, off.manning_n)
    h_f = _depth_setting(off.friction_depth, h_f_auto) if off.manning_n > 0 else 0.0
    # what the leapfrog would run nonlinear (fv2, linear: reported, not applied)
    leap_nl = float((d <= h_nl).mean())
    regions = off.scheme == "nonlinear"
    nl_frac = {"linear": 0.0, "fv2": 1.0}.get(off.scheme, leap_nl)
    fr_frac = (float((d < h_f).mean()) if regions else 1.0) if off.manning_n > 0 else 0.0
    # dispersion: the long-wave phase-speed error at the source's length scale
    from offshore.effects import dispersion_matters
    measurable = math.isfinite(width) and width > 0 and depth > 0
    kh = 2 * math.pi * depth / width if measurable else 0.0
    disp_matters, disp_err = dispersion_matters(depth, width) if measurable else (False, 0.0)
    disp_on = ((disp_matters and off.scheme != "fv2") if off.dispersion == "auto"
               else bool(off.dispersion))
    ny, nx = off.shape
    return {"dispersion": disp_on, "dispersion_error": disp_err, "kh": kh,
            "dispersion_matters": disp_matters, "dispersion_kind": "1d" if ny <= 2 else "2d",
            "coriolis_f": f if cor_on else 0.0, "coriolis_on": cor_on, "latitude": off.latitude,
            "f_at_latitude": f, "rossby_radius_m": rossby, "domain_m": size,
            "domain_over_rossby": ratio_c,
            "nonlinear_depth": h_nl if regions else math.inf,
            "friction_depth": (h_f if regions else math.inf) if off.manning_n > 0 else math.inf,
            "h_nl": h_nl, "h_nl_auto": h_nl_auto, "h_f": h_f, "h_f_auto": h_f_auto,
            "a0": a0, "h0": h0, "k0": k0, "nonlinear_fraction": nl_frac,
            "leapfrog_nonlinear_fraction": leap_nl, "friction_fraction": fr_frac}



def _m(v: float) -> str:
    return "everywhere (inf)" if v == math.inf else f"{v:.3g} m"


def offshore_effects(scene: Scene, cells: int, steps: int, t: dict) -> dict[str, Effect]:
    """Each offshore effect's decision (nonlinearity, friction, the Kajiura filter and the
    horizontal uplift for an Okada source, Coriolis, dispersion) for a run of ``cells`` x
    ``steps`` cell updates with the terms ``t`` (offshore_terms): its cost or saving at the
    measured rates of ``cases.costs``."""
    off = scene.offshore
    depth, a, width = max_depth(scene), source_amplitude(scene), source_width(scene)
    rate = costs.OFFSHORE_CELL_UPDATES_PER_S[off.scheme]
    wall = cells * steps / rate            # the scheme with every term everywhere
    eff = {}
    ratio = a / depth if depth > 0 else float("inf")
    nl_crit = (f"a(h)/h > 0.01 with Green's law a(h) = a0 (h0/h)^(1/4), a0 = {a:.3g} m at "
               f"h0 = {t['h0']:.3g} m: h < h_nl = (100 a0 h0^(1/4))^(4/5) = {_m(t['h_nl_auto'])}")
    if not (math.isfinite(t["h_nl_auto"]) or off.scheme != "linear"):
        nl_crit = None
    if off.scheme == "linear":
        eff["nonlinearity"] = Effect(False, f"scheme = linear (a/h = {ratio:.3g}; the linear "
                                     "long-wave equations are accurate for a/h << 0.1)",
                                     criterion=nl_crit)
    elif off.scheme == "fv2":
        eff["nonlinearity"] = Effect(
            True, f"scheme = fv2: every cell (a conservative Riemann solver has no linear "
            f"region); a/h = {ratio:.3g}; the nonlinear leapfrog would run nonlinear in "
            f"{100 * t['leapfrog_nonlinear_fraction']:.3g}% of the cells", criterion=nl_crit,
            fraction_cells=1.0, leapfrog_fraction_cells=t["leapfrog_nonlinear_fraction"])
    else:
        phi = t["nonlinear_fraction"]
        saved = cells * steps * (1 - phi) * (
            1 / rate - 1 / costs.OFFSHORE_MASKED_LINEAR_CELL_UPDATES_PER_S)
        setting = ("auto" if off.nonlinear_depth == "auto" else
                   f"nonlinear_depth = {off.nonlinear_depth}")
        eff["nonlinearity"] = Effect(
            phi > 0, f"scheme = nonlinear, {setting}: nonlinear terms in {100 * phi:.3g}% of the "
            f"cells (still depth <= {_m(t['h_nl'])}), linear long-wave update deeper",
            criterion=nl_crit, threshold_depth_m=t["h_nl"], fraction_cells=phi,
            estimated_saving_s=saved)

    fr_over = costs.OFFSHORE_FRICTION_OVERHEAD[off.scheme]
    if off.manning_n <= 0:
        eff["friction"] = Effect(False, "manning_n = 0", estimated_saving_s=wall * fr_over)
    else:
        phi = t["friction_fraction"]
        crit = (f"g n^2 a(h) c / (w h^(7/3)) > 0.01 (Manning against the inertia, w = k0 "
                f"sqrt(g h0) kept, k0 = {t['k0']:.3g} 1/m from the source's length scale): h < "
                f"h_f = (g n^2 a0 / (0.01 k0 h0^(1/4)))^(12/25) = {_m(t['h_f_auto'])}")
        if off.scheme == "nonlinear":
            eff["friction"] = Effect(phi > 0, f"manning_n = {off.manning_n:g}, in "
                                     f"{100 * phi:.3g}% of the cells (still depth < "
                                     f"{_m(t['h_f'])})", criterion=crit,
                                     threshold_depth_m=t["h_f"], fraction_cells=phi,
                                     estimated_saving_s=wall * fr_over * (1 - phi))
        else:
            eff["friction"] = Effect(True, f"manning_n = {off.manning_n:g}, every cell (scheme "
                                     f"= {off.scheme} has no friction regions)", criterion=crit,
                                     fraction_cells=1.0)
    if off.source.kind == "okada":
        on = off.source["kajiura"]
        eff["kajiura_filter"] = Effect(on, ("kajiura = true" if on else "kajiura = false")
                                       + f"; source width / depth = {width / max(depth, 1e-9):.3g}"
                                       " (the filter matters below ~10)")
        eff["horizontal_uplift"] = Effect(off.source["horizontal"], "horizontal = "
                                          f"{str(off.source['horizontal']).lower()} "
                                          "(Tanioka & Satake: u_h . grad H)")
    lat = f"{abs(off.latitude):g} {'N' if off.latitude >= 0 else 'S'}"
    ratio_c, rossby = t["domain_over_rossby"], t["rossby_radius_m"]
    crit = (f"L / R > 0.1, R = sqrt(g H)/|f|, f = 2 Omega sin(latitude): L = "
            f"{t['domain_m'] / 1e3:.3g} km, R = {rossby / 1e3:.3g} km at {lat} "
            f"(H = {depth:.3g} m): L/R = {ratio_c:.2g}")
    c_cost = wall * costs.OFFSHORE_CORIOLIS_OVERHEAD[off.scheme]
    why = ("coriolis = auto: " + ("L/R > 0.1, rotation matters" if ratio_c > 0.1 else
                                  "L/R <= 0.1, negligible") if off.coriolis == "auto"
           else f"coriolis = {str(off.coriolis).lower()}")
    on = t["coriolis_on"]
    eff["coriolis"] = Effect(on, why, criterion=crit, coriolis_f=t["coriolis_f"],
                             latitude=off.latitude, rossby_radius_m=rossby,
                             domain_over_rossby=ratio_c,
                             estimated_cost_s=c_cost if on else None,
                             estimated_saving_s=None if on else c_cost)
    kh, err = t["kh"], t["dispersion_error"]
    d_cost = cells * steps * costs.OFFSHORE_DISPERSION_S_PER_CELL[t["dispersion_kind"]]
    crit = (f"1 - sqrt(tanh(kH)/kH) >= 2% (Airy's phase speed against the long-wave sqrt(gH)): "
            f"kH = {kh:.3g} for the source's length scale at H = {depth:.3g} m, error "
            f"{100 * err:.2g}%")
    if t["dispersion"]:
        why = ("dispersion = auto: the long-wave error >= 2%" if off.dispersion == "auto"
               else "dispersion = true") + " (linear Boussinesq, offshore.dispersion)"
        eff["dispersion"] = Effect(True, why, criterion=crit, estimated_cost_s=d_cost)
    elif t["dispersion_matters"] and off.scheme == "fv2":
        eff["dispersion"] = Effect(False, "scheme = fv2 has no dispersive form, but the "
                                   f"long-wave phase speed is {100 * err:.2g}% off (>= 2%): "
                                   "scheme = 'nonlinear' with dispersion = true would add it; "
                                   "treat arrival times with care", criterion=crit,
                                   estimated_cost_s=d_cost)
    else:
        why = ("dispersion = auto: the long-wave error < 2%, negligible"
               if off.dispersion == "auto" else "dispersion = false")
        eff["dispersion"] = Effect(False, why, criterion=crit, estimated_saving_s=d_cost)
    return eff
