"""OccupancyGrid: states, clamping, profiles, bookkeeping, sizes, world<->cell agreement."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flightstack.core.errors import ConfigError, InvalidInput
from flightstack.core.profiles import ARENA_RANGE_M
from flightstack.core.types import GridSpec, Pose, RangeScan
from flightstack.mapping import CellState, MapperConfig, OccupancyGrid

UNK, FREE, OCC = CellState.UNKNOWN, CellState.FREE, CellState.OCCUPIED
SPEC10 = GridSpec(0.0, 0.0, 1.0, 10, 10)


def one_beam(reading: float, angle: float = 0.0, max_range: float = 8.0) -> RangeScan:
    return RangeScan.from_readings([angle], [reading], max_range)


def lidar(readings: float | np.ndarray, n: int = 720, max_range: float = 3.0) -> RangeScan:
    angles = np.linspace(-np.pi, np.pi, n, endpoint=False)
    return RangeScan.from_readings(angles, np.broadcast_to(readings, (n,)), max_range)


def test_states_follow_the_threshold_and_observed_cells() -> None:
    grid = OccupancyGrid(SPEC10, MapperConfig(max_range_m=None))
    grid.integrate(one_beam(5.0), Pose(0.5, 0.5))
    lo = grid.log_odds()
    states = grid.states()
    assert states.dtype == np.int8
    observed = states != UNK
    expect = np.where(lo > grid.config.occupied_threshold, OCC, FREE)
    assert np.array_equal(states[observed], expect[observed])
    assert np.all(lo[~observed] == grid.config.log_odds_prior)


def test_log_odds_are_clamped_both_ways() -> None:
    cfg = MapperConfig(max_range_m=None)
    grid = OccupancyGrid(SPEC10, cfg)
    for _ in range(50):
        grid.integrate(one_beam(5.0), Pose(0.5, 0.5))
    lo = grid.log_odds()
    assert lo[0, 5] == pytest.approx(cfg.log_odds_max)
    assert lo[0, 0] == pytest.approx(cfg.log_odds_min)


def test_confirmed_obstacle_clears_slowly_not_instantly() -> None:
    cfg = MapperConfig(max_range_m=None)
    grid = OccupancyGrid(SPEC10, cfg)
    for _ in range(20):
        grid.integrate(one_beam(5.0), Pose(0.5, 0.5))
    frees_needed = math.floor((cfg.log_odds_max - cfg.occupied_threshold) / -cfg.log_odds_free)
    for _ in range(frees_needed):
        grid.integrate(one_beam(math.inf), Pose(0.5, 0.5))
        assert grid.states()[0, 5] == OCC
    grid.integrate(one_beam(math.inf), Pose(0.5, 0.5))
    assert grid.states()[0, 5] == FREE


def test_paper_profile_reproduces_the_reference_map_server_values() -> None:
    grid = OccupancyGrid(SPEC10, MapperConfig.for_profile("paper"))
    grid.integrate(one_beam(2.0), Pose(0.5, 0.5))  # fused 3 times: -1 -> 39 -> 79 -> 100
    lo = grid.log_odds()
    assert lo[0, 2] == 100.0
    assert lo[0, 0] == 0.0
    for _ in range(30):  # permanent once above 80: free evidence no longer clears it
        grid.integrate(one_beam(math.inf), Pose(0.5, 0.5))
    assert grid.states()[0, 2] == OCC
    assert grid.log_odds()[0, 2] == 100.0


def test_paper_profile_single_fusion_matches_reference_chain() -> None:
    cfg = MapperConfig.for_profile("paper")
    single = MapperConfig(
        log_odds_hit=cfg.log_odds_hit,
        log_odds_free=cfg.log_odds_free,
        log_odds_min=cfg.log_odds_min,
        log_odds_max=cfg.log_odds_max,
        log_odds_prior=cfg.log_odds_prior,
        occupied_threshold=cfg.occupied_threshold,
        permanent_above=cfg.permanent_above,
        max_range_m=None,
    )
    grid = OccupancyGrid(SPEC10, single)
    grid.integrate(one_beam(2.0), Pose(0.5, 0.5))
    assert grid.log_odds()[0, 2] == 39.0  # reference: first hit -1 -> 39
    assert grid.states()[0, 2] == OCC
    grid.integrate(one_beam(math.inf), Pose(0.5, 0.5))
    assert grid.log_odds()[0, 2] == 29.0
    for _ in range(5):  # reference would read "unknown" at -1; we stay known and free
        grid.integrate(one_beam(math.inf), Pose(0.5, 0.5))
        assert grid.states()[0, 2] == FREE


def test_profiles_and_validation() -> None:
    assert MapperConfig.for_profile("paper").max_range_m == 3.0
    assert MapperConfig.for_profile("default").max_range_m == 3.0
    arena = MapperConfig.for_profile("arena")
    assert arena.max_range_m == ARENA_RANGE_M == 1.07
    assert arena.free_within_range
    with pytest.raises(ConfigError):
        MapperConfig.for_profile("nope")
    with pytest.raises(ConfigError):
        MapperConfig(log_odds_hit=-1.0)
    with pytest.raises(ConfigError):
        MapperConfig(log_odds_min=1.0, log_odds_max=0.5)
    with pytest.raises(ConfigError):
        MapperConfig(max_range_m=0.0)
    with pytest.raises(ConfigError):
        MapperConfig(fusions_per_scan=0)
    with pytest.raises(ConfigError):
        MapperConfig(occupied_threshold=10.0)


def test_arena_profile_clips_at_one_metre() -> None:
    grid = OccupancyGrid(GridSpec.centered(5.0, 0.1), MapperConfig.for_profile("arena"))
    grid.integrate(lidar(2.0, n=4, max_range=4.0), Pose(0.05, 0.05))
    states = grid.states()
    assert np.count_nonzero(states == OCC) == 0
    row, col = grid.spec.cell_of(0.05 + 1.0, 0.05)
    assert states[row, col] == FREE
    assert states[row, col + 1] == UNK


def test_known_fraction_counts_observed_cells() -> None:
    grid = OccupancyGrid(SPEC10, MapperConfig(max_range_m=None))
    assert grid.known_fraction() == 0.0
    grid.integrate(one_beam(5.0), Pose(0.5, 0.5))
    assert grid.known_fraction() == pytest.approx(6 / 100)
    assert grid.observed_cells == 6
    grid.integrate(one_beam(5.0), Pose(0.5, 0.5))  # nothing new
    assert grid.known_fraction() == pytest.approx(6 / 100)


def test_masks_partition_the_grid() -> None:
    grid = OccupancyGrid(SPEC10, MapperConfig(max_range_m=None))
    grid.integrate(RangeScan.from_readings([0.0, 1.0, 2.0], [3.0, 9.0, 2.0], 8.0), Pose(4.5, 4.5))
    total = grid.free_mask().astype(int) + grid.occupied_mask() + grid.unknown_mask()
    assert np.all(total == 1)
    assert np.array_equal(grid.unknown_mask(), grid.states() == UNK)


def test_version_snapshot_copy_and_reset() -> None:
    grid = OccupancyGrid(SPEC10, MapperConfig(max_range_m=None))
    v0 = grid.version
    before = grid.states()
    assert grid.states() is before  # cached while nothing changes
    with pytest.raises(ValueError, match="read-only"):
        before[0, 0] = 1
    assert grid.integrate(one_beam(5.0), Pose(0.5, 0.5)) == 6
    assert grid.version == v0 + 1
    assert np.all(before == UNK)  # an old snapshot never changes
    clone = grid.copy()
    clone.integrate(one_beam(5.0, angle=math.pi / 2), Pose(0.5, 0.5))
    assert grid.observed_cells == 6
    assert clone.observed_cells > 6
    grid.reset()
    assert grid.version == v0 + 2
    assert np.all(grid.states() == UNK)
    assert grid.known_fraction() == 0.0
    grid.integrate(one_beam(5.0), Pose(0.5, 0.5))
    assert grid.log_odds()[0, 5] == pytest.approx(grid.config.log_odds_hit)


def test_integrate_refuses_wrong_types() -> None:
    grid = OccupancyGrid(SPEC10)
    with pytest.raises(InvalidInput):
        grid.integrate(Pose(0.0, 0.0), Pose(0.0, 0.0))  # type: ignore[arg-type]


def test_stamp_marks_are_recycled_before_overflow() -> None:
    grid = OccupancyGrid(SPEC10, MapperConfig(max_range_m=None))
    grid.integrate(one_beam(5.0), Pose(0.5, 0.5))
    grid._next_mark = np.iinfo(np.int32).max - 3
    grid.integrate(RangeScan.from_readings([0.0, 0.0], [5.0, math.inf], 8.0), Pose(0.5, 0.5))
    grid.integrate(RangeScan.from_readings([0.0, 0.0], [5.0, math.inf], 8.0), Pose(0.5, 0.5))
    assert grid.states()[0, 5] == OCC
    assert grid.log_odds()[0, 5] == pytest.approx(3 * grid.config.log_odds_hit)


@pytest.mark.parametrize(
    ("side_m", "res", "cells", "beams"), [(5.0, 0.1, 50, 720), (20.0, 0.01, 2000, 4000)]
)
def test_small_and_large_grids(side_m: float, res: float, cells: int, beams: int) -> None:
    spec = GridSpec.centered(side_m, res)
    assert spec.shape == (cells, cells)
    grid = OccupancyGrid(spec, MapperConfig())
    grid.integrate(lidar(2.0, n=beams, max_range=30.0), Pose(0.0, 0.0))
    rows, cols = np.indices(spec.shape)
    x, y = spec.cell_to_world(rows, cols)
    dist = np.hypot(x, y)
    known = grid.states() != UNK
    assert np.all(known[dist <= 2.0 - 1.5 * res])  # the disc is covered without holes
    assert np.all(dist[known] <= 2.0 + res)
    assert grid.known_fraction() == pytest.approx(known.mean())
    occupied = np.argwhere(grid.states() == OCC)
    x, y = spec.cell_to_world(occupied[:, 0], occupied[:, 1])
    assert np.all(np.abs(np.hypot(x, y) - 2.0) <= res)


@given(
    origin=st.tuples(st.floats(-50, 50), st.floats(-50, 50)),
    res=st.sampled_from([0.05, 0.1, 0.25, 1.0]),
    pose_uv=st.tuples(st.floats(0.0, 1.0), st.floats(0.0, 1.0)),
    angle=st.floats(-math.pi, math.pi),
    reading=st.floats(0.01, 5.0),
)
@settings(max_examples=150, deadline=None)
def test_hit_cell_and_sensor_cell_agree_with_gridspec(
    origin: tuple[float, float],
    res: float,
    pose_uv: tuple[float, float],
    angle: float,
    reading: float,
) -> None:
    spec = GridSpec(origin[0], origin[1], res, 40, 30)
    pose = Pose(origin[0] + pose_uv[0] * spec.width_m, origin[1] + pose_uv[1] * spec.height_m)
    grid = OccupancyGrid(spec, MapperConfig(max_range_m=None))
    grid.integrate(one_beam(reading, angle=angle, max_range=10.0), pose)
    end = spec.cell_of(pose.x + reading * math.cos(angle), pose.y + reading * math.sin(angle))
    occupied = {tuple(c) for c in np.argwhere(grid.states() == OCC).tolist()}
    assert occupied == ({end} if spec.contains_cell(*end) else set())
    start = spec.cell_of(pose.x, pose.y)
    if spec.contains_cell(*start) and start != end:
        assert grid.states()[start] == FREE


scan_strategy = st.tuples(
    st.tuples(st.floats(-3.0, 13.0), st.floats(-3.0, 13.0), st.floats(-math.pi, math.pi)),
    st.lists(
        st.tuples(
            st.floats(-math.pi, math.pi),
            st.one_of(st.floats(0.0, 12.0), st.just(math.inf), st.just(math.nan)),
        ),
        min_size=1,
        max_size=12,
    ),
)


@given(st.lists(scan_strategy, min_size=1, max_size=8), st.sampled_from(["paper", "default"]))
@settings(max_examples=80, deadline=None)
def test_observed_set_only_grows(
    scans: list[tuple[tuple[float, float, float], list[tuple[float, float]]]], profile: str
) -> None:
    grid = OccupancyGrid(SPEC10, MapperConfig.for_profile(profile))
    known = np.zeros(SPEC10.shape, dtype=bool)
    for (x, y, yaw), beams in scans:
        angles, readings = zip(*beams, strict=True)
        scan = RangeScan.from_readings(angles, readings, 8.0, 0.05)
        grid.integrate(scan, Pose(x, y, yaw=yaw))
        now = grid.states() != UNK
        assert np.all(now[known])
        known = now
        assert grid.observed_cells == int(now.sum())
        assert grid.known_fraction() == pytest.approx(now.mean())
        lo = grid.log_odds()
        cfg = grid.config
        assert np.all((lo[now] >= cfg.log_odds_min) & (lo[now] <= cfg.log_odds_max))


def test_from_states_holds_a_logged_map_and_refuses_a_bad_one() -> None:
    spec = GridSpec.centered(1.0, 0.1)
    states = np.full(spec.shape, CellState.UNKNOWN, dtype=np.int8)
    states[2:5, 2:5] = CellState.FREE
    states[3, 7] = CellState.OCCUPIED
    grid = OccupancyGrid.from_states(spec, states)
    assert np.array_equal(grid.states(), states)
    assert grid.known_fraction() == pytest.approx(10 / 100)
    odds = grid.log_odds()
    cfg = grid.config
    assert odds[3, 3] == pytest.approx(cfg.log_odds_min)
    assert odds[3, 7] == pytest.approx(cfg.log_odds_max)
    assert odds[0, 0] == pytest.approx(cfg.log_odds_prior)
    assert grid.occupied_mask().sum() == 1
    with pytest.raises(InvalidInput, match="shape"):
        OccupancyGrid.from_states(spec, states[:5])
    bad = states.copy()
    bad[0, 0] = 7
    with pytest.raises(InvalidInput, match="codes"):
        OccupancyGrid.from_states(spec, bad)


def test_free_within_range_frees_only_cells_whose_centre_the_clipped_beam_reaches() -> None:
    # 0.1 m cells, the sensor at x = 0.03 m, the beam clipped at 1.0 m along +x: it ends at
    # x = 1.03 m, in the cell whose centre (1.05 m) lies 1.02 m from the sensor.
    spec = GridSpec(0.0, 0.0, 0.1, 5, 30)
    pose = Pose(0.03, 0.25)
    touched = OccupancyGrid(spec, MapperConfig(max_range_m=1.0))
    touched.integrate(one_beam(3.0), pose)
    within = OccupancyGrid(spec, MapperConfig(max_range_m=1.0, free_within_range=True))
    within.integrate(one_beam(3.0), pose)
    row = touched.states()[2]
    assert np.all(row[:11] == FREE)
    assert np.all(row[11:] == UNK)
    row = within.states()[2]
    assert np.all(row[:10] == FREE)  # centres up to 0.95 m: 0.92 m from the sensor
    assert np.all(row[10:] == UNK)  # the end cell is only grazed
    # A return is not affected: its cells up to the hit are free, the hit cell occupied.
    hit = OccupancyGrid(spec, MapperConfig(max_range_m=1.0, free_within_range=True))
    hit.integrate(one_beam(0.72), pose)
    assert np.all(hit.states()[2, :7] == FREE)
    assert hit.states()[2, 7] == OCC


def test_free_within_range_makes_a_spins_edge_independent_of_the_beam_angles() -> None:
    # Two spins of one beam at 1.0 m, sampled at angles offset by half a step: the cells the
    # clipped beams touch differ at the edge of the disc; the cells within range do not.
    spec = GridSpec(0.0, 0.0, 0.1, 40, 40)
    pose = Pose(2.0, 2.0)

    def spin(offset: float, within: bool) -> np.ndarray:
        grid = OccupancyGrid(spec, MapperConfig(max_range_m=1.0, free_within_range=within))
        for a in np.arange(0.0, 2.0 * np.pi, 0.06) + offset:
            grid.integrate(one_beam(3.0, float(a)), pose)
        return grid.states()

    assert np.count_nonzero(spin(0.0, False) != spin(0.03, False)) > 0
    assert np.count_nonzero(spin(0.0, True) != spin(0.03, True)) == 0


def test_the_arena_disc_is_as_large_as_the_touched_1_m_disc_and_independent_of_the_angles() -> None:
    # The arena frees cells by their centre up to 1.07 m (ARENA_RANGE_M): a spin of one
    # beam sampled at two angle offsets maps the same cells, and about as many as the
    # reference's 1.0 m clip touches (which depends on the offset).
    spec = GridSpec(0.0, 0.0, 0.1, 40, 40)
    pose = Pose(2.03, 1.98)

    def spin(config: MapperConfig, offset: float) -> np.ndarray:
        grid = OccupancyGrid(spec, config)
        for a in np.arange(0.0, 2.0 * np.pi, 0.05) + offset:
            grid.integrate(one_beam(3.0, float(a)), pose)
        return grid.states()

    arena = MapperConfig.for_profile("arena")
    a, b = spin(arena, 0.0), spin(arena, 0.025)
    assert np.count_nonzero(a != b) == 0
    touched = [np.count_nonzero(spin(MapperConfig(max_range_m=1.0), o) == FREE)
               for o in (0.0, 0.025)]  # fmt: skip
    assert touched[0] != touched[1]
    free = np.count_nonzero(a == FREE)
    assert abs(free - np.mean(touched)) <= 0.05 * np.mean(touched)
