"""Where the nested grids lie: each nest's cells, snapped to its parent's, and the refusals.

A nest refines a rectangle of its parent's cells by an integer ``ratio`` r (3 by default): it
covers the parent cells whose centres lie in its ``extent = [x0, x1, y0, y1]`` (m, both ends
included; an edge between the parent's outer cell face and its outermost centre counts as on
the parent's edge), edge to edge, so each parent cell under it holds exactly r x r of its cells and the
parent's cell faces along its edge are the nest's.  Its nodes (cell centres) are

    x_k = X0 + (k + 1/2) dx / r,   k = 0 .. r (i1 - i0 + 1) - 1,   X0 = x_parent[i0] - dx/2

(likewise in y), dx the parent's cell.  A level's sides are ``"nest"`` (ghost cells fed by the
parent, ``offshore.nesting``) or, where the nest's edge lies on its parent's wall, ``"wall"``
(a channel's side walls: the nest spans the channel).

Refused (``NestError``: names the nest, the key, the value and what is allowed):

* a ratio that is not an integer >= 2;
* a name that is not a unique identifier ([A-Za-z0-9_-], it names ``offshore_<name>.nc``);
* a parent that is not another nest's name, or a chain of parents that loops;
* an extent that holds no parent cell centre or leaves the parent;
* fewer than MIN_CELLS parent cells across;
* an edge closer than MARGIN parent cells to the parent's edge (the ghost cells are
  interpolated from the parent's cells outside the nest and their neighbours), unless it lies
  on the parent's edge and that edge is a wall;
* siblings that overlap or come closer than MARGIN parent cells (the parent cells between them
  must be the parent's own, not another nest's average, for the refluxing to conserve water).
"""
from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Mapping, Sequence

import numpy as np

__all__ = ["LevelGeometry", "NestError", "nest_layout", "MARGIN", "MIN_CELLS", "SIDES"]

MARGIN = 3        # parent cells between a nest's edge and its parent's edge or a sibling
MIN_CELLS = 2     # parent cells across a nest, each way
SIDES = ("west", "east", "south", "north")
_NAME = re.compile(r"^[A-Za-z0-9_-]+$")


class NestError(ValueError):
    """A nest that cannot be laid out; ``index`` is its position in the list, ``key`` the key."""

    def __init__(self, index: int, key: str, value, allowed: str):
        self.index, self.key, self.value, self.allowed = index, key, value, allowed
        super().__init__(f"nests[{index}] {key} = {value!r}: {allowed}")


@dataclasses.dataclass(frozen=True)
class LevelGeometry:
    """One level of the hierarchy: the base grid (index 0, ``parent`` None) or a nest.

    ``i0 .. i1``, ``j0 .. j1``: the parent cells it covers (inclusive); ``sides``: per side of
    ``SIDES``, ``"nest"``, ``"wall"`` or (base) its boundary kind."""

    name: str
    parent: int | None
    ratio: int
    depth: int
    dx: float
    x0: float
    y0: float
    nx: int
    ny: int
    i0: int = 0
    i1: int = 0
    j0: int = 0
    j1: int = 0
    sides: tuple[str, ...] = ("wall", "wall", "wall", "wall")

    @property
    def x(self) -> np.ndarray:
        return self.x0 + self.dx * np.arange(self.nx)

    @property
    def y(self) -> np.ndarray:
        return self.y0 + self.dx * np.arange(self.ny)

    @property
    def cells(self) -> int:
        return self.nx * self.ny

    @property
    def node_extent(self) -> tuple[float, float, float, float]:
        """[x of the first node, x of the last, y first, y last] (m)."""
        return (self.x0, self.x0 + (self.nx - 1) * self.dx,
                self.y0, self.y0 + (self.ny - 1) * self.dx)

    @property
    def cell_extent(self) -> tuple[float, float, float, float]:
        """The area its cells cover, face to face (m)."""
        a, b, c, d = self.node_extent
        h = 0.5 * self.dx
        return (a - h, b + h, c - h, d + h)

    def covers(self, x, y) -> np.ndarray:
        """Whether points lie within its node box (bilinear interpolation needs four nodes);
        exact comparisons against ``x``, ``y`` (a point a rounding error outside reads the
        parent)."""
        xs, ys = self.x, self.y
        x, y = np.asarray(x, float), np.asarray(y, float)
        return (x >= xs[0]) & (x <= xs[-1]) & (y >= ys[0]) & (y <= ys[-1])


def base_geometry(extent, dx: float, boundaries: Mapping[str, str] | None = None) -> LevelGeometry:
    """The base grid of ``offshore.bathymetry.make_grid(extent, dx)``: nodes from the extent's
    corner, ``round(span / dx) + 1`` of them."""
    x0, x1, y0, y1 = (float(v) for v in extent)
    nx = int(round((x1 - x0) / dx)) + 1
    ny = int(round((y1 - y0) / dx)) + 1
    b = dict(boundaries or {})
    return LevelGeometry("base", None, 1, 0, float(dx), x0, y0, nx, ny, 0, nx - 1, 0, ny - 1,
                         tuple(b.get(s, "wall") for s in SIDES))


def _number(i, key, v):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise NestError(i, key, v, "must be a finite number")
    return float(v)


def nest_layout(base: LevelGeometry, nests: Sequence[Mapping]) -> list[LevelGeometry]:
    """The levels: ``base`` first, then the nests, each after its parent.

    ``nests``: mappings with ``name``, ``extent`` [x0, x1, y0, y1], optional ``ratio`` (3) and
    ``parent`` (a nest's name; the base grid if absent or None).  Raises NestError."""
    names: dict[str, int] = {}
    for i, n in enumerate(nests):
        name = n.get("name")
        if not isinstance(name, str) or not _NAME.match(name):
            raise NestError(i, "name", name, "must be a name of letters, digits, '_' or '-' "
                            "(it names the output offshore_<name>.nc)")
        if name in names or name == "base":
            raise NestError(i, "name", name, "nest names must be unique and not 'base'")
        names[name] = i
        ratio = n.get("ratio", 3)
        if isinstance(ratio, bool) or not isinstance(ratio, (int, float)) or \
                not float(ratio).is_integer() or ratio < 2:
            raise NestError(i, "ratio", ratio, "must be an integer >= 2 (each parent cell holds "
                            "ratio x ratio of the nest's cells)")
        ext = n.get("extent")
        if not isinstance(ext, (list, tuple)) or len(ext) != 4:
            raise NestError(i, "extent", ext, "must be [x0, x1, y0, y1] in metres")
        e = [_number(i, "extent", v) for v in ext]
        if not (e[0] < e[1] and e[2] < e[3]):
            raise NestError(i, "extent", list(ext), "must have x0 < x1 and y0 < y1")
    parents: dict[int, int | None] = {}
    for i, n in enumerate(nests):
        p = n.get("parent")
        if p is None:
            parents[i] = None
        elif p not in names or names[p] == i:
            raise NestError(i, "parent", p, "must name another nest (" + (
                ", ".join(k for k in names if names[k] != i) or "there is none") +
                "); leave it out for the base grid")
        else:
            parents[i] = names[p]
    # parents before children; a loop never reaches the base
    order: list[int] = []
    state = dict.fromkeys(range(len(nests)), 0)

    def visit(i, chain):
        if state[i] == 2:
            return
        if state[i] == 1:
            raise NestError(i, "parent", nests[i].get("parent"),
                            "the parents form a loop (" + " -> ".join(
                                nests[k]["name"] for k in chain + [i]) + ")")
        state[i] = 1
        if parents[i] is not None:
            visit(parents[i], chain + [i])
        state[i] = 2
        order.append(i)

    for i in range(len(nests)):
        visit(i, [])
    levels = [base]
    index_of = {None: 0}
    for i in order:
        n = nests[i]
        parent = levels[index_of[parents[i]]]
        geom = _place(i, n, parent, index_of[parents[i]])
        index_of[i] = len(levels)
        levels.append(geom)
    _check_siblings(levels, nests, order)
    return levels


def _place(i: int, n: Mapping, parent: LevelGeometry, parent_index: int) -> LevelGeometry:
    r = int(n.get("ratio", 3))
    x0, x1, y0, y1 = (float(v) for v in n["extent"])
    dxp = parent.dx
    tol = 1e-9
    # the parent cells whose centres lie in [x0, x1] x [y0, y1]
    i0 = math.ceil((x0 - parent.x0) / dxp - tol)
    i1 = math.floor((x1 - parent.x0) / dxp + tol)
    j0 = math.ceil((y0 - parent.y0) / dxp - tol)
    j1 = math.floor((y1 - parent.y0) / dxp + tol)
    px0, px1, py0, py1 = parent.node_extent
    cx0, cx1, cy0, cy1 = parent.cell_extent
    t = 1e-9 * max(1.0, abs(cx0), abs(cx1), abs(cy0), abs(cy1))
    if x0 < cx0 - t or x1 > cx1 + t or y0 < cy0 - t or y1 > cy1 + t:
        raise NestError(i, "extent", list(n["extent"]), f"leaves its parent "
                        f"'{parent.name}', whose cells cover x {cx0:g} .. {cx1:g}, y {cy0:g} .. "
                        f"{cy1:g} m")
    # an edge between the parent's outer cell face and its first cell centre: on that edge
    i0, j0 = max(i0, 0), max(j0, 0)
    i1, j1 = min(i1, parent.nx - 1), min(j1, parent.ny - 1)
    if i1 - i0 + 1 < MIN_CELLS or j1 - j0 + 1 < MIN_CELLS:
        raise NestError(i, "extent", list(n["extent"]), f"covers {max(i1 - i0 + 1, 0)} x "
                        f"{max(j1 - j0 + 1, 0)} cell centres of its parent '{parent.name}' "
                        f"(dx = {dxp:g} m); at least {MIN_CELLS} each way")
    gaps = {"west": i0, "east": parent.nx - 1 - i1, "south": j0, "north": parent.ny - 1 - j1}
    sides = []
    for k, side in enumerate(SIDES):
        gap = gaps[side]
        if gap == 0 and parent.sides[k] == "wall":
            sides.append("wall")
            continue
        if gap < MARGIN:
            wall_at = {"west": f"x0 <= {px0:g}", "east": f"x1 >= {px1:g}",
                       "south": f"y0 <= {py0:g}", "north": f"y1 >= {py1:g}"}[side]
            what = (f"its {side} edge lies on the parent's {side} edge, which is "
                    f"'{parent.sides[k]}' (a nest may share only a wall)" if gap == 0 else
                    f"its {side} edge lies {gap} parent cell(s) from the parent's "
                    f"(the parent's first cell centre there: {wall_at} m puts it on that "
                    f"edge)")
            raise NestError(i, "extent", list(n["extent"]), f"{what}; keep at least {MARGIN} "
                            f"parent cells ({MARGIN * dxp:g} m of '{parent.name}') between them, "
                            "or put the edge on a wall")
        sides.append("nest")
    dx = dxp / r
    X0 = parent.x0 + (i0 - 0.5) * dxp
    Y0 = parent.y0 + (j0 - 0.5) * dxp
    return LevelGeometry(str(n["name"]), parent_index, r, parent.depth + 1, dx, X0 + 0.5 * dx,
                         Y0 + 0.5 * dx, r * (i1 - i0 + 1), r * (j1 - j0 + 1), i0, i1, j0, j1,
                         tuple(sides))


def _check_siblings(levels, nests, order):
    where = {levels[k + 1].name: order[k] for k in range(len(order))}
    for a in range(1, len(levels)):
        for b in range(a + 1, len(levels)):
            la, lb = levels[a], levels[b]
            if la.parent != lb.parent:
                continue
            gap_x = max(lb.i0 - la.i1, la.i0 - lb.i1) - 1
            gap_y = max(lb.j0 - la.j1, la.j0 - lb.j1) - 1
            gap = max(gap_x, gap_y)
            if gap < MARGIN:
                i = max(where[la.name], where[lb.name])
                other = la.name if where[lb.name] == i else lb.name
                what = "overlaps" if gap < 0 else f"comes within {gap} parent cell(s) of"
                raise NestError(i, "extent", list(nests[i]["extent"]),
                                f"{what} its sibling '{other}'; siblings must keep at least "
                                f"{MARGIN} parent cells apart (merge them into one nest, or "
                                "move one)")
