"""Cell-linked lists for the SPH neighbour search (numba).

Particles are binned into cubic cells of edge ``cell_size`` (= the kernel support radius
2h) by a counting sort: ``cell_of[i]`` is the flat cell index, ``cell_start[c] ..
cell_start[c+1]`` the range of ``sorted_idx`` holding the particles of cell c.  Every pair
closer than the support lies in the same or an adjacent cell, so a gather loops over the
3^dim cells around the receiving particle, in rows of x-adjacent cells (contiguous in
``sorted_idx``): prange over receivers i, no two threads write the same i, and the
neighbour loop every kernel uses is written once here (``cell_rows``/``cell_row``, and
``neighbour_rows``/``row_span`` for the kernels that walk the density pass's list when it
is on).

Arrays are kept between builds and regrown only when too small (``CellList.build``).
In 2D the third cell dimension has one cell (nc[2] = 1), so the same loops serve both.
"""
from __future__ import annotations

import numpy as np
from numba import njit, prange

from .particles import WALL

_NO_KINDS = np.zeros(0, dtype=np.int8)      # CellList.build without a kind left out


@njit(cache=True)
def _bounds(pos, first, n, dim, out, kind, skip):
    """The box of rows first..n-1 (those of kind skip left out, skip >= 0) into out; their
    count."""
    for d in range(dim):
        out[0, d] = np.inf
        out[1, d] = -np.inf
    m = 0
    for i in range(first, n):
        if skip >= 0 and kind[i] == skip:
            continue
        m += 1
        for d in range(dim):
            x = pos[i, d]
            if x < out[0, d]:
                out[0, d] = x
            if x > out[1, d]:
                out[1, d] = x
    return m


@njit(cache=True, inline="always")
def cell_coord(x, lo, inv_cs, nc):
    c = int((x - lo) * inv_cs)
    if c < 0:
        return 0
    if c >= nc:
        return nc - 1
    return c


@njit(cache=True, inline="always")
def cells_of(x, i, dim, lo, inv_cs, nc, nr):
    """Cell ranges [x0, x1) x [y0, y1) x [z0, z1) within nr cells of particle i's cell."""
    cx = cell_coord(x[i, 0], lo[0], inv_cs, nc[0])
    cy = cell_coord(x[i, 1], lo[1], inv_cs, nc[1])
    zlo, zhi = 0, 1
    if dim == 3:
        cz = cell_coord(x[i, 2], lo[2], inv_cs, nc[2])
        zlo, zhi = max(cz - nr, 0), min(cz + nr + 1, nc[2])
    return (max(cx - nr, 0), min(cx + nr + 1, nc[0]), max(cy - nr, 0), min(cy + nr + 1, nc[1]),
            zlo, zhi)


# The neighbour loop, written once. A receiver i's candidates come in rows: one row of
# x-adjacent cells per (z, y) cell row around it, each a contiguous range of the sorted ids
# ``srt`` (cell_start[c] .. cell_start[c + x1 - x0]), or, with the density pass's list,
# one row, its range nidx[nst[i] .. nst[i] + ncnt[i]]. Every kernel walks them as
#
#     rows = neighbour_rows(x, i, dim, lo, inv_cs, nc, nr, use_list)
#     ids = nidx if use_list else srt
#     for rz in range(rows[5]):
#         for ry in range(rows[3]):
#             k_lo, k_hi = row_span(i, rz, ry, rows, use_list, nst, ncnt, cs, nc)
#             for kk in range(k_lo, k_hi):
#                 j = ids[kk]            # the kernel's pair physics
#
# (``cell_rows``/``cell_row`` for the kernels that have no list). z-major then y, as the
# nested cell loops ran, so sums keep their order.

@njit(cache=True, inline="always")
def beyond(x, i, dim, lo, inv_cs, nc, r):
    """Whether particle i lies farther than r from the box of a grid (along some axis)."""
    for d in range(dim):
        if x[i, d] < lo[d] - r or x[i, d] > lo[d] + nc[d] / inv_cs + r:
            return True
    return False


@njit(cache=True, inline="always")
def cell_rows(x, i, dim, lo, inv_cs, nc, nr):
    """(x0, x1, y0, ny, z0, nz): the nz x ny cell rows within nr cells of particle i, each
    the cells x0 .. x1 - 1 of one (z, y)."""
    x0, x1, y0, y1, z0, z1 = cells_of(x, i, dim, lo, inv_cs, nc, nr)
    return x0, x1, y0, y1 - y0, z0, z1 - z0


@njit(cache=True, inline="always")
def cell_row(rz, ry, rows, cs, nc):
    """[k_lo, k_hi) in the sorted ids of the cell row (rz, ry) of ``rows`` (``cell_rows``)."""
    x0, x1, y0, _, z0, _ = rows
    c = x0 + nc[0] * (y0 + ry + nc[1] * (z0 + rz))
    return cs[c], cs[c + x1 - x0]


@njit(cache=True, inline="always")
def neighbour_rows(x, i, dim, lo, inv_cs, nc, nr, use_list):
    """``cell_rows`` of particle i, or its one list row (1 x 1) when ``use_list``."""
    if use_list:
        return 0, 0, 0, 1, 0, 1
    return cell_rows(x, i, dim, lo, inv_cs, nc, nr)


@njit(cache=True, inline="always")
def row_span(i, rz, ry, rows, use_list, nst, ncnt, cs, nc):
    """[k_lo, k_hi) of row (rz, ry): into the list (nidx) or into the sorted ids (srt)."""
    if use_list:
        return nst[i], nst[i] + ncnt[i]
    return cell_row(rz, ry, rows, cs, nc)


# The density pass's list keeps each room in two parts: the j within 2h first, then the j
# of the skin (2h <= r < r_list), each in search order. The passes at the positions the list
# was written at (wall extrapolation, sweep, corrector) read the first part only
# (NeighbourList.near) and see the same pairs in the same order as a search would; the next
# step's predictor reads both. While a room is written the skin's j fill it from its end.

@njit(cache=True, inline="always")
def list_put(nidx, k0, room, m_near, m_skin, j, near):
    """Write j into room [k0, k0 + room) of nidx: after the m_near j within 2h if ``near``,
    else before the m_skin j of the skin at the room's end; nothing once the room is full
    (the caller counts on and refills the room: NeighbourList.overflowed). Returns the new
    (m_near, m_skin)."""
    if m_near + m_skin < room:
        if near:
            nidx[k0 + m_near] = j
        else:
            nidx[k0 + room - 1 - m_skin] = j
    if near:
        return m_near + 1, m_skin
    return m_near, m_skin + 1


@njit(cache=True, inline="always")
def list_close(nidx, k0, room, m_near, m_skin):
    """Move the skin's j (written backwards from the room's end) to follow the j within 2h,
    in search order; a room that overflowed is left to the refill."""
    if m_near + m_skin > room or m_skin == 0:
        return
    a = k0 + room - m_skin
    b = k0 + room - 1
    while a < b:
        t = nidx[a]
        nidx[a] = nidx[b]
        nidx[b] = t
        a += 1
        b -= 1
    src = k0 + room - m_skin
    dst = k0 + m_near
    if dst < src:
        for t in range(m_skin):
            nidx[dst + t] = nidx[src + t]


@njit(cache=True)
def build_cells(pos, first, n, dim, lo, inv_cs, nc, cell_of, cell_start, sorted_idx, kind, skip):
    """Counting sort of particles first..n-1 (those of kind skip left out, skip >= 0, and
    those before first: cell_of -1) into cells; fills cell_of[:n], cell_start[:ncell+1] and
    sorted_idx[:m] in place, m the particles binned."""
    ncell = nc[0] * nc[1] * nc[2]
    for c in range(ncell + 1):
        cell_start[c] = 0
    for i in range(n):
        if i < first or (skip >= 0 and kind[i] == skip):
            cell_of[i] = -1
            continue
        cx = cell_coord(pos[i, 0], lo[0], inv_cs, nc[0])
        cy = cell_coord(pos[i, 1], lo[1], inv_cs, nc[1])
        cz = 0
        if dim == 3:
            cz = cell_coord(pos[i, 2], lo[2], inv_cs, nc[2])
        c = cx + nc[0] * (cy + nc[1] * cz)
        cell_of[i] = c
        cell_start[c + 1] += 1
    for c in range(ncell):
        cell_start[c + 1] += cell_start[c]
    # second pass places particles; cell_start[c] is used as a cursor and restored after
    for i in range(n):
        c = cell_of[i]
        if c < 0:
            continue
        sorted_idx[cell_start[c]] = i
        cell_start[c] += 1
    for c in range(ncell, 0, -1):
        cell_start[c] = cell_start[c - 1]
    cell_start[0] = 0


class CellList:
    """Reusable cell grid.  ``build(pos, n)`` re-bins; arrays grow only when needed."""

    def __init__(self, dim: int, cell_size: float):
        if dim not in (2, 3):
            raise ValueError(f"dim={dim!r} is not allowed: use 2 or 3")
        if not cell_size > 0:
            raise ValueError(f"cell_size={cell_size!r} must be > 0")
        self.dim = dim
        self.cell_size = float(cell_size)
        self.inv_cs = 1.0 / self.cell_size
        self.lo = np.zeros(3)
        self.nc = np.ones(3, dtype=np.int64)
        self._bb = np.zeros((2, dim))
        # int32: particle and cell indices of one process stay far below 2^31 (a grid of
        # 2^31 cells would need a 17 GB cell_start); 8 bytes a particle less than int64
        self.cell_of = np.zeros(0, dtype=np.int32)
        self.sorted_idx = np.zeros(0, dtype=np.int32)
        self.cell_start = np.zeros(1, dtype=np.int64)
        self.n = 0

    def build(self, pos: np.ndarray, n: int, kind=None, skip: int = -1, first: int = 0) -> None:
        """Bin rows first..n-1, or with ``kind`` and skip >= 0 those not of kind skip (self.n:
        the rows binned)."""
        if n > self.cell_of.size:
            cap = max(n, 2 * self.cell_of.size)
            self.cell_of = np.zeros(cap, dtype=np.int32)
            self.sorted_idx = np.zeros(cap, dtype=np.int32)
        if kind is None:
            kind, skip = _NO_KINDS, -1
        m = _bounds(pos, first, n, self.dim, self._bb, kind, skip)
        for d in range(self.dim):
            lo, hi = (self._bb[0, d], self._bb[1, d]) if m else (0.0, 0.0)
            self.lo[d] = lo - 1e-9
            self.nc[d] = int((hi - lo) * self.inv_cs) + 1
        ncell = int(self.nc[0] * self.nc[1] * self.nc[2])
        if ncell + 1 > self.cell_start.size:
            self.cell_start = np.zeros(max(ncell + 1, 2 * self.cell_start.size), dtype=np.int64)
        build_cells(pos, first, n, self.dim, self.lo, self.inv_cs, self.nc, self.cell_of,
                    self.cell_start, self.sorted_idx, kind, skip)
        self.n = m

    def nbytes(self) -> int:
        return self.cell_of.nbytes + self.sorted_idx.nbytes + self.cell_start.nbytes


def cell_order(cells: CellList) -> np.ndarray:
    """Permutation (new[i] = old[perm[i]]) that sorts particles by cell, for locality."""
    return cells.sorted_idx[: cells.n].copy()


@njit(cache=True, parallel=True)
def count_neighbours(pos, n, dim, lo, inv_cs, nc, cell_start, sorted_idx, radius, out):
    """out[i] = number of particles j != i with |r_i - r_j| < radius (the gather pattern)."""
    r2max = radius * radius
    for i in prange(n):
        rows = cell_rows(pos, i, dim, lo, inv_cs, nc, 1)
        cnt = 0
        for rz in range(rows[5]):
            for ry in range(rows[3]):
                k_lo, k_hi = cell_row(rz, ry, rows, cell_start, nc)
                for k in range(k_lo, k_hi):
                    j = sorted_idx[k]
                    if j == i:
                        continue
                    r2 = 0.0
                    for d in range(dim):
                        dx = pos[i, d] - pos[j, d]
                        r2 += dx * dx
                    if r2 < r2max:
                        cnt += 1
        out[i] = cnt


@njit(cache=True)
def _plan(count, n, start):
    """start[i+1] = start[i] + count[i] + count[i]/16 + 2: each particle's room in the
    flat list, its last count with 6% + 2 slots of headroom; returns the total."""
    start[0] = 0
    for i in range(n):
        c = count[i]
        start[i + 1] = start[i] + c + (c >> 4) + 2
    return start[n]


@njit(cache=True)
def _overflow(start, count, n, over, fill):
    """Number of particles whose count exceeds their room; with fill, over[:k] = them."""
    k = 0
    for i in range(n):
        if count[i] > start[i + 1] - start[i]:
            if fill:
                over[k] = i
            k += 1
    return k


@njit(cache=True)
def _relocate(start, count, n, over, k):
    """Give each overflowing particle a room at the tail (after start[n]); returns the new
    end.  start[i] then is particle i's list start (the readers use start[i] and count[i]
    only; the next plan lays everything out afresh)."""
    tail = start[n]
    for m in range(k):
        i = over[m]
        start[i] = tail
        tail += count[i]
    return tail


@njit(cache=True)
def moved_within(x, lx, kind, lkind, n, dim, r):
    """Whether every row i < n lies within r of lx[i] (NaN: no), none listed as a wall (whose
    list lacks the walls) now another kind."""
    r2 = r * r
    for i in range(n):
        if lkind[i] == WALL and kind[i] != WALL:
            return False
        d2 = 0.0
        for d in range(dim):
            t = x[i, d] - lx[i, d]
            d2 += t * t
        if not d2 <= r2:
            return False
    return True


@njit(cache=True)
def walls_unchanged(x, lx, kind, lkind, ln, dim):
    """Whether rows [0, ln) hold the walls they held at lx: a row a wall now iff it was, every
    wall exactly where it was."""
    for i in range(ln):
        was = lkind[i] == WALL
        now = kind[i] == WALL
        if was != now:
            return False
        if now:
            for d in range(dim):
                if x[i, d] != lx[i, d]:
                    return False
    return True


class NeighbourList:
    """Per-particle neighbour lists in one flat int32 array (CSR with headroom): the
    neighbours of particle i are ``index[start[i] : start[i] + count[i]]``, the first
    ``near[i]`` of them those within 2h where the list was written (``list_put``).  The pass that
    searches the cells (EISPH's density) writes it; later passes over the same positions read
    it instead of searching 3^dim (or (2 reach + 1)^dim) cells again.

    A list written with a skin (every j within 2h + skin of i at the positions x_l it was
    written at, ``remember``) still holds every j within 2h at positions x when no row has
    moved by more than skin/2 from x_l: |x_i - x_j| < 2h gives |x_l,i - x_l,j| < 2h + skin.
    ``holds`` tests that (the rows, the moves, and that no row listed as a wall -- whose list
    holds only the non-wall j -- is now fluid), so a pass at the next step's
    positions may read the list instead of searching; the readers skip the j beyond 2h
    (the passes at the list's own positions read only its part within 2h, ``near``).
    The test is on rows, not on particles: a reorder, an exchange, a row removed or one
    inserted fails it (a moved or different row), and ``forget`` drops the list outright.
    Rows appended since (inflow, walls made as the water comes) leave the lists of the rows
    before them holding the pairs among those; the reader searches the appended rows.
    The same memory tells the density pass which walls are those it last saw
    (``walls_kept``), so that it may reuse their sums over walls alone.

    ``plan(n)`` lays the rooms out from the previous counts (headroom 6% + 2 slots, so
    the list is rebuilt in place without a counting pass); the writer still counts every
    neighbour, and ``overflowed(n)`` returns the particles that outgrew their room, now
    moved to rooms of their true size at the tail -- the caller refills just their lists.
    New particles start at count 0; ``permute(perm)`` carries the counts through a
    reorder.  Arrays grow only (x1.1 headroom), never per step; ``refilled`` counts the
    particles refilled so far."""

    def __init__(self):
        self.start = np.zeros(1, dtype=np.int64)
        self.count = np.zeros(0, dtype=np.int32)
        self.near = np.zeros(0, dtype=np.int32)     # of count[i], the j within 2h (first)
        self.index = np.zeros(0, dtype=np.int32)
        self._over = np.zeros(0, dtype=np.int32)
        self.refilled = 0
        # where the list was written (``remember``): rows' positions and kinds, n and n_owned
        self._lx = np.zeros((0, 1))
        self._lkind = np.zeros(0, dtype=np.int8)
        self._ln = self._lno = -1   # -1: nothing remembered (or forgotten)
        self.reused = 0           # passes that read the list at later positions (``holds``)

    def plan(self, n: int) -> None:
        if n + 1 > self.start.size:
            cap = max(n + 1, int(1.1 * self.start.size))
            start = np.zeros(cap, dtype=np.int64)
            count = np.zeros(cap - 1, dtype=np.int32)
            count[: self.count.size] = self.count
            self.start, self.count = start, count
            self.near = np.zeros(cap - 1, dtype=np.int32)
        total = _plan(self.count, n, self.start)
        if total > self.index.size or total < 0.6 * self.index.size:
            # grown (x1.1 headroom), or shrunk after the first step's overestimate
            self.index = np.zeros(int(1.1 * total) + 16, dtype=np.int32)

    def overflowed(self, n: int):
        """The particles that outgrew their rooms, moved to rooms of their size at the
        tail (empty: none), or None when more than n/8 did (first step, after a reorder
        the counts did not follow): then plan again and repeat the pass."""
        k = _overflow(self.start, self.count, n, self._over, False)
        if k == 0:
            return self._over[:0]
        if k > n // 8:
            return None
        if k > self._over.size:
            self._over = np.zeros(max(2 * self._over.size, k, 64), dtype=np.int32)
        _overflow(self.start, self.count, n, self._over, True)
        end = _relocate(self.start, self.count, n, self._over, k)
        if end > self.index.size:
            grown = np.zeros(int(1.1 * end) + 16, dtype=np.int32)
            grown[: self.index.size] = self.index
            self.index = grown
        self.refilled += k
        return self._over[:k]

    def permute(self, perm: np.ndarray) -> None:
        """new[i] = old[perm[i]] for the first len(perm) rows (Particles.reorder)."""
        m = len(perm)
        if m <= self.count.size:
            self.count[:m] = self.count[perm]
        self.forget()

    def remember(self, x, kind, n: int, n_owned: int) -> None:
        """The list was just written at positions x[:n] (rows [0, n_owned) its receivers)."""
        if x.shape[0] > self._lx.shape[0] or x.shape[1] != self._lx.shape[1]:
            self._lx = np.zeros((max(x.shape[0], 1), x.shape[1]))
            self._lkind = np.zeros(max(x.shape[0], 1), dtype=np.int8)
        self._lx[:n] = x[:n]
        self._lkind[:n] = kind[:n]
        self._ln, self._lno = n, n_owned

    def holds(self, x, kind, n: int, n_owned: int, skin: float) -> int:
        """The rows [0, k) whose lists hold every pair within 2h among them at x (the class
        docstring), k = the rows listed, or 0: every listed row within skin/2 of where it was
        listed, and either the same n and n_owned or rows only appended after them (no
        ghosts before or now; the pairs with the appended rows are the reader's to search)."""
        ln = self._ln
        if not (self._rows_follow(n, n_owned) and (n == ln or n_owned == n)):
            return 0
        if not moved_within(x, self._lx, kind, self._lkind, ln, x.shape[1], 0.5 * skin):
            return 0
        self.reused += 1
        return ln

    def walls_kept(self, x, kind, n: int, n_owned: int) -> int:
        """The rows [0, k) whose walls are those of the last ``remember`` (the same rows walls,
        each exactly where it was; rows after them only appended), k = the rows remembered, or
        0 (rows removed, a wall moved or gone, or forgotten): the walls' sums over walls the
        last density pass found then hold for them, but for the walls appended since.  The
        owned rows must be those it summed for: the same n_owned, or rows appended where
        there were and are no ghosts (a ghost wall that became an owned one has no sum)."""
        ln = self._ln
        if not self._rows_follow(n, n_owned):
            return 0
        return ln if walls_unchanged(x, self._lx, kind, self._lkind, ln, x.shape[1]) else 0

    def _rows_follow(self, n: int, n_owned: int) -> bool:
        """Whether n rows, n_owned of them owned, can still start with the rows remembered:
        something remembered, rows only appended after them, and the rows owned then owned now
        (the same n_owned, or no ghosts then and now)."""
        ln = self._ln
        return ln > 0 and n >= ln and (n_owned == self._lno or (n_owned == n and self._lno == ln))

    def forget(self) -> None:
        """No later pass may read the list (a checkpoint was taken: a run resumed from it has
        none, and must step as this one does)."""
        self._ln = self._lno = -1

    def nbytes(self) -> int:
        return self.start.nbytes + self.count.nbytes + self.near.nbytes + self.index.nbytes \
            + self._over.nbytes \
            + self._lx.nbytes + self._lkind.nbytes
