"""A scene's hand-over as the coupling takes it (``coupling.site``): the coupling line and
frame, the nearshore face with its bed z_b(xy), the offshore grid's extent and cell, and the
end of the nearshore window. The coupling package reads no scene; this is where one is read."""
from __future__ import annotations

from coupling.site import HandoverLine, HandoverSite, NearshoreFace


def nearshore_bed(near):
    """The nearshore terrain z_t(xy) (xy of shape (k, dim-1)) of a scene's [nearshore], or None
    for a flat floor."""
    terr = near.terrain
    if terr is not None and "slope" in terr:
        from nearshore.walls import terrain_height
        return terrain_height(dict(terr), near.dimension)
    if terr is not None and "file" in terr:
        import xarray as xr

        from nearshore.walls import terrain_height
        with xr.open_dataset(terr["file"]) as ds:
            dem = {"x": ds["x"].values, "z": ds[terr["variable"]].values}
            if near.dimension == 3:
                dem["y"] = ds["y"].values
            else:
                dem["z"] = dem["z"].reshape(-1) if dem["z"].ndim == 1 else dem["z"][0]
        return terrain_height(dem, near.dimension)
    return None


def handover_line(scene) -> HandoverLine:
    """The scene's [coupling] line, frame and threshold."""
    c = scene.coupling
    return HandoverLine(points=tuple(tuple(map(float, p)) for p in c.points), axis=c.axis,
                        origin=tuple(c.origin), rotation=float(c.rotation),
                        threshold=float(c.threshold), samples=int(c.samples), profile=c.profile)


def handover_site(scene, bed: bool = True) -> HandoverSite:
    """The hand-over of a ``cases.scene.Scene`` (it must have [offshore], [nearshore] and [coupling]). ``bed``:
    read the nearshore terrain (a DEM file is opened); the geometry checks do without it."""
    near, off = scene.nearshore, scene.offshore
    face = NearshoreFace(dimension=int(near.dimension), domain_min=tuple(near.domain_min),
                         domain_max=tuple(near.domain_max), spacing=float(near.spacing),
                         open=tuple(near.open), bed=nearshore_bed(near) if bed else None,
                         bed_follows=near.terrain is not None and near.terrain_walls == "following")
    return HandoverSite(line=handover_line(scene), near=face, offshore_extent=tuple(off.extent),
                        offshore_dx=float(off.dx), end_time=float(scene.duration))
