"""Cell-linked lists give exactly the brute-force neighbour sets."""
import numpy as np
import pytest

from nearshore.neighbours import CellList, cell_order, count_neighbours


@pytest.mark.parametrize("dim", [2, 3])
def test_cell_list_counts_match_brute_force(dim):
    rng = np.random.default_rng(3)
    n = 400 if dim == 2 else 600
    pos = rng.uniform(0, 1, (n, dim))
    radius = 0.13
    cells = CellList(dim, radius)
    cells.build(pos, n)
    out = np.zeros(n, dtype=np.int64)
    count_neighbours(pos, n, dim, cells.lo, cells.inv_cs, cells.nc, cells.cell_start,
                     cells.sorted_idx, radius, out)
    d = np.linalg.norm(pos[:, None, :] - pos[None, :, :], axis=2)
    brute = (d < radius).sum(axis=1) - 1
    assert np.array_equal(out, brute)


def test_cells_are_reused_and_order_sorts_by_cell():
    rng = np.random.default_rng(4)
    pos = rng.uniform(0, 1, (300, 2))
    cells = CellList(2, 0.1)
    cells.build(pos, 300)
    arr = cells.sorted_idx
    cells.build(pos[:200], 200)       # smaller: no regrowth
    assert cells.sorted_idx is arr
    perm = cell_order(cells)
    assert sorted(perm) == list(range(200))
    c = cells.cell_of[perm]
    assert np.all(np.diff(c) >= 0)


def test_cell_reorder_permutes_only_the_owned_particles():
    """Ghosts (rows [n_owned, n)) keep their rows when the solver reorders by cell."""
    from nearshore.eisph import EISPH, EISPHParams
    from nearshore.setup import build_particles
    P = build_particles(2, 0.02, [0, 0], [0.2, 0.2], fluid=[{"min": [0, 0], "max": [0.2, 0.1]}])
    P.n_owned = P.n - 10
    ghost_ids = P.id[P.n_owned:P.n].copy()
    rng = np.random.default_rng(1)
    perm = rng.permutation(P.n_owned)
    P.reorder(perm)                     # scramble the owned part, so the reorder has work
    EISPH(P, EISPHParams(2, 0.02)).step()
    assert np.array_equal(P.id[P.n_owned:P.n], ghost_ids)
    assert sorted(P.id[:P.n_owned].tolist()) == sorted(set(range(P.n)) - set(ghost_ids.tolist()))


def _column_with_and_without_the_list(dim, steps, reorder_every, between):
    """A column collapsing in a tank, stepped with the neighbour list on and off;
    ``between(k, P, s)`` runs before step k.  Returns per run the state ordered by id
    (positions, velocities, pressures, densities) and the list's counters (refilled, reused)."""
    from nearshore.eisph import EISPH, EISPHParams
    from nearshore.setup import build_particles
    dx = 0.02 if dim == 2 else 0.04
    hi = [0.6, 0.4] if dim == 2 else [0.6, 0.24, 0.4]
    fl = [0.2, 0.3] if dim == 2 else [0.2, 0.24, 0.3]
    runs = []
    for use in (True, False):
        P = build_particles(dim, dx, [0] * dim, hi, fluid=[{"min": [0] * dim, "max": fl}],
                            hydrostatic=False)
        s = EISPH(P, EISPHParams(dim, dx, neighbour_list=use, reorder_every=reorder_every))
        for k in range(steps):
            between(k, P, s)
            s.step()
        o = np.argsort(P.id[: P.n])
        runs.append(((P.position[: P.n][o], P.velocity[: P.n][o], P.pressure[: P.n][o],
                      P.density[: P.n][o]), (s.nlist.refilled, s.nlist.reused)))
    return runs


def _agree_to_round_off(runs):
    # the sums run in another order with the list (measured: at most 7.4e-16 of the largest
    # value after 24-25 steps).  That the list holds every pair is the brute-force tests' to
    # show: a pair that enters the support between r* and r^{n+1} does so at q ~ 2, where the
    # kernel is ~0, so these runs do not see a list without its skin
    for a, b in zip(runs[0][0], runs[1][0]):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-13 * np.abs(b).max())


@pytest.mark.parametrize("dim", [2, 3])
def test_neighbour_list_with_and_without_gives_the_same_steps(dim):
    """The density pass's list (with its overflow refills and a cell reorder on the way)
    holds the same neighbours as the search, and the next step's predictor reads it where it
    still holds.  Not bit for bit: with the list the grid's cells reach the skin too and the
    predictor sums in the order of the last step's search, so the sums differ in order only
    (round-off: at most 6e-16 of the largest value here)."""
    def shrink_rooms(k, P, s):
        if s.prm.use_neighbour_list and k in (10, 17):
            s.nlist.count[:9] = 0       # rooms too small for a few: the refill path

    runs = _column_with_and_without_the_list(dim, 25, 7, shrink_rooms)   # neighbourhoods change
    _agree_to_round_off(runs)
    (refilled, reused), (_, reused_off) = runs[0][1], runs[1][1]
    assert refilled > 0                 # the refill path was taken
    assert reused >= 15                 # the predictor read the list (not after a reorder)
    assert reused_off == 0


def test_density_pass_writes_the_brute_force_neighbour_sets():
    """Fluid particles list every j != i within 2h + skin, walls only their non-wall
    neighbours."""
    from nearshore.eisph import EISPH, EISPHParams
    from nearshore.particles import WALL
    from nearshore.setup import build_particles
    dx = 0.02
    P = build_particles(2, dx, [0, 0], [0.3, 0.3], fluid=[{"min": [0, 0], "max": [0.3, 0.15]}],
                        hydrostatic=False)
    rng = np.random.default_rng(5)
    f = P.kind[: P.n] != WALL
    P.position[: P.n][f] += rng.uniform(-0.2, 0.2, (f.sum(), 2)) * dx
    s = EISPH(P, EISPHParams(2, dx, g=0.0, nu=0.0, alpha=0.0, neighbour_list=True))
    s.step(1e-3)                        # at rest, p = 0: r* = r
    n, x, kind, nl = P.n, s.xs[: P.n], P.kind[: P.n], s.nlist
    d = np.linalg.norm(x[:, None, :] - x[None, :, :], axis=2)
    assert s.skin > 0
    near = (d < 2 * s.h + s.skin) & ~np.eye(n, dtype=bool)
    near[kind == WALL] &= (kind != WALL)[None, :]
    for i in range(n):
        got = nl.index[nl.start[i]: nl.start[i] + nl.count[i]]
        assert sorted(got.tolist()) == np.flatnonzero(near[i]).tolist()


def test_the_list_holds_the_pairs_within_2h_first_each_part_in_search_order():
    """The passes at r* read only a room's first part, NeighbourList.near (no distance test
    there): it must be exactly the j within 2h, in the order a search visits them (the sums
    keep their order); the skin's j follow, in that order too. A search visits the cells in
    increasing index, so its order is that of the grid's sorted ids. Rooms made too small
    for some (the refill path) are checked as well."""
    from nearshore.eisph import EISPH, EISPHParams
    from nearshore.particles import WALL
    from nearshore.setup import build_particles
    dx = 0.02
    P = build_particles(3, dx, [0, 0, 0], [0.2, 0.14, 0.2],
                        fluid=[{"min": [0, 0, 0], "max": [0.2, 0.14, 0.1]}], hydrostatic=False)
    rng = np.random.default_rng(7)
    f = P.kind[: P.n] != WALL
    P.position[: P.n][f] += rng.uniform(-0.2, 0.2, (f.sum(), 3)) * dx
    s = EISPH(P, EISPHParams(3, dx, g=0.0, nu=0.0, alpha=0.0, neighbour_list=True))
    s.step(1e-3)                        # at rest, p = 0: r* = r
    some = np.flatnonzero(P.kind[: P.n] != WALL)[:40]
    s.nlist.count[some] = 3             # too small rooms for 40: refilled in the next step
    s.step(1e-3)
    assert s.nlist.refilled >= 40
    n, x, kind, nl = P.n, s.xs[: P.n], P.kind[: P.n], s.nlist
    d2 = ((x[:, None, :] - x[None, :, :]) ** 2).sum(axis=2)
    listed = (d2 < (2 * s.h + s.skin) ** 2) & ~np.eye(n, dtype=bool)
    listed[kind == WALL] &= (kind != WALL)[None, :]
    within = listed & (d2 < 4 * s.h * s.h)
    rank = np.empty(n, dtype=np.int64)
    walls_known = s.nlist.walls_kept(s.xs, P.kind, n, P.n_owned) > 0
    for i in range(n):
        grid = s.others if (walls_known and kind[i] == WALL) else s.grid
        ids = grid.sorted_idx[: grid.n]
        rank[ids] = np.arange(ids.size)
        k0, m, c = nl.start[i], nl.near[i], nl.count[i]
        first, skin = nl.index[k0: k0 + m], nl.index[k0 + m: k0 + c]
        assert sorted(first.tolist()) == np.flatnonzero(within[i]).tolist(), i
        assert sorted(skin.tolist()) == np.flatnonzero(listed[i] & ~within[i]).tolist(), i
        assert np.all(np.diff(rank[first]) > 0) and np.all(np.diff(rank[skin]) > 0), i


def test_a_list_that_holds_has_every_pair_within_2h_at_the_new_positions():
    """NeighbourList.holds: after a step of a collapsing column, the list written at r* holds
    (every row moved less than skin/2) and contains every j within 2h of each non-wall i at
    r^{n+1}, by brute force; a row moved by more than skin/2, a row added, or a wall row
    turned fluid, and it no longer holds."""
    from nearshore.eisph import EISPH, EISPHParams
    from nearshore.particles import FLUID, WALL
    from nearshore.setup import build_particles
    dx = 0.02
    P = build_particles(2, dx, [0, 0], [0.4, 0.4], fluid=[{"min": [0, 0], "max": [0.15, 0.3]}],
                        hydrostatic=False)
    s = EISPH(P, EISPHParams(2, dx, reorder_every=0))
    for _ in range(30):
        s.step()
    n, nl, x, kind = P.n, s.nlist, P.position[: P.n], P.kind[: P.n]
    moved = np.linalg.norm(x - s.xs[:n], axis=1).max()
    assert 0 < moved < 0.5 * s.skin
    assert nl.holds(P.position, P.kind, n, P.n_owned, s.skin)
    d = np.linalg.norm(x[:, None, :] - x[None, :, :], axis=2)
    for i in np.flatnonzero(kind != WALL):
        got = set(nl.index[nl.start[i]: nl.start[i] + nl.count[i]].tolist())
        want = set(np.flatnonzero((d[i] < 2 * s.h) & (np.arange(n) != i)).tolist())
        assert want <= got
    i = int(np.flatnonzero(kind == FLUID)[0])
    keep = P.position[i].copy()
    P.position[i, 0] += 0.51 * s.skin
    assert not nl.holds(P.position, P.kind, n, P.n_owned, s.skin)
    P.position[i] = keep
    assert not nl.holds(P.position, P.kind, n + 1, P.n_owned, s.skin)   # a ghost, not appended
    assert nl.holds(P.position, P.kind, n + 1, n + 1, s.skin) == n      # appended: the rows before
    w = int(np.flatnonzero(kind == WALL)[0])
    P.kind[w] = FLUID
    assert not nl.holds(P.position, P.kind, n, P.n_owned, s.skin)
    P.kind[w] = WALL
    assert nl.holds(P.position, P.kind, n, P.n_owned, s.skin)
    nl.forget()
    assert not nl.holds(P.position, P.kind, n, P.n_owned, s.skin)


def test_the_neighbour_loop_is_written_once():
    # every kernel walks its neighbours through nearshore.neighbours (cell_rows/cell_row,
    # neighbour_rows/row_span): no module retypes the cell-range loop
    import pathlib
    import re

    import nearshore
    copied = re.compile(r"for c[zy] in range\(|cs\[c\w* \+ x1 - x0\]|cell_start\[c \+ 1\]")
    here = pathlib.Path(nearshore.__file__).parent
    found = {f.name: [n + 1 for n, ln in enumerate(f.read_text().splitlines()) if copied.search(ln)]
             for f in sorted(here.glob("*.py")) if f.name != "neighbours.py"}
    assert not {k: v for k, v in found.items() if v}, found
    src = (here / "neighbours.py").read_text()
    assert "def cell_rows(" in src and "def row_span(" in src


def test_a_walls_sums_over_walls_are_kept_while_the_walls_stay():
    """density with walls_known (the walls' sums over walls from the last pass, a wall then
    searching only the other particles) gives the densities and lists of a full search, to
    round-off; NeighbourList.walls_kept says no as soon as a wall row moves (by 1e-12 m), a
    row goes, a ghost row becomes owned, or a fluid row becomes a wall, and keeps the rows
    before an appended one."""
    from nearshore.eisph import EISPH, EISPHParams
    from nearshore.forms import FREE_SURFACE_FORMS
    from nearshore.kernels import SUPPORT
    from nearshore.particles import FLUID, WALL
    from nearshore.pressure import density
    from nearshore.setup import build_particles
    dx = 0.04
    P = build_particles(3, dx, [0, 0, 0], [0.6, 0.24, 0.4],
                        fluid=[{"min": [0, 0, 0], "max": [0.2, 0.24, 0.3]}], hydrostatic=False)
    s = EISPH(P, EISPHParams(3, dx, reorder_every=0))
    for _ in range(12):
        s.step()
    n, no, nl, prm = P.n, P.n_owned, s.nlist, s.prm
    assert nl.walls_kept(s.xs, P.kind, n, n)
    s.grid.build(s.xs, n)
    s.others.build(s.xs, n, P.kind, WALL)
    o = s.others
    assert o.n == int((P.kind[:n] != WALL).sum())
    got = []
    for known in (0, 1):
        rho = np.zeros(n)
        free = np.zeros(n, dtype=np.int8)
        nl.plan(no)
        density(s.xs, P.kind, P.mass, no, 3, *s._cell_args(), s.h, s.kid, prm.rho0,
                prm.free_surface_threshold, 1.0 / s.lattice_sum, s.lattice_m,
                FREE_SURFACE_FORMS[prm.free_surface][0], rho, free, s.cmat, 0,
                nl.start, nl.count, nl.near, nl.index, 1, SUPPORT * s.h + s.skin,
                o.lo, o.inv_cs, o.nc, o.cell_start, o.sorted_idx, s.rho_w, known)
        assert nl.overflowed(no).size == 0
        got.append((rho, [sorted(nl.index[nl.start[i]: nl.start[i] + nl.count[i]].tolist())
                          for i in range(no)]))
    wall = P.kind[:no] == WALL
    assert wall.sum() > 1000 and (got[0][0][wall] > 0).all()
    np.testing.assert_allclose(got[1][0], got[0][0], rtol=1e-14, atol=0)
    assert got[1][1] == got[0][1]
    w = int(np.flatnonzero(wall)[0])
    keep = s.xs[w].copy()
    s.xs[w, 0] += 1e-12
    assert not nl.walls_kept(s.xs, P.kind, n, n)
    s.xs[w] = keep
    assert nl.walls_kept(s.xs, P.kind, n, n)
    x1 = np.vstack([s.xs[:n], [[0.3, 0.1, 0.1]]])          # a row appended: the rows before
    assert nl.walls_kept(x1, np.append(P.kind[:n], np.int8(WALL)), n + 1, n + 1) == n
    nl.remember(s.xs, P.kind, n, n - 5)           # remembered with 5 ghosts, now owned
    assert not nl.walls_kept(s.xs, P.kind, n, n)
    nl.remember(s.xs, P.kind, n, n)
    assert not nl.walls_kept(s.xs, P.kind, n - 1, n - 1)           # a row gone
    f = int(np.flatnonzero(P.kind[:n] == FLUID)[0])
    P.kind[f] = WALL
    assert not nl.walls_kept(s.xs, P.kind, n, n)


@pytest.mark.parametrize("dim", [2, 3])
def test_rows_appended_between_steps_leave_the_kept_list_and_walls_right(dim):
    """Fluid dropped in and wall rows added between steps (as the inflow and the expanding
    walls do): the predictor reads the list for the rows before them and searches the appended
    ones, the walls' sums take the new walls in (walls_extend), and the run agrees with the
    list off to round-off."""
    from nearshore.particles import FLUID, WALL
    dx = 0.02 if dim == 2 else 0.04

    built = {}

    def drop_in(k, P, s):
        if k == 0:                  # the walls as built, before any is added
            built["walls"] = P.position[: P.n][P.kind[: P.n] == WALL].copy()
        if k % 3 != 1:
            return
        m = float(P.mass[0])
        top = np.full(dim, 0.1)
        top[-1] = 0.3 + dx
        top[0] = 0.05 + 0.3 * dx * k
        P.add(top, kind=FLUID, mass=m)
        # a wall row under the floor's lowest layer, among the walls
        floor = built["walls"]
        w = floor[np.argmin(floor[:, -1])].copy()
        w[0] = 0.3 + 0.5 * dx * k
        w[-1] -= dx
        P.add(w, kind=WALL, mass=m)

    runs = _column_with_and_without_the_list(dim, 24, 0, drop_in)
    _agree_to_round_off(runs)
    assert runs[0][1][1] >= 20      # the list read on the steps after an addition too
