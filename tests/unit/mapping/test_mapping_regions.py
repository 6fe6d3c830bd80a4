"""Connected regions: labelling against scipy, flood fill, ordering along a region."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import ndimage

from flightstack.core.errors import InvalidInput
from flightstack.mapping.regions import flood_fill, label_regions, order_along

EIGHT = np.ones((3, 3), dtype=bool)


@given(st.integers(0, 10_000), st.floats(0.2, 0.7), st.integers(1, 5), st.sampled_from([4, 8]))
@settings(max_examples=40, deadline=None)
def test_labels_match_scipy(seed: int, density: float, min_cells: int, connectivity: int) -> None:
    mask = np.random.default_rng(seed).random((23, 31)) < density
    cell_r, cell_c, starts = label_regions(mask, min_cells, connectivity)
    # scipy's default structure is the 4-neighbour cross.
    labels, _ = ndimage.label(mask, structure=EIGHT if connectivity == 8 else None)
    sizes = np.bincount(labels.ravel())[1:]
    assert np.array_equal(np.diff(starts), sizes[sizes >= min_cells])
    firsts = []
    for k in range(len(starts) - 1):
        got = labels[cell_r[starts[k] : starts[k + 1]], cell_c[starts[k] : starts[k + 1]]]
        assert np.all(got == got[0])
        firsts.append(int(got[0]))
    assert firsts == sorted(firsts)  # scipy numbers regions in raster order too


def test_diagonal_neighbours_join_only_with_eight_connectivity() -> None:
    mask = np.eye(4, dtype=bool)
    assert label_regions(mask)[2].tolist() == [0, 4]
    assert label_regions(mask, connectivity=4)[2].tolist() == [0, 1, 2, 3, 4]
    with pytest.raises(InvalidInput, match="connectivity"):
        label_regions(mask, connectivity=6)


def test_empty_mask_has_no_regions() -> None:
    cell_r, _, starts = label_regions(np.zeros((4, 5), dtype=bool))
    assert cell_r.shape == (0,)
    assert starts.tolist() == [0]


def test_flood_fill_follows_diagonals_and_stops_at_walls() -> None:
    passable = np.array(
        [
            [1, 1, 0, 0, 1],
            [0, 0, 1, 0, 1],
            [0, 0, 0, 0, 1],
        ],
        dtype=bool,
    )
    reached = flood_fill(passable, np.array([[0, 0]]))
    assert reached.astype(int).tolist() == [[1, 1, 0, 0, 0], [0, 0, 1, 0, 0], [0, 0, 0, 0, 0]]
    both = flood_fill(passable, np.array([[0, 0], [2, 4], [2, 0]]))  # (2, 0) is blocked
    assert np.array_equal(both, passable)
    with pytest.raises(InvalidInput):
        flood_fill(passable, np.array([[3, 0]]))


def ring_cells(thickness: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rows, cols = np.indices((80, 80))
    dist = np.hypot(rows - 39.5, cols - 39.5)
    ring = (dist <= 30.0) & (dist > 30.0 - thickness)
    cell_r, cell_c, starts = label_regions(ring)
    assert len(starts) == 2
    return cell_r, cell_c, starts


@pytest.mark.parametrize("thickness", [1.0, 2.5, 4.0])
def test_ring_cut_into_runs_gives_contiguous_arcs(thickness: float) -> None:
    cell_r, cell_c, starts = ring_cells(thickness)
    out_r, out_c = order_along(cell_r, cell_c, starts, 1)
    n = len(cell_r)
    assert sorted(zip(out_r.tolist(), out_c.tolist(), strict=True)) == sorted(
        zip(cell_r.tolist(), cell_c.tolist(), strict=True)
    )
    step = math.ceil(n / (n // 35))
    for first in range(0, n, step):
        chunk = np.zeros((80, 80), dtype=bool)
        chunk[out_r[first : first + step], out_c[first : first + step]] = True
        assert ndimage.label(chunk, structure=EIGHT)[1] == 1


def test_line_is_ordered_end_to_end_from_the_raster_first_end() -> None:
    mask = np.zeros((5, 60), dtype=bool)
    mask[2, 3:57] = True
    mask[3, 20:40] = True  # a thicker middle part
    cell_r, cell_c, starts = label_regions(mask)
    _, out_c = order_along(cell_r, cell_c, starts, 1)
    assert out_c[0] == 3
    assert out_c[-1] == 56
    assert np.all(np.diff(out_c) >= -1)  # never walks back more than one column


def test_small_regions_keep_their_order() -> None:
    mask = np.zeros((6, 6), dtype=bool)
    mask[1, :] = True
    cell_r, cell_c, starts = label_regions(mask)
    out_r, out_c = order_along(cell_r, cell_c, starts, 7)
    assert np.array_equal(out_r, cell_r)
    assert np.array_equal(out_c, cell_c)


@given(st.integers(0, 10_000), st.floats(0.3, 0.7), st.integers(1, 6))
@settings(max_examples=40, deadline=None)
def test_flood_fill_matches_scipy_components(seed: int, density: float, n_seeds: int) -> None:
    rng = np.random.default_rng(seed)
    passable = rng.random((37, 29)) < density
    seeds = np.stack([rng.integers(0, 37, n_seeds), rng.integers(0, 29, n_seeds)], axis=1)
    labels, _ = ndimage.label(passable, structure=EIGHT)
    wanted = {int(labels[r, c]) for r, c in seeds} - {0}
    expected = np.isin(labels, list(wanted)) & passable
    assert np.array_equal(flood_fill(passable, seeds), expected)
