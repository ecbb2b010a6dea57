"""The pheromone update of Eq. 4, used by both fields (rho_fire and rho_cov)."""

from __future__ import annotations

import os

import numpy as np


def _neighbour_sums(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(the Moore neighbour sum, ``a``) of a [h, w] array, both flat and contiguous.

    Every cell's sum is added in one fixed order, ((W + E) + (W' + E' + N)) + (W'' + E'' + S) with the
    row above (') and below (''), so that the result does not depend on the box it is computed over:
    cells outside the array count as exact zeros.  The east/west sums are shifts of the flat array;
    at row ends they carry the neighbouring row's cell in, and the first and last column are then
    written again from the array itself (W + 0 and 0 + E are exact), which is cheaper than padding."""
    h, w = a.shape
    f = np.ascontiguousarray(a).reshape(-1)
    total = np.empty_like(f)
    if w == 1:
        total[:] = 0
    else:
        np.add(f[:-2], f[2:], out=total[1:-1])
        total[0], total[-1] = f[1], f[-2]
        rows = total.reshape(h, w)
        rows[:, 0] = a[:, 1]
        rows[:, -1] = a[:, -2]
    col = total + f  # the three cells of each row that the rows above and below see
    total[w:] += col[:-w]
    total[:-w] += col[w:]
    return total, f


def neighbour_sum(a: np.ndarray) -> np.ndarray:
    """Sum over the 8 Moore neighbours of every cell of a [y, x] array; cells outside the grid contribute
    nothing.  Only additions of the field's values: no term is ever subtracted, so the sum of a
    non-negative field is non-negative and holds no cancellation error.  (A box sum minus the centre, or a
    shift that wraps across row ends and is undone by a subtraction, loses a small cell beside a large
    one in float32, and Eq. 4 then went below zero.)"""
    return _neighbour_sums(a)[0].reshape(a.shape)


def keep_border_share(out: np.ndarray, sub: np.ndarray, box: tuple[slice, slice], shape: tuple[int, int],
                      weight: float) -> None:
    """The reflecting border: every cell of the grid's border keeps ``weight`` (evap * mu / 8) times its
    value for each of its neighbours that lie off the grid (3 on an edge, 5 at a corner), the share an
    absorbing border would send off the grid.  ``sub`` = the field on ``box``; ``out`` its update."""
    h, w = shape
    ys, xs = box
    missing = np.zeros(sub.shape, dtype=out.dtype)
    if ys.start == 0:
        missing[0, :] += 3
    if ys.stop == h:
        missing[-1, :] += 3
    if xs.start == 0:
        missing[:, 0] += 3
    if xs.stop == w:
        missing[:, -1] += 3
    # a corner is on two edges (3 + 3) but misses 5 neighbours, not 6
    for r, c in ((0, 0), (0, -1), (-1, 0), (-1, -1)):
        if missing[r, c] == 6:
            missing[r, c] = 5
    out += missing * out.dtype.type(weight) * sub


def _diffused(sub: np.ndarray, mu: float, evap: float) -> np.ndarray:
    """evap * [(mu / 8) * sum_N8 + (1 - mu) * centre]: two non-negative weights (mu in [0, 1]) on
    non-negative terms, so a non-negative field stays non-negative whatever the rounding."""
    dtype = sub.dtype.type
    out, flat = _neighbour_sums(sub)
    out *= dtype(evap * mu / 8.0)
    out += flat * dtype(evap * (1.0 - mu))
    return out.reshape(sub.shape)


def _active_box(rho: np.ndarray, cells: np.ndarray | None) -> tuple[slice, slice] | None:
    """Rows and columns that can be non-zero after the update: the non-zero cells and the deposit
    cells, grown by one cell for diffusion.  None when the field stays all zero."""
    h, w = rho.shape
    if rho[:2].any() and rho[-2:].any() and rho[:, :2].any() and rho[:, -2:].any():
        return slice(0, h), slice(0, w)  # non-zero within a cell of every edge: the whole grid (no scan)
    y0, y1, x0, x1 = h, -1, w, -1
    if cells is not None and cells.size:
        cy = cells // w
        cx = cells - cy * w
        y0, y1, x0, x1 = int(cy.min()), int(cy.max()), int(cx.min()), int(cx.max())
    ys = np.flatnonzero(rho.any(axis=1))
    if ys.size:
        y0, y1 = min(y0, int(ys[0])), max(y1, int(ys[-1]))
        # Columns only of the occupied rows: cheap for a sparse field, the whole grid otherwise.
        xs = np.flatnonzero(rho[ys[0]:ys[-1] + 1].any(axis=0))
        if xs.size:
            x0, x1 = min(x0, int(xs[0])), max(x1, int(xs[-1]))
    if y1 < 0:
        return None
    return slice(max(y0 - 1, 0), min(y1 + 2, h)), slice(max(x0 - 1, 0), min(x1 + 2, w))


def diffuse_evaporate(rho: np.ndarray, deposit: np.ndarray | tuple[np.ndarray, float] | None,
                      mu: float, evap: float, cap: float | None = None, reflect: bool = False) -> np.ndarray:
    """Eq. 4:  rho' = evap * [ (1 - mu) * rho + deposit + (mu / 8) * sum_{N8} rho ].

    Our reading of the extracted text: ``evap`` multiplies the whole bracket (PAPER.md).  Diffusion
    alone never creates pheromone: interior cells pass on exactly what they give.  The share a border
    cell sends off the grid is lost (``reflect = False``, cells outside the grid contribute nothing) or
    kept by that cell (``reflect = True``, pheromone.boundary = reflecting: no diffusion out of the grid).
    ``deposit`` is a dense array like ``rho``, or sparse as (flat cell indices, amount per index;
    repeated indices add up).  ``cap`` (if given) clips the result from above.  Returns a new array.
    Only the bounding box of the cells that can be non-zero is computed (fields are mostly empty).
    """
    dtype = rho.dtype.type
    if deposit is not None and not isinstance(deposit, tuple):
        deposit = (np.flatnonzero(deposit), deposit.reshape(-1)[np.flatnonzero(deposit)])
    cells = None if deposit is None else np.asarray(deposit[0])
    box = _active_box(rho, cells)
    if box is None:
        return np.zeros_like(rho)
    full = box[0] == slice(0, rho.shape[0]) and box[1] == slice(0, rho.shape[1])
    sub = rho if full else np.ascontiguousarray(rho[box])
    out = _diffused(sub, mu, evap)
    if reflect:
        keep_border_share(out, sub, box, rho.shape, evap * mu / 8.0)
    if cells is not None and cells.size:
        if full:
            local = cells
        else:
            cy = cells // rho.shape[1]
            local = (cy - box[0].start) * out.shape[1] + (cells - cy * rho.shape[1] - box[1].start)
        np.add.at(out.reshape(-1), local, np.asarray(deposit[1], dtype=rho.dtype) * dtype(evap))
    if cap is not None and out.max() > cap:
        # np.minimum with a scalar is several times slower than a compare + masked copy here.
        np.copyto(out, dtype(cap), where=out > cap)
    if full:
        return out
    result = np.zeros_like(rho)
    result[box] = out
    return result


Box = tuple[int, int, int, int]  # y0, y1, x0, x1 (inclusive) holding every non-zero cell; y1 < y0 = empty
EMPTY_BOX: Box = (1 << 30, -1, 1 << 30, -1)


def diffuse_evaporate_inplace(rho: np.ndarray, cells: np.ndarray, amounts: np.ndarray, mu: float, evap: float,
                              cap: float | None, box: Box, reflect: bool = False) -> Box:
    """Eq. 4 on ``rho`` in place, for fields whose non-zero cells the caller tracks in ``box`` (many small
    fields, e.g. every drone's own map: no scan for non-zero cells).  The same arithmetic per cell as
    :func:`diffuse_evaporate`; returns the tight box of the result.  The reference of the compiled kernel
    (core.pheromone_kernel.eq4_box)."""
    h, w = rho.shape
    y0, y1, x0, x1 = box
    if cells.size:
        cy = cells // w
        cx = cells - cy * w
        y0, y1 = min(y0, int(cy.min())), max(y1, int(cy.max()))
        x0, x1 = min(x0, int(cx.min())), max(x1, int(cx.max()))
    if y1 < y0:
        return box
    y0, y1, x0, x1 = max(y0 - 1, 0), min(y1 + 1, h - 1), max(x0 - 1, 0), min(x1 + 1, w - 1)
    dtype = rho.dtype.type
    sub = rho[y0:y1 + 1, x0:x1 + 1]
    out = _diffused(np.ascontiguousarray(sub), mu, evap)
    if reflect:
        keep_border_share(out, sub, (slice(y0, y1 + 1), slice(x0, x1 + 1)), (h, w), evap * mu / 8.0)
    if cells.size:
        local = (cy - y0) * out.shape[1] + (cx - x0)
        np.add.at(out.reshape(-1), local, np.asarray(amounts, dtype=rho.dtype) * dtype(evap))
    if cap is not None and out.max() > cap:
        np.copyto(out, dtype(cap), where=out > cap)
    sub[...] = out
    return _nonzero_box(out, y0, x0)


def _nonzero_box(out: np.ndarray, y0: int, x0: int) -> Box:
    """The tight box of the non-zero cells of ``out`` (placed at row ``y0``, column ``x0`` of its field).

    The box must shrink where pheromone has underflowed to exact zero: grown by a cell each tick for
    diffusion and never shrunk, every drone's map covered the whole grid within 300 ticks, though most of
    it held zeros (a 5x slower comms study, issue 25).  Two boolean scans cost far less than Eq. 4."""
    rows = np.flatnonzero(out.any(axis=1))
    if rows.size == 0:
        return EMPTY_BOX
    cols = np.flatnonzero(out[rows[0]:rows[-1] + 1].any(axis=0))
    return y0 + int(rows[0]), y0 + int(rows[-1]), x0 + int(cols[0]), x0 + int(cols[-1])


def grow_box(box: Box, cells: np.ndarray, width: int) -> Box:
    """``box`` grown to hold the flat ``cells`` of a field ``width`` wide."""
    if cells.size == 0:
        return box
    cy = cells // width
    cx = cells - cy * width
    y0, y1, x0, x1 = box
    return min(y0, int(cy.min())), max(y1, int(cy.max())), min(x0, int(cx.min())), max(x1, int(cx.max()))


def diffuse_evaporate_stack(fields: np.ndarray, boxes: np.ndarray, cells: np.ndarray, amounts: np.ndarray,
                            starts: np.ndarray, mu: float, evap: float, cap: float | None, reflect: bool = False,
                            compiled: bool = True) -> None:
    """:func:`diffuse_evaporate_inplace` on every field of a stack (n, H, W): field ``d`` has the box
    ``boxes[d]`` (an (n, 4) int64 array, updated in place) and the deposits ``cells[starts[d]:starts[d + 1]]``
    with ``amounts`` (in order).  ``compiled``: one call of the numba kernel for the whole stack
    (core.pheromone_kernel.eq4_maps, the same bits) unless :func:`use_kernel` chose the numpy reference."""
    kernels = compiled_kernels() if compiled else None
    if kernels is not None:
        dtype = fields.dtype.type
        gains = np.asarray(amounts, dtype=fields.dtype) * dtype(evap)
        kernels.eq4_maps(fields, boxes, cells.astype(np.int64), gains, starts.astype(np.int64),
                         dtype(evap * mu / 8.0), dtype(evap * (1.0 - mu)), dtype(0.0 if cap is None else cap),
                         cap is not None, reflect, dtype(evap * mu / 8.0))
        return
    for d in range(fields.shape[0]):
        lo, hi = int(starts[d]), int(starts[d + 1])
        boxes[d] = diffuse_evaporate_inplace(fields[d], cells[lo:hi], amounts[lo:hi], mu, evap, cap,
                                             tuple(int(v) for v in boxes[d]), reflect)


def nonzero_box(rho: np.ndarray) -> Box:
    """The tight box of the non-zero cells of a [h, w] field (EMPTY_BOX when there are none)."""
    h, w = rho.shape
    if rho[0].any() and rho[-1].any() and rho[:, 0].any() and rho[:, -1].any():
        return 0, h - 1, 0, w - 1  # non-zero on every edge: the whole grid (no scan)
    return _nonzero_box(rho, 0, 0)


def diffuse_evaporate_fields(fields: np.ndarray, cells: np.ndarray, starts: np.ndarray, amount: float, mu: float,
                             evap: float, cap: float | None, reflect: bool = False,
                             boxes: np.ndarray | None = None) -> np.ndarray:
    """Eq. 4 in place on a stack of fields (B, H, W), e.g. one pheromone field of B worlds: field ``b``
    receives ``amount`` at each flat cell ``cells[starts[b]:starts[b + 1]]`` (repeats add up, in order).
    Each field's result is :func:`diffuse_evaporate`'s, bit for bit (the same arithmetic per cell).
    ``boxes`` (B, 4): boxes holding each field's non-zero cells, as this returned them last tick (None:
    found by a scan); returns the tight boxes after the update."""
    if boxes is None:
        boxes = np.array([nonzero_box(f) for f in fields], dtype=np.int64).reshape(-1, 4)
    amounts = np.full(cells.size, amount, dtype=fields.dtype)
    diffuse_evaporate_stack(fields, boxes, cells, amounts, starts, mu, evap, cap, reflect)
    return boxes


KERNELS = ("numba", "numpy")
_KERNELS: list = []  # [core.pheromone_kernel or None], filled on first use or by use_kernel


def use_kernel(name: str) -> None:
    """Run the drones' maps on the compiled kernel (``numba``, when installed) or the ``numpy`` reference;
    the environment's ``EMBERSWARM_KERNEL`` chooses at start (default numba).  Both give the same bits."""
    if name not in KERNELS:
        raise ValueError(f"kernel {name!r} is not one of {', '.join(KERNELS)}")
    _KERNELS[:] = [_load(name)]


def _load(name: str):
    if name == "numpy":
        return None
    try:
        from . import pheromone_kernel
    except ImportError:  # numba is optional (the `fast` extra): the reference runs instead
        return None
    return pheromone_kernel


def warm_kernel() -> None:
    """Load (or compile) the kernel now: its first call takes about a second, which a drone process must
    not spend inside a tick (the other drones would stop waiting for its gossip)."""
    kernels = compiled_kernels()
    if kernels is not None:
        diffuse_evaporate_stack(np.zeros((1, 1, 1), dtype=np.float32), np.array([EMPTY_BOX], dtype=np.int64),
                                np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.float32), np.zeros(2, dtype=np.int64),
                                0.0, 0.5, None)


def kernels_loaded() -> bool:
    """Whether this process runs the compiled kernels: compiled_kernels() has been asked and chose numba (asking
    here loads nothing)."""
    return bool(_KERNELS) and _KERNELS[0] is not None


def compiled_kernels():
    """The module core.pheromone_kernel, or None (numba is not installed, or the numpy reference was
    asked for).  Imported on first use, so a process that never needs it never loads numba."""
    if not _KERNELS:
        name = os.environ.get("EMBERSWARM_KERNEL", "numba")
        if name not in KERNELS:
            raise ValueError(f"EMBERSWARM_KERNEL={name!r} is not one of {', '.join(KERNELS)}")
        use_kernel(name)
    return _KERNELS[0]
