"""A* and distance fields against an independent Dijkstra (scipy.sparse.csgraph)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from flightstack.core.errors import InvalidInput, NoPathFound
from flightstack.planning import astar, distance_field, path_length_cells

SQRT2 = math.sqrt(2.0)
MOVES = [(dr, dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1) if (dr, dc) != (0, 0)]


def reference_graph(
    trav: np.ndarray, start: tuple[int, int], *, uniform: bool, cut: bool
) -> csr_matrix:
    """Directed 8-connected graph: edges leave traversable cells (and the start), enter
    traversable cells; a diagonal needs both orthogonal cells unless corner cutting is on."""
    rows, cols = trav.shape
    src, dst, w = [], [], []
    for r in range(rows):
        for c in range(cols):
            if not (trav[r, c] or (r, c) == start):
                continue
            for dr, dc in MOVES:
                nr, nc = r + dr, c + dc
                if not (0 <= nr < rows and 0 <= nc < cols) or not trav[nr, nc]:
                    continue
                diagonal = dr != 0 and dc != 0
                if diagonal and not cut and not (trav[r + dr, c] and trav[r, c + dc]):
                    continue
                src.append(r * cols + c)
                dst.append(nr * cols + nc)
                w.append(1.0 if uniform or not diagonal else SQRT2)
    return csr_matrix((w, (src, dst)), shape=(rows * cols, rows * cols))


def reference_distances(
    trav: np.ndarray, start: tuple[int, int], *, uniform: bool = False, cut: bool = False
) -> np.ndarray:
    graph = reference_graph(trav, start, uniform=uniform, cut=cut)
    dist = dijkstra(graph, directed=True, indices=start[0] * trav.shape[1] + start[1])
    return np.asarray(dist).reshape(trav.shape)


def check_path(path: np.ndarray, trav: np.ndarray, start, goal, *, cut: bool) -> None:
    assert path.dtype == np.int64
    assert path.ndim == 2
    assert path.shape[1] == 2
    assert tuple(path[0]) == tuple(start)
    assert tuple(path[-1]) == tuple(goal)
    steps = np.diff(path, axis=0)
    assert np.all(np.abs(steps).max(axis=1) == 1), "steps must be 8-neighbour moves"
    assert trav[path[1:, 0], path[1:, 1]].all(), "path enters a blocked cell"
    if not cut:
        for (r, c), (dr, dc) in zip(path[:-1], steps, strict=True):
            if dr != 0 and dc != 0:
                assert trav[r + dr, c], "corner cut"
                assert trav[r, c + dc], "corner cut"


grids = st.integers(2, 9).flatmap(
    lambda n: st.tuples(
        arrays(np.bool_, (n, n + 1), elements=st.booleans()),
        st.tuples(st.integers(0, n - 1), st.integers(0, n)),
        st.tuples(st.integers(0, n - 1), st.integers(0, n)),
    )
)


@settings(max_examples=150, deadline=None)
@given(grids, st.booleans())
def test_astar_length_equals_dijkstra_reference(case, cut) -> None:
    trav, start, goal = case
    expected = reference_distances(trav, start, cut=cut)[goal]
    if start == goal:
        expected = 0.0
    if not trav[goal] or not np.isfinite(expected):
        with pytest.raises(NoPathFound):
            astar(trav, start, goal, allow_corner_cutting=cut)
        return
    path = astar(trav, start, goal, allow_corner_cutting=cut)
    check_path(path, trav, start, goal, cut=cut)
    assert path_length_cells(path) == pytest.approx(expected, abs=1e-9)


@settings(max_examples=150, deadline=None)
@given(grids, st.booleans())
def test_uniform_cost_minimises_step_count(case, cut) -> None:
    trav, start, goal = case
    expected = reference_distances(trav, start, uniform=True, cut=cut)[goal]
    if start == goal:
        expected = 0.0
    if not trav[goal] or not np.isfinite(expected):
        with pytest.raises(NoPathFound):
            astar(trav, start, goal, uniform_cost=True, allow_corner_cutting=cut)
        return
    path = astar(trav, start, goal, uniform_cost=True, allow_corner_cutting=cut)
    check_path(path, trav, start, goal, cut=cut)
    assert path.shape[0] - 1 == expected


@settings(max_examples=100, deadline=None)
@given(grids, st.booleans())
def test_distance_field_matches_reference_and_astar(case, cut) -> None:
    trav, start, _ = case
    field = distance_field(trav, start, allow_corner_cutting=cut)
    expected = reference_distances(trav, start, cut=cut)
    expected[start] = 0.0
    np.testing.assert_allclose(field, expected, atol=1e-9)
    for goal in zip(*np.nonzero(np.isfinite(field) & trav), strict=True):
        path = astar(trav, start, goal, allow_corner_cutting=cut)
        assert path_length_cells(path) == pytest.approx(field[goal], abs=1e-9)


def test_hand_made_detour() -> None:
    trav = np.ones((10, 10), dtype=bool)
    trav[5, 1:] = False  # a wall with a gap at column 0
    path = astar(trav, (0, 0), (9, 9))
    assert path_length_cells(path) == pytest.approx(12 + 3 * SQRT2)
    assert (5, 0) in {tuple(p) for p in path}


def test_no_corner_cutting_between_diagonal_blocks() -> None:
    trav = np.ones((2, 2), dtype=bool)
    trav[0, 1] = trav[1, 0] = False
    with pytest.raises(NoPathFound):
        astar(trav, (0, 0), (1, 1))
    path = astar(trav, (0, 0), (1, 1), allow_corner_cutting=True)
    assert path.tolist() == [[0, 0], [1, 1]]


def test_uniform_cost_takes_fewer_but_longer_steps() -> None:
    trav = np.array(
        [
            [1, 1, 1, 1, 0, 0, 1],
            [1, 0, 1, 1, 1, 1, 1],
            [0, 1, 1, 1, 1, 1, 1],
            [0, 1, 0, 0, 1, 1, 1],
            [1, 1, 1, 1, 1, 0, 1],
            [0, 0, 1, 1, 1, 1, 1],
            [1, 1, 1, 1, 1, 1, 1],
        ],
        dtype=bool,
    )
    metric = astar(trav, (0, 0), (5, 2))
    uniform = astar(trav, (0, 0), (5, 2), uniform_cost=True)
    assert (len(metric) - 1, path_length_cells(metric)) == (9, pytest.approx(9.0))
    assert (len(uniform) - 1, path_length_cells(uniform)) == (8, pytest.approx(5 + 3 * SQRT2))


def test_start_equals_goal_and_blocked_start() -> None:
    trav = np.ones((3, 3), dtype=bool)
    assert astar(trav, (1, 1), (1, 1)).tolist() == [[1, 1]]
    trav[0, 0] = False  # the robot may stand on a blocked cell and leave it
    assert astar(trav, (0, 0), (2, 2)).tolist() == [[0, 0], [1, 1], [2, 2]]
    assert distance_field(trav, (0, 0))[0, 0] == 0.0


def test_blocked_goal_and_disconnected_map_raise() -> None:
    trav = np.ones((5, 5), dtype=bool)
    trav[:, 2] = False
    with pytest.raises(NoPathFound, match=r"goal cell \(0, 2\) is not traversable"):
        astar(trav, (0, 0), (0, 2))
    with pytest.raises(NoPathFound, match=r"not connected to start cell \(0, 0\)"):
        astar(trav, (0, 0), (4, 4))
    field = distance_field(trav, (0, 0))
    assert np.isinf(field[:, 2:]).all()
    assert np.isfinite(field[:, :2]).all()


def test_invalid_inputs() -> None:
    trav = np.ones((3, 3), dtype=bool)
    with pytest.raises(InvalidInput, match=r"goal cell \(3, 0\)"):
        astar(trav, (0, 0), (3, 0))
    with pytest.raises(InvalidInput, match="start cell"):
        distance_field(trav, (-1, 0))
    with pytest.raises(InvalidInput, match="bool"):
        astar(np.ones((3, 3)), (0, 0), (1, 1))
    with pytest.raises(InvalidInput, match="2-D"):
        astar(np.ones(3, dtype=bool), (0, 0), (1, 1))


def test_non_contiguous_mask_is_accepted() -> None:
    trav = np.ones((6, 8), dtype=bool)[:, ::2]
    assert path_length_cells(astar(trav, (0, 0), (5, 3))) == pytest.approx(2 + 3 * SQRT2)
