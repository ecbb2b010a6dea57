"""The drones' observations, compiled (numba): the windows of world.sensing.observe_worlds' numpy reference
(the pheromone patches quantised for the wire, the seen and burning windows, the other drones, N_new) read
in one pass per drone instead of a dozen gathers and masks over (M, 7, 7) arrays.

Why it earns its place: a batch of 16 training worlds observes 800 drones a tick; the reference took about
0.45 s of a 5.2 s collection (`emberswarm bench collect`), most of it building index arrays and masks.
Everything here is a read, a comparison or an integer count, but for the quantisation, which does the
reference's float32 operations (core.observation.quantise_rho: v / RHO_QUANTUM in float32, rounded half to
even, clipped to 0..65535).  ``tests/world/test_sensing_kernel.py`` compares the two bit for bit, and
``EMBERSWARM_KERNEL=numpy`` runs the reference.
"""

from __future__ import annotations

import numba
import numpy as np

from core.actions import MOVE_DX, MOVE_DY, N_MOVES
from core.cells import BURNING

_BURNING = np.uint8(BURNING)
# Indices: an array index numba cannot prove non-negative gets a wraparound check per access (core.pheromone_kernel)
_U = numba.uint64
_DX, _DY = MOVE_DX[:N_MOVES].copy(), MOVE_DY[:N_MOVES].copy()


@numba.njit(cache=True, nogil=True)
def observe_windows(cells: np.ndarray, seen: np.ndarray, rho_fire: np.ndarray, rho_cov: np.ndarray,
                    occupied: np.ndarray, x: np.ndarray, y: np.ndarray, offset: np.ndarray, n: int, sense_r: int,
                    patch_r: int, detect_r: int, count_r: int, quantum: np.float32,
                    top: np.float32) -> tuple[np.ndarray, ...]:
    """The windows of M drones at (``x``, ``y``), each on the n x n grid starting at flat cell ``offset[i]`` of
    the flattened stacks ``cells``, ``seen``, ``rho_fire``, ``rho_cov`` and ``occupied`` (live drones' cells).
    Returns (rho_fire, rho_cov) (M, p, p) uint16 steps of ``quantum`` clipped to ``top``, (seen, burning,
    drones) (M, k, k) bool and n_new (M, 8) int64, as observe_worlds gives them: a cell off the grid is
    seen, not burning, holds no drone and no pheromone; burning only within ``detect_r`` (Chebyshev); a
    drone's own cell holds no other drone; n_new[i, k] counts the unseen cells of the (2 count_r + 1)-window
    centred on the cell of move k."""
    m = x.size
    k, p, c = 2 * sense_r + 1, 2 * patch_r + 1, 2 * count_r + 3
    out_fire = np.empty((m, p, p), dtype=np.uint16)
    out_cov = np.empty((m, p, p), dtype=np.uint16)
    out_seen = np.empty((m, k, k), dtype=np.bool_)
    out_burning = np.empty((m, k, k), dtype=np.bool_)
    out_drones = np.empty((m, k, k), dtype=np.bool_)
    n_new = np.empty((m, _DX.size), dtype=np.int64)
    # Each window's cells are first clipped into the grid (what numpy's reference gathers too), so that the
    # reads are branch-free loops whose cache misses overlap; the cells off the grid are then overwritten.
    cell, inside = np.empty((k, k), dtype=np.int64), np.empty((k, k), dtype=np.bool_)
    ccell, cinside = np.empty((c, c), dtype=np.int64), np.empty((c, c), dtype=np.bool_)
    area = np.zeros((c + 1, c + 1), dtype=np.int64)  # summed unseen cells of the count window
    side = 2 * count_r + 1
    for i in range(m):
        _window(x[i], y[i], sense_r, n, offset[i], cell, inside)
        ui = _U(i)
        for r in range(k):
            ur = _U(r)
            for q in range(k):
                uq = _U(q)
                at = _U(cell[ur, uq])
                ok = inside[ur, uq]
                out_seen[ui, ur, uq] = seen[at] | ~ok
                out_burning[ui, ur, uq] = (cells[at] == _BURNING) & ok \
                    & (abs(r - sense_r) <= detect_r) & (abs(q - sense_r) <= detect_r)
                out_drones[ui, ur, uq] = occupied[at] & ok
        out_drones[ui, _U(sense_r), _U(sense_r)] = False
        for r in range(p):
            for q in range(p):
                rr, qq = _U(r + sense_r - patch_r), _U(q + sense_r - patch_r)
                at = _U(cell[rr, qq])
                f, v = rho_fire[at], rho_cov[at]
                if not inside[rr, qq]:
                    f = v = np.float32(0.0)
                out_fire[ui, _U(r), _U(q)] = _quantise(f, quantum, top)
                out_cov[ui, _U(r), _U(q)] = _quantise(v, quantum, top)
        _window(x[i], y[i], count_r + 1, n, offset[i], ccell, cinside)
        for r in range(c):
            ur, ur1 = _U(r), _U(r + 1)
            for q in range(c):
                uq, uq1 = _U(q), _U(q + 1)
                unseen = np.int64(cinside[ur, uq] & ~seen[_U(ccell[ur, uq])])
                area[ur1, uq1] = unseen + area[ur, uq1] + area[ur1, uq] - area[ur, uq]
        for d in range(_DX.size):
            r0, q0 = 1 + _DY[d], 1 + _DX[d]
            a, b = _U(r0), _U(q0)
            e, f2 = _U(r0 + side), _U(q0 + side)
            n_new[ui, _U(d)] = area[e, f2] - area[a, f2] - area[e, b] + area[a, b]
    return out_fire, out_cov, out_seen, out_burning, out_drones, n_new


@numba.njit(cache=True, nogil=True)
def _window(x: int, y: int, radius: int, n: int, base: int, cell: np.ndarray, inside: np.ndarray) -> None:
    """core.windows.world_window_index of one drone into ``cell`` and ``inside`` ((2r+1, 2r+1): [dy, dx])."""
    for r in range(2 * radius + 1):
        yy = y + r - radius
        cy = min(max(yy, 0), n - 1)
        for q in range(2 * radius + 1):
            xx = x + q - radius
            cx = min(max(xx, 0), n - 1)
            cell[_U(r), _U(q)] = base + cy * n + cx
            inside[_U(r), _U(q)] = (cy == yy) & (cx == xx)


@numba.njit(cache=True, nogil=True)
def _quantise(v: np.float32, quantum: np.float32, top: np.float32) -> np.uint16:
    """core.observation.quantise_rho of one float32 value."""
    s = np.rint(v / quantum)
    if s < 0:
        s = np.float32(0.0)
    if s > top:
        s = top
    return np.uint16(s)


@numba.njit(cache=True, nogil=True)
def sense_windows(seen: np.ndarray, cells: np.ndarray, occupied: np.ndarray, x: np.ndarray, y: np.ndarray,
                  alive: np.ndarray, offset: np.ndarray, n: int, nb: int, sense_r: int, seen_r: int, reward_r: int,
                  detect_r: int, cov_r: int, near_r: int) -> tuple[np.ndarray, ...]:
    """The step's sensing (world.step, stage 4, and the reward's near-drone test) of M drones after their moves,
    world by world (drone i in the grid at flat cell ``offset[i]`` of the stacks, ``n`` x ``n`` each, ``nb``
    of them); lost drones sense nothing.  Marks the cells within ``seen_r`` seen, in place, and returns, as
    world.step._sense_reference does: per drone the cells it saw first within min(seen_r, reward_r) and those
    seen before within ``reward_r``, per world the cells seen for the first time, the (M, k, k) burning cells
    within ``detect_r``, per drone whether it detects fire and whether another live drone lies within
    ``near_r``, and the fire and coverage deposits (cells of their own grid, drone by drone, each window row by
    row, with each world's count)."""
    m, nn = x.size, n * n
    big = max(sense_r, seen_r, reward_r)
    k = 2 * sense_r + 1
    newly = np.zeros(m, dtype=np.int64)
    already = np.zeros(m, dtype=np.int64)
    burning = np.zeros((m, k, k), dtype=np.bool_)
    detected = np.zeros(m, dtype=np.bool_)
    near = np.zeros(m, dtype=np.bool_)
    fire_cells = np.empty(m * k * k, dtype=np.int64)
    cov_cells = np.empty(m * (2 * cov_r + 1) ** 2, dtype=np.int64)
    fresh = np.empty(m * (2 * seen_r + 1) ** 2, dtype=np.int64)
    fire_count = np.zeros(nb, dtype=np.int64)
    cov_count = np.zeros(nb, dtype=np.int64)
    first_seen = np.zeros(nb, dtype=np.int64)
    nf = nc = ns = 0
    small = min(seen_r, reward_r)
    for i in range(m):
        if not alive[i]:
            continue
        base = offset[i]
        world = base // nn
        for dy in range(-big, big + 1):
            yy = y[i] + dy
            if yy < 0 or yy >= n:
                continue
            ay = abs(dy)
            for dx in range(-big, big + 1):
                xx = x[i] + dx
                if xx < 0 or xx >= n:
                    continue
                ax = abs(dx)
                local = yy * n + xx
                cell = base + local
                before = seen[cell]
                if ay <= small and ax <= small and not before:
                    newly[i] += 1
                if ay <= reward_r and ax <= reward_r and before:
                    already[i] += 1
                if ay <= seen_r and ax <= seen_r and not before:
                    fresh[ns] = cell
                    ns += 1
                if ay > sense_r or ax > sense_r:
                    continue
                if ay <= detect_r and ax <= detect_r and cells[cell] == _BURNING:
                    burning[i, _U(dy + sense_r), _U(dx + sense_r)] = True
                    detected[i] = True
                    fire_cells[nf] = local
                    nf += 1
                    fire_count[world] += 1
                if ay <= cov_r and ax <= cov_r:
                    cov_cells[nc] = local
                    nc += 1
                    cov_count[world] += 1
                if ay <= near_r and ax <= near_r and (ay or ax) and occupied[cell]:
                    near[i] = True
    for j in range(ns):  # marked after every drone has read the map as it was (overlapping windows)
        if not seen[fresh[j]]:
            seen[fresh[j]] = True
            first_seen[fresh[j] // nn] += 1
    return (newly, already, first_seen, burning, detected, near, fire_cells[:nf], fire_count, cov_cells[:nc],
            cov_count)
