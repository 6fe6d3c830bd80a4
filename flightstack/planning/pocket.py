"""A way out for a robot stuck in a pocket of the traversable mask.

Inflation can close over the robot: new readings reveal two poles whose inflated discs meet
around it. ``traversable_mask`` lets it leave along rising clearance, but that escape can end
in a crumb of free cells. A robot left there sees no reachable frontier and its exploration
ends as if the map were complete. The same happens on a larger scale: a robot that flew down
a corridor between poles, mapped only in part when it went in, is left in a dead end of a few
square metres once the poles' far sides are seen and their inflation closes the corridor's
mouth (SITL, default profile, high density: two missions ended "complete" at 43 % and 47 %
known, in components of 243 and 61 cells). ``connect_pocket`` opens the shortest way over
known-free cells from such a component to the nearest larger region; the flight's survey and
the training env (``default`` and ``arena`` profiles) both use it.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from scipy import ndimage

BoolArray = npt.NDArray[np.bool_]

_FOUR = ndimage.generate_binary_structure(2, 1)
_EIGHT = ndimage.generate_binary_structure(2, 2)

_STEPS_4 = ((-1, 0), (1, 0), (0, -1), (0, 1))
_STEPS_8 = (*_STEPS_4, (-1, -1), (-1, 1), (1, -1), (1, 1))

POCKET_MAX_CELLS = 60
"""A robot component this small is a pocket (e.g. between a pole's inflation and the fence)."""


def connect_pocket(
    trav: BoolArray, passable: BoolArray, robot_cell: tuple[int, int], corner_cutting: bool
) -> bool:
    """Open the shortest known-free way from a robot stuck in a pocket to a larger region.

    A pocket is the robot's component of ``trav`` when it holds at most
    ``POCKET_MAX_CELLS`` cells, or when another component is larger (the robot is cut off
    from the bulk of the map). The way out leads to the nearest component larger than both
    the pocket and ``POCKET_MAX_CELLS``: a breadth-first search from the whole pocket over
    known-free cells (``passable``) that have known-free cells all round, or over any
    known-free cell when those leave no way, so it never crosses an obstacle or unknown
    space, and leaves by the corridor's mouth the robot came in through when there is one.
    The route's cells are opened in ``trav`` (in place).

    Args:
        trav: (rows, cols) traversable mask, modified in place.
        passable: (rows, cols) known-free cells a way out may cross.
        robot_cell: The robot's (row, col).
        corner_cutting: The planner's connectivity (8 when True, else 4).

    Returns:
        True when a way out was opened.
    """
    labels, _ = ndimage.label(trav, structure=_EIGHT if corner_cutting else _FOUR)
    mine = labels[robot_cell]
    if mine == 0:
        return False
    sizes = np.bincount(labels.ravel())
    sizes[0] = 0
    own = int(sizes[mine])
    if own > POCKET_MAX_CELLS and own >= int(np.max(np.delete(sizes, mine))):
        return False
    # Only a larger region is a way out: the nearest other cell may be another pocket (two
    # poles whose inflation closes over the vehicle leave crumbs of free cells around it),
    # and a robot joined to a crumb is still stuck (SITL MAVLink seed 4 then called the map
    # complete at 78.6 % coverage).
    big = sizes > max(own, POCKET_MAX_CELLS)
    others = big[labels]
    if not others.any():
        return False
    pocket = labels == mine
    free = np.asarray(passable, dtype=bool)
    roomy = ndimage.binary_erosion(free, structure=_EIGHT, border_value=0)
    for allowed in (roomy | trav, free | trav):
        route = _route(pocket, others, allowed, corner_cutting)
        if route is not None:
            trav[route] = True
            return True
    return False


def _route(
    sources: BoolArray, targets: BoolArray, allowed: BoolArray, corner_cutting: bool
) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64]] | None:
    """Cells of a shortest ``allowed`` route from any source cell to a target cell, or None."""
    rows, cols = allowed.shape
    steps = _STEPS_8 if corner_cutting else _STEPS_4
    parent = np.full(rows * cols, -2, dtype=np.int64)
    frontier = np.flatnonzero(sources)
    parent[frontier] = -1
    flat_allowed = allowed.ravel()
    flat_targets = targets.ravel()
    while frontier.size:
        r, c = np.divmod(frontier, cols)
        nxt: list[npt.NDArray[np.int64]] = []
        for dr, dc in steps:
            nr, nc = r + dr, c + dc
            ok = (nr >= 0) & (nr < rows) & (nc >= 0) & (nc < cols)
            idx = nr[ok] * cols + nc[ok]
            src = frontier[ok]
            fresh = (parent[idx] == -2) & flat_allowed[idx]
            idx, src = idx[fresh], src[fresh]
            idx, first = np.unique(idx, return_index=True)
            parent[idx] = src[first]
            nxt.append(idx)
        frontier = np.unique(np.concatenate(nxt))
        hit = frontier[flat_targets[frontier]]
        if hit.size:
            cell = int(hit[0])
            path = [cell]
            while parent[cell] >= 0:
                cell = int(parent[cell])
                path.append(cell)
            flat = np.asarray(path, dtype=np.int64)
            return flat // cols, flat % cols
    return None
