"""Open travelling-salesman tours from a fixed start: nearest neighbour, then 2-opt.

The tour starts at node 0 (the robot) and does not return (an exploration route). The
cost matrix may be asymmetric-free planner distances (symmetric on a grid) and may hold
``inf`` for unreachable pairs, which the construction avoids while it can.

References: G. A. Croes, "A method for solving traveling-salesman problems" (1958) for
2-opt; https://en.wikipedia.org/wiki/2-opt.
"""

from __future__ import annotations

import numba
import numpy as np
import numpy.typing as npt

from flightstack.core.errors import InvalidInput

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

_BIG = 1e12  # stands in for inf so that 2-opt arithmetic stays finite


@numba.njit(cache=True)
def _nearest_neighbour(cost: FloatArray) -> IntArray:
    n = cost.shape[0]
    order = np.empty(n, dtype=np.int64)
    used = np.zeros(n, dtype=np.bool_)
    order[0] = 0
    used[0] = True
    for k in range(1, n):
        last = order[k - 1]
        best = -1
        best_cost = np.inf
        for j in range(n):
            if not used[j] and cost[last, j] < best_cost:
                best_cost = cost[last, j]
                best = j
        order[k] = best
        used[best] = True
    return order


@numba.njit(cache=True)
def _two_opt(cost: FloatArray, order: IntArray, max_rounds: int) -> IntArray:
    n = order.shape[0]
    tour = order.copy()
    for _ in range(max_rounds):
        improved = False
        for i in range(1, n - 1):
            for k in range(i + 1, n):
                a, b = tour[i - 1], tour[i]
                c = tour[k]
                # Open tour: reversing up to the last node removes no closing edge.
                before = cost[a, b] + (cost[c, tour[k + 1]] if k + 1 < n else 0.0)
                after = cost[a, c] + (cost[b, tour[k + 1]] if k + 1 < n else 0.0)
                if after < before - 1e-9:
                    tour[i : k + 1] = tour[i : k + 1][::-1].copy()
                    improved = True
        if not improved:
            break
    return tour


def solve_open_tour(cost: npt.ArrayLike, max_rounds: int = 50) -> IntArray:
    """Order the nodes into a short open tour that starts at node 0.

    Args:
        cost: (n, n) travel costs (e.g. planner distances, m); ``inf`` = unreachable.
        max_rounds: Cap on 2-opt improvement sweeps.

    Returns:
        (n,) int64 permutation of ``0..n-1`` with ``order[0] == 0``.

    Raises:
        InvalidInput: If ``cost`` is not square or has negative or NaN entries.
    """
    c = np.asarray(cost, dtype=np.float64)
    if c.ndim != 2 or c.shape[0] != c.shape[1] or c.shape[0] == 0:
        raise InvalidInput(f"cost matrix must be square and non-empty, got {c.shape}")
    if np.isnan(c).any() or (c < 0).any():
        raise InvalidInput("cost matrix has NaN or negative entries")
    c = np.where(np.isfinite(c), c, _BIG)
    order: IntArray = _two_opt(c, _nearest_neighbour(c), max_rounds)
    return order


def tour_cost(cost: npt.ArrayLike, order: npt.ArrayLike) -> float:
    """Total cost of visiting ``order`` in sequence (open tour)."""
    c = np.asarray(cost, dtype=np.float64)
    o = np.asarray(order, dtype=np.int64)
    return float(c[o[:-1], o[1:]].sum()) if o.shape[0] > 1 else 0.0
