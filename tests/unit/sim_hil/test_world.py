"""Tests for sim_hil.world: seeded generation, profile constraints, geometry, JSON files."""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flightstack.core import ConfigError, Pose
from sim_hil.world import World, WorldProfile, generate_world, world_for_seed

PROFILES = ("paper", "default", "arena")
DENSITIES = ("low", "medium", "high")
SEEDS = range(60)


def _pair_distances(poles: np.ndarray) -> np.ndarray:
    diff = poles[:, None, :] - poles[None, :, :]
    d = np.sqrt((diff**2).sum(-1))
    return np.asarray(d[np.triu_indices(poles.shape[0], k=1)])


def _centre_distances(world: World, x: float, y: float) -> np.ndarray:
    return np.hypot(world.poles_xy[:, 0] - x, world.poles_xy[:, 1] - y)


def _hand_world(poles: list[list[float]], side: float = 20.0) -> World:
    return World(
        arena_side_m=side,
        poles_xy=np.array(poles, dtype=np.float64),
        pole_radius_m=0.25,
        start=Pose(0.0, 0.0, 1.0),
        profile="default",
        density="low",
    )


# Seeding -------------------------------------------------------------------------------------


@pytest.mark.parametrize("profile", PROFILES)
@pytest.mark.parametrize("density", DENSITIES)
def test_same_seed_gives_identical_world(profile: str, density: str) -> None:
    first = world_for_seed(profile, density, 1234)
    second = world_for_seed(profile, density, 1234)

    assert first == second
    np.testing.assert_array_equal(first.poles_xy, second.poles_xy)
    assert first.start == second.start
    assert first.seed == 1234


def test_same_generator_state_gives_identical_world() -> None:
    a = generate_world("default", "medium", np.random.default_rng(99))
    b = generate_world("default", "medium", np.random.default_rng(99))

    assert a == b
    assert a.seed is None


@pytest.mark.parametrize("profile", PROFILES)
def test_different_seeds_give_different_worlds(profile: str) -> None:
    worlds = [world_for_seed(profile, "medium", s) for s in range(10)]

    starts = {(w.start.x, w.start.y) for w in worlds}
    assert len(starts) == 10
    for a, b in itertools.pairwise(worlds):
        assert a != b
        if a.n_poles == b.n_poles:
            assert not np.array_equal(a.poles_xy, b.poles_xy)


# Profile constraints -------------------------------------------------------------------------


@pytest.mark.parametrize("profile", ["paper", "default"])
@pytest.mark.parametrize(("density", "count"), [("low", 20), ("medium", 40), ("high", 80)])
def test_pole_counts_per_density(profile: str, density: str, count: int) -> None:
    for seed in range(5):
        world = world_for_seed(profile, density, seed)
        assert world.n_poles == count
        assert world.poles_xy.shape == (count, 2)
        assert world.poles_xy.dtype == np.float64


@pytest.mark.parametrize("density", DENSITIES)
def test_paper_constraints_hold_over_many_seeds(density: str) -> None:
    for seed in SEEDS:
        world = world_for_seed("paper", density, seed)
        poles, start = world.poles_xy, world.start

        assert world.arena_side_m == 20.0
        assert world.pole_radius_m == 0.25
        assert np.all(np.abs(poles) <= 10.0)
        np.testing.assert_allclose(poles, np.round(poles, 2), atol=0.0)
        assert abs(start.x) <= 10.0
        assert abs(start.y) <= 10.0
        assert (start.x, start.y) == (round(start.x, 2), round(start.y, 2))
        assert _centre_distances(world, start.x, start.y).min() >= 1.0
        assert start.z == 1.0
        assert -math.pi <= start.yaw < math.pi


def test_paper_allows_overlapping_poles() -> None:
    closest = min(_pair_distances(world_for_seed("paper", "high", s).poles_xy).min() for s in SEEDS)

    assert closest < 2 * 0.25


@pytest.mark.parametrize("density", DENSITIES)
def test_default_constraints_hold_over_many_seeds(density: str) -> None:
    for seed in SEEDS:
        world = world_for_seed("default", density, seed)
        start = world.start

        assert _pair_distances(world.poles_xy).min() >= 0.6
        assert np.all(np.abs(world.poles_xy) <= 10.0 - 0.25)
        assert world.is_free(start.x, start.y, margin_m=0.5)
        assert _centre_distances(world, start.x, start.y).min() >= 0.75
        assert world.in_arena(start.x, start.y, margin_m=0.5)
        assert start.z == 1.0


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(min_value=0, max_value=2**63 - 1))
def test_default_high_density_constraints_property(seed: int) -> None:
    world = world_for_seed("default", "high", seed)

    assert world.n_poles == 80
    assert _pair_distances(world.poles_xy).min() >= 0.6
    assert world.distance_to_nearest_pole(world.start.x, world.start.y) >= 0.5


def test_arena_profile_has_five_to_six_poles_in_five_metres() -> None:
    counts: dict[str, set[int]] = {d: set() for d in DENSITIES}
    for density in DENSITIES:
        for seed in SEEDS:
            world = world_for_seed("arena", density, seed)
            counts[density].add(world.n_poles)
            assert world.arena_side_m == 5.0
            assert np.all(np.abs(world.poles_xy) <= 2.5 - 0.25)
            assert world.is_free(world.start.x, world.start.y, margin_m=0.5)
            assert world.in_arena(world.start.x, world.start.y, margin_m=0.5)
            assert _pair_distances(world.poles_xy).min() >= 1.0

    assert counts == {"low": {5}, "medium": {5, 6}, "high": {6}}


def test_scaled_profile_keeps_density_for_a_40m_forest() -> None:
    base = WorldProfile.for_profile("default")
    big = base.scaled(side_m=40.0)

    world = generate_world(big, "high", np.random.default_rng(3), seed=3)

    assert big.pole_counts == ((80, 80), (160, 160), (320, 320))
    assert world.arena_side_m == 40.0
    assert world.n_poles / 40.0**2 == pytest.approx(80 / 20.0**2)
    assert np.all(np.abs(world.poles_xy) <= 20.0 - 0.25)
    assert _pair_distances(world.poles_xy).min() >= 0.6
    assert world.grid_spec(0.1).shape == (400, 400)


def test_profile_replace_gives_a_custom_forest() -> None:
    custom = dataclasses.replace(
        WorldProfile.for_profile("default"), pole_counts=((3, 3), (4, 4), (5, 5))
    )

    assert generate_world(custom, "medium", np.random.default_rng(0)).n_poles == 4


def test_infeasible_spacing_raises_config_error() -> None:
    crowded = dataclasses.replace(
        WorldProfile.for_profile("arena"), pole_counts=((200, 200), (200, 200), (200, 200))
    )

    with pytest.raises(ConfigError, match="min_pole_spacing_m"):
        generate_world(crowded, "low", np.random.default_rng(0))


def test_unreachable_start_clearance_raises_config_error() -> None:
    greedy = dataclasses.replace(
        WorldProfile.for_profile("default"), start_clearance_m=30.0, max_attempts=500
    )

    with pytest.raises(ConfigError, match="start"):
        generate_world(greedy, "low", np.random.default_rng(0))


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("arena_side_m", -1.0),
        ("pole_radius_m", 0.0),
        ("pole_counts", ((5, 4), (1, 1), (1, 1))),
        ("min_pole_spacing_m", -0.1),
        ("start_edge_margin_m", 10.0),
        ("pole_z_max_m", -3.0),
        ("max_attempts", 0),
    ],
)
def test_bad_profile_values_raise_config_error_naming_the_field(field: str, value: Any) -> None:
    with pytest.raises(ConfigError, match=field):
        dataclasses.replace(WorldProfile.for_profile("default"), **{field: value})


def test_unknown_profile_or_density_raises_config_error() -> None:
    with pytest.raises(ConfigError, match="profile"):
        WorldProfile.for_profile("moon")
    with pytest.raises(ConfigError, match="density"):
        world_for_seed("default", "extreme", 0)


# Geometry ------------------------------------------------------------------------------------


def test_distance_to_nearest_pole_surface_is_signed() -> None:
    world = _hand_world([[0.0, 0.0], [3.0, 0.0]])

    assert world.distance_to_nearest_pole(1.0, 0.0) == pytest.approx(0.75)
    assert world.distance_to_nearest_pole(2.0, 0.0) == pytest.approx(0.75)
    assert world.distance_to_nearest_pole(0.0, 0.0) == pytest.approx(-0.25)
    assert world.distance_to_nearest_pole(0.0, 0.25) == pytest.approx(0.0)
    np.testing.assert_allclose(
        world.distances_to_nearest_pole([[1.5, 2.0], [3.0, -1.25]]), [2.5 - 0.25, 1.0]
    )


def test_is_free_respects_margin_and_empty_world() -> None:
    world = _hand_world([[0.0, 0.0]])
    empty = _hand_world([])

    assert world.is_free(1.0, 0.0, margin_m=0.5)
    assert not world.is_free(1.0, 0.0, margin_m=0.8)
    assert not world.is_free(0.1, 0.0)
    assert empty.is_free(0.0, 0.0, margin_m=100.0)
    assert empty.distance_to_nearest_pole(1.0, 1.0) == math.inf


def test_in_arena_and_poles_at_height() -> None:
    world = _hand_world([[1.0, 1.0]], side=5.0)

    assert world.in_arena(2.5, -2.5)
    assert not world.in_arena(2.6, 0.0)
    assert not world.in_arena(2.2, 0.0, margin_m=0.5)
    assert world.poles_at_height(1.0).shape == (1, 2)
    assert world.poles_at_height(2.5).shape == (1, 2)
    assert world.poles_at_height(2.6).shape == (0, 2)
    assert world.poles_at_height(-3.0).shape == (0, 2)


@pytest.mark.parametrize(
    ("side", "res", "cells"), [(20.0, 0.1, 200), (5.0, 0.1, 50), (5.0, 0.3, 17)]
)
def test_grid_spec_covers_the_arena(side: float, res: float, cells: int) -> None:
    spec = _hand_world([], side=side).grid_spec(res)

    assert spec.shape == (cells, cells)
    assert spec.origin_x <= -side / 2
    assert spec.origin_y <= -side / 2
    assert spec.origin_x + spec.width_m >= side / 2 - 1e-9
    assert spec.origin_x == pytest.approx(-spec.width_m / 2)


def test_world_poles_are_read_only_copies() -> None:
    source = np.array([[1.0, 2.0]])
    world = _hand_world(source.tolist())
    source[0, 0] = 99.0

    with pytest.raises(ValueError, match="read-only"):
        world.poles_xy[0, 0] = 5.0
    assert world.poles_xy[0, 0] == 1.0


def test_bad_world_values_raise_config_error() -> None:
    with pytest.raises(ConfigError, match="poles_xy"):
        _hand_world([[1.0, 2.0, 3.0]])
    with pytest.raises(ConfigError, match="poles_xy"):
        _hand_world([[1.0, math.nan]])
    with pytest.raises(ConfigError, match="arena_side_m"):
        _hand_world([], side=0.0)


# JSON ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("profile", PROFILES)
def test_json_round_trip_is_exact(profile: str) -> None:
    world = world_for_seed(profile, "high", 42)

    back = World.from_json(world.to_json())

    assert back == world
    np.testing.assert_array_equal(back.poles_xy, world.poles_xy)
    assert back.start == world.start
    assert (back.profile, back.density, back.seed) == (profile, "high", 42)


def test_save_and_load_round_trip(tmp_path: Path) -> None:
    world = generate_world("default", "low", np.random.default_rng(5))
    path = tmp_path / "world.json"

    world.save(path)
    back = World.load(path)

    assert back == world
    assert back.seed is None
    assert json.loads(path.read_text())["format"] == "sim_hil.world"


def test_load_missing_file_raises_config_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="cannot read"):
        World.load(tmp_path / "nope.json")


def test_corrupt_json_raises_config_error() -> None:
    text = world_for_seed("paper", "low", 1).to_json()

    with pytest.raises(ConfigError, match="not valid JSON"):
        World.from_json(text[: len(text) // 2])
    with pytest.raises(ConfigError, match="expected an object"):
        World.from_json("[1, 2]")


def _record() -> dict[str, Any]:
    return dict(json.loads(world_for_seed("default", "low", 7).to_json()))


@pytest.mark.parametrize(
    "key",
    [
        "format",
        "version",
        "profile",
        "density",
        "seed",
        "arena_side_m",
        "pole_radius_m",
        "pole_z_min_m",
        "pole_z_max_m",
        "poles_xy",
        "start",
    ],
)
def test_missing_key_raises_config_error_naming_it(key: str) -> None:
    record = _record()
    del record[key]

    with pytest.raises(ConfigError, match=f"missing key '{key}'"):
        World.from_json(json.dumps(record))


@pytest.mark.parametrize("key", ["x", "y", "z", "yaw"])
def test_missing_start_key_raises_config_error_naming_it(key: str) -> None:
    record = _record()
    del record["start"][key]

    with pytest.raises(ConfigError, match=rf"start\.{key}"):
        World.from_json(json.dumps(record))


@pytest.mark.parametrize(
    ("key", "value"),
    [
        ("arena_side_m", -20.0),
        ("arena_side_m", "20"),
        ("pole_radius_m", True),
        ("poles_xy", "abc"),
        ("poles_xy", [[1.0, "a"]]),
        ("poles_xy", [[1.0, 2.0, 3.0]]),
        ("seed", 1.5),
        ("seed", True),
        ("profile", "moon"),
        ("profile", 3),
        ("density", "extreme"),
        ("format", "other"),
        ("version", 99),
        ("start", [0.0, 0.0]),
    ],
)
def test_bad_value_raises_config_error_naming_the_key(key: str, value: Any) -> None:
    record = _record()
    record[key] = value

    with pytest.raises(ConfigError, match=key):
        World.from_json(json.dumps(record))


def test_non_finite_start_value_raises_config_error() -> None:
    record = _record()
    record["start"]["yaw"] = math.nan

    with pytest.raises(ConfigError, match=r"start\.yaw"):
        World.from_json(json.dumps(record))
