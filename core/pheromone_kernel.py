"""Eq. 4 on a box of one field, compiled (numba): the same float32 operations, in the same order, as the
numpy reference ``core.pheromone.diffuse_evaporate_inplace``, fused into one pass over the box.

Why it earns its place: the drones' own maps (comms.maps.OwnMaps: 50 drones x 2 fields) make every
episode under a degraded link or in gossip mode several times slower than one with the paper's perfect
map; numpy runs about fifteen passes over each box, the compiled loop one.  ``emberswarm bench maps``
times both in one run: 2.07x at loss 0.5, 1.87x in gossip mode (docs/COMMS.md, What it costs).
The numpy path stays the reference: ``tests/world/test_pheromone_kernel.py`` compares the two bit for bit,
and ``EMBERSWARM_KERNEL=numpy`` runs it instead.

Bit for bit means IEEE float32 additions and multiplications with no reassociation and no fused
multiply-add, which is numba's default (``fastmath`` off): each cell's sum is ((W + E) + (W' + E' + N))
+ (W'' + E'' + S) as in ``core.pheromone._neighbour_sums``.
"""

from __future__ import annotations

import numba
import numpy as np

# Indices: a loop over ``range`` of unsigned bounds compiles to plain loads; a signed index that numba
# cannot prove non-negative gets a wraparound check per access, which was 10-20x slower here.
_U = numba.uint64


@numba.njit(cache=True, nogil=True)
def _load_row(rho: np.ndarray, y: int, x0: int, w: int, src: np.ndarray, we: np.ndarray) -> None:
    """Row ``y`` of the box (``w`` cells from column ``x0``) into ``src``, and the west + east sum of each
    of its cells into ``we`` (0 + E and W + 0 are exact, so the ends copy a neighbour)."""
    row = rho[y]
    lo = _U(x0)
    for c in range(_U(0), _U(w)):
        src[c] = row[lo + c]
    if w == 1:
        we[0] = np.float32(0.0)
        return
    we[0] = src[1]
    we[w - 1] = src[w - 2]
    for c in range(_U(1), _U(w - 1)):
        we[c] = src[c - _U(1)] + src[c + _U(1)]


@numba.njit(cache=True, nogil=True)
def _any_nonzero(values: np.ndarray, lo: int, hi: int) -> bool:
    """Whether ``values[lo:hi]`` holds a non-zero (or NaN) cell; no branch a cell."""
    found = False
    for c in range(lo, hi):
        found |= values[c] != 0
    return found


@numba.njit(cache=True, nogil=True)
def _border_cell(nxt: np.ndarray, src: np.ndarray, r: int, h: int, c: int, w: int,
                 at: tuple[bool, bool, bool, bool], w_border: np.float32) -> None:
    """core.pheromone.keep_border_share for cell ``c`` of row ``r`` of the box, on its outer ring (``nxt`` =
    the row's new values, ``src`` = the row as it was; ``at`` = the box touches the grid's top, bottom, west,
    east edge)."""
    m = 0
    if at[0] and r == 0:
        m += 3
    if at[1] and r == h - 1:
        m += 3
    if at[2] and c == 0:
        m += 3
    if at[3] and c == w - 1:
        m += 3
    if m == 6 and (r == 0 or r == h - 1) and (c == 0 or c == w - 1):
        m = 5  # a corner is on two edges (3 + 3) but misses 5 neighbours
    if m:
        nxt[c] = nxt[c] + (np.float32(m) * w_border) * src[c]


@numba.njit(cache=True, nogil=True)
def eq4_box(rho: np.ndarray, y0: int, y1: int, x0: int, x1: int, cells: np.ndarray, rows: np.ndarray,
            gains: np.ndarray, c_neigh: np.float32, c_centre: np.float32, cap: np.float32, has_cap: bool, reflect: bool,
            w_border: np.float32) -> tuple[int, int, int, int]:
    """Eq. 4 in place on ``rho[y0:y1 + 1, x0:x1 + 1]`` (``rho`` C-contiguous; the box holds every cell
    that can be non-zero after the update); ``gains[i]`` (deposit x evap, float32) is added at flat grid
    cell ``cells[i]`` (in row ``rows[i]``), in order.  Returns the tight box of the non-zero cells (y1 < y0: none).

    Row by row, in one pass over memory: the row above, the row and the row below, as they were, are kept
    in three buffers; each row's new values go to a fourth, are finished there (deposits, cap) and written
    back, capped, in one loop.  Capping in place instead (``if row[c] > cap: row[c] = cap``, or a select,
    which LLVM turns back into that) vectorises as a masked store (vmaskmovps), microcoded on AMD cores:
    that was half of Eq. 4's time there."""
    grid_h, grid_w = rho.shape
    h, w = y1 - y0 + 1, x1 - x0 + 1
    at = (y0 == 0, y1 == grid_h - 1, x0 == 0, x1 == grid_w - 1)
    src_a, src_h, src_b = np.empty(w, np.float32), np.empty(w, np.float32), np.empty(w, np.float32)
    we_a, we_h, we_b = np.empty(w, np.float32), np.empty(w, np.float32), np.empty(w, np.float32)
    nxt = np.empty(w, np.float32)
    lo = _U(x0)
    ty0, ty1, tx0, tx1 = 1 << 30, -1, 1 << 30, -1
    # the deposits grouped by row, each row's in their order (a stable counting sort)
    by_row = np.zeros(h + 1, dtype=np.int64)
    for i in range(cells.size):
        by_row[rows[i] - y0 + 1] += 1
    for r in range(h):
        by_row[r + 1] += by_row[r]
    order = np.empty(cells.size, dtype=np.int64)
    filled = by_row[:h].copy()
    for i in range(cells.size):
        r = rows[i] - y0
        order[filled[r]] = i
        filled[r] += 1
    _load_row(rho, y0, x0, w, src_h, we_h)
    for r in range(h):
        if r < h - 1:
            _load_row(rho, y0 + r + 1, x0, w, src_b, we_b)
        if r > 0 and r < h - 1:
            for c in range(_U(0), _U(w)):
                nxt[c] = ((we_h[c] + (we_a[c] + src_a[c])) + (we_b[c] + src_b[c])) * c_neigh + src_h[c] * c_centre
        elif r > 0:
            for c in range(_U(0), _U(w)):
                nxt[c] = (we_h[c] + (we_a[c] + src_a[c])) * c_neigh + src_h[c] * c_centre
        elif r < h - 1:
            for c in range(_U(0), _U(w)):
                nxt[c] = (we_h[c] + (we_b[c] + src_b[c])) * c_neigh + src_h[c] * c_centre
        else:
            for c in range(_U(0), _U(w)):
                nxt[c] = we_h[c] * c_neigh + src_h[c] * c_centre
        if reflect:  # only the box's outer ring can lie on the grid's border
            ring = r == 0 or r == h - 1
            for c in range(w):
                if ring or c == 0 or c == w - 1:
                    _border_cell(nxt, src_h, r, h, c, w, at, w_border)
        # Then, while the row is in cache: its deposits (in their order), the cap, its non-zero ends.
        y = y0 + r
        for j in range(_U(by_row[r]), _U(by_row[r + 1])):
            i = order[j]
            k = _U(cells[i] - y * grid_w) - lo
            nxt[k] = nxt[k] + gains[i]
        row = rho[y]
        if has_cap:
            for c in range(_U(0), _U(w)):
                v = nxt[c]
                row[lo + c] = cap if v > cap else v
        else:
            for c in range(_U(0), _U(w)):
                row[lo + c] = nxt[c]
        # The row's first and last non-zero cell, scanned from either end in blocks of 16 cells whose test has
        # no branch (it vectorises), then cell by cell in the block that holds one: a sparse field's rows
        # were mostly zeros scanned one branch a cell.
        first = _U(0)
        while first < _U(w) and not _any_nonzero(nxt, first, min(first + _U(16), _U(w))):
            first += _U(16)
        while first < _U(w) and nxt[first] == 0:
            first += _U(1)
        if first < _U(w):
            last = _U(w)  # one past
            while last >= first + _U(16) and not _any_nonzero(nxt, last - _U(16), last):
                last -= _U(16)
            last -= _U(1)
            while nxt[last] == 0:
                last -= _U(1)
            ty0, ty1 = min(ty0, y), max(ty1, y)
            tx0, tx1 = min(tx0, x0 + np.int64(first)), max(tx1, x0 + np.int64(last))
        src_a, src_h, src_b = src_h, src_b, src_a
        we_a, we_h, we_b = we_h, we_b, we_a
    return ty0, ty1, tx0, tx1


@numba.njit(cache=True, nogil=True)
def eq4_maps(fields: np.ndarray, boxes: np.ndarray, cells: np.ndarray, gains: np.ndarray, starts: np.ndarray,
             c_neigh: np.float32, c_centre: np.float32, cap: np.float32, has_cap: bool, reflect: bool,
             w_border: np.float32) -> None:
    """Eq. 4 on every field of a stack (n, H, W), each with the box of its non-zero cells ``boxes[d]``
    (y0, y1, x0, x1; updated in place) and its deposits ``cells[starts[d]:starts[d + 1]]`` (flat, in
    order) with ``gains`` (deposit x evap): one call a tick for all the drones' maps, the box arithmetic of
    core.pheromone.diffuse_evaporate_inplace."""
    n, grid_h, grid_w = fields.shape
    rows = np.empty(cells.size, dtype=np.int64)  # each deposit's row, divided once (three times before)
    for i in range(cells.size):
        rows[i] = cells[i] // grid_w
    for d in range(n):
        y0, y1, x0, x1 = boxes[d, 0], boxes[d, 1], boxes[d, 2], boxes[d, 3]
        for i in range(starts[d], starts[d + 1]):
            cy = rows[i]
            cx = cells[i] - cy * grid_w
            y0, y1, x0, x1 = min(y0, cy), max(y1, cy), min(x0, cx), max(x1, cx)
        if y1 < y0:
            continue
        y0, y1, x0, x1 = max(y0 - 1, 0), min(y1 + 1, grid_h - 1), max(x0 - 1, 0), min(x1 + 1, grid_w - 1)
        lo, hi = starts[d], starts[d + 1]
        box = eq4_box(fields[d], y0, y1, x0, x1, cells[lo:hi], rows[lo:hi], gains[lo:hi], c_neigh, c_centre, cap,
                      has_cap, reflect, w_border)
        boxes[d, 0], boxes[d, 1], boxes[d, 2], boxes[d, 3] = box
