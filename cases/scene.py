"""Scene files: TOML parsed into typed, immutable objects, every key checked before anything runs.

Size (~850 lines): the whole scene vocabulary in one module, each section's dataclass beside
its parser, so that a key's type, default and refusal are read together (DESIGN.md §3).

The vocabulary is DESIGN.md §3. `load_scene(path)` returns a frozen `Scene`; any problem raises
`SceneError` whose message names the key path, the bad value and what is allowed. Files a scene
names (DEMs, initial conditions) are opened here too, so a missing file, a missing variable or
a NaN in a DEM is refused before any stage starts.
"""
from __future__ import annotations

import dataclasses
import math
import pathlib
import tomllib
from dataclasses import dataclass, field
from typing import Any, Mapping

from offshore.cfl import MAX_CFL as OFFSHORE_MAX_CFL  # a light module: no kernels

from .validation import SceneError, Table, check_box, frozen

OUTPUTS = ("snapshots", "maxima", "gauges", "boundary", "particles", "probes", "inundation",
           "loads", "report")
SCHEMES = ("linear", "nonlinear", "fv2")
SIDES = ("west", "east", "south", "north")
BOUNDARY_KINDS = ("wall", "open", "series")
PROFILES = ("flat", "plane_beach", "parabolic_bowl", "conical_island")
SOURCES = ("okada", "solitary", "gaussian", "dam_break", "file", "none")
FACES_3D = ("west", "east", "south", "north", "bottom", "top")
FACES_2D = ("west", "east", "bottom", "top")
BUILDING_FACES = ("west", "east", "south", "north", "roof")
WALL_MODES = ("expanding", "up_front")
PROBE_KINDS = ("pressure", "water_level", "force")
KERNELS = ("wendland", "cubic")
SECTIONS = ("scene", "offshore", "coupling", "nearshore", "loads")
# the solvers' own stability bounds, here so that a scene is refused when read, not when its
# stage starts: the offshore ones are imported (OFFSHORE_MAX_CFL, above), the nearshore ones
# copied (the solver's module loads kernels; tests/cases/test_scene_sections.py holds them equal)
NEARSHORE_MAX_CFL = 0.5                   # nearshore.eisph.EISPHParams: 0 < cfl <= 0.5
NEARSHORE_ALPHA_MAX = 1.0e-3              # nearshore.eisph.ALPHA_MAX (the lagged sweep's bound)
REFERENCES = ("none", "ritter", "stoker", "thacker", "synolakis", "martin_moyce", "kleefsman",
              "hydrostatic")


@dataclass(frozen=True)
class Spec:
    """A tagged variant (a bathymetry profile, a source): its `kind` and checked parameters."""
    kind: str
    params: Mapping[str, Any]
    tag: str | None = "type"        # the key that names the kind: "type", "profile" or none

    def __getitem__(self, key):
        return self.params[key]

    def get(self, key, default=None):
        return self.params.get(key, default)

    def as_dict(self) -> dict:
        head = {self.tag: self.kind} if self.tag else {}
        return {**head, **_thaw(self.params)}


def _thaw(v):
    if isinstance(v, Mapping):
        return {k: _thaw(x) for k, x in v.items()}
    if isinstance(v, tuple):
        return [_thaw(x) for x in v]
    return v


@dataclass(frozen=True)
class Gauge:
    name: str
    x: float
    y: float


@dataclass(frozen=True)
class Nest:
    """One ``[[offshore.nests]]`` table: a child grid refining its parent by ``ratio``."""
    name: str
    extent: tuple[float, float, float, float]
    ratio: int = 3
    parent: str | None = None                   # a nest's name; None: the base grid
    bathymetry: Spec | None = None              # None: the parent's bed, interpolated


@dataclass(frozen=True)
class Offshore:
    dx: float
    extent: tuple[float, float, float, float]
    bathymetry: Spec
    source: Spec
    scheme: str = "fv2"
    manning_n: float = 0.0
    boundaries: Mapping[str, str] = field(default_factory=dict)
    gauges: tuple[Gauge, ...] = ()
    snapshot_every: float | None = None
    cfl: float | None = None
    arrival_threshold: float = 1e-3
    latitude: float = 38.0                      # degrees north (f-plane Coriolis parameter)
    coriolis: str | bool = "auto"               # "auto": the planner's L / R_rossby criterion
    dispersion: str | bool = "auto"             # "auto": the planner's phase-speed criterion
    nonlinear_depth: str | float = "auto"       # m, "auto" or "everywhere" (nonlinear scheme)
    friction_depth: str | float = "auto"        # m, "auto" or "everywhere" (nonlinear scheme)
    nests: tuple[Nest, ...] = ()
    levels: tuple = ()                          # offshore.nest_layout.LevelGeometry, base first

    @property
    def shape(self) -> tuple[int, int]:
        """(ny, nx) node counts of the grid."""
        x0, x1, y0, y1 = self.extent
        return (int(round((y1 - y0) / self.dx)) + 1, int(round((x1 - x0) / self.dx)) + 1)

    @property
    def cells(self) -> int:
        ny, nx = self.shape
        return nx * ny


@dataclass(frozen=True)
class Coupling:
    points: tuple[tuple[float, float], ...]     # the coupling line, in offshore coordinates
    axis: str                                   # "x" (line x = const), "y" or "polyline"
    origin: tuple[float, float] = (0.0, 0.0)    # nearshore frame origin in offshore coordinates
    rotation: float = 0.0                       # degrees, nearshore x axis from offshore x
    threshold: float = 1e-3                     # |eta| that starts the nearshore stage
    samples: int = 0                            # points along the line (0: one per offshore cell)
    profile: str = "uniform"


@dataclass(frozen=True)
class Building:
    name: str
    min: tuple[float, ...]
    max: tuple[float, ...]
    wall: float
    openings: tuple[Mapping[str, Any], ...] = ()
    inner_walls: tuple[Mapping[str, Any], ...] = ()

    def as_dict(self) -> dict:
        return {"name": self.name, "min": list(self.min), "max": list(self.max), "wall": self.wall,
                "openings": [self.opening_box(o) for o in self.openings],
                "inner_walls": _thaw(self.inner_walls)}

    def opening_box(self, o: Mapping[str, Any]) -> dict:
        """The opening as a box through the whole wall: along the face's normal it spans the
        wall thickness, whatever extent (often zero) the scene gave it there."""
        dim = len(self.min)
        axis, upper = {"west": (0, False), "east": (0, True), "south": (1, False),
                       "north": (1, True), "roof": (dim - 1, True)}[o["face"]]
        lo, hi = list(o["min"]), list(o["max"])
        face = self.max[axis] if upper else self.min[axis]
        lo[axis], hi[axis] = (face - self.wall, face) if upper else (face, face + self.wall)
        return {"face": o["face"], "min": lo, "max": hi}


@dataclass(frozen=True)
class Probe:
    name: str
    kind: str
    at: tuple[float, ...] = ()
    building: str | None = None
    face: str | None = None
    normal: tuple[float, ...] | None = None     # pressure probe on a wall: out of it into the water
    bandwidth_hz: float | None = None           # pressure probe: sensor low-pass (nearshore.probes)

    def as_dict(self) -> dict:
        d = {"name": self.name, "kind": self.kind}
        if self.kind == "force":
            d.update(building=self.building, face=self.face)
        else:
            d["at"] = list(self.at)
        if self.normal is not None:
            d["normal"] = list(self.normal)
        if self.bandwidth_hz is not None:
            d["bandwidth_hz"] = self.bandwidth_hz
        return d


@dataclass(frozen=True)
class Decomposition:
    nx: int = 1
    ny: int = 1
    balance_every: int = 50
    balance: str = "time"                       # "time", "count" or "off"


@dataclass(frozen=True)
class Nearshore:
    spacing: float
    domain_min: tuple[float, ...]
    domain_max: tuple[float, ...]
    dimension: int = 3
    fluid: tuple[tuple[tuple[float, ...], tuple[float, ...]], ...] = ()
    obstacles: tuple[tuple[tuple[float, ...], tuple[float, ...]], ...] = ()
    buildings: tuple[Building, ...] = ()
    terrain: Mapping[str, Any] | None = None
    open: tuple[str, ...] = ("top",)
    alpha: float = 0.0002
    nu: float = 1e-6
    kernel: str = "wendland"
    cfl: float | None = None
    dt: float | None = None
    pressure_cfl: float | None = None
    shifting: bool = False
    sps: bool = False
    sps_cs: float = 0.12
    walls: str = "up_front"
    terrain_walls: str = "lattice"
    wall_function: bool = True
    decomposition: Decomposition = Decomposition()
    probes: tuple[Probe, ...] = ()
    snapshot_every: float | None = None
    fields: tuple[str, ...] = ("position", "velocity", "pressure", "density", "kind", "id", "rank",
                               "load_pressure")
    checkpoint_every: float | None = None

    @property
    def volume(self) -> float:
        return math.prod(b - a for a, b in zip(self.domain_min, self.domain_max))


@dataclass(frozen=True)
class Loads:
    buildings: tuple[str, ...]
    E: float
    nu: float
    order: int = 2
    mesh_size: float | None = None
    spike_duration: float = 0.05
    Cd: float = 2.0
    face_force: str = "wall"        # "wall" (probes.nc force) or "fluid" (force_fluid)


@dataclass(frozen=True)
class Scene:
    name: str
    duration: float
    outputs: tuple[str, ...]
    path: pathlib.Path | None = None
    description: str = ""
    reference: str = "none"
    offshore: Offshore | None = None
    coupling: Coupling | None = None
    nearshore: Nearshore | None = None
    loads: Loads | None = None
    raw: Mapping[str, Any] = field(default_factory=dict, repr=False, compare=False)

    @property
    def base_dir(self) -> pathlib.Path:
        return self.path.parent if self.path else pathlib.Path(".")

    def with_values(self, **dotted: Any) -> "Scene":
        """The same scene with some keys changed, e.g. ``{"offshore.grid.dx": 0.1}``; rechecked."""
        data = _thaw(self.raw)
        for key, value in dotted.items():
            if "." not in key:
                # `--set duration=600` names no section: say which one holds the key
                owners = [f"{sec}.{key}" for sec, t in data.items()
                          if isinstance(t, dict) and key in t]
                hint = f"; did you mean {' or '.join(map(repr, owners))}?" if owners else ""
                raise SceneError(f"{key!r}: a key is SECTION.KEY, e.g. scene.duration or "
                                 f"nearshore.spacing (sections: {', '.join(SECTIONS)}){hint}")
            set_dotted(data, key, value)
        return parse_scene(data, self.path)


def set_dotted(data: dict, key: str, value: Any) -> None:
    parts = key.split(".")
    node = data
    for p in parts[:-1]:
        if p not in node or not isinstance(node[p], dict):
            node[p] = {}
        node = node[p]
    node[parts[-1]] = value


# ---------------------------------------------------------------------------------------
def load_scene(path: str | pathlib.Path) -> Scene:
    path = pathlib.Path(path)
    if not path.exists():
        raise SceneError(f"scene file {str(path)!r} does not exist")
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as err:
        raise SceneError(f"{path.name}: invalid TOML: {err}") from None
    return parse_scene(data, path)


def parse_scene(data: Mapping[str, Any], path: pathlib.Path | None = None) -> Scene:
    root = Table(data, "")
    for key in data:
        if key not in SECTIONS:
            from .validation import suggest
            raise SceneError(f"unknown section [{key}]{suggest(key, SECTIONS)}; allowed: "
                             + ", ".join(SECTIONS))
    base = path.parent if path else pathlib.Path(".")
    s = root.table("scene", required=True)
    name = s.string("name", default=path.stem if path else "scene")
    duration = s.number("duration", required=True, gt=0, unit="s")
    outputs = s.strings("outputs", OUTPUTS, default=None)
    description = s.string("description", default="")
    reference = s.choice("reference", REFERENCES, default="none")
    s.done()

    off = _offshore(root.table("offshore"), duration, base) if "offshore" in data else None
    near = _nearshore(root.table("nearshore"), base) if "nearshore" in data else None
    coup = _coupling(root.table("coupling"), off, near) if "coupling" in data else None
    loads = _loads(root.table("loads"), near) if "loads" in data else None
    if coup is not None and "east" not in near.open:
        # the face at the coupling line is the inflow face by definition: open, unlisted
        near = replace(near, open=near.open + ("east",))
    if not outputs:
        outputs = _default_outputs(off, coup, near, loads)
    elif "boundary" in outputs and coup is None:
        raise SceneError("[scene] outputs = " + str(list(outputs)) + ": 'boundary' is the series "
                         "on the coupling line, and the scene has no [coupling] section; drop "
                         "'boundary' or add [coupling] line = { x = ... }")
    scene = Scene(name=name, duration=duration, outputs=outputs, path=path,
                  description=description, reference=reference,
                  offshore=off, coupling=coup, nearshore=near, loads=loads, raw=frozen(data))
    if coup is not None:
        _check_handover_geometry(scene)
    return scene


def _check_handover_geometry(scene: Scene) -> None:
    """What the hand-over needs of the three sections together, checked as the scene is read
    (coupling.handover.check_geometry: the nearshore domain on the offshore grid, the line on
    its +x face), and the line wet there: its still depth comes from the offshore bed."""
    import numpy as np

    from coupling.handover import HandoverError, check_geometry
    from offshore.bathymetry import bed_at

    from .handover_site import handover_site
    try:
        geo = check_geometry(handover_site(scene, bed=False))
    except HandoverError as err:
        raise SceneError(f"{err} (nearshore.domain = {list(scene.nearshore.domain_min)} .. "
                         f"{list(scene.nearshore.domain_max)})") from None
    face = geo["face"]
    z = bed_at(scene.offshore.bathymetry.as_dict(), face[:, 0], face[:, 1],
               base_dir=str(scene.base_dir))
    if np.any(z >= 0):
        k = int(np.argmax(z))
        raise SceneError(f"[coupling] line = {geo['points'].tolist()}: is dry where it meets the "
                         f"nearshore model (offshore bed z = {z[k]:.4g} m at offshore "
                         f"({face[k, 0]:.6g}, {face[k, 1]:.6g})); put it offshore of the shoreline")


def _default_outputs(off, coup, near, loads) -> tuple[str, ...]:
    out = []
    if off:
        out += ["snapshots", "maxima", "gauges"]
    if coup:
        out += ["boundary"]
    if near:
        out += ["particles", "probes"]
    if off or near:
        out += ["inundation"]
    if loads:
        out += ["loads"]
    return tuple(out)


# -- offshore ---------------------------------------------------------------------------
PROFILE_KEYS = {
    "flat": {"depth": dict(required=True, ge=0)},           # 0: a dry bed (Ritter)
    "plane_beach": {"depth": dict(required=True, gt=0), "slope": dict(required=True, gt=0, le=10),
                    "shore_x": dict(default=0.0)},
    "parabolic_bowl": {"h0": dict(required=True, gt=0), "a": dict(required=True, gt=0),
                       "x0": dict(default=0.0), "y0": dict(default=0.0)},
    "conical_island": {"depth": dict(required=True, gt=0), "radius_base": dict(required=True, gt=0),
                       "radius_top": dict(default=0.0, ge=0), "height": dict(required=True, gt=0),
                       "x0": dict(required=True), "y0": dict(required=True)},
}


def _offshore(t: Table, duration: float, base: pathlib.Path) -> Offshore:
    g = t.table("grid", required=True)
    dx = g.number("dx", required=True, gt=0, unit="m")
    extent = g.numbers("extent", 4, required=True)
    g.done()
    x0, x1, y0, y1 = extent
    if not (x0 < x1 and y0 < y1):
        raise g.fail("extent", list(extent), "must be [xmin, xmax, ymin, ymax] with xmin < xmax "
                     "and ymin < ymax")
    if dx > min(x1 - x0, y1 - y0):
        raise g.fail("dx", dx, f"is larger than the grid extent ({min(x1 - x0, y1 - y0):g} m)")
    ncell = (round((x1 - x0) / dx) + 1) * (round((y1 - y0) / dx) + 1)
    if ncell > 4e8:
        raise g.fail("dx", dx, f"gives {ncell:.3g} cells; at most 4e8 fit in memory here")

    bathy = _bathymetry(t.table("bathymetry", required=True), extent, base)
    source = _source(t.table("source", required=True), extent, bathy, base, dx)
    scheme = t.choice("scheme", SCHEMES, default="fv2")
    manning = t.number("manning_n", default=0.0, ge=0, le=0.2, unit="s/m^(1/3)")
    b = t.table("boundaries")
    bounds = {side: "wall" for side in SIDES}
    if b is not None:
        for side in list(b.data):
            if side not in SIDES:
                b.raw(side)
                from .validation import suggest
                raise SceneError(f"[offshore.boundaries] {side}: unknown side{suggest(side, SIDES)}; "
                                 "allowed: " + ", ".join(SIDES))
            bounds[side] = b.choice(side, BOUNDARY_KINDS)
        b.done()
    if "series" in bounds.values():
        raise SceneError("[offshore.boundaries] 'series' boundaries are fed by the coupling API "
                         "(offshore.ShallowWater(boundary_series=...)); a scene file cannot give "
                         "one yet: allowed here: wall, open")
    gauges = []
    for gt in t.tables("gauges"):
        name = gt.string("name", required=True)
        gx = gt.number("x", required=True)
        gy = gt.number("y", required=True)
        gt.done()
        if not (x0 <= gx <= x1 and y0 <= gy <= y1):
            raise SceneError(f"[{gt.path}] gauge '{name}' at ({gx:g}, {gy:g}) lies outside the grid "
                             f"extent [{x0:g}, {x1:g}] x [{y0:g}, {y1:g}]")
        if any(gg.name == name for gg in gauges):
            raise SceneError(f"[{gt.path}] name = '{name}': gauge names must be unique")
        gauges.append(Gauge(name, gx, gy))
    snap = t.number("snapshot_every", default=None, gt=0, unit="s")
    cfl = t.number("cfl", default=None, gt=0, le=OFFSHORE_MAX_CFL[scheme])
    thr = t.number("arrival_threshold", default=1e-3, gt=0, unit="m")
    latitude = t.number("latitude", default=38.0, ge=-90.0, le=90.0, unit="degrees")
    coriolis = t.raw("coriolis", "auto")
    if coriolis != "auto" and not isinstance(coriolis, bool):
        raise t.fail("coriolis", coriolis, "allowed: 'auto' (on where the domain is above 0.1 "
                     "Rossby radius), true or false")
    dispersion = t.raw("dispersion", "auto")
    if dispersion != "auto" and not isinstance(dispersion, bool):
        raise t.fail("dispersion", dispersion, "allowed: 'auto' (on where the long-wave phase "
                     "speed is off by >= 2% at the source's length scale), true or false")
    if dispersion is True and scheme == "fv2":
        raise t.fail("dispersion", dispersion, "scheme 'fv2' has no dispersive form: use "
                     "scheme = 'linear' or 'nonlinear' (leapfrog) with dispersion = true")
    regions = {key: _region_depth(t, key) for key in ("nonlinear_depth", "friction_depth")}
    nests, levels = _nests(t, extent, dx, bounds, scheme, base)
    t.done()
    return Offshore(dx=dx, extent=extent, bathymetry=bathy, source=source, scheme=scheme,
                    manning_n=manning, boundaries=frozen(bounds), gauges=tuple(gauges),
                    snapshot_every=snap, cfl=cfl, arrival_threshold=thr, latitude=latitude,
                    coriolis=coriolis, dispersion=dispersion, **regions, nests=nests,
                    levels=levels)


def _nests(t: Table, extent, dx, bounds, scheme, base: pathlib.Path):
    """``[[offshore.nests]]``: each checked, laid out on its parent's cells
    (offshore.nest_layout; refusals name the nest's table and key)."""
    tables = t.tables("nests")
    if not tables:
        return (), ()
    if scheme != "fv2":
        raise t.fail("scheme", scheme, "nests run scheme 'fv2' only (its fluxes sit on the "
                     "cell faces a nest shares with its parent); use scheme = 'fv2' or drop "
                     "[[offshore.nests]]")
    from offshore.nest_layout import NestError, base_geometry, nest_layout
    raw = []
    for nt in tables:
        d = {"name": nt.string("name", required=True), "extent": nt.raw("extent", required=True),
             "ratio": nt.raw("ratio", 3), "parent": nt.string("parent")}
        if not isinstance(d["ratio"], int) or isinstance(d["ratio"], bool):
            raise nt.fail("ratio", d["ratio"], "must be an integer >= 2 (each parent cell holds "
                          "ratio x ratio of the nest's cells)")
        raw.append(d)
    try:
        levels = nest_layout(base_geometry(extent, dx, bounds), raw)
    except NestError as err:
        nt = tables[err.index]
        raise nt.fail(err.key, err.value, err.allowed) from None
    by_name = {g.name: g for g in levels}
    nests = []
    for nt, d in zip(tables, raw):
        g = by_name[d["name"]]
        bt = nt.table("bathymetry")
        bathy = _bathymetry(bt, g.node_extent, base) if bt is not None else None
        nt.done()
        nests.append(Nest(name=d["name"], extent=tuple(float(v) for v in d["extent"]),
                          ratio=int(d["ratio"]), parent=d["parent"], bathymetry=bathy))
    return tuple(nests), tuple(levels)


def _region_depth(t: Table, key: str) -> str | float:
    """A region threshold of the nonlinear scheme: "auto" (the planner's criterion),
    "everywhere" or a still depth in m >= 0."""
    value = t.raw(key, "auto")
    if isinstance(value, str):
        if value not in ("auto", "everywhere"):
            raise t.fail(key, value, "allowed: 'auto', 'everywhere' or a depth in m >= 0")
        return value
    return t.check_number(key, value, ge=0, unit="m")


def _open_netcdf(t: Table, key: str, base: pathlib.Path, variables: list[str]):
    import xarray as xr
    fname = t.string(key, required=True)
    path = (base / fname).resolve()
    if not path.exists():
        raise t.fail(key, fname, f"file not found (looked for {path})")
    try:
        ds = xr.open_dataset(path)
    except Exception as err:  # xarray raises several types for unreadable files
        raise t.fail(key, fname, f"cannot be read as netCDF ({type(err).__name__}: {err})") from None
    for v in variables:
        if v not in ds:
            raise SceneError(f"[{t.path}] {fname} has no variable '{v}'; it has: "
                             + ", ".join(ds.data_vars))
    for c in ("x", "y"):
        if c not in ds.coords:
            raise SceneError(f"[{t.path}] {fname}: variable needs coordinates 'x' and 'y' (metres); "
                             f"'{c}' is missing")
    return ds, path


def _bathymetry(t: Table, extent, base: pathlib.Path) -> Spec:
    if t.has("file"):
        var = t.string("variable", default="z")
        ds, path = _open_netcdf(t, "file", base, [var])
        import numpy as np
        z = ds[var].values
        if not np.all(np.isfinite(z)):
            raise SceneError(f"[{t.path}] {path.name}: variable '{var}' holds "
                             f"{int((~np.isfinite(z)).sum())} NaN or infinite values; fill them")
        x, y = ds["x"].values, ds["y"].values
        x0, x1, y0, y1 = extent
        if x.min() > x0 or x.max() < x1 or y.min() > y0 or y.max() < y1:
            raise SceneError(f"[{t.path}] {path.name} covers [{x.min():g}, {x.max():g}] x "
                             f"[{y.min():g}, {y.max():g}], not the grid extent {list(extent)}")
        ds.close()
        t.done()
        return Spec("file", frozen({"file": str(path), "variable": var}), tag=None)
    profile = t.choice("profile", PROFILES, required=True)
    params = {}
    for key, rule in PROFILE_KEYS[profile].items():
        params[key] = t.number(key, unit="m" if key != "slope" else "", **rule)
    t.done()
    return Spec(profile, frozen(params), tag="profile")


FAULT_KEYS = ("x", "y", "depth", "length", "width", "strike", "dip", "rake", "slip")


def _source(t: Table, extent, bathy: Spec, base: pathlib.Path, dx: float) -> Spec:
    kind = t.choice("type", SOURCES, required=True)
    x0, x1, y0, y1 = extent
    p: dict[str, Any] = {}
    if kind == "okada":
        faults = []
        ft = t.tables("faults")
        if not ft:
            raise SceneError(f"[{t.path}] faults is missing or empty: give at least one "
                             "{ x, y, depth, length, width, strike, dip, rake, slip }")
        for f in ft:
            d = {"x": f.number("x", required=True, unit="m"),
                 "y": f.number("y", required=True, unit="m"),
                 "depth": f.number("depth", required=True, ge=0, unit="m"),
                 "length": f.number("length", required=True, gt=0, unit="m"),
                 "width": f.number("width", required=True, gt=0, unit="m"),
                 "strike": f.number("strike", required=True, ge=-360, le=360, unit="degrees"),
                 "dip": f.number("dip", required=True, gt=0, le=90, unit="degrees"),
                 "rake": f.number("rake", required=True, ge=-360, le=360, unit="degrees"),
                 "slip": f.number("slip", required=True, ge=0, unit="m")}
            f.done()
            faults.append(d)
        p["faults"] = faults
        p["kajiura"] = t.boolean("kajiura", True)
        p["horizontal"] = t.boolean("horizontal", True)
        p["poisson"] = t.number("poisson", default=0.25, gt=-1, lt=0.5)
    elif kind == "solitary":
        p["height"] = t.number("height", required=True, gt=0, unit="m")
        p["x0"] = t.number("x0", required=True, unit="m")
        p["direction"] = t.choice("direction", ("west", "east"), default="west")
        if not x0 <= p["x0"] <= x1:
            raise t.fail("x0", p["x0"], f"must lie inside the grid, [{x0:g}, {x1:g}]")
        depth = bathy.get("depth")
        if depth is not None and p["height"] >= depth:
            raise t.fail("height", p["height"], f"must be below the offshore depth {depth:g} m "
                         "(a solitary wave with H >= d breaks at once)")
    elif kind == "gaussian":
        p["amplitude"] = t.number("amplitude", required=True, unit="m")
        p["x0"] = t.number("x0", required=True, unit="m")
        p["y0"] = t.number("y0", required=True, unit="m")
        p["radius"] = t.number("radius", required=True, gt=0, unit="m")
    elif kind == "dam_break":
        p["x0"] = t.number("x0", required=True, unit="m")
        p["h_left"] = t.number("h_left", required=True, ge=0, unit="m")
        p["h_right"] = t.number("h_right", required=True, ge=0, unit="m")
        if not x0 < p["x0"] < x1:
            raise t.fail("x0", p["x0"], f"must lie inside the grid, ({x0:g}, {x1:g})")
        if p["h_left"] == p["h_right"]:
            raise t.fail("h_right", p["h_right"], "must differ from h_left (no dam to break)")
    elif kind == "file":
        names = [t.string("eta", default="eta")]
        for opt in ("u", "v"):
            if t.has(opt):
                names.append(t.string(opt))
        ds, path = _open_netcdf(t, "file", base, names)
        # the grid's nodes must lie on the file (to a small fraction of a cell: rounding)
        import numpy as np

        from offshore.sources import covers
        gx = x0 + dx * np.arange(round((x1 - x0) / dx) + 1)      # as make_grid's nodes
        gy = y0 + dx * np.arange(round((y1 - y0) / dx) + 1)
        for name in names:
            fx, fy = ds[name]["x"].values, ds[name]["y"].values
            if not covers(fx, fy, gx, gy):
                ds.close()
                raise t.fail("file", t.data["file"], f"variable '{name}' covers x {fx.min():.10g}.."
                             f"{fx.max():.10g}, y {fy.min():.10g}..{fy.max():.10g}; the grid's "
                             f"nodes need x {gx[0]:.10g}..{gx[-1]:.10g}, y {gy[0]:.10g}.."
                             f"{gy[-1]:.10g}")
        ds.close()
        p.update(file=str(path), eta=names[0], u=t.string("u"), v=t.string("v"))
    t.done()
    return Spec(kind, frozen(p))


# -- coupling ---------------------------------------------------------------------------
def _coupling(t: Table, off: Offshore | None, near: Nearshore | None) -> Coupling:
    if off is None or near is None:
        missing = "offshore" if off is None else "nearshore"
        raise SceneError(f"[coupling] needs both [offshore] and [nearshore]; [{missing}] is missing")
    line = t.table("line", required=True)
    x0, x1, y0, y1 = off.extent
    if line.has("x"):
        x = line.number("x", required=True)
        line.done()
        if not x0 < x < x1:
            raise line.fail("x", x, f"the coupling line must lie inside the offshore grid, "
                            f"({x0:g}, {x1:g})")
        pts, axis = ((x, y0), (x, y1)), "x"
    elif line.has("y"):
        y = line.number("y", required=True)
        line.done()
        if not y0 < y < y1:
            raise line.fail("y", y, f"the coupling line must lie inside the offshore grid, "
                            f"({y0:g}, {y1:g})")
        pts, axis = ((x0, y), (x1, y)), "y"
    else:
        raw = line.raw("points", required=True)
        if not isinstance(raw, list) or len(raw) < 2:
            raise line.fail("points", raw, "must be a list of at least two [x, y] points")
        pts = []
        for i, pt in enumerate(raw):
            if not (isinstance(pt, list) and len(pt) == 2):
                raise line.fail("points", raw, f"point {i} must be [x, y]")
            px, py = (line.check_number("points", v) for v in pt)
            if not (x0 <= px <= x1 and y0 <= py <= y1):
                raise line.fail("points", pt, "the coupling line must lie inside the offshore grid")
            pts.append((px, py))
        line.done()
        pts, axis = tuple(pts), "polyline"
    origin = t.numbers("origin", 2, default=[0.0, 0.0])
    rotation = t.number("rotation", default=0.0, ge=-360, le=360, unit="degrees")
    thr = t.number("threshold", default=1e-3, gt=0, unit="m")
    samples = t.integer("samples", default=0, ge=0)
    profile = t.choice("profile", ("uniform", "log"), default="uniform")
    t.done()
    return Coupling(points=tuple(pts), axis=axis, origin=origin, rotation=rotation, threshold=thr,
                    samples=samples, profile=profile)


# -- nearshore --------------------------------------------------------------------------
def _nearshore(t: Table, base: pathlib.Path = pathlib.Path(".")) -> Nearshore:
    dim = t.integer("dimension", default=3, choices=(2, 3))
    spacing = t.number("spacing", required=True, gt=0, unit="m")
    dom = t.table("domain", required=True)
    lo, hi = check_box(dom, "min", "max", dim)
    dom.done()
    if min(b - a for a, b in zip(lo, hi)) < 4 * spacing:
        raise t.fail("spacing", spacing, "is too coarse for the domain: need at least 4 particles "
                     f"across its smallest side ({min(b - a for a, b in zip(lo, hi)):g} m)")
    n_est = math.prod((b - a) / spacing for a, b in zip(lo, hi))
    if n_est > 2e8:
        raise t.fail("spacing", spacing, f"gives ~{n_est:.3g} particles over the domain; at most 2e8 "
                     "on one machine (use mpiexec and a decomposition for more)")
    coord = "[x, z]" if dim == 2 else "[x, y, z]"

    def boxes(key):
        out = []
        for b in t.tables(key):
            out.append(check_box(b, "min", "max", dim))
            b.done()
        return tuple(out)

    fluid = boxes("fluid")
    obstacles = boxes("obstacles")
    buildings = []
    faces = BUILDING_FACES if dim == 3 else ("west", "east", "roof")
    for b in t.tables("buildings"):
        name = b.string("name", required=True)
        bl, bh = check_box(b, "min", "max", dim)
        wall = b.number("wall", required=True, gt=0, unit="m")
        if 2 * wall >= min(h - l for l, h in zip(bl, bh)):
            raise b.fail("wall", wall, "must be less than half the building's smallest side")
        if wall < spacing:
            raise b.fail("wall", wall, f"is thinner than one particle spacing ({spacing:g} m)")
        openings = []
        for o in b.tables("openings"):
            face = o.choice("face", faces, required=True)
            ol = o.numbers("min", dim, required=True)
            oh = o.numbers("max", dim, required=True)
            normal = {"west": 0, "east": 0, "south": 1, "north": 1, "roof": dim - 1}[face]
            for i, (a, c) in enumerate(zip(ol, oh)):
                # along the face's normal a zero-thickness opening means "through the wall"
                if c < a or (c == a and i != normal):
                    raise o.fail("max", list(oh), f"must exceed min = {list(ol)} across the "
                                 f"{face} face (component {i}: {c:g} <= {a:g})")
            o.done()
            openings.append({"face": face, "min": ol, "max": oh})
        inner = []
        for w in b.tables("inner_walls"):
            wl, wh = check_box(w, "min", "max", dim)
            w.done()
            inner.append({"min": wl, "max": wh})
        b.done()
        if any(x.name == name for x in buildings):
            raise b.fail("name", name, "building names must be unique")
        buildings.append(Building(name, bl, bh, wall, frozen(openings), frozen(inner)))

    terrain = None
    tt = t.table("terrain")
    if tt is not None:
        if tt.has("file"):
            import numpy as np
            var = tt.string("variable", default="z")
            ds, path = _open_netcdf(tt, "file", base, [var])
            finite = bool(np.all(np.isfinite(ds[var].values)))
            ds.close()
            if not finite:
                raise SceneError(f"[{tt.path}] {path.name}: variable '{var}' holds NaN values")
            terrain = {"file": str(path), "variable": var}
        else:
            terrain = {"slope": tt.number("slope", required=True, gt=0, le=10),
                       "shore_x": tt.number("shore_x", default=0.0)}
        tt.done()
    faces_allowed = FACES_3D if dim == 3 else FACES_2D
    open_faces = t.strings("open", faces_allowed, default=["top"])
    alpha = t.number("alpha", default=0.0002, ge=0, le=NEARSHORE_ALPHA_MAX)
    nu = t.number("nu", default=1e-6, ge=0, unit="m^2/s")
    kernel = t.choice("kernel", KERNELS, default="wendland")
    cfl = t.number("cfl", default=None, gt=0, le=NEARSHORE_MAX_CFL)
    dt = t.number("dt", default=None, gt=0, unit="s")
    # dt = pressure_cfl h / sqrt(g H) (EISPHParams.pressure_cfl); 0.1 is the stability limit
    pressure_cfl = t.number("pressure_cfl", default=None, gt=0, le=0.1)
    shifting = t.boolean("shifting", False)
    sps = t.boolean("sps", False)
    sps_cs = t.number("sps_cs", default=0.12, gt=0, le=0.5)
    # walls made as the water comes near pay off where there is terrain or a building to skip
    walls = t.choice("walls", WALL_MODES,
                     default="expanding" if (terrain or buildings) else "up_front")
    # "following": the terrain's wall particles (and the water's first layer) lie on the
    # DEM, not on the lattice's staircase (nearshore.walls.Lattice.follow_terrain)
    terrain_walls = t.choice("terrain_walls", ("lattice", "following"), default="lattice")
    # the log-law bed stress on the first fluid layer (EISPHParams.wall_function); off where
    # the references are frictionless (shallow water with manning_n = 0, the run-up law)
    wall_function = t.boolean("wall_function", True)
    d = t.table("decomposition")
    decomp = Decomposition()
    if d is not None:
        decomp = Decomposition(nx=d.integer("nx", default=1, ge=1), ny=d.integer("ny", default=1, ge=1),
                               balance_every=d.integer("balance_every", default=50, ge=1),
                               balance=d.choice("balance", ("time", "count", "off"), default="time"))
        if dim == 2 and decomp.ny != 1:
            raise d.fail("ny", decomp.ny, "must be 1 in 2D (the slice grid cuts x only)")
        d.done()
    names = {b.name for b in buildings}
    probes = []
    for p in t.tables("probes"):
        pname = p.string("name", required=True)
        kind = p.choice("kind", PROBE_KINDS, default="pressure")
        if kind == "force":
            bname = p.string("building", required=True)
            if bname not in names:
                raise p.fail("building", bname, "no such building; buildings here: "
                             + (", ".join(sorted(names)) or "none"))
            face = p.choice("face", faces, required=True)      # 2D: west, east, roof
            probes.append(Probe(pname, kind, building=bname, face=face))
        else:
            n = dim if kind == "pressure" else dim - 1
            at = p.numbers("at", n, required=True)
            for i, v in enumerate(at):
                axis = (lo[i], hi[i])
                if not axis[0] <= v <= axis[1]:
                    raise p.fail("at", list(at), f"lies outside the nearshore domain {list(lo)} .. "
                                 f"{list(hi)}; points are {coord}")
            extra = {}
            if kind == "pressure":
                extra["bandwidth_hz"] = p.number("bandwidth_hz", default=None, gt=0, unit="Hz")
                nrm = p.numbers("normal", dim, default=None)
                if nrm is not None and not any(nrm):
                    raise p.fail("normal", list(nrm), "must be a non-zero vector (out of the "
                                 "wall into the water)")
                extra["normal"] = tuple(nrm) if nrm is not None else None
            probes.append(Probe(pname, kind, at=at, **extra))
        p.done()
        if sum(q.name == pname for q in probes) > 1:
            raise p.fail("name", pname, "probe names must be unique")
    snap = t.number("snapshot_every", default=None, gt=0, unit="s")
    fields = t.strings("fields", ("position", "velocity", "pressure", "density", "kind", "id",
                                  "rank", "mass", "load_pressure"),
                       default=None) or Nearshore.fields
    ck = t.number("checkpoint_every", default=None, gt=0, unit="s")
    t.done()
    near = Nearshore(spacing=spacing, domain_min=lo, domain_max=hi, dimension=dim, fluid=fluid,
                     obstacles=obstacles, buildings=tuple(buildings),
                     terrain=frozen(terrain) if terrain else None, open=open_faces, alpha=alpha,
                     nu=nu, kernel=kernel, cfl=cfl, dt=dt, pressure_cfl=pressure_cfl,
                     shifting=shifting, sps=sps,
                     sps_cs=sps_cs, walls=walls, terrain_walls=terrain_walls, wall_function=wall_function, decomposition=decomp, probes=tuple(probes), snapshot_every=snap,
                     fields=tuple(fields), checkpoint_every=ck)
    # a pressure probe inside a solid reads no water, or the far side of a wall: refused
    from .site import check_probe_sites
    check_probe_sites(near, t)
    return near


def _loads(t: Table, near: Nearshore | None) -> Loads:
    if near is None:
        raise SceneError("[loads] needs a [nearshore] section: the loads come from its wall pressures")
    names = {b.name for b in near.buildings}
    buildings = t.strings("buildings", default=None)
    if not buildings:
        raise SceneError("[loads] buildings is missing or empty: name the buildings to load; "
                         "buildings here: " + (", ".join(sorted(names)) or "none"))
    for b in buildings:
        if b not in names:
            raise t.fail("buildings", list(buildings), f"'{b}' is not a nearshore building; "
                         "buildings here: " + (", ".join(sorted(names)) or "none"))
    if near.dimension != 3:
        raise t.fail("buildings", list(buildings), "loads need a 3D nearshore model (dimension = 3)")
    m = t.table("material", required=True)
    E = m.number("E", required=True, gt=0, unit="Pa")
    nu = m.number("nu", required=True, gt=-1, lt=0.5)
    m.done()
    order = t.integer("order", default=2, choices=(1, 2))
    size = t.number("mesh_size", default=None, gt=0, unit="m")
    spike = t.number("spike_duration", default=0.05, gt=0, unit="s")
    cd = t.number("Cd", default=2.0, gt=0)
    # which face force loads the structure (cases.stage_loads.FACE_FORCES)
    face_force = t.choice("face_force", ("wall", "fluid"), default="wall")
    t.done()
    # the structural mesh is cheap to make and its limits (wall thickness against element
    # size, openings on their faces) are the user's to fix: check it before anything runs
    from coupling.structure import building_mesh_from_scene
    for b in near.buildings:
        if b.name in buildings:
            try:
                building_mesh_from_scene(b.as_dict(), size=size, order=order)
            except ValueError as err:
                raise SceneError(f"[loads] building '{b.name}' cannot be meshed "
                                 f"(order = {order}, mesh_size = {size}): {err}") from None
    return Loads(buildings=tuple(buildings), E=E, nu=nu, order=order, mesh_size=size,
                 spike_duration=spike, Cd=cd, face_force=face_force)


def replace(obj, **kw):
    return dataclasses.replace(obj, **kw)
