"""inundation.nc: maximum flow depth and speed on land, and which model each cell came from.

On the offshore grid: land is where the bed is above still water (z > 0); there
max_depth = max over t of h and max_speed = max over t of |u|, from the offshore model.
Inside the nearshore domain (when the nearshore stage ran) the cells take the nearshore
model's maxima instead, since it resolves the site (`model` = 1 there, 0 elsewhere;
cases.site_inundation: each offshore node takes the largest of the site cells on it), and
the site raster itself is kept as ``site_max_depth(y_site, x_site)``, ``site_max_speed``,
``site_z`` in the nearshore frame (cells of two particle spacings).
Sea cells are NaN: inundation is a statement about land.
"""
from __future__ import annotations

import pathlib

import numpy as np

OFFSHORE, NEARSHORE = 0, 1


def write_inundation(scene, out: pathlib.Path, context) -> None:
    """inundation.nc from ``context`` (a ``cases.stage_context.StageContext``): the offshore
    grid's maxima, the site's carried onto its nodes where both ran, or the site's alone."""
    import xarray as xr
    from offshore.output import COORD_ENCODING, X_ATTRS, Y_ATTRS, atomic_path, cf_global_attrs

    o, n = context.offshore, context.nearshore_inundation
    grid, model_kind = (o, OFFSHORE) if o is not None else (n, NEARSHORE)
    x, y, z = grid.x, grid.y, grid.z
    depth, speed = grid.max_depth.copy(), grid.max_speed.copy()
    model = np.full(z.shape, model_kind, dtype=np.int8)
    site = None
    if o is not None and n is not None:
        from coupling.site import Frame

        from .site_inundation import on_offshore_nodes
        site = n
        c = scene.coupling
        frame = Frame(c.origin, c.rotation) if c is not None else Frame()
        # the site's maxima carried onto the offshore nodes its cells fall on
        inside, d_n, s_n = on_offshore_nodes(site, frame, x, y)
        depth[inside] = d_n[inside]
        speed[inside] = s_n[inside]
        model[inside] = NEARSHORE
    land = z > 0
    depth = np.where(land, depth, np.nan)
    speed = np.where(land, np.where(depth > 0, speed, 0.0), np.nan)
    ds = xr.Dataset(
        {"max_depth": (("y", "x"), depth.astype(np.float32),
                       {"units": "m", "long_name": "maximum flow depth on land",
                        "standard_name": "flood_water_thickness", "cell_methods": "time: maximum"}),
         "max_speed": (("y", "x"), speed.astype(np.float32),
                       {"units": "m s-1", "long_name": "maximum flow speed on land",
                        "standard_name": "flood_water_speed", "cell_methods": "time: maximum"}),
         "model": (("y", "x"), model, {"long_name": "model the maxima come from",
                                       "flag_values": np.array([0, 1], dtype=np.int8),
                                       "flag_meanings": "offshore nearshore"}),
         "z": (("y", "x"), z.astype(np.float32), {"units": "m", "long_name": "bed elevation",
                                                  "standard_name": "height_above_mean_sea_level"})},
        coords={"x": ("x", x, X_ATTRS), "y": ("y", y, Y_ATTRS)},
        attrs=cf_global_attrs(f"sojo inundation: {scene.name}",
                              "sojo offshore shallow-water model and nearshore EISPH model maxima"))
    if site is not None:
        # the site raster itself, in the nearshore frame: what the site-scale map is drawn from
        land_s = site.z > 0
        ds["site_max_depth"] = (("y_site", "x_site"),
                                np.where(land_s, site.max_depth, np.nan).astype(np.float32),
                                {"units": "m", "long_name": "maximum flow depth on the site's land "
                                 "(nearshore model, nearshore frame)",
                                 "standard_name": "flood_water_thickness",
                                 "cell_methods": "time: maximum"})
        ds["site_max_speed"] = (("y_site", "x_site"),
                                np.where(land_s, site.max_speed, np.nan).astype(np.float32),
                                {"units": "m s-1", "long_name": "maximum flow speed on the site's land",
                                 "standard_name": "flood_water_speed", "cell_methods": "time: maximum"})
        ds["site_z"] = (("y_site", "x_site"), site.z.astype(np.float32),
                        {"units": "m", "long_name": "ground elevation on the site raster"})
        ds = ds.assign_coords(
            x_site=("x_site", site.x, {"units": "m", "standard_name": "projection_x_coordinate",
                                          "long_name": "x of the nearshore model's frame"}),
            y_site=("y_site", site.y, {"units": "m", "standard_name": "projection_y_coordinate",
                                          "long_name": "y of the nearshore model's frame"}))
    enc = {v: {"zlib": True, "complevel": 4} for v in ds.data_vars}
    enc.update({c: dict(COORD_ENCODING) for c in ds.coords if ds[c].dtype.kind == "f"})
    with atomic_path(out / "inundation.nc") as part:
        ds.to_netcdf(part, engine="netcdf4", encoding=enc)
