"""Connected regions of grid cells: labelling, flood fill, and ordering a region along its length.

Generic 8-connected graph walks over boolean cell masks, compiled with numba, used by the
frontier detector (``flightstack.exploration.frontiers``) and usable by the planner. All
walks visit neighbours in one fixed order (4-neighbours first, then diagonals), so every
result is deterministic.

Ordering a curve-like region (``order_along``) is the frontier splitter's "order the pixels
along the boundary": a breadth-first walk from an extreme cell found by a double BFS sweep
(the reference uses a greedy nearest-neighbour walk, reference_spec.md 3.1). A closed loop
is first cut open by taking a small geodesic ball around the extreme cell, so the walk goes
round the loop in one direction instead of down both sides at once.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TypeVar, cast

import numba
import numpy as np
import numpy.typing as npt

from flightstack.core.errors import InvalidInput
from flightstack.core.types import BoolArray, IntArray

_F = TypeVar("_F", bound=Callable[..., object])
# The 8-neighbourhood, 4-neighbours first so that walks prefer straight steps (and the first
# four rows are the 4-neighbourhood).
OFFSETS_8 = np.array(
    [[-1, 0], [1, 0], [0, -1], [0, 1], [-1, -1], [-1, 1], [1, -1], [1, 1]], dtype=np.int64
)


def _jit(func: _F) -> _F:
    """Compile ``func`` with numba in nopython mode, cached on disk, keeping its type."""
    return cast(_F, numba.njit(cache=True, nogil=True)(func))


def label_regions(
    mask: BoolArray, min_cells: int = 1, connectivity: int = 8
) -> tuple[IntArray, IntArray, IntArray]:
    """Connected regions of ``mask``, numbered in raster order of their first cell.

    Same partition and numbering as ``scipy.ndimage.label`` (with a 3x3 structure for 8,
    its default cross for 4), but the cells come grouped by region, and regions smaller
    than ``min_cells`` are dropped.

    Args:
        mask: (rows, cols) bool.
        min_cells: Smallest region kept.
        connectivity: 8, or 4.

    Returns:
        (rows, cols, starts): the kept cells grouped by region (breadth-first from the
        region's first raster cell) and each region's offset (length n_regions + 1).

    Raises:
        InvalidInput: For a connectivity other than 4 or 8.
    """
    if connectivity not in (4, 8):
        raise InvalidInput(f"label_regions connectivity must be 4 or 8, got {connectivity}")
    offsets = OFFSETS_8 if connectivity == 8 else OFFSETS_8[:4]
    return _label(np.ascontiguousarray(mask, dtype=np.bool_), int(min_cells), offsets)


def region_sizes(mask: BoolArray, connectivity: int = 8) -> IntArray:
    """Each cell's region size: the cell count of its connected region of ``mask``.

    Args:
        mask: (rows, cols) bool.
        connectivity: 8, or 4.

    Returns:
        (rows, cols) int64, 0 outside ``mask``.

    Raises:
        InvalidInput: For a connectivity other than 4 or 8.
    """
    cell_r, cell_c, starts = label_regions(mask, 1, connectivity)
    return np.asarray(_paint_sizes(mask.shape[0], mask.shape[1], cell_r, cell_c, starts))


def flood_fill(passable: BoolArray, seeds_rc: IntArray, connectivity: int = 8) -> BoolArray:
    """Cells of ``passable`` connected to any of the seed cells.

    Args:
        passable: (rows, cols) bool.
        seeds_rc: (k, 2) int (row, col) seeds inside the grid; non-passable seeds are ignored.
        connectivity: 8, or 4. An 8-connected planner that forbids corner cutting reaches
            exactly the 4-connected region, so reachability must use 4 then.

    Returns:
        (rows, cols) bool, the union of the seeds' regions.

    Raises:
        InvalidInput: If a seed lies outside the grid.
    """
    seeds = np.ascontiguousarray(np.asarray(seeds_rc, dtype=np.int64).reshape(-1, 2))
    rows, cols = passable.shape
    if np.any((seeds < 0) | (seeds >= np.array([rows, cols]))):
        raise InvalidInput(f"flood_fill seeds outside the {rows}x{cols} grid")
    if connectivity not in (4, 8):
        raise InvalidInput(f"flood_fill connectivity must be 4 or 8, got {connectivity}")
    diagonal = 1 if connectivity == 8 else 0
    return np.asarray(_flood(np.ascontiguousarray(passable, dtype=np.bool_), seeds, diagonal))


def order_along(
    cell_r: IntArray, cell_c: IntArray, starts: IntArray, min_cells: int
) -> tuple[IntArray, IntArray]:
    """Reorder the cells of each region with at least ``min_cells`` cells along its length.

    Args:
        cell_r: Row of each cell, grouped by region (as ``label_regions`` returns them).
        cell_c: Column of each cell.
        starts: Offsets of the regions (length n_regions + 1); each region 8-connected.
        min_cells: Smaller regions keep their order.

    Returns:
        (rows, cols) with every large region's cells in walk order (a permutation inside
        each region).
    """
    rows = np.ascontiguousarray(cell_r, dtype=np.int64)
    cols = np.ascontiguousarray(cell_c, dtype=np.int64)
    offsets = np.ascontiguousarray(starts, dtype=np.int64)
    return _order_regions(rows, cols, offsets, int(min_cells), OFFSETS_8)


@_jit
def _order_regions(
    cell_r: npt.NDArray[np.int64],
    cell_c: npt.NDArray[np.int64],
    starts: npt.NDArray[np.int64],
    min_cells: int,
    offsets: npt.NDArray[np.int64],
) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64]]:
    """Kernel of ``order_along``."""
    out_r = cell_r.copy()
    out_c = cell_c.copy()
    for k in range(starts.shape[0] - 1):
        first, last = starts[k], starts[k + 1]
        if last - first >= min_cells:
            order = _boundary_order(cell_r[first:last], cell_c[first:last], offsets)
            out_r[first:last] = cell_r[first:last][order]
            out_c[first:last] = cell_c[first:last][order]
    return out_r, out_c


@_jit
def _claim_run(
    passable: npt.NDArray[np.bool_],
    reached: npt.NDArray[np.bool_],
    r: int,
    c: int,
    runs: npt.NDArray[np.int32],
    top: int,
) -> int:
    """Mark the open run of row ``r`` through column ``c`` reached and push it on ``runs``."""
    cols = passable.shape[1]
    lo = c
    while lo > 0 and passable[r, lo - 1] and not reached[r, lo - 1]:
        lo -= 1
    hi = c
    while hi + 1 < cols and passable[r, hi + 1] and not reached[r, hi + 1]:
        hi += 1
    for j in range(lo, hi + 1):
        reached[r, j] = True
    runs[top, 0] = r
    runs[top, 1] = lo
    runs[top, 2] = hi
    return top + 1


@_jit
def _flood(
    passable: npt.NDArray[np.bool_], seeds: npt.NDArray[np.int64], diagonal: int
) -> npt.NDArray[np.bool_]:
    """Kernel of ``flood_fill``: a scanline fill, whole row runs at a time.

    ``diagonal`` is 1 for 8-connectivity (runs touching [lo - 1, hi + 1]) and 0 for
    4-connectivity (runs overlapping [lo, hi]).

    A run is marked when it is found, so each run is pushed once and the stack never holds
    more runs than a grid can have (one per two cells of a row, plus one per row).
    """
    rows, cols = passable.shape
    reached = np.zeros((rows, cols), dtype=np.bool_)
    runs = np.empty((rows * (cols // 2 + 1) + 1, 3), dtype=np.int32)
    top = 0
    for k in range(seeds.shape[0]):
        r, c = seeds[k, 0], seeds[k, 1]
        if passable[r, c] and not reached[r, c]:
            top = _claim_run(passable, reached, r, c, runs, top)
        while top > 0:
            top -= 1
            r, lo, hi = runs[top, 0], runs[top, 1], runs[top, 2]
            for nr in (r - 1, r + 1):
                if 0 <= nr < rows:
                    for j in range(max(lo - diagonal, 0), min(hi + 1 + diagonal, cols)):
                        if passable[nr, j] and not reached[nr, j]:
                            top = _claim_run(passable, reached, nr, j, runs, top)
    return reached


@_jit
def _paint_sizes(
    rows: int,
    cols: int,
    cell_r: npt.NDArray[np.int64],
    cell_c: npt.NDArray[np.int64],
    starts: npt.NDArray[np.int64],
) -> IntArray:
    """Kernel of ``region_sizes``: write each region's size on its cells."""
    sizes = np.zeros((rows, cols), dtype=np.int64)
    for k in range(starts.shape[0] - 1):
        for i in range(starts[k], starts[k + 1]):
            sizes[cell_r[i], cell_c[i]] = starts[k + 1] - starts[k]
    return sizes


@_jit
def _label(
    mask: npt.NDArray[np.bool_], min_cells: int, offsets: npt.NDArray[np.int64]
) -> tuple[IntArray, IntArray, IntArray]:
    """Kernel of ``label_regions``."""
    rows, cols = mask.shape
    seen = np.zeros((rows, cols), dtype=np.bool_)
    total = 0
    for r in range(rows):
        for c in range(cols):
            if mask[r, c]:
                total += 1
    cell_r = np.empty(total, dtype=np.int64)
    cell_c = np.empty(total, dtype=np.int64)
    starts = np.zeros(total + 1, dtype=np.int64)
    n_kept = 0
    tail = 0
    for r in range(rows):
        for c in range(cols):
            if not mask[r, c] or seen[r, c]:
                continue
            head = tail
            first = tail
            seen[r, c] = True
            cell_r[tail] = r
            cell_c[tail] = c
            tail += 1
            while head < tail:
                cr = cell_r[head]
                cc = cell_c[head]
                head += 1
                for k in range(offsets.shape[0]):
                    nr = cr + offsets[k, 0]
                    nc = cc + offsets[k, 1]
                    if 0 <= nr < rows and 0 <= nc < cols and mask[nr, nc] and not seen[nr, nc]:
                        seen[nr, nc] = True
                        cell_r[tail] = nr
                        cell_c[tail] = nc
                        tail += 1
            if tail - first < min_cells:
                tail = first
            else:
                n_kept += 1
                starts[n_kept] = tail
    return cell_r[:tail], cell_c[:tail], starts[: n_kept + 1]


@_jit
def _neighbour_table(
    lr: npt.NDArray[np.int64], lc: npt.NDArray[np.int64], offsets: npt.NDArray[np.int64]
) -> npt.NDArray[np.int64]:
    """(n, 8) indices of each cell's 8-neighbours inside the region (-1 where none)."""
    n = lr.shape[0]
    r0 = lr.min() - 1
    c0 = lc.min() - 1
    index = np.full((lr.max() - r0 + 2, lc.max() - c0 + 2), -1, dtype=np.int64)
    for i in range(n):
        index[lr[i] - r0, lc[i] - c0] = i
    table = np.empty((n, 8), dtype=np.int64)
    for i in range(n):
        for k in range(8):
            table[i, k] = index[lr[i] - r0 + offsets[k, 0], lc[i] - c0 + offsets[k, 1]]
    return table


@_jit
def _bfs(
    table: npt.NDArray[np.int64],
    free: npt.NDArray[np.bool_],
    source: int,
    dist: npt.NDArray[np.int64],
    out: npt.NDArray[np.int64],
    start: int,
) -> int:
    """Breadth-first walk from ``source`` over cells with ``free`` set, consuming them.

    Appends the visited cells (in non-decreasing distance) to ``out[start:]``, writes their
    hop distance into ``dist`` and returns how many were visited.
    """
    free[source] = False
    dist[source] = 0
    out[start] = source
    head = start
    tail = start + 1
    while head < tail:
        cell = out[head]
        head += 1
        for k in range(8):
            nb = table[cell, k]
            if nb >= 0 and free[nb]:
                free[nb] = False
                dist[nb] = dist[cell] + 1
                out[tail] = nb
                tail += 1
    return tail - start


@_jit
def _sweep_from_extreme(
    table: npt.NDArray[np.int64], lr: npt.NDArray[np.int64], lc: npt.NDArray[np.int64]
) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64]]:
    """BFS order and hop distances from an extreme cell found by a double sweep.

    Of the two extremes, the one first in raster order is used, for a stable direction.
    """
    n = lr.shape[0]
    dist = np.full(n, -1, dtype=np.int64)
    walk = np.empty(n, dtype=np.int64)
    visited = _bfs(table, np.ones(n, dtype=np.bool_), 0, dist, walk, 0)
    start = walk[visited - 1]
    reached = _bfs(table, np.ones(n, dtype=np.bool_), start, dist, walk, 0)
    other = walk[reached - 1]
    if (lr[other], lc[other]) < (lr[start], lc[start]):
        reached = _bfs(table, np.ones(n, dtype=np.bool_), other, dist, walk, 0)
    return walk[:reached], dist


@_jit
def _boundary_order(
    lr: npt.NDArray[np.int64], lc: npt.NDArray[np.int64], offsets: npt.NDArray[np.int64]
) -> npt.NDArray[np.int64]:
    """Order one 8-connected region's cells along its length (see the module docstring).

    Cells within a geodesic ball around the extreme cell are cut off first. The rest is
    walked breadth-first from ``entry``, its cell nearest the ball; the ball itself is
    walked from ``entry`` too and put first in reverse, so the order runs one way round a
    loop: ball (far side -> entry side), then the rest from ``entry`` onwards.
    """
    n = lr.shape[0]
    table = _neighbour_table(lr, lc, offsets)
    by_dist, dist = _sweep_from_extreme(table, lr, lc)
    ball = math.ceil(n / max(dist[by_dist[-1]], 1)) + 1  # about twice the thickness
    rest = dist > ball
    entry = -1
    for cell in by_dist:
        if rest[cell]:
            entry = cell
            break
    if entry < 0:
        return by_dist
    in_ball = ~rest
    in_ball[entry] = True
    scratch = np.full(n, -1, dtype=np.int64)
    ball_walk = np.empty(n, dtype=np.int64)
    count = _bfs(table, in_ball, entry, scratch, ball_walk, 0)
    order = np.empty(n, dtype=np.int64)
    k = 0
    for j in range(count - 1, 0, -1):  # skip ball_walk[0], the entry cell itself
        order[k] = ball_walk[j]
        k += 1
    for cell in by_dist:
        if in_ball[cell]:  # ball cells the walk from entry missed (not expected)
            order[k] = cell
            k += 1
    for cell in by_dist:
        if rest[cell]:
            k += _bfs(table, rest, cell, scratch, order, k)
    return order[:k]
