"""Line-of-sight visibility of grid cells from a viewpoint, within a sensor disc.

This is the ``visible(c, p)`` predicate of the paper's Eq. 5 and Eq. 8: a cell ``c`` is
visible from a viewpoint ``p`` when it lies within the sensor range (Euclidean, cell
centres) and no *blocking* cell lies strictly between them on a digital ray.

The rays are a precomputed tree over the cells of the disc (a :class:`VisibilityKernel`):
every disc cell's parent is the previous cell on the DDA line from the centre to it, so a
cell is visible iff its parent is visible and the parent does not block. One pass over the
disc, in order of Chebyshev distance, decides visibility of every cell in ``O(disc)`` per
viewpoint (about 2,800 cells for a 3 m range at 0.1 m), in numba. The blocking cell itself
is visible (it is the surface the ray hits). Cells outside the grid are never visible and
end their rays.

Which cells block and which are counted is the caller's choice (``blocked`` and ``target``
masks): the Information-Gain selector blocks on occupied cells and counts unknown ones
(unknown cells are treated as transparent, the optimistic assumption of Eq. 5).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numba
import numpy as np
import numpy.typing as npt

from flightstack.core.errors import InvalidInput

BoolArray = npt.NDArray[np.bool_]
IntArray = npt.NDArray[np.int64]


@dataclass(frozen=True, eq=False)
class VisibilityKernel:
    """The ray tree over the cells of a disc.

    Attributes:
        radius_cells: Disc radius in cells (sensor range / resolution).
        offsets: (N, 2) int64 (d_row, d_col) of the disc cells, centre first, sorted by
            Chebyshev distance so that every parent precedes its children.
        parent: (N,) int64 index of each cell's parent in ``offsets``; -1 for the centre.
    """

    radius_cells: float
    offsets: IntArray
    parent: IntArray

    @property
    def size(self) -> int:
        """Number of cells in the disc."""
        return int(self.offsets.shape[0])


@functools.lru_cache(maxsize=16)
def make_kernel(radius_m: float, resolution_m: float) -> VisibilityKernel:
    """Build (and cache) the ray tree for a sensor range on a grid.

    Args:
        radius_m: Sensor range, m (> 0).
        resolution_m: Grid cell side, m (> 0).

    Returns:
        The kernel; a cell is in the disc when its centre is within ``radius_m`` of the
        viewpoint cell's centre.

    Raises:
        InvalidInput: If a value is not positive and finite.
    """
    if not (math.isfinite(radius_m) and radius_m > 0 and resolution_m > 0):
        raise InvalidInput(f"bad visibility radius {radius_m} m or resolution {resolution_m} m")
    r = radius_m / resolution_m
    n = math.floor(r)
    dr, dc = np.mgrid[-n : n + 1, -n : n + 1]
    inside = dr**2 + dc**2 <= r * r + 1e-9
    dr, dc = dr[inside].astype(np.int64), dc[inside].astype(np.int64)
    cheb = np.maximum(np.abs(dr), np.abs(dc))
    order = np.lexsort((dr**2 + dc**2, cheb))
    dr, dc, cheb = dr[order], dc[order], cheb[order]
    index = {(int(a), int(b)): i for i, (a, b) in enumerate(zip(dr, dc, strict=True))}
    parent = np.full(dr.shape[0], -1, dtype=np.int64)
    for i in range(1, dr.shape[0]):
        d = int(cheb[i])
        # The previous DDA step towards the centre: scale by (d-1)/d and round.
        key = (round(float(dr[i]) * (d - 1) / d), round(float(dc[i]) * (d - 1) / d))
        parent[i] = index[key]
    offsets = np.stack([dr, dc], axis=1)
    offsets.setflags(write=False)
    parent.setflags(write=False)
    return VisibilityKernel(radius_cells=r, offsets=offsets, parent=parent)


@numba.njit(cache=True)
def _visible_flags(
    blocked: BoolArray, r0: int, c0: int, offsets: IntArray, parent: IntArray, vis: BoolArray
) -> None:
    rows, cols = blocked.shape
    n = offsets.shape[0]
    vis[0] = 0 <= r0 < rows and 0 <= c0 < cols
    for i in range(1, n):
        r = r0 + offsets[i, 0]
        c = c0 + offsets[i, 1]
        if r < 0 or r >= rows or c < 0 or c >= cols:
            vis[i] = False
            continue
        p = parent[i]
        if not vis[p]:
            vis[i] = False
            continue
        # The centre never blocks its own rays (the sensor sits there).
        vis[i] = p == 0 or not blocked[r0 + offsets[p, 0], c0 + offsets[p, 1]]


@numba.njit(cache=True)
def _count_many(
    blocked: BoolArray, target: BoolArray, cells: IntArray, offsets: IntArray, parent: IntArray
) -> IntArray:
    out = np.zeros(cells.shape[0], dtype=np.int64)
    vis = np.zeros(offsets.shape[0], dtype=np.bool_)
    for k in range(cells.shape[0]):
        r0, c0 = cells[k, 0], cells[k, 1]
        _visible_flags(blocked, r0, c0, offsets, parent, vis)
        count = 0
        for i in range(offsets.shape[0]):
            if vis[i] and target[r0 + offsets[i, 0], c0 + offsets[i, 1]]:
                count += 1
        out[k] = count
    return out


@numba.njit(cache=True)
def _sets_many(
    blocked: BoolArray, target: BoolArray, cells: IntArray, offsets: IntArray, parent: IntArray
) -> tuple[IntArray, IntArray]:
    cols = blocked.shape[1]
    indptr = np.zeros(cells.shape[0] + 1, dtype=np.int64)
    buf = np.empty(cells.shape[0] * offsets.shape[0], dtype=np.int64)
    vis = np.zeros(offsets.shape[0], dtype=np.bool_)
    m = 0
    for k in range(cells.shape[0]):
        r0, c0 = cells[k, 0], cells[k, 1]
        _visible_flags(blocked, r0, c0, offsets, parent, vis)
        for i in range(offsets.shape[0]):
            if vis[i]:
                r = r0 + offsets[i, 0]
                c = c0 + offsets[i, 1]
                if target[r, c]:
                    buf[m] = r * cols + c
                    m += 1
        indptr[k + 1] = m
    return indptr, buf[:m].copy()


def _check(blocked: BoolArray, target: BoolArray, cells: npt.ArrayLike) -> IntArray:
    if blocked.ndim != 2 or blocked.shape != target.shape:
        raise InvalidInput(f"blocked {blocked.shape} and target {target.shape} must match (2-D)")
    arr = np.asarray(cells, dtype=np.int64).reshape(-1, 2)
    return np.ascontiguousarray(arr)


def count_visible(
    blocked: BoolArray, target: BoolArray, cells: npt.ArrayLike, kernel: VisibilityKernel
) -> IntArray:
    """Count the target cells visible from each viewpoint cell.

    Args:
        blocked: (rows, cols) bool, cells that stop a ray (e.g. occupied).
        target: (rows, cols) bool, cells that are counted (e.g. unknown).
        cells: (n, 2) (row, col) viewpoint cells; out-of-grid viewpoints see nothing.
        kernel: The ray tree for the sensor range.

    Returns:
        (n,) int64 counts.
    """
    arr = _check(blocked, target, cells)
    b = np.ascontiguousarray(blocked, dtype=np.bool_)
    t = np.ascontiguousarray(target, dtype=np.bool_)
    result: IntArray = _count_many(b, t, arr, kernel.offsets, kernel.parent)
    return result


def visible_sets(
    blocked: BoolArray, target: BoolArray, cells: npt.ArrayLike, kernel: VisibilityKernel
) -> tuple[IntArray, IntArray]:
    """The target cells visible from each viewpoint, as a CSR structure.

    Args:
        blocked: (rows, cols) bool, cells that stop a ray.
        target: (rows, cols) bool, cells that are reported.
        cells: (n, 2) (row, col) viewpoint cells.
        kernel: The ray tree for the sensor range.

    Returns:
        ``(indptr, indices)``: viewpoint ``k`` sees the flat cell indices
        ``indices[indptr[k]:indptr[k + 1]]`` (``row * cols + col``).
    """
    arr = _check(blocked, target, cells)
    b = np.ascontiguousarray(blocked, dtype=np.bool_)
    t = np.ascontiguousarray(target, dtype=np.bool_)
    indptr, indices = _sets_many(b, t, arr, kernel.offsets, kernel.parent)
    return indptr, indices


def visible_mask(blocked: BoolArray, cell: tuple[int, int], kernel: VisibilityKernel) -> BoolArray:
    """All cells visible from one viewpoint, as a (rows, cols) mask (tests, plots).

    Args:
        blocked: (rows, cols) bool, cells that stop a ray.
        cell: (row, col) of the viewpoint.
        kernel: The ray tree for the sensor range.

    Returns:
        (rows, cols) bool, True where visible.
    """
    everything = np.ones_like(blocked, dtype=np.bool_)
    _, indices = visible_sets(blocked, everything, [cell], kernel)
    out = np.zeros(blocked.size, dtype=np.bool_)
    out[indices] = True
    return out.reshape(blocked.shape)
