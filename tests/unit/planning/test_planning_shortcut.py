"""Line-of-sight test and path shortening."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from flightstack.core.errors import InvalidInput, NoPathFound
from flightstack.planning import astar, line_of_sight, shortcut


def touched_cells(a: tuple[int, int], b: tuple[int, int]) -> set[tuple[int, int]]:
    """Cells whose closed square meets the segment between the centres of a and b
    (Liang-Barsky clipping, cell (r, c) = [c, c+1] x [r, r+1])."""
    (r0, c0), (r1, c1) = a, b
    x0, y0, dx, dy = c0 + 0.5, r0 + 0.5, c1 - c0, r1 - r0
    out = set()
    for r in range(min(r0, r1) - 1, max(r0, r1) + 2):
        for c in range(min(c0, c1) - 1, max(c0, c1) + 2):
            lo, hi = 0.0, 1.0
            ok = True
            for p, q in ((-dx, x0 - c), (dx, c + 1 - x0), (-dy, y0 - r), (dy, r + 1 - y0)):
                if p == 0:
                    ok = ok and q >= 0
                elif p < 0:
                    lo = max(lo, q / p)
                else:
                    hi = min(hi, q / p)
            if ok and lo <= hi + 1e-12:
                out.add((r, c))
    return out


@settings(max_examples=200, deadline=None)
@given(
    arrays(np.bool_, (8, 9), elements=st.booleans()),
    st.tuples(st.integers(0, 7), st.integers(0, 8)),
    st.tuples(st.integers(0, 7), st.integers(0, 8)),
)
def test_line_of_sight_is_the_supercover_of_the_segment(trav, a, b) -> None:
    expected = all(trav[cell] for cell in touched_cells(a, b))
    assert line_of_sight(trav, a[0], a[1], b[0], b[1]) == expected
    assert line_of_sight(trav, b[0], b[1], a[0], a[1]) == expected


def test_line_of_sight_never_slips_through_a_diagonal_gap() -> None:
    trav = np.ones((4, 4), dtype=bool)
    trav[1, 2] = False
    assert not line_of_sight(trav, 0, 0, 3, 3)  # (1, 2) touches the corner at (2, 2)
    trav = np.ones((4, 4), dtype=bool)
    trav[0, 1] = False  # beside the corner the diagonal passes through
    assert not line_of_sight(trav, 0, 0, 1, 1)
    assert line_of_sight(np.ones((4, 4), dtype=bool), 0, 0, 3, 3)


def test_straight_corridor_reduces_to_its_ends() -> None:
    trav = np.ones((3, 12), dtype=bool)
    path = astar(trav, (1, 0), (1, 11))
    assert shortcut(path, trav).tolist() == [[1, 0], [1, 11]]


def test_l_shaped_corridor_keeps_the_corner() -> None:
    trav = np.zeros((10, 10), dtype=bool)
    trav[0, :] = True
    trav[:, 9] = True
    path = astar(trav, (0, 0), (9, 9))
    assert shortcut(path, trav).tolist() == [[0, 0], [0, 9], [9, 9]]


def test_single_cell_path() -> None:
    trav = np.ones((2, 2), dtype=bool)
    assert shortcut(np.array([[1, 1]]), trav).tolist() == [[1, 1]]


def test_shortcut_input_validation() -> None:
    trav = np.ones((3, 3), dtype=bool)
    with pytest.raises(InvalidInput):
        shortcut(np.zeros((0, 2), dtype=np.int64), trav)
    with pytest.raises(InvalidInput):
        shortcut(np.array([[0, 0], [3, 0]]), trav)


@settings(max_examples=100, deadline=None)
@given(arrays(np.bool_, (12, 12), elements=st.sampled_from([True, True, True, False])))
def test_shortcut_keeps_endpoints_order_and_sight(trav) -> None:
    trav[0, 0] = trav[11, 11] = True
    try:
        path = astar(trav, (0, 0), (11, 11))
    except NoPathFound:
        return
    ways = shortcut(path, trav)
    assert ways[0].tolist() == [0, 0]
    assert ways[-1].tolist() == [11, 11]
    index = [next(i for i, p in enumerate(path.tolist()) if p == w) for w in ways.tolist()]
    assert index == sorted(index)
    assert len(set(index)) == len(index)
    for (r0, c0), (r1, c1) in itertools.pairwise(ways):
        assert line_of_sight(trav, r0, c0, r1, c1)
        assert all(trav[cell] for cell in touched_cells((r0, c0), (r1, c1)))
