"""Compiled grid searches (A*, Dijkstra) and their building blocks: heap, moves, heuristic.

Everything here is compiled with numba (``cache=True``, so the machine code is reused between
processes). Every compiled function that calls another lives in this one file on purpose:
numba invalidates a cached function when *its own* source file changes, not when a callee's
does, so a kernel split across files would keep running a stale copy of an edited helper.

The open list is an indexed binary heap: ``pos[node]`` holds the node's slot in
the heap, ``UNSEEN`` (-1) before it is first reached and ``CLOSED`` (-2) once expanded. A
node whose cost improves has its key lowered in place (decrease-key) instead of being pushed
again: on a 1000x1000 forest map, lazy deletion popped almost one stale entry per useful one
and was 1.5x slower. Entries are ordered by f, ties broken towards the larger g (the deeper
node), which keeps A* from flooding plateaus of equal f on open maps.

Moves are the 8 grid neighbours, on a flattened copy of the mask padded with a blocked border
(no bounds checks in the inner loop). A diagonal move is "corner cutting" when one of the two
orthogonal cells it passes between is blocked; unless allowed, such a move is refused.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Final, TypeVar, cast

import numba
import numpy as np
import numpy.typing as npt

_F = TypeVar("_F", bound=Callable[..., Any])

BoolArray = npt.NDArray[np.bool_]
FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
MoveArray = npt.NDArray[np.int8]
PosArray = npt.NDArray[np.int32]

SQRT2: Final[float] = float(np.sqrt(2.0))
UNSEEN: Final[int] = -1
CLOSED: Final[int] = -2

# The 8 moves (d_row, d_col): orthogonal ones first, then diagonal ones.
MOVE_DR: Final = np.array([-1, 1, 0, 0, -1, -1, 1, 1], dtype=np.int64)
MOVE_DC: Final = np.array([0, 0, -1, 1, -1, 1, -1, 1], dtype=np.int64)


def njit_cached(fn: _F) -> _F:
    """Compile ``fn`` with numba in nopython mode, caching the machine code on disk."""
    return cast(_F, numba.njit(cache=True, nogil=True)(fn))


@njit_cached
def padded(trav: npt.NDArray[np.bool_]) -> npt.NDArray[np.bool_]:
    """The mask with a one-cell blocked border, flattened: moves then need no bounds checks.

    Cell (r, c) of ``trav`` is index (r + 1) * (cols + 2) + c + 1 of the result.
    """
    rows, cols = trav.shape
    out = np.zeros((rows + 2) * (cols + 2), dtype=np.bool_)
    for r in range(rows):
        base = (r + 1) * (cols + 2) + 1
        for c in range(cols):
            out[base + c] = trav[r, c]
    return out


@njit_cached
def move_allowed(flat: npt.NDArray[np.bool_], u: int, width: int, k: int, allow_cut: bool) -> bool:
    """True when move ``k`` from padded index ``u`` lands on a traversable cell, legally.

    Args:
        flat: Padded flat mask from ``padded``.
        u: Padded index of the cell moved from.
        width: Padded row length (cols + 2).
        k: Move index into ``MOVE_DR`` / ``MOVE_DC``.
        allow_cut: Allow a diagonal move between two cells of which one is blocked.

    Returns:
        Whether the move is legal.
    """
    dr = MOVE_DR[k]
    dc = MOVE_DC[k]
    if not flat[u + dr * width + dc]:
        return False
    if k >= 4 and not allow_cut:
        return bool(flat[u + dr * width] and flat[u + dc])
    return True


@njit_cached
def heuristic(r: int, c: int, gr: int, gc: int, uniform: bool) -> float:
    """Admissible, consistent distance estimate to the goal, in cells (or steps).

    Octile distance for the sqrt(2) diagonal cost; Chebyshev distance (step count) for the
    uniform cost.
    """
    dy = abs(gr - r)
    dx = abs(gc - c)
    lo = min(dx, dy)
    hi = max(dx, dy)
    if uniform:
        return float(hi)
    return float(hi - lo) + SQRT2 * float(lo)


@njit_cached
def heap_less(f1: float, g1: float, f2: float, g2: float) -> bool:
    """Heap order: smaller f first, then larger g."""
    return f1 < f2 or (f1 == f2 and g1 > g2)


@njit_cached
def new_heap(capacity: int) -> FloatArray:
    """Empty heap storage: one row (f, g, node) per entry, kept together for cache locality."""
    return np.empty((capacity, 3), dtype=np.float64)


@njit_cached
def heap_reserve(heap: FloatArray, size: int, extra: int) -> FloatArray:
    """Return heap storage with room for ``extra`` more entries (doubling when full)."""
    if size + extra <= heap.shape[0]:
        return heap
    grown = np.empty((max(2 * heap.shape[0], size + extra), 3), dtype=np.float64)
    grown[:size] = heap[:size]
    return grown


@njit_cached
def _copy_row(heap: FloatArray, pos: PosArray, src: int, dst: int) -> None:
    heap[dst, 0] = heap[src, 0]
    heap[dst, 1] = heap[src, 1]
    heap[dst, 2] = heap[src, 2]
    pos[int(heap[dst, 2])] = dst


@njit_cached
def _sift_up(heap: FloatArray, pos: PosArray, i: int) -> None:
    f = heap[i, 0]
    g = heap[i, 1]
    v = heap[i, 2]
    while i > 0:
        p = (i - 1) >> 1
        if not heap_less(f, g, heap[p, 0], heap[p, 1]):
            break
        _copy_row(heap, pos, p, i)
        i = p
    heap[i, 0] = f
    heap[i, 1] = g
    heap[i, 2] = v
    pos[int(v)] = i


@njit_cached
def heap_update(heap: FloatArray, pos: PosArray, size: int, f: float, g: float, v: int) -> int:
    """Insert node ``v`` with (f, g), or lower its key if it is queued; returns the new size.

    The caller guarantees capacity (``heap_reserve``) and that (f, g) improves on a queued
    entry (costs only decrease).
    """
    i = pos[v]
    if i < 0:
        i = size
        size += 1
    heap[i, 0] = f
    heap[i, 1] = g
    heap[i, 2] = v
    _sift_up(heap, pos, i)
    return size


@njit_cached
def heap_pop(heap: FloatArray, pos: PosArray, size: int) -> tuple[float, int, int]:
    """Pop the smallest entry and mark its node ``CLOSED``; returns (g, node, new size)."""
    top_g = heap[0, 1]
    top_v = int(heap[0, 2])
    pos[top_v] = CLOSED
    size -= 1
    f = heap[size, 0]
    g = heap[size, 1]
    v = heap[size, 2]
    i = 0
    while True:
        child = 2 * i + 1
        if child >= size:
            break
        if child + 1 < size and heap_less(
            heap[child + 1, 0], heap[child + 1, 1], heap[child, 0], heap[child, 1]
        ):
            child += 1
        if not heap_less(heap[child, 0], heap[child, 1], f, g):
            break
        _copy_row(heap, pos, child, i)
        i = child
    if size > 0:
        heap[i, 0] = f
        heap[i, 1] = g
        heap[i, 2] = v
        pos[int(v)] = i
    return top_g, top_v, size


@njit_cached
def _reconstruct(move: MoveArray, start: int, goal: int, width: int) -> IntArray:
    """Cell path (n, 2) from padded index ``start`` to ``goal``, following the arrival moves."""
    n = 1
    v = goal
    while v != start:
        v -= MOVE_DR[move[v]] * width + MOVE_DC[move[v]]
        n += 1
    out = np.empty((n, 2), dtype=np.int64)
    v = goal
    for i in range(n - 1, -1, -1):
        out[i, 0] = v // width - 1
        out[i, 1] = v % width - 1
        if i > 0:
            v -= MOVE_DR[move[v]] * width + MOVE_DC[move[v]]
    return out


@njit_cached
def astar_kernel(
    trav: BoolArray, sr: int, sc: int, gr: int, gc: int, uniform: bool, allow_cut: bool
) -> IntArray:
    """A* search; returns the (n, 2) cell path, or an empty (0, 2) array when unreachable."""
    width = trav.shape[1] + 2
    flat = padded(trav)
    pos = np.full(flat.shape[0], UNSEEN, dtype=np.int32)
    g = np.empty(flat.shape[0], dtype=np.float64)  # valid where pos != UNSEEN
    move = np.empty(flat.shape[0], dtype=np.int8)  # arrival move, valid where reached
    start = (sr + 1) * width + sc + 1
    goal = (gr + 1) * width + gc + 1
    heap = new_heap(1024)
    g[start] = 0.0
    size = heap_update(heap, pos, 0, heuristic(sr, sc, gr, gc, uniform), 0.0, start)
    while size > 0:
        gu, u, size = heap_pop(heap, pos, size)
        if u == goal:
            return _reconstruct(move, start, goal, width)
        r = u // width - 1
        c = u % width - 1
        heap = heap_reserve(heap, size, 8)
        for k in range(8):
            if not move_allowed(flat, u, width, k, allow_cut):
                continue
            v = u + MOVE_DR[k] * width + MOVE_DC[k]
            gv = gu + (1.0 if (uniform or k < 4) else SQRT2)
            if pos[v] == UNSEEN or gv < g[v]:
                g[v] = gv
                move[v] = k
                f = gv + heuristic(r + MOVE_DR[k], c + MOVE_DC[k], gr, gc, uniform)
                size = heap_update(heap, pos, size, f, gv, v)
    return np.empty((0, 2), dtype=np.int64)


@njit_cached
def dijkstra_kernel(trav: BoolArray, sr: int, sc: int, allow_cut: bool) -> FloatArray:
    """Metric (sqrt(2) diagonal) distance from (sr, sc) to every cell, in cells."""
    rows, cols = trav.shape
    width = cols + 2
    flat = padded(trav)
    pos = np.full(flat.shape[0], UNSEEN, dtype=np.int32)
    g = np.full(flat.shape[0], np.inf)
    start = (sr + 1) * width + sc + 1
    heap = new_heap(4096)
    g[start] = 0.0
    size = heap_update(heap, pos, 0, 0.0, 0.0, start)
    while size > 0:
        gu, u, size = heap_pop(heap, pos, size)
        heap = heap_reserve(heap, size, 8)
        for k in range(8):
            if not move_allowed(flat, u, width, k, allow_cut):
                continue
            v = u + MOVE_DR[k] * width + MOVE_DC[k]
            gv = gu + (1.0 if k < 4 else SQRT2)
            if gv < g[v]:
                g[v] = gv
                size = heap_update(heap, pos, size, gv, gv, v)
    return g.reshape(rows + 2, width)[1:-1, 1:-1].copy()
