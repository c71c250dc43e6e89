"""A scene's hand-over as the coupling takes it (``coupling.site``): the coupling line and
frame, the nearshore face with its bed z_b(xy), the offshore grid's extent and cell, and the
end of the nearshore window. The coupling package reads no scene; this is where one is read
(the terrain through ``cases.site.site_bed``, as the walls and probes read it)."""
from __future__ import annotations

from coupling.site import HandoverLine, HandoverSite, NearshoreFace

from .site import site_bed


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
                         open=tuple(near.open), bed=site_bed(near) if bed else None,
                         bed_follows=near.terrain is not None and near.terrain_walls == "following")
    return HandoverSite(line=handover_line(scene), near=face, offshore_extent=tuple(off.extent),
                        offshore_dx=float(off.dx), end_time=float(scene.duration))
