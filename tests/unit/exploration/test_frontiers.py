"""Frontier detection on hand-made maps with known answers, plus properties on scanned maps."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import ndimage

from flightstack.core.errors import ConfigError, InvalidInput
from flightstack.core.types import GridSpec, Pose, RangeScan
from flightstack.exploration.frontiers import FrontierConfig, detect_frontiers, frontier_cells
from flightstack.mapping import CellState, MapperConfig, OccupancyGrid

UNK, FREE, OCC = int(CellState.UNKNOWN), int(CellState.FREE), int(CellState.OCCUPIED)
EIGHT = np.ones((3, 3), dtype=bool)


def spec_for(rows: int, cols: int, res: float = 0.1) -> GridSpec:
    return GridSpec(0.0, 0.0, res, rows, cols)


def square_map(rows: int = 20, lo: int = 5, hi: int = 15) -> np.ndarray:
    states = np.full((rows, rows), UNK, dtype=np.int8)
    states[lo:hi, lo:hi] = FREE
    return states


def border(lo: int, hi: int) -> set[tuple[int, int]]:
    return {(r, c) for r in range(lo, hi) for c in range(lo, hi)} - {
        (r, c) for r in range(lo + 1, hi - 1) for c in range(lo + 1, hi - 1)
    }


def as_set(mask: np.ndarray) -> set[tuple[int, int]]:
    return {(int(r), int(c)) for r, c in np.argwhere(mask)}


def cfg(min_cells: int = 1, max_cells: int = 1000, clearance: float = 0.0) -> FrontierConfig:
    return FrontierConfig(min_cells, max_cells, clearance, require_reachable=True)


def test_free_square_in_unknown_has_exactly_its_border_as_frontier() -> None:
    states = square_map()
    spec = spec_for(20, 20)
    assert as_set(frontier_cells(states, spec, 0.0)) == border(5, 15)
    found = detect_frontiers(states, spec, cfg(10, 100))
    assert len(found) == 1
    front = found[0]
    assert front.size_cells == 36
    assert front.cluster_id == 0
    assert front.centroid_xy == pytest.approx((1.0, 1.0))  # centre of cells 5..14
    assert front.goal_cell in border(5, 15)
    best = min((r - 9.5) ** 2 + (c - 9.5) ** 2 for r, c in border(5, 15))
    assert (front.goal_cell[0] - 9.5) ** 2 + (front.goal_cell[1] - 9.5) ** 2 == best
    assert front.goal_xy == pytest.approx(spec.center_of(*front.goal_cell))


def test_cluster_below_min_size_is_dropped() -> None:
    states = square_map(rows=9, lo=3, hi=6)  # 3x3 free block: 8 frontier cells
    spec = spec_for(9, 9)
    assert detect_frontiers(states, spec, cfg(min_cells=9)) == []
    (front,) = detect_frontiers(states, spec, cfg(min_cells=8))
    assert front.size_cells == 8
    assert abs(front.goal_cell[0] - 4) + abs(front.goal_cell[1] - 4) == 1  # nearest the centre


def long_strip() -> tuple[np.ndarray, GridSpec]:
    states = np.full((10, 100), UNK, dtype=np.int8)
    states[:5, :] = FREE  # frontier: row 4, all 100 columns
    return states, spec_for(10, 100)


def test_long_straight_frontier_splits_into_two_chunks_of_fifty() -> None:
    states, spec = long_strip()
    assert as_set(frontier_cells(states, spec, 0.0)) == {(4, c) for c in range(100)}
    found = detect_frontiers(states, spec, FrontierConfig.for_profile("paper"))
    assert [f.size_cells for f in found] == [50, 50]
    assert [f.cluster_id for f in found] == [0, 0]
    assert found[0].goal_cell[0] == found[1].goal_cell[0] == 4
    assert found[0].goal_cell[1] in (24, 25)  # walk starts at the raster-first end
    assert found[1].goal_cell[1] in (74, 75)
    assert found[0].centroid_xy == pytest.approx(spec.center_of(4, 24) + np.array([0.05, 0]))
    assert found[1].centroid_xy == pytest.approx(spec.center_of(4, 74) + np.array([0.05, 0]))


def test_split_sizes_follow_the_reference_rule() -> None:
    states = np.full((10, 106), UNK, dtype=np.int8)
    states[:5, :] = FREE  # 106 cells, max 35: floor(106/35) = 3 parts of ceil(106/3) = 36
    found = detect_frontiers(states, spec_for(10, 106), cfg(25, 35))
    assert [f.size_cells for f in found] == [36, 36, 34]
    assert [f.goal_cell[1] for f in found] == sorted(f.goal_cell[1] for f in found)


def test_frontier_cells_next_to_an_obstacle_are_excluded() -> None:
    states = square_map()
    states[5, 9] = OCC
    spec = spec_for(20, 20)
    paper = border(5, 15) - {(5, 8), (5, 9), (5, 10)}  # never 8-adjacent to an obstacle
    assert as_set(frontier_cells(states, spec, 0.0)) == paper
    wide = border(5, 15) - {(5, c) for c in range(7, 12)}  # 0.2 m = 2 cells, centre to centre
    assert as_set(frontier_cells(states, spec, 0.2)) == wide
    for front in detect_frontiers(states, spec, cfg(clearance=0.2)):
        assert front.goal_cell in wide


def test_map_edge_is_not_a_frontier() -> None:
    spec = spec_for(12, 12)
    assert detect_frontiers(np.full((12, 12), FREE, dtype=np.int8), spec, cfg()) == []
    states = np.full((12, 12), UNK, dtype=np.int8)
    states[:, :6] = FREE  # free half touching three map edges
    assert as_set(frontier_cells(states, spec, 0.0)) == {(r, 5) for r in range(12)}


@given(st.integers(0, 10_000), st.sampled_from([0.0, 0.1, 0.2, 0.25, 0.45]))
@settings(max_examples=60, deadline=None)
def test_frontier_mask_matches_a_dilation_reference(seed: int, clearance: float) -> None:
    rng = np.random.default_rng(seed)
    states = rng.choice(np.array([UNK, FREE, OCC], dtype=np.int8), (31, 27), p=[0.3, 0.65, 0.05])
    spec = spec_for(31, 27)
    radius = clearance / spec.resolution_m
    half = max(1, math.floor(radius + 1e-9))
    dr, dc = np.mgrid[-half : half + 1, -half : half + 1]
    halo = (dr * dr + dc * dc <= radius * radius + 1e-9) | ((abs(dr) <= 1) & (abs(dc) <= 1))
    near_occ = ndimage.binary_dilation(states == OCC, structure=halo)
    unknown = np.pad(states == UNK, 1)
    near_unknown = unknown[:-2, 1:-1] | unknown[2:, 1:-1] | unknown[1:-1, :-2] | unknown[1:-1, 2:]
    expected = (states == FREE) & near_unknown & ~near_occ
    assert np.array_equal(frontier_cells(states, spec, clearance), expected)


def walled_map() -> tuple[np.ndarray, GridSpec]:
    states = np.full((24, 24), UNK, dtype=np.int8)
    states[2:22, 2:22] = FREE
    states[2:22, 12] = OCC  # wall splitting the free area into two pockets
    return states, spec_for(24, 24)


def test_unreachable_pocket_is_dropped_when_reachability_is_required() -> None:
    states, spec = walled_map()
    robot_xy = spec.center_of(10, 5)
    both = detect_frontiers(states, spec, cfg(5))
    assert {f.goal_cell[1] < 12 for f in both} == {True, False}
    left = detect_frontiers(states, spec, cfg(5), robot_xy=robot_xy)
    assert left
    assert all(f.goal_cell[1] < 12 for f in left)
    lax = FrontierConfig(5, 1000, 0.0, require_reachable=False)
    assert detect_frontiers(states, spec, lax, robot_xy=robot_xy) == both


def test_traversable_mask_limits_goals_and_drops_chunks_without_one() -> None:
    states, spec = long_strip()
    traversable = states == FREE
    traversable[:, 50:] = False
    found = detect_frontiers(states, spec, cfg(25, 35), traversable=traversable)
    assert len(found) == 1
    assert found[0].goal_cell[1] < 50


def test_robot_on_a_blocked_cell_reaches_its_neighbourhood() -> None:
    states, spec = walled_map()
    traversable = states == FREE
    traversable[9:12, 4:7] = False  # robot inside an inflation halo
    found = detect_frontiers(
        states, spec, cfg(5), robot_xy=spec.center_of(10, 5), traversable=traversable
    )
    assert found
    assert all(f.goal_cell[1] < 12 for f in found)


def test_invalid_inputs_raise() -> None:
    states, spec = walled_map()
    with pytest.raises(InvalidInput):
        detect_frontiers(states[:-1], spec, cfg())
    with pytest.raises(InvalidInput):
        detect_frontiers(states, spec, cfg(), traversable=np.ones((3, 3), dtype=bool))
    with pytest.raises(InvalidInput):
        detect_frontiers(states, spec, cfg(), robot_xy=(-5.0, 1.0))
    with pytest.raises(InvalidInput):
        detect_frontiers(np.where(states == OCC, 100, states), spec, cfg())


def test_profiles_and_validation() -> None:
    paper = FrontierConfig.for_profile("paper")
    assert (paper.min_cells, paper.max_cells, paper.obstacle_clearance_m) == (25, 35, 0.0)
    default = FrontierConfig.for_profile("default")
    assert (default.min_cells, default.max_cells, default.obstacle_clearance_m) == (10, 35, 0.2)
    assert default.min_unknown_cells == 40
    assert FrontierConfig.for_profile("paper").min_unknown_cells == 0
    assert FrontierConfig.for_profile("arena").min_unknown_cells == 0
    assert FrontierConfig.for_profile("arena").open_unknown_cells == 40
    assert FrontierConfig.for_profile("default").open_unknown_cells == 0
    assert FrontierConfig.for_profile("paper").open_unknown_cells == 0
    arena = FrontierConfig.for_profile("arena")
    assert (arena.min_cells, arena.max_cells, arena.obstacle_clearance_m) == (8, 20, 0.25)
    with pytest.raises(ConfigError):
        FrontierConfig.for_profile("sim")
    with pytest.raises(ConfigError):
        FrontierConfig(min_cells=0)
    with pytest.raises(ConfigError):
        FrontierConfig(obstacle_clearance_m=-0.1)


def cast_to_poles(poles: np.ndarray, radius: float, origin: Pose, angles: np.ndarray) -> np.ndarray:
    """Distance along each world ray to the first pole surface (inf = none)."""
    d = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    rel = poles - np.array(origin.xy)
    b = d @ rel.T
    disc = b * b - (np.sum(rel * rel, axis=1) - radius**2)
    t = b - np.sqrt(np.maximum(disc, 0.0))
    return np.asarray(np.where((disc >= 0.0) & (t > 0.0), t, np.inf).min(axis=1))


def scanned_map(
    seed: int, side_m: float = 8.0, scans: int = 3
) -> tuple[np.ndarray, GridSpec, Pose]:
    rng = np.random.default_rng(seed)
    spec = GridSpec.centered(side_m, 0.1)
    grid = OccupancyGrid(spec, MapperConfig.for_profile("default"))
    poles = rng.uniform(-side_m / 2, side_m / 2, (int(rng.integers(0, 12)), 2))
    angles = np.linspace(-np.pi, np.pi, 360, endpoint=False)
    pose = Pose(0.0, 0.0)
    for _ in range(scans):
        xy = rng.uniform(-side_m / 3, side_m / 3, 2)
        if len(poles) and np.min(np.hypot(*(poles - xy).T)) < 0.5:
            continue
        pose = Pose(float(xy[0]), float(xy[1]))
        dist = cast_to_poles(poles, 0.25, pose, angles) if len(poles) else np.full(360, np.inf)
        grid.integrate(RangeScan.from_readings(angles, dist, 10.0), pose)
    return np.array(grid.states()), spec, pose


@given(st.integers(0, 10_000), st.sampled_from(["paper", "default", "arena"]))
@settings(max_examples=40, deadline=None)
def test_goals_are_free_frontier_cells_and_chunks_respect_sizes(seed: int, profile: str) -> None:
    states, spec, pose = scanned_map(seed)
    config = FrontierConfig.for_profile(profile)
    found = detect_frontiers(states, spec, config, robot_xy=pose.xy)
    cells = frontier_cells(states, spec, config.obstacle_clearance_m)
    reach, _ = ndimage.label(states == FREE, structure=EIGHT)
    robot_label = reach[spec.cell_of(*pose.xy)]
    for front in found:
        assert states[front.goal_cell] == FREE
        assert cells[front.goal_cell]
        assert reach[front.goal_cell] == robot_label
        assert front.size_cells >= 1
    per_cluster: dict[int, list[int]] = {}
    for front in found:
        per_cluster.setdefault(front.cluster_id, []).append(front.size_cells)
    for sizes in per_cluster.values():
        # A cluster is one FREE 8-connected piece, so its chunks are all kept or all dropped.
        n = sum(sizes)
        # Below min_cells only through the open rule (the arena's), never below its floor.
        assert n >= (config.open_min_cells if config.open_unknown_cells else config.min_cells)
        parts = n // config.max_cells
        if parts <= 1:
            assert sizes == [n]
        else:
            step = math.ceil(n / parts)
            assert sizes == [step] * (len(sizes) - 1) + [n - step * (len(sizes) - 1)]
    assert [f.cluster_id for f in found] == sorted(f.cluster_id for f in found)


@given(st.integers(0, 10_000))
@settings(max_examples=20, deadline=None)
def test_detection_is_deterministic(seed: int) -> None:
    states, spec, pose = scanned_map(seed)
    config = FrontierConfig.for_profile("default")
    first = detect_frontiers(states, spec, config, robot_xy=pose.xy)
    again = detect_frontiers(states.copy(), spec, config, robot_xy=pose.xy)
    assert first == again


def test_first_scan_ring_splits_into_quarter_arcs() -> None:
    spec = GridSpec.centered(20.0, 0.1)
    grid = OccupancyGrid(spec, MapperConfig.for_profile("paper"))
    angles = np.linspace(-np.pi, np.pi, 720)
    grid.integrate(RangeScan.from_readings(angles, np.full(720, np.inf), 30.0), Pose(0.0, 0.0))
    found = detect_frontiers(grid.states(), spec, FrontierConfig.for_profile("paper"), (0.0, 0.0))
    total = int(frontier_cells(grid.states(), spec, 0.0).sum())
    assert sum(f.size_cells for f in found) == total
    assert len(found) == total // 35
    for front in found:
        assert math.hypot(*front.goal_xy) == pytest.approx(3.0, abs=0.15)
        assert math.hypot(*front.centroid_xy) == pytest.approx(3.0, abs=0.6)
    bearings = sorted(math.atan2(f.goal_xy[1], f.goal_xy[0]) for f in found)
    gaps = np.diff([*bearings, bearings[0] + 2 * math.pi])
    assert np.all(gaps > 2 * math.pi / len(found) * 0.7)  # spread round the ring


@pytest.mark.parametrize(("connectivity", "reached"), [(4, False), (8, True)])
def test_region_touching_only_diagonally_is_reachable_only_with_corner_cutting(
    connectivity: int, reached: bool
) -> None:
    # Two free squares that touch at one corner: a planner that forbids corner cutting
    # cannot pass, so its frontiers must not count as reachable (4-connectivity).
    states = np.full((30, 30), UNK, dtype=np.int8)
    states[2:10, 2:10] = FREE
    states[10:18, 10:18] = FREE
    states[2:10, 10:18] = OCC
    states[10:18, 2:10] = OCC
    spec = spec_for(30, 30)
    config = FrontierConfig(1, 1000, 0.0, require_reachable=True, reach_connectivity=connectivity)
    found = detect_frontiers(states, spec, config, robot_xy=spec.center_of(5, 5))
    far = [f for f in found if f.goal_cell[0] >= 10 and f.goal_cell[1] >= 10]
    assert bool(far) is reached
    assert any(f.goal_cell[0] < 10 for f in found)


def pocket_map() -> np.ndarray:
    """Free 30x30 map; a 12-cell unknown pocket at the top edge and a 10x10 unknown block.

    The pocket (rows 27-29, cols 3-6) touches the map edge: only its 4-neighbouring free
    cells see it. The block (rows 10-19, cols 15-24) is 100 unknown cells.
    """
    states = np.full((30, 30), FREE, dtype=np.int8)
    states[27:30, 3:7] = UNK
    states[10:20, 15:25] = UNK
    return states


def test_frontier_of_a_small_unknown_pocket_is_dropped_at_min_unknown_cells() -> None:
    states, spec = pocket_map(), spec_for(30, 30)
    every = detect_frontiers(states, spec, cfg(min_cells=5))
    assert sorted(f.size_cells for f in every) == [10, 40]  # pocket rim, block rim
    for limit, sizes in ((12, [10, 40]), (13, [40]), (100, [40]), (101, [])):
        config = FrontierConfig(5, 1000, 0.0, min_unknown_cells=limit)
        assert sorted(f.size_cells for f in detect_frontiers(states, spec, config)) == sizes
    with pytest.raises(ConfigError):
        FrontierConfig(min_unknown_cells=-1)


def test_a_cluster_bordering_a_pocket_and_a_large_region_is_kept() -> None:
    states, spec = pocket_map(), spec_for(30, 30)
    states[26, 4:16] = UNK  # a 1-cell-wide unknown corridor joins the pocket ...
    states[20:26, 15] = UNK  # ... to the block
    config = FrontierConfig(5, 1000, 0.0, min_unknown_cells=50)
    found = detect_frontiers(states, spec, config)
    assert sum(f.size_cells for f in found) == int(frontier_cells(states, spec, 0.0).sum())


def gap_map() -> np.ndarray:
    """Free below a wall (row 15) with a 7-cell gap (cols 10-16); unknown above it.

    The gap's 5 middle cells are the only frontier cells (the outer two touch the wall), and
    they open on 14 x 30 = 420 unknown cells. A 1 x 2 unknown pocket at (3, 3-4) in the free
    part has a rim of 6 frontier cells.
    """
    states = np.full((30, 30), FREE, dtype=np.int8)
    states[15, :] = OCC
    states[15, 10:17] = FREE
    states[16:, :] = UNK
    states[3, 3:5] = UNK
    return states


def test_a_short_cluster_opening_on_a_large_unknown_region_is_kept() -> None:
    states, spec = gap_map(), spec_for(30, 30)
    assert int(frontier_cells(states, spec, 0.0).sum()) == 5 + 6
    plain = FrontierConfig(8, 20, 0.0)
    assert detect_frontiers(states, spec, plain) == []  # both below min_cells
    opened = FrontierConfig(8, 20, 0.0, open_unknown_cells=40)
    (gap,) = detect_frontiers(states, spec, opened)  # the pocket's rim stays dropped
    assert gap.size_cells == 5
    assert gap.goal_cell == (15, 13)
    for config in (
        FrontierConfig(8, 20, 0.0, open_unknown_cells=421),  # the region holds 420
        FrontierConfig(8, 20, 0.0, open_unknown_cells=40, open_min_cells=6),
    ):
        assert detect_frontiers(states, spec, config) == []
    # min_cells still rules when it is the smaller floor, and the pocket rule still applies.
    assert (
        len(detect_frontiers(states, spec, FrontierConfig(5, 20, 0.0, open_unknown_cells=40))) == 2
    )
    pockets = FrontierConfig(5, 20, 0.0, min_unknown_cells=10, open_unknown_cells=40)
    assert [f.size_cells for f in detect_frontiers(states, spec, pockets)] == [5]
    with pytest.raises(ConfigError, match="open_unknown_cells"):
        FrontierConfig(open_unknown_cells=-1)
    with pytest.raises(ConfigError, match="open_min_cells"):
        FrontierConfig(open_min_cells=0)


@given(st.integers(0, 10_000), st.integers(0, 200), st.integers(1, 9))
@settings(max_examples=30, deadline=None)
def test_open_rule_matches_a_labelling_reference(seed: int, limit: int, floor: int) -> None:
    states, spec, pose = scanned_map(seed)
    config = FrontierConfig(10, 35, 0.2, open_unknown_cells=limit, open_min_cells=floor)
    kept = detect_frontiers(states, spec, config, robot_xy=pose.xy)
    labels, _ = ndimage.label(states == UNK)
    sizes = np.bincount(labels.ravel())
    sizes[0] = 0
    padded = np.pad(labels, 1)
    clusters, _ = ndimage.label(frontier_cells(states, spec, 0.2), structure=EIGHT)
    expected = set()
    for cid in range(1, int(clusters.max()) + 1):
        rr, cc = np.nonzero(clusters == cid)
        near = [padded[rr + 1 + dr, cc + 1 + dc] for dr, dc in ((-1, 0), (1, 0), (0, -1), (0, 1))]
        opens = limit > 0 and sizes[np.concatenate(near)].max() >= limit
        if rr.size >= 10 or (opens and rr.size >= floor):
            expected.add(cid)
    every = detect_frontiers(
        states, spec, FrontierConfig(1, 35, 0.2), robot_xy=pose.xy
    )  # every cluster with a reachable goal
    reachable_ids = {int(clusters[f.goal_cell]) for f in every}
    assert {int(clusters[f.goal_cell]) for f in kept} == expected & reachable_ids


@given(st.integers(0, 10_000), st.integers(1, 400))
@settings(max_examples=30, deadline=None)
def test_pocket_rule_matches_a_labelling_reference(seed: int, limit: int) -> None:
    states, spec, pose = scanned_map(seed)
    base = FrontierConfig(10, 35, 0.2)  # the default profile's sizes, every pocket kept
    kept = detect_frontiers(
        states, spec, FrontierConfig(10, 35, 0.2, min_unknown_cells=limit), robot_xy=pose.xy
    )
    labels, _ = ndimage.label(states == UNK)  # 4-connected by default
    sizes = np.bincount(labels.ravel())
    sizes[0] = 0
    padded = np.pad(labels, 1)
    cells = frontier_cells(states, spec, base.obstacle_clearance_m)
    clusters, _ = ndimage.label(cells, structure=EIGHT)
    expected = set()
    for cid in range(1, int(clusters.max()) + 1):
        rr, cc = np.nonzero(clusters == cid)
        if rr.size < base.min_cells:
            continue
        near = [padded[rr + 1 + dr, cc + 1 + dc] for dr, dc in ((-1, 0), (1, 0), (0, -1), (0, 1))]
        if sizes[np.concatenate(near)].max() >= limit:
            expected.add((int(rr[0]), int(cc[0])))
    # Cluster ids are renumbered after the drop: compare the reference's cluster labels.
    every = detect_frontiers(states, spec, base, robot_xy=pose.xy)
    assert {f.goal_cell for f in kept} <= {f.goal_cell for f in every}
    kept_ids = {int(clusters[f.goal_cell]) for f in kept}
    reachable_ids = {int(clusters[f.goal_cell]) for f in every}
    assert kept_ids == {int(clusters[rc]) for rc in expected} & reachable_ids
