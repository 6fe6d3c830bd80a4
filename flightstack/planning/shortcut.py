"""Line-of-sight path shortening for flight: keep only the waypoints the robot must turn at.

Greedy: from the current waypoint, skip ahead along the cell path for as long as the straight
segment to the next cell stays on traversable cells, then keep the last visible cell.

Line of sight is tested with a supercover line between cell centres: every cell the segment
passes through, and where it crosses a cell corner exactly, both cells beside the corner (so a
segment never slips diagonally between two blocked cells). This is conservative: a segment
accepted here never touches a blocked cell. The walk is the supercover variant of the grid
walk in "Line drawing on a grid", Red Blob Games (https://www.redblobgames.com/grids/line-drawing/).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from flightstack.core.errors import InvalidInput
from flightstack.planning._kernels import njit_cached
from flightstack.planning.astar import as_traversable

IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]


@njit_cached
def _open(trav: BoolArray, r: int, c: int) -> bool:
    return 0 <= r < trav.shape[0] and 0 <= c < trav.shape[1] and bool(trav[r, c])


@njit_cached
def line_of_sight(trav: BoolArray, r0: int, c0: int, r1: int, c1: int) -> bool:
    """True when the supercover line from cell (r0, c0) to cell (r1, c1) is all traversable.

    Both end cells are part of the line.
    """
    nr = abs(r1 - r0)
    nc = abs(c1 - c0)
    sr = 1 if r1 > r0 else -1
    sc = 1 if c1 > c0 else -1
    r = r0
    c = c0
    if not _open(trav, r, c):
        return False
    ir = 0
    ic = 0
    while ir < nr or ic < nc:
        # Compare where the segment leaves the current cell: through a vertical side
        # ((0.5 + ic) / nc) or a horizontal one ((0.5 + ir) / nr), cross-multiplied.
        decision = (1 + 2 * ic) * nr - (1 + 2 * ir) * nc
        if decision == 0:
            if not (_open(trav, r + sr, c) and _open(trav, r, c + sc)):
                return False
            r += sr
            c += sc
            ir += 1
            ic += 1
        elif decision < 0:
            c += sc
            ic += 1
        else:
            r += sr
            ir += 1
        if not _open(trav, r, c):
            return False
    return True


@njit_cached
def _shortcut_kernel(cells: IntArray, trav: BoolArray) -> IntArray:
    n = cells.shape[0]
    keep = np.zeros(n, dtype=np.bool_)
    keep[0] = True
    keep[n - 1] = True
    anchor = 0
    while anchor < n - 1:
        best = anchor + 1  # the next path cell is adjacent: always reachable
        k = anchor + 2
        while k < n and line_of_sight(
            trav, cells[anchor, 0], cells[anchor, 1], cells[k, 0], cells[k, 1]
        ):
            best = k
            k += 1
        keep[best] = True
        anchor = best
    return cells[keep].copy()


def shortcut(cells: npt.ArrayLike, traversable: npt.ArrayLike) -> IntArray:
    """Reduce a cell path to line-of-sight waypoints.

    Args:
        cells: int (n, 2) cell path of 8-neighbour steps (e.g. from ``astar``), n >= 1.
        traversable: Bool mask, shape (rows, cols), the one the path was planned on.

    Returns:
        int64 (k, 2) waypoints, a subsequence of ``cells`` that starts with its first cell and
        ends with its last; consecutive waypoints see each other (supercover test), except that
        a waypoint may follow its predecessor on the original path when no line of sight
        exists (e.g. out of a blocked start cell).

    Raises:
        InvalidInput: ``cells`` is not (n, 2) with n >= 1 or leaves the grid.
    """
    trav = as_traversable(traversable)
    path = np.ascontiguousarray(np.asarray(cells), dtype=np.int64)
    if path.ndim != 2 or path.shape[1] != 2 or path.shape[0] == 0:
        raise InvalidInput(f"cells must have shape (n, 2) with n >= 1, got {path.shape}")
    inside = (path >= 0).all() and (path[:, 0] < trav.shape[0]).all()
    if not (inside and (path[:, 1] < trav.shape[1]).all()):
        raise InvalidInput("cells leave the traversable grid")
    out: IntArray = _shortcut_kernel(path, trav)
    return out
