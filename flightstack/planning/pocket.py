"""A way out for a robot stuck in a pocket of the traversable mask.

Inflation can close over the robot: new readings reveal two poles whose inflated discs meet
around it. ``traversable_mask`` lets it leave along rising clearance, but that escape can end
in a crumb of free cells. A robot left there sees no reachable frontier and its exploration
ends as if the map were complete. ``connect_pocket`` opens a straight line over known-free
cells to the nearest larger region; the flight's survey and the training env (``default`` and
``arena`` profiles) both use it.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from scipy import ndimage

BoolArray = npt.NDArray[np.bool_]

_FOUR = ndimage.generate_binary_structure(2, 1)
_EIGHT = ndimage.generate_binary_structure(2, 2)

POCKET_MAX_CELLS = 60
"""A robot component this small is a pocket (e.g. between a pole's inflation and the fence)."""


def connect_pocket(
    trav: BoolArray, passable: BoolArray, robot_cell: tuple[int, int], corner_cutting: bool
) -> bool:
    """Open a straight way from a robot stuck in a pocket to the nearest larger region.

    The start's escape route in ``traversable_mask`` climbs the clearance gradient away
    from the nearest obstacle, which can run into the fence; a robot left in such a pocket
    would see no reachable frontier and call the map complete. The way out is opened (in
    place) only along known-free cells (``passable``), so it never crosses an obstacle.

    Returns:
        True when a way out was opened.
    """
    labels, _ = ndimage.label(trav, structure=_EIGHT if corner_cutting else _FOUR)
    mine = labels[robot_cell]
    sizes = np.bincount(labels.ravel())
    if mine == 0 or sizes[mine] > POCKET_MAX_CELLS:
        return False
    # Only a larger region is a way out: the nearest other cell may be another pocket (two
    # poles whose inflation closes over the vehicle leave crumbs of free cells around it),
    # and a robot joined to a crumb is still stuck (SITL MAVLink seed 4 then called the map
    # complete at 78.6 % coverage).
    big = sizes > POCKET_MAX_CELLS
    big[0] = False
    others = big[labels]
    if not others.any():
        return False
    _, (ir, ic) = ndimage.distance_transform_edt(~others, return_indices=True)
    r0, c0 = robot_cell
    r1, c1 = int(ir[r0, c0]), int(ic[r0, c0])
    n = 2 * max(abs(r1 - r0), abs(c1 - c0)) + 1
    rows = np.rint(np.linspace(r0, r1, n)).astype(np.int64)
    cols = np.rint(np.linspace(c0, c1, n)).astype(np.int64)
    if not bool(np.all(passable[rows, cols] | trav[rows, cols])):
        return False
    # Each step of the sampled line may move diagonally; open its 4-neighbour corner too.
    trav[rows, cols] = True
    trav[rows[1:], cols[:-1]] |= passable[rows[1:], cols[:-1]]
    return True
