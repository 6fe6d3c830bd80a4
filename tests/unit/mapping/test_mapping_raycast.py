"""Ray casting into the occupancy grid: exact cells on hand-made 10x10 cases."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from flightstack.core.types import GridSpec, Pose, RangeScan
from flightstack.mapping import CellState, MapperConfig, OccupancyGrid
from flightstack.mapping.raycast import _walk

UNK, FREE, OCC = CellState.UNKNOWN, CellState.FREE, CellState.OCCUPIED
SPEC10 = GridSpec(0.0, 0.0, 1.0, 10, 10)  # cell (row, col) covers [col, col+1) x [row, row+1)


def beams(angles: list[float], readings: list[float], max_range: float = 8.0) -> RangeScan:
    return RangeScan.from_readings(angles, readings, max_range)


def grid10(config: MapperConfig | None = None) -> OccupancyGrid:
    return OccupancyGrid(SPEC10, config or MapperConfig(max_range_m=None))


def cells_with(states: np.ndarray, value: int) -> set[tuple[int, int]]:
    return {(int(r), int(c)) for r, c in zip(*np.nonzero(states == value), strict=True)}


def exact_cells(u0: float, v0: float, u1: float, v1: float) -> list[tuple[int, int]]:
    """Independent reference: split the segment at every grid line crossing."""
    ts = [0.0, 1.0]
    for a0, a1 in ((u0, u1), (v0, v1)):
        if a1 != a0:
            lo, hi = sorted((a0, a1))
            ts += [(k - a0) / (a1 - a0) for k in range(math.ceil(lo), math.floor(hi) + 1)]
    ts = sorted(t for t in ts if 0.0 <= t <= 1.0)
    out: list[tuple[int, int]] = []
    for t0, t1 in itertools.pairwise(ts):
        if t1 - t0 < 1e-12:
            continue
        tm = 0.5 * (t0 + t1)
        cell = (math.floor(v0 + tm * (v1 - v0)), math.floor(u0 + tm * (u1 - u0)))
        if not out or out[-1] != cell:
            out.append(cell)
    return out


def test_hit_beam_frees_cells_along_it_and_marks_the_hit() -> None:
    grid = grid10()
    grid.integrate(beams([0.0], [5.0]), Pose(0.5, 0.5))
    states = grid.states()
    assert cells_with(states, FREE) == {(0, c) for c in range(5)}
    assert cells_with(states, OCC) == {(0, 5)}
    assert np.count_nonzero(states == UNK) == 100 - 6


def test_diagonal_beam_crosses_exactly_the_cells_it_touches() -> None:
    grid = grid10()
    # From (0.5, 0.5) to (7.5, 3.8): slope 3.3/7, never through a cell corner.
    angle = math.atan2(3.3, 7.0)
    grid.integrate(beams([angle], [math.hypot(7.0, 3.3)]), Pose(0.5, 0.5))
    expected = [(0, 0), (0, 1), (1, 1), (1, 2), (1, 3), (2, 3), (2, 4), (2, 5), (3, 5), (3, 6)]
    expected.append((3, 7))
    assert exact_cells(0.5, 0.5, 7.5, 3.8) == expected
    states = grid.states()
    assert cells_with(states, FREE) == set(expected[:-1])
    assert cells_with(states, OCC) == {(3, 7)}


def test_body_angle_is_added_to_the_pose_yaw() -> None:
    grid = grid10()
    grid.integrate(beams([math.pi / 4], [3.0]), Pose(4.5, 0.5, yaw=math.pi / 4))
    states = grid.states()
    assert cells_with(states, OCC) == {(3, 4)}  # straight up (+y) from (4.5, 0.5)
    assert cells_with(states, FREE) == {(0, 4), (1, 4), (2, 4)}


def test_max_range_beam_frees_its_end_cell() -> None:
    grid = grid10()
    grid.integrate(beams([0.0], [math.inf], max_range=4.0), Pose(0.5, 0.5))
    states = grid.states()
    assert cells_with(states, FREE) == {(0, c) for c in range(5)}  # end point x = 4.5
    assert cells_with(states, OCC) == set()


def test_mapper_range_clip_turns_a_far_hit_into_free_space() -> None:
    grid = grid10(MapperConfig(max_range_m=3.0))
    grid.integrate(beams([0.0], [6.0]), Pose(0.5, 0.5))
    states = grid.states()
    assert cells_with(states, FREE) == {(0, c) for c in range(4)}  # end point x = 3.5
    assert cells_with(states, OCC) == set()


def test_beam_leaving_the_grid_is_truncated_at_the_edge() -> None:
    grid = grid10()
    grid.integrate(beams([0.0, math.pi / 2], [30.0, 30.0], max_range=40.0), Pose(0.5, 0.5))
    states = grid.states()
    assert cells_with(states, FREE) == {(0, c) for c in range(10)} | {(r, 0) for r in range(10)}
    assert cells_with(states, OCC) == set()


def test_sensor_outside_the_grid_maps_the_part_inside() -> None:
    grid = grid10()
    grid.integrate(beams([0.0, math.pi], [8.0, 3.0], max_range=10.0), Pose(-5.5, 2.5))
    states = grid.states()
    assert cells_with(states, FREE) == {(2, 0), (2, 1)}
    assert cells_with(states, OCC) == {(2, 2)}


def test_nan_and_too_short_beams_are_ignored() -> None:
    grid = grid10()
    scan = RangeScan.from_readings([0.0, 1.0, 2.0], [math.nan, 0.01, math.nan], 8.0, 0.05)
    assert not scan.valid.any()
    grid.integrate(scan, Pose(4.5, 4.5))
    assert np.all(grid.states() == UNK)
    assert grid.known_fraction() == 0.0


def test_invalid_beam_is_skipped_but_valid_ones_are_used() -> None:
    grid = grid10()
    scan = RangeScan.from_readings([0.0, math.pi / 2], [math.nan, 2.0], 8.0)
    grid.integrate(scan, Pose(0.5, 0.5))
    assert cells_with(grid.states(), OCC) == {(2, 0)}
    assert cells_with(grid.states(), FREE) == {(0, 0), (1, 0)}


@pytest.mark.parametrize("hit_first", [True, False])
def test_within_one_scan_a_hit_beats_free(hit_first: bool) -> None:
    grid = grid10()
    readings = [5.0, math.inf] if hit_first else [math.inf, 5.0]
    grid.integrate(beams([0.0, 0.0], readings), Pose(0.5, 0.5))
    states = grid.states()
    assert cells_with(states, OCC) == {(0, 5)}
    assert cells_with(states, FREE) == {(0, c) for c in range(9) if c != 5}
    # One update per cell and scan: the hit cell got exactly one hit increment.
    assert grid.log_odds()[0, 5] == pytest.approx(grid.config.log_odds_hit)
    assert grid.log_odds()[0, 0] == pytest.approx(grid.config.log_odds_free)


def test_many_beams_through_one_cell_update_it_once_per_scan() -> None:
    grid = grid10()
    angles = np.linspace(-0.3, 0.3, 31)
    grid.integrate(beams(list(angles), [4.0] * 31), Pose(0.5, 4.5))
    assert grid.log_odds()[4, 0] == pytest.approx(grid.config.log_odds_free)


@given(
    st.floats(0.01, 9.99),
    st.floats(0.01, 9.99),
    st.floats(0.01, 9.99),
    st.floats(0.01, 9.99),
)
@settings(max_examples=200, deadline=None)
def test_walk_matches_an_exact_reference_traversal(
    u0: float, v0: float, u1: float, v1: float
) -> None:
    # Exclude end points on grid lines and segments passing (numerically) through a cell
    # corner, where a 4-connected walk must pick one of the two side cells.
    assume(all(abs(x - round(x)) > 1e-7 for x in (u0, v0, u1, v1)))
    crossings = [
        (k - u0) / (u1 - u0) for k in range(11) if u1 != u0 and 0 < (k - u0) / (u1 - u0) < 1
    ]
    assume(all(abs((v0 + t * (v1 - v0)) - round(v0 + t * (v1 - v0))) > 1e-7 for t in crossings))
    expected = exact_cells(u0, v0, u1, v1)
    out_r = np.empty(32, dtype=np.int64)
    out_c = np.empty(32, dtype=np.int64)
    n = _walk(u0, v0, u1, v1, 10, 10, out_r, out_c)
    got = list(zip(out_r[:n].tolist(), out_c[:n].tolist(), strict=True))
    assert got == expected
    steps = np.abs(np.diff(np.stack([out_r[:n], out_c[:n]]), axis=1)).sum(axis=0)
    assert np.all(steps == 1)  # 4-connected, no cell skipped or repeated
