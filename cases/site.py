"""The nearshore site of a scene as the solver reads it: its terrain, its geometry, its solids
for the probes, and the scene check of the pressure probes' sites. Imported by the scene
parser, the nearshore stage and the site's inundation alike (it imports none of them)."""
from __future__ import annotations


def site_terrain(near) -> dict | None:
    """The [nearshore] terrain as nearshore.walls reads it: {slope, shore_x} or DEM arrays."""
    terrain = dict(near.terrain) if near.terrain else None
    if terrain and "file" in terrain:
        import xarray as xr
        with xr.open_dataset(terrain["file"]) as ds:
            terrain = {"x": ds["x"].values, "z": ds[terrain["variable"]].values}
            if near.dimension == 3:
                terrain["y"] = ds["y"].values
    return terrain


def site_geometry(near) -> dict:
    """The [nearshore] site as nearshore.setup.build_particles and nearshore.walls take it."""
    return dict(dim=near.dimension, spacing=near.spacing, domain_min=near.domain_min,
                domain_max=near.domain_max,
                obstacles=[{"min": list(lo), "max": list(hi)} for lo, hi in near.obstacles],
                buildings=[b.as_dict() for b in near.buildings], terrain=site_terrain(near),
                open=near.open, terrain_walls=near.terrain_walls)


def site_bed(near):
    """The [nearshore] terrain as a function z_t(xy) of plan points (k, dim-1), or None for a
    flat floor."""
    from nearshore.walls import terrain_height
    terrain = site_terrain(near)
    return terrain_height(terrain, near.dimension) if terrain else None


def site_solids(near):
    """The scene's solids as nearshore.probes reads them, and its terrain as z_t(xy)."""
    return dict(dim=near.dimension, domain_min=near.domain_min, domain_max=near.domain_max,
                obstacles=[{"min": list(lo), "max": list(hi)} for lo, hi in near.obstacles],
                buildings=[b.as_dict() for b in near.buildings], terrain=site_bed(near))


def check_probe_sites(near, table=None) -> None:
    """Scene check: a pressure probe outside the domain or inside a solid is refused, with
    its name, before anything runs (nearshore.probe_sites.check_probe_sites)."""
    from nearshore.probe_sites import check_probe_sites as check
    from .validation import SceneError
    specs = [p.as_dict() for p in near.probes]
    if not any(p["kind"] == "pressure" for p in specs):
        return          # the domain check of the others is the scene parser's own
    try:
        check(specs, **site_solids(near), within=near.spacing)
    except ValueError as err:
        where = f"[{table.path}.probes]" if table is not None else "[nearshore.probes]"
        raise SceneError(f"{where} {err}") from None
