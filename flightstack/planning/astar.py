"""8-connected A* and Dijkstra distance fields on a traversable mask, compiled with numba.

Algorithms: P. E. Hart, N. J. Nilsson, B. Raphael, "A Formal Basis for the Heuristic
Determination of Minimum Cost Paths" (1968), and E. W. Dijkstra (1959); octile heuristic as in
https://en.wikipedia.org/wiki/A*_search_algorithm (grid maps).

Two cost models:

* metric (default): straight step 1, diagonal step sqrt(2), octile heuristic (admissible and
  consistent), so the path is a shortest 8-connected path in length;
* uniform (``uniform_cost=True``, the ``paper`` profile): every step costs 1, so g counts steps,
  with the Chebyshev heuristic (also admissible and consistent), so the path has the fewest
  steps. This reproduces the reference's uniform step cost only: its Euclidean heuristic is
  inadmissible for step counts, and its missing re-parenting makes it suboptimal; neither is
  reproduced (reference_spec.md 5.2). Whatever the cost model, the caller measures the
  returned path's metric length (``plan`` does).

The start cell may itself be blocked (the robot is where it is); the goal must be
traversable. Cells are (row, col), see ``flightstack.core.types.GridSpec``.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from flightstack.core.errors import InvalidInput, NoPathFound
from flightstack.planning._kernels import astar_kernel, dijkstra_kernel

IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]
FloatArray = npt.NDArray[np.float64]


def as_traversable(traversable: npt.ArrayLike) -> BoolArray:
    """Validate a traversable mask and return it as a C-contiguous 2-D bool array.

    Raises:
        InvalidInput: The mask is not 2-D, empty or not boolean.
    """
    arr = np.asarray(traversable)
    if arr.ndim != 2 or arr.size == 0:
        raise InvalidInput(f"traversable mask must be a non-empty 2-D array, got {arr.shape}")
    if arr.dtype != np.bool_:
        raise InvalidInput(f"traversable mask must be bool, got {arr.dtype}")
    return np.ascontiguousarray(arr)


def check_cell(cell: tuple[int, int], shape: tuple[int, ...], name: str) -> tuple[int, int]:
    """Return ``cell`` as plain ints, raising ``InvalidInput`` if it lies outside ``shape``."""
    r, c = int(cell[0]), int(cell[1])
    if not (0 <= r < shape[0] and 0 <= c < shape[1]):
        raise InvalidInput(f"{name} cell {(r, c)} is outside the {shape[0]}x{shape[1]} grid")
    return r, c


def astar(
    traversable: npt.ArrayLike,
    start_cell: tuple[int, int],
    goal_cell: tuple[int, int],
    *,
    uniform_cost: bool = False,
    allow_corner_cutting: bool = False,
) -> IntArray:
    """Shortest 8-connected cell path from ``start_cell`` to ``goal_cell``.

    Args:
        traversable: Bool mask, shape (rows, cols), True where the robot centre may be.
        start_cell: (row, col) of the start; used even when it is not traversable.
        goal_cell: (row, col) of the goal; must be traversable.
        uniform_cost: Count steps (cost 1 for diagonal moves too) instead of length.
        allow_corner_cutting: Allow diagonal moves past a blocked orthogonal neighbour.

    Returns:
        int64 array (n, 2) of (row, col), from the start to the goal, both included
        (n = 1 when they are the same cell).

    Raises:
        InvalidInput: A cell lies outside the grid or the mask is malformed.
        NoPathFound: The goal is blocked or not connected to the start.
    """
    trav = as_traversable(traversable)
    sr, sc = check_cell(start_cell, trav.shape, "start")
    gr, gc = check_cell(goal_cell, trav.shape, "goal")
    if not trav[gr, gc]:
        raise NoPathFound(f"goal cell {(gr, gc)} is not traversable")
    path: IntArray = astar_kernel(
        trav, sr, sc, gr, gc, bool(uniform_cost), bool(allow_corner_cutting)
    )
    if path.shape[0] == 0:
        raise NoPathFound(f"goal cell {(gr, gc)} is not connected to start cell {(sr, sc)}")
    return path


def distance_field(
    traversable: npt.ArrayLike,
    start_cell: tuple[int, int],
    *,
    allow_corner_cutting: bool = False,
) -> FloatArray:
    """Shortest-path length from ``start_cell`` to every cell (Dijkstra, octile moves).

    Uses the same moves as ``astar`` with the metric cost, so ``field[goal]`` equals the length
    of ``astar``'s path to ``goal``, in cells.

    Args:
        traversable: Bool mask, shape (rows, cols).
        start_cell: (row, col) of the source; its own value is 0 even if it is blocked.
        allow_corner_cutting: Allow diagonal moves past a blocked orthogonal neighbour.

    Returns:
        float64 array (rows, cols) of path lengths in cells (multiply by the resolution for
        metres); ``inf`` where unreachable.

    Raises:
        InvalidInput: The start lies outside the grid or the mask is malformed.
    """
    trav = as_traversable(traversable)
    sr, sc = check_cell(start_cell, trav.shape, "start")
    field: FloatArray = dijkstra_kernel(trav, sr, sc, bool(allow_corner_cutting))
    return field
