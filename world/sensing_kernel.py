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
    out_fire = np.zeros((m, p, p), dtype=np.uint16)
    out_cov = np.zeros((m, p, p), dtype=np.uint16)
    out_seen = np.ones((m, k, k), dtype=np.bool_)
    out_burning = np.zeros((m, k, k), dtype=np.bool_)
    out_drones = np.zeros((m, k, k), dtype=np.bool_)
    n_new = np.zeros((m, _DX.size), dtype=np.int64)
    unseen = np.zeros((c, c), dtype=np.int64)
    for i in range(m):
        base = offset[i]
        for r in range(k):
            yy = y[i] + r - sense_r
            if yy < 0 or yy >= n:
                continue
            for q in range(k):
                xx = x[i] + q - sense_r
                if xx < 0 or xx >= n:
                    continue
                cell = base + yy * n + xx
                out_seen[i, r, q] = seen[cell]
                if abs(r - sense_r) <= detect_r and abs(q - sense_r) <= detect_r:
                    out_burning[i, r, q] = cells[cell] == _BURNING
                if r != sense_r or q != sense_r:
                    out_drones[i, r, q] = occupied[cell]
                pr, pq = r - sense_r + patch_r, q - sense_r + patch_r
                if 0 <= pr < p and 0 <= pq < p:
                    out_fire[i, pr, pq] = _quantise(rho_fire[cell], quantum, top)
                    out_cov[i, pr, pq] = _quantise(rho_cov[cell], quantum, top)
        half = count_r + 1
        for r in range(c):
            yy = y[i] + r - half
            for q in range(c):
                xx = x[i] + q - half
                inside = 0 <= yy < n and 0 <= xx < n
                unseen[r, q] = 1 if inside and not seen[base + yy * n + xx] else 0
        for d in range(_DX.size):
            r0, q0 = 1 + _DY[d], 1 + _DX[d]
            total = 0
            for r in range(r0, r0 + 2 * count_r + 1):
                for q in range(q0, q0 + 2 * count_r + 1):
                    total += unseen[r, q]
            n_new[i, d] = total
    return out_fire, out_cov, out_seen, out_burning, out_drones, n_new


@numba.njit(cache=True, nogil=True)
def _quantise(v: np.float32, quantum: np.float32, top: np.float32) -> np.uint16:
    """core.observation.quantise_rho of one float32 value."""
    s = np.rint(v / quantum)
    if s < 0:
        s = np.float32(0.0)
    if s > top:
        s = top
    return np.uint16(s)
