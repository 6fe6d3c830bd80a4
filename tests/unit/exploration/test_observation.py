"""The observation encoder: layout, semantics, registration across map sizes, spec identity."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from flightstack.core.errors import ConfigError, InvalidInput
from flightstack.core.types import Frontier, GridSpec, Pose
from flightstack.exploration.observation import (
    CH_AGENT,
    CH_FREE,
    CH_FRONTIER,
    CH_OCCUPIED,
    CH_UNKNOWN,
    IDENTITY,
    ROT180,
    VIEW_SETS,
    Observation,
    ObservationSpec,
    ViewElement,
    check_views,
    encode,
    transform,
    view_batch,
)
from flightstack.mapping import CellState

UNK, FREE, OCC = int(CellState.UNKNOWN), int(CellState.FREE), int(CellState.OCCUPIED)
SPEC = ObservationSpec()


def frontier_at(spec: GridSpec, x: float, y: float) -> Frontier:
    return Frontier(spec.cell_of(x, y), (x, y), (x, y), 30)


def frontier_on(spec: GridSpec, row: int, col: int) -> Frontier:
    xy = spec.center_of(row, col)
    return Frontier((row, col), xy, xy, 30)


def peak(channel: np.ndarray) -> tuple[int, int]:
    r, c = np.unravel_index(int(np.argmax(channel)), channel.shape)
    return int(r), int(c)


@pytest.fixture
def arena() -> tuple[np.ndarray, GridSpec]:
    """A 200x200, 20 m grid centred on the origin: left half free, a wall, unknown right."""
    spec = GridSpec.centered(20.0, 0.1)
    states = np.full(spec.shape, UNK, dtype=np.int8)
    states[:, :100] = FREE
    states[40:60, 50] = OCC
    return states, spec


def test_shapes_dtypes_and_read_only(arena) -> None:
    states, spec = arena
    obs = encode(states, spec, [frontier_on(spec, 10, 10)], Pose(0.0, 0.0), SPEC)
    assert isinstance(obs, Observation)
    assert obs.map_u8.shape == (5, 200, 200)
    assert obs.map_u8.dtype == np.uint8
    assert obs.features.shape == (64, 5)
    assert obs.features.dtype == np.float32
    assert obs.mask.shape == (64,)
    assert obs.mask.dtype == np.bool_
    assert obs.frontier_index.shape == (64,)
    assert obs.frontier_index.dtype == np.int64
    for arr in (obs.map_u8, obs.features, obs.mask, obs.frontier_index):
        assert not arr.flags.writeable


def test_map_channels_match_the_states_without_transposition(arena) -> None:
    states, spec = arena
    obs = encode(states, spec, [], Pose(0.0, 0.0), SPEC)
    np.testing.assert_array_equal(obs.map_u8[CH_FREE] == 255, states == FREE)
    np.testing.assert_array_equal(obs.map_u8[CH_OCCUPIED] == 255, states == OCC)
    np.testing.assert_array_equal(obs.map_u8[CH_UNKNOWN] == 255, states == UNK)
    assert set(np.unique(obs.map_u8[:3])) == {0, 255}
    assert (obs.map_u8[:3].astype(int).sum(axis=0) == 255).all(), "one state per pixel"
    assert obs.map_u8[CH_OCCUPIED, 45, 50] == 255  # row = grid row (y), col = grid col (x)


def test_gaussians_peak_on_their_points_and_combine_by_max(arena) -> None:
    states, spec = arena
    fronts = [frontier_on(spec, 100, 30), frontier_on(spec, 100, 33)]
    pose = Pose(*spec.center_of(20, 170))
    obs = encode(states, spec, fronts, pose, SPEC)
    ch3 = obs.map_u8[CH_FRONTIER].astype(int)
    assert ch3[100, 30] == 255
    assert ch3[100, 33] == 255
    alone = encode(states, spec, fronts[:1], pose, SPEC).map_u8[CH_FRONTIER].astype(int)
    other = encode(states, spec, fronts[1:], pose, SPEC).map_u8[CH_FRONTIER].astype(int)
    np.testing.assert_array_equal(ch3, np.maximum(alone, other))
    # sigma = 3 pixels, amplitude 255, truncated; patch reaches 3 sigma = 9 pixels.
    assert alone[100, 33] == int(255 * math.exp(-9 / 18))
    assert alone[100, 39] == int(255 * math.exp(-81 / 18))
    assert alone[100, 40] == 0
    assert peak(obs.map_u8[CH_AGENT]) == (20, 170)
    assert obs.map_u8[CH_AGENT, 20, 170] == 255
    assert obs.map_u8[CH_AGENT].astype(int).sum() == alone.sum()


def test_gaussians_reach_the_last_row_and_column(arena) -> None:
    states, spec = arena
    obs = encode(states, spec, [frontier_on(spec, 199, 199)], Pose(0.0, 0.0), SPEC)
    assert obs.map_u8[CH_FRONTIER, 199, 199] == 255
    assert obs.map_u8[CH_FRONTIER, 199, 195] > 0
    assert obs.map_u8[CH_FRONTIER, 195, 199] > 0


def test_features_are_eq1_with_the_true_distance(arena) -> None:
    states, spec = arena
    pose = Pose(-4.0, 3.0)
    fronts = [frontier_at(spec, 5.05, -2.95), frontier_at(spec, -9.95, 9.95)]
    obs = encode(states, spec, fronts, pose, SPEC)
    xa, ya = (pose.x + 10.0) / 20.0, (pose.y + 10.0) / 20.0
    for row, f in zip(obs.features[:2], fronts, strict=True):
        xf, yf = (f.goal_xy[0] + 10.0) / 20.0, (f.goal_xy[1] + 10.0) / 20.0
        dist = math.hypot(f.goal_xy[0] - pose.x, f.goal_xy[1] - pose.y) / (math.sqrt(2) * 20.0)
        np.testing.assert_allclose(row, [xf, yf, dist, xa, ya], rtol=1e-6)
    assert (obs.features >= 0).all()
    assert (obs.features <= 1).all()


def test_mask_and_padding(arena) -> None:
    states, spec = arena
    fronts = [frontier_on(spec, 10 * i, 20) for i in range(3)]
    obs = encode(states, spec, fronts, Pose(0.0, 0.0), SPEC)
    assert obs.mask.tolist() == [True] * 3 + [False] * 61
    assert obs.frontier_index.tolist() == [0, 1, 2] + [-1] * 61
    assert obs.num_frontiers == 3
    assert not obs.features[3:].any()


def test_zero_frontiers_is_a_valid_all_padding_observation(arena) -> None:
    states, spec = arena
    obs = encode(states, spec, [], Pose(0.0, 0.0), SPEC)
    assert not obs.mask.any()
    assert (obs.frontier_index == -1).all()
    assert not obs.features.any()
    assert not obs.map_u8[CH_FRONTIER].any()
    assert obs.map_u8[CH_AGENT].max() == 255


def test_more_than_k_frontiers_keeps_the_k_nearest_in_input_order(arena) -> None:
    states, spec = arena
    spec4 = ObservationSpec(max_frontiers=4)
    distances = [9.0, 1.0, 7.0, 3.0, 8.0, 2.0, 6.0, 4.0, 5.0]
    fronts = [frontier_at(spec, 0.05 + d, 0.05) for d in distances]
    obs = encode(states, spec, fronts, Pose(0.05, 0.05), spec4)
    assert obs.frontier_index.tolist() == [1, 3, 5, 7]
    assert obs.mask.all()
    np.testing.assert_allclose(
        obs.features[:, 2], np.array([1.0, 3.0, 2.0, 4.0]) / (20.0 * math.sqrt(2)), rtol=1e-6
    )
    # every frontier still shows on the map channel
    assert (obs.map_u8[CH_FRONTIER, 100, [100 + 10 * int(d) for d in distances]] == 255).all()


def test_agent_outside_the_grid_is_clamped(arena) -> None:
    states, spec = arena
    obs = encode(states, spec, [frontier_on(spec, 0, 0)], Pose(50.0, -50.0), SPEC)
    np.testing.assert_allclose(obs.features[0, 3:], [1.0, 0.0])
    assert peak(obs.map_u8[CH_AGENT]) == (0, 199)
    assert 0.0 <= obs.features[0, 2] <= 1.0


def test_frontier_outside_the_grid_and_bad_states_raise(arena) -> None:
    states, spec = arena
    with pytest.raises(InvalidInput, match="frontier 0"):
        encode(states, spec, [frontier_at(spec, 10.5, 0.0)], Pose(0.0, 0.0), SPEC)
    with pytest.raises(InvalidInput, match="shape"):
        encode(states[:, :50], spec, [], Pose(0.0, 0.0), SPEC)
    with pytest.raises(InvalidInput, match="integer"):
        encode(states.astype(float), spec, [], Pose(0.0, 0.0), SPEC)


@pytest.mark.parametrize("cells", [50, 200, 400])
def test_frontier_and_agent_register_with_the_map_channels(cells: int) -> None:
    spec = GridSpec(-1.0, 2.0, 0.1, cells, cells)
    side_m = cells * 0.1
    rng = np.random.default_rng(cells)
    states = rng.choice(np.array([UNK, FREE, OCC], dtype=np.int8), size=spec.shape)
    origin = np.array([spec.origin_x, spec.origin_y])
    for x, y in rng.uniform(0.0, side_m, size=(20, 2)) + origin:
        row, col = spec.cell_of(x, y)
        obs = encode(states, spec, [frontier_at(spec, x, y)], Pose(x, y), SPEC)
        pr, pc = peak(obs.map_u8[CH_FRONTIER])
        assert peak(obs.map_u8[CH_AGENT]) == (pr, pc)
        # the peak pixel's world footprint contains the point ...
        pix_m = side_m / 200
        assert pc * pix_m <= x - spec.origin_x < (pc + 1) * pix_m
        assert pr * pix_m <= y - spec.origin_y < (pr + 1) * pix_m
        if cells <= 200:  # ... and, when not downsampling, shows the point's own cell
            state = states[row, col]
            ch = {UNK: CH_UNKNOWN, FREE: CH_FREE, OCC: CH_OCCUPIED}[int(state)]
            assert obs.map_u8[ch, pr, pc] == 255


def test_arena_50_to_200_registration_case() -> None:
    spec = GridSpec.centered(5.0, 0.1)  # the real 5x5 m arena, 50x50 cells
    states = np.full(spec.shape, FREE, dtype=np.int8)
    states[10, 37] = OCC
    states[30:, :] = UNK
    front = frontier_on(spec, 29, 12)
    obs = encode(states, spec, [front], Pose(*spec.center_of(5, 5)), SPEC)
    assert peak(obs.map_u8[CH_FRONTIER]) == (4 * 29 + 2, 4 * 12 + 2)
    assert peak(obs.map_u8[CH_AGENT]) == (22, 22)
    np.testing.assert_array_equal(
        np.argwhere(obs.map_u8[CH_OCCUPIED] == 255).min(axis=0), [40, 148]
    )
    assert (obs.map_u8[CH_OCCUPIED, 40:44, 148:152] == 255).all()
    assert (obs.map_u8[CH_UNKNOWN, 120:] == 255).all()
    assert not obs.map_u8[CH_UNKNOWN, :120].any()
    # features are scale invariant: the same relative layout as a 200x200, 20 m map
    big = GridSpec.centered(20.0, 0.1)
    big_front = frontier_at(big, *[4.0 * v for v in front.goal_xy])
    big_obs = encode(
        np.zeros(big.shape, np.int8),
        big,
        [big_front],
        Pose(*[4.0 * v for v in spec.center_of(5, 5)]),
        SPEC,
    )
    np.testing.assert_allclose(obs.features[0], big_obs.features[0], atol=1e-6)
    # sigma is in output pixels: the blob looks the same at both sizes
    np.testing.assert_array_equal(obs.map_u8[CH_AGENT], big_obs.map_u8[CH_AGENT])


def test_non_square_grid_is_padded_with_unknown() -> None:
    spec = GridSpec(0.0, 0.0, 0.1, 30, 50)  # 3 m tall, 5 m wide
    states = np.zeros(spec.shape, dtype=np.int8)
    obs = encode(states, spec, [frontier_on(spec, 29, 49)], Pose(2.5, 10.0), SPEC)
    assert (obs.map_u8[CH_FREE, :120] == 255).all()
    assert (obs.map_u8[CH_UNKNOWN, 120:] == 255).all()
    np.testing.assert_allclose(obs.features[0, 3:], [0.5, 3.0 / 5.0])  # clamped into the grid
    np.testing.assert_allclose(obs.features[0, :2], [4.95 / 5.0, 2.95 / 5.0], rtol=1e-6)
    assert peak(obs.map_u8[CH_FRONTIER]) == (118, 198)


def test_spec_json_round_trip_and_validation() -> None:
    spec = ObservationSpec(size=128, max_frontiers=32, frontier_sigma_cells=2.5)
    assert ObservationSpec.from_json(spec.to_json()) == spec
    assert spec.to_json() == ObservationSpec.from_json(spec.to_json()).to_json()
    with pytest.raises(ConfigError, match="exactly"):
        ObservationSpec.from_json('{"version": "fs-obs-1"}')
    with pytest.raises(ConfigError, match="malformed"):
        ObservationSpec.from_json("{not json")
    for bad in (
        {"size": 0},
        {"channels": 4},
        {"feature_dim": 6},
        {"max_frontiers": True},
        {"agent_sigma_cells": 0.0},
        {"frontier_sigma_cells": float("nan")},
        {"version": ""},
    ):
        with pytest.raises(ConfigError):
            ObservationSpec(**bad)  # type: ignore[arg-type]


def test_fingerprint_is_stable_and_detects_every_change() -> None:
    base = ObservationSpec()
    assert base.version == "fs-obs-1"
    assert base.fingerprint() == ObservationSpec().fingerprint()
    # pinned: a change to the canonical form would silently orphan every exported model
    assert base.fingerprint() == (
        "05d77d9edc3216afee5996a9b58085a8315b2af8e9406d2ac5caf46b0d54d3b6"
    )
    changes = {
        "version": "fs-obs-2",
        "size": 128,
        "max_frontiers": 65,
        "frontier_sigma_cells": 3.5,
        "agent_sigma_cells": 2.0,
    }
    assert ObservationSpec(frontier_sigma_cells=3).fingerprint() == base.fingerprint()
    prints = {base.fingerprint()}
    for name, value in changes.items():
        prints.add(dataclasses.replace(base, **{name: value}).fingerprint())
    assert len(prints) == len(changes) + 1


# --- symmetric views ----------------------------------------------------------------------


def _moved_cell(element: ViewElement, row: int, col: int, n: int) -> tuple[int, int]:
    """Where cell (row, col) of an n x n grid lands under ``element`` (rows are y)."""
    transpose, flip_cols, flip_rows = element
    if transpose:
        row, col = col, row
    if flip_cols:
        col = n - 1 - col
    if flip_rows:
        row = n - 1 - row
    return row, col


def _moved_states(element: ViewElement, states: np.ndarray) -> np.ndarray:
    transpose, flip_cols, flip_rows = element
    out = states.T if transpose else states
    if flip_cols:
        out = out[:, ::-1]
    if flip_rows:
        out = out[::-1, :]
    return np.ascontiguousarray(out)


def _world(rng: np.random.Generator, spec: GridSpec, n_frontiers: int):
    states = rng.choice([UNK, FREE, OCC], size=spec.shape, p=[0.5, 0.4, 0.1]).astype(np.int8)
    cells = [tuple(int(v) for v in rng.integers(0, spec.rows, size=2)) for _ in range(n_frontiers)]
    agent = tuple(int(v) for v in rng.integers(0, spec.rows, size=2))
    return states, cells, agent


@pytest.mark.parametrize("element", VIEW_SETS[8])
def test_a_view_is_the_observation_of_the_transformed_world(element: ViewElement) -> None:
    # Points on cell centres of a 200-cell grid lie inside output pixels, so the view must be
    # exact: the same tensor, features and slots as encoding the mirrored/rotated world.
    spec = GridSpec.centered(20.0, 0.1)
    n = spec.rows
    rng = np.random.default_rng(7)
    for n_frontiers in (1, 9, 40):
        states, cells, agent = _world(rng, spec, n_frontiers)
        obs = encode(states, spec, [frontier_on(spec, *c) for c in cells],
                     Pose(*spec.center_of(*agent)), SPEC)  # fmt: skip
        moved = encode(
            _moved_states(element, states),
            spec,
            [frontier_on(spec, *_moved_cell(element, *c, n)) for c in cells],
            Pose(*spec.center_of(*_moved_cell(element, *agent, n))),
            SPEC,
        )
        view = transform(obs, element)
        assert np.array_equal(view.map_u8, moved.map_u8)
        assert np.allclose(view.features, moved.features, atol=1e-6)
        assert np.array_equal(view.mask, moved.mask)
        assert np.array_equal(view.frontier_index, moved.frontier_index)
        assert not view.map_u8.flags.writeable
        assert not view.features.flags.writeable


def test_view_sets_are_closed_groups_of_distinct_views() -> None:
    spec = GridSpec.centered(20.0, 0.1)
    states, cells, agent = _world(np.random.default_rng(3), spec, 5)
    obs = encode(states, spec, [frontier_on(spec, *c) for c in cells],
                 Pose(*spec.center_of(*agent)), SPEC)  # fmt: skip

    def key(o: Observation) -> bytes:
        return o.map_u8.tobytes() + np.round(o.features, 5).tobytes()

    for count, elements in VIEW_SETS.items():
        views = {key(transform(obs, e)) for e in elements}
        assert len(views) == count
        for e in elements:  # closure: a member applied to a member stays in the set
            for f in elements:
                assert key(transform(transform(obs, e), f)) in views


def test_view_batch_stacks_the_observation_first_and_keeps_padding_zero(arena) -> None:
    states, spec = arena
    fronts = [frontier_on(spec, 10, 10), frontier_on(spec, 150, 99), frontier_on(spec, 60, 30)]
    obs = encode(states, spec, fronts, Pose(-3.0, 2.0), SPEC)
    maps, feats, masks = view_batch(obs, 2)
    assert maps.shape == (2, 5, 200, 200)
    assert feats.shape == (2, 64, 5)
    assert masks.shape == (2, 64)
    assert np.array_equal(maps[0], obs.map_u8)
    assert np.array_equal(feats[0], obs.features)
    assert np.array_equal(maps[1], transform(obs, ROT180).map_u8)
    assert np.array_equal(maps[1], obs.map_u8[:, ::-1, ::-1])
    assert np.allclose(feats[1, :3][:, [0, 1, 3, 4]], 1.0 - obs.features[:3][:, [0, 1, 3, 4]])
    assert np.array_equal(feats[1, :3, 2], obs.features[:3, 2])
    assert not feats[1, 3:].any()
    assert (masks == obs.mask).all()
    assert transform(obs, IDENTITY).map_u8.tobytes() == obs.map_u8.tobytes()


@pytest.mark.parametrize("bad", [0, 3, 16, -1, True, 2.0])
def test_unknown_view_counts_are_refused(bad) -> None:
    with pytest.raises(ConfigError, match="views"):
        check_views(bad)
