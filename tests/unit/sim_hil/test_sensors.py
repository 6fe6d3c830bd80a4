"""Tests for sim_hil.sensors: ray casting, the lidar, the Multi-ranger deck and zrange."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flightstack.core import ConfigError, Pose
from sim_hil.sensors import (
    MULTIRANGER_SCAN_ANGLES_RAD,
    OUT_OF_RANGE_MM,
    Lidar,
    LidarConfig,
    MultiRanger,
    MultiRangerConfig,
    MultiRangerReading,
    cast_rays,
    range_to_deck_mm,
    zrange,
)
from sim_hil.world import World, world_for_seed

R = 0.25
QUIET_MR = MultiRangerConfig(noise_sigma_m=0.0, noise_range_fraction=0.0)


def _world(poles: list[list[float]], side: float = 20.0) -> World:
    return World(
        arena_side_m=side,
        poles_xy=np.array(poles, dtype=np.float64),
        pole_radius_m=R,
        start=Pose(0.0, 0.0, 1.0),
        profile="default",
        density="low",
    )


def _quiet_lidar(profile: str = "default") -> Lidar:
    return Lidar(dataclasses.replace(LidarConfig.for_profile(profile), noise_sigma_m=0.0))


# cast_rays against analytic answers -----------------------------------------------------------


@pytest.mark.parametrize("d", [0.5, 1.0, 2.9, 3.25])
def test_single_pole_straight_ahead_is_d_minus_r(d: float) -> None:
    got = cast_rays([[d, 0.0]], R, (0.0, 0.0), [0.0], 3.0)

    assert got[0] == pytest.approx(d - R, abs=1e-12)


@pytest.mark.parametrize("theta", [0.3, 1.7, -2.5, math.pi])
def test_pole_in_any_direction_from_any_origin(theta: float) -> None:
    origin = (1.5, -2.0)
    centre = [origin[0] + 2.0 * math.cos(theta), origin[1] + 2.0 * math.sin(theta)]

    got = cast_rays([centre], R, origin, [theta], 3.0)

    assert got[0] == pytest.approx(2.0 - R, abs=1e-12)


def test_tangent_ray_touches_and_slightly_wider_misses() -> None:
    touching = cast_rays([[2.0, R]], R, (0.0, 0.0), [0.0], 3.0)
    missing = cast_rays([[2.0, R + 1e-9]], R, (0.0, 0.0), [0.0], 3.0)

    assert touching[0] == pytest.approx(2.0)
    assert missing[0] == math.inf


@pytest.mark.parametrize("offset", [0.0, 0.1, 0.2, 0.249])
def test_grazing_ray_hits_the_chord(offset: float) -> None:
    got = cast_rays([[2.0, offset]], R, (0.0, 0.0), [0.0], 3.0)

    assert got[0] == pytest.approx(2.0 - math.sqrt(R**2 - offset**2), abs=1e-12)


def test_ray_pointing_away_sees_nothing() -> None:
    got = cast_rays([[2.0, 0.0]], R, (0.0, 0.0), [math.pi, math.pi / 2, -math.pi / 2], 3.0)

    np.testing.assert_array_equal(got, [math.inf] * 3)


def test_origin_inside_a_pole_reads_zero_everywhere() -> None:
    got = cast_rays([[0.1, 0.0], [2.0, 0.0]], R, (0.0, 0.0), np.linspace(-3, 3, 7), 3.0)

    np.testing.assert_array_equal(got, np.zeros(7))


def test_several_poles_give_the_nearest() -> None:
    poles = [[3.0, 0.0], [1.5, 0.0], [5.0, 0.0], [1.0, 1.0]]

    got = cast_rays(poles, R, (0.0, 0.0), [0.0, math.pi / 4], 6.0)

    assert got[0] == pytest.approx(1.5 - R)
    assert got[1] == pytest.approx(math.sqrt(2.0) - R)


def test_hits_beyond_max_range_are_inf() -> None:
    beyond = cast_rays([[3.3, 0.0]], R, (0.0, 0.0), [0.0], 3.0)
    exactly = cast_rays([[3.25, 0.0]], R, (0.0, 0.0), [0.0], 3.0)

    assert beyond[0] == math.inf
    assert exactly[0] == pytest.approx(3.0)


def test_no_poles_means_no_hits() -> None:
    got = cast_rays(np.empty((0, 2)), R, (0.0, 0.0), np.zeros(5), 3.0)

    assert got.shape == (5,)
    assert np.all(np.isinf(got))


def _segment_clearance(centre: np.ndarray, origin: np.ndarray, u: np.ndarray, t: float) -> float:
    """Distance from a circle centre to the ray segment origin + [0, t] u."""
    s = float(np.clip(np.dot(centre - origin, u), 0.0, t))
    return float(np.linalg.norm(origin + s * u - centre))


@settings(max_examples=60, deadline=None)
@given(
    poles=st.lists(st.tuples(st.floats(-4, 4), st.floats(-4, 4)), min_size=1, max_size=12),
    origin=st.tuples(st.floats(-4, 4), st.floats(-4, 4)),
    angles=st.lists(st.floats(-math.pi, math.pi), min_size=1, max_size=16),
)
def test_cast_rays_matches_geometry(
    poles: list[tuple[float, float]], origin: tuple[float, float], angles: list[float]
) -> None:
    centres = np.array(poles)
    o = np.array(origin)
    if np.min(np.linalg.norm(centres - o, axis=1)) <= R + 1e-6:
        return  # origin inside or on a pole: covered by its own test
    got = cast_rays(centres, R, origin, angles, 3.0)

    for theta, t in zip(angles, got, strict=True):
        u = np.array([math.cos(theta), math.sin(theta)])
        if math.isfinite(t):
            assert 0.0 < t <= 3.0
            hit_point = o + t * u
            assert np.min(np.linalg.norm(centres - hit_point, axis=1)) == pytest.approx(R, abs=1e-9)
            clear_until = max(t - 1e-6, 0.0)
            assert all(_segment_clearance(c, o, u, clear_until) >= R - 1e-6 for c in centres)
        else:
            assert all(_segment_clearance(c, o, u, 3.0) >= R - 1e-9 for c in centres)


# Lidar ----------------------------------------------------------------------------------------


def test_lidar_profiles() -> None:
    paper = LidarConfig.for_profile("paper")
    default = LidarConfig.for_profile("default")
    arena = LidarConfig.for_profile("arena")

    np.testing.assert_array_equal(paper.angles_rad(), np.linspace(-math.pi, math.pi, 720))
    assert paper.angles_rad()[0] == -math.pi
    assert paper.angles_rad()[-1] == math.pi
    assert paper.mount_z_offset_m == -0.5
    step = np.diff(default.angles_rad())
    assert default.angles_rad().shape == (720,)
    np.testing.assert_allclose(step, 2 * math.pi / 720)
    assert default.angles_rad()[-1] < math.pi
    assert (paper.max_range_m, default.max_range_m, arena.max_range_m) == (3.0, 3.0, 1.07)
    assert paper.noise_sigma_m == default.noise_sigma_m == 0.01
    assert default.min_range_m == 0.04


def test_lidar_config_validation() -> None:
    with pytest.raises(ConfigError, match="num_beams"):
        LidarConfig(num_beams=0)
    with pytest.raises(ConfigError, match="max_range_m"):
        LidarConfig(max_range_m=math.inf)
    with pytest.raises(ConfigError, match="noise_sigma_m"):
        LidarConfig(noise_sigma_m=-0.1)


def test_lidar_no_hit_beams_are_explicit(rng: np.random.Generator) -> None:
    scan = Lidar(LidarConfig.for_profile("default")).scan(_world([]), Pose(0, 0, 1), rng, 4.5)

    assert scan.size == 720
    assert not scan.hit.any()
    np.testing.assert_array_equal(scan.ranges_m, np.full(720, 3.0))
    assert scan.valid.all()
    assert scan.max_range_m == 3.0
    assert scan.timestamp_s == 4.5


@pytest.mark.parametrize(
    ("pole", "yaw", "body_angle"),
    [
        ([2.0, 0.0], 0.0, 0.0),
        ([0.0, 2.0], math.pi / 2, 0.0),
        ([2.0, 0.0], math.pi / 2, -math.pi / 2),
    ],
)
def test_lidar_reports_body_frame_angles(
    pole: list[float], yaw: float, body_angle: float, rng: np.random.Generator
) -> None:
    lidar = _quiet_lidar()

    scan = lidar.scan(_world([pole]), Pose(0.0, 0.0, 1.0, yaw), rng)

    i = int(np.argmin(np.abs(scan.angles_rad - body_angle)))
    assert scan.hit[i]
    assert scan.ranges_m[i] == pytest.approx(2.0 - R, abs=1e-9)
    assert scan.ranges_m[scan.hit].min() == pytest.approx(2.0 - R, abs=1e-9)
    assert np.all(np.abs(np.angle(np.exp(1j * (scan.angles_rad[scan.hit] - body_angle)))) < 0.2)


def test_lidar_beyond_the_arena_edge_sees_nothing(rng: np.random.Generator) -> None:
    world = _world([[9.0, 0.0]])
    lidar = _quiet_lidar()

    inside = lidar.scan(world, Pose(8.0, 0.0, 1.0), rng)
    outward = lidar.scan(world, Pose(9.8, 0.0, 1.0), rng)

    assert inside.hit[360]
    assert inside.ranges_m[360] == pytest.approx(0.75)
    facing_out = np.abs(outward.angles_rad) < math.pi / 2
    assert not outward.hit[facing_out].any()
    np.testing.assert_array_equal(outward.ranges_m[facing_out], 3.0)


def test_lidar_noise_statistics(rng: np.random.Generator) -> None:
    world = _world([[1.25, 0.0], [-2.0, 1.0]])
    lidar = Lidar(LidarConfig.for_profile("default"))
    pose = Pose(0.0, 0.0, 1.0, 0.3)
    truth = cast_rays(world.poles_xy, R, (0.0, 0.0), lidar.config.angles_rad() + 0.3, 3.0)

    residuals = []
    for _ in range(200):
        scan = lidar.scan(world, pose, rng)
        np.testing.assert_array_equal(scan.hit, np.isfinite(truth))
        residuals.append(scan.ranges_m[scan.hit] - truth[scan.hit])
    res = np.concatenate(residuals)

    assert res.size > 10_000
    assert np.std(res) == pytest.approx(0.01, rel=0.05)
    assert abs(np.mean(res)) < 0.001


def test_lidar_hits_are_clipped_to_min_and_below_max(rng: np.random.Generator) -> None:
    far = Lidar(dataclasses.replace(LidarConfig(), noise_sigma_m=0.05))
    near_scan = far.scan(_world([[0.27, 0.0]]), Pose(0.0, 0.0, 1.0), rng)
    far_scan = far.scan(_world([[3.24, 0.0]]), Pose(0.0, 0.0, 1.0), rng)

    assert near_scan.ranges_m[near_scan.hit].min() >= 0.04
    assert near_scan.hit[360]
    assert far_scan.hit.sum() > 0
    assert far_scan.ranges_m[far_scan.hit].max() < 3.0


def test_lidar_respects_pole_height(rng: np.random.Generator) -> None:
    world = _world([[2.0, 0.0]])

    above = _quiet_lidar("default").scan(world, Pose(0.0, 0.0, 2.6), rng)
    paper_mount = _quiet_lidar("paper").scan(world, Pose(0.0, 0.0, 2.9), rng)

    assert not above.hit.any()
    assert paper_mount.hit.any()


def test_lidar_same_seed_same_scan() -> None:
    world = world_for_seed("paper", "high", 3)
    lidar = Lidar(LidarConfig.for_profile("paper"))

    a = lidar.scan(world, world.start, np.random.default_rng(8))
    b = lidar.scan(world, world.start, np.random.default_rng(8))

    np.testing.assert_array_equal(a.ranges_m, b.ranges_m)
    np.testing.assert_array_equal(a.hit, b.hit)


# Multi-ranger ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("yaw", "side"),
    [(0.0, "front_m"), (math.pi / 2, "right_m"), (-math.pi / 2, "left_m"), (math.pi, "back_m")],
)
def test_multiranger_directions_follow_yaw(yaw: float, side: str, rng: np.random.Generator) -> None:
    world = _world([[2.0, 0.0]])  # east of the drone

    reading = MultiRanger(QUIET_MR).read(world, Pose(0.0, 0.0, 1.0, yaw), rng)

    values = dataclasses.asdict(reading)
    assert values.pop(side) == pytest.approx(1.75)
    assert all(v is None for v in values.values())


def test_multiranger_quantises_to_millimetres(rng: np.random.Generator) -> None:
    exact = MultiRanger(QUIET_MR).read(_world([[2.2504, 0.0]]), Pose(0.0, 0.0, 1.0), rng)
    noisy = MultiRanger(MultiRangerConfig()).read(_world([[1.0, 0.0]]), Pose(0.0, 0.0, 1.0), rng)

    assert exact.front_m == 2.0
    assert noisy.front_m is not None
    assert noisy.front_m * 1000 == pytest.approx(round(noisy.front_m * 1000), abs=1e-9)
    assert noisy.front_m == round(noisy.front_m, 3)


def test_multiranger_out_of_range_maps_to_none_and_deck_sentinel(rng: np.random.Generator) -> None:
    reading = MultiRanger(QUIET_MR).read(_world([[4.5, 0.0]]), Pose(0.0, 0.0, 1.0), rng)

    assert reading.front_m is None
    deck = reading.to_deck_mm()
    assert deck["range.front"] == OUT_OF_RANGE_MM
    assert all(v >= 8000 for v in deck.values())
    assert reading.to_deck_mm(out_of_range_mm=8000)["range.front"] == 8000
    with pytest.raises(ConfigError, match="out_of_range_mm"):
        reading.to_deck_mm(out_of_range_mm=4000)


def test_deck_mm_values() -> None:
    reading = MultiRangerReading(front_m=1.234, back_m=0.05, left_m=None, right_m=3.999, up_m=0.0)

    deck = reading.to_deck_mm()

    assert deck == {
        "range.front": 1234,
        "range.back": 50,
        "range.up": 0,
        "range.left": OUT_OF_RANGE_MM,
        "range.right": 3999,
    }
    assert all(isinstance(v, int) and 0 <= v <= 65535 for v in deck.values())
    assert range_to_deck_mm(None) == OUT_OF_RANGE_MM
    assert range_to_deck_mm(math.inf) == OUT_OF_RANGE_MM


def test_multiranger_up_sees_only_a_configured_ceiling(rng: np.random.Generator) -> None:
    pose = Pose(0.0, 0.0, 1.0)
    outdoors = MultiRanger(QUIET_MR).read(_world([]), pose, rng)
    indoors = MultiRanger(dataclasses.replace(QUIET_MR, ceiling_m=2.5)).read(_world([]), pose, rng)

    assert outdoors.up_m is None
    assert indoors.up_m == 1.5


def test_multiranger_noise_grows_with_range(rng: np.random.Generator) -> None:
    mr = MultiRanger(MultiRangerConfig())
    world = _world([[2.25, 0.0]])

    fronts = np.array([mr.read(world, Pose(0.0, 0.0, 1.0), rng).front_m for _ in range(3000)])

    assert np.std(fronts) == pytest.approx(0.005 + 0.01 * 2.0, rel=0.08)
    assert np.mean(fronts) == pytest.approx(2.0, abs=0.002)


def test_multiranger_scan_has_four_body_frame_beams(rng: np.random.Generator) -> None:
    world = _world([[2.0, 0.0]])

    scan = MultiRanger(QUIET_MR).scan(world, Pose(0.0, 0.0, 1.0, math.pi / 2), rng, 2.0)

    np.testing.assert_allclose(scan.angles_rad, MULTIRANGER_SCAN_ANGLES_RAD)
    np.testing.assert_allclose(scan.angles_rad, [0.0, math.pi / 2, math.pi, -math.pi / 2])
    np.testing.assert_array_equal(scan.hit, [False, False, False, True])
    np.testing.assert_allclose(scan.ranges_m, [4.0, 4.0, 4.0, 1.75])
    assert scan.max_range_m == 4.0
    assert scan.timestamp_s == 2.0


def test_multiranger_config_validation_and_profiles() -> None:
    with pytest.raises(ConfigError, match="max_range_m"):
        MultiRangerConfig(max_range_m=9.0)
    with pytest.raises(ConfigError, match="resolution_m"):
        MultiRangerConfig(resolution_m=0.0)
    assert MultiRangerConfig.for_profile("default").rate_hz == 10.0
    assert MultiRangerConfig.for_profile("paper").noise_sigma_m == 0.01


def test_zrange_over_flat_ground(rng: np.random.Generator) -> None:
    assert zrange(Pose(0.0, 0.0, 1.0), rng, QUIET_MR) == 1.0
    assert zrange(Pose(0.0, 0.0, 1.0, roll=0.5), rng, QUIET_MR) == round(1.0 / math.cos(0.5), 3)
    assert zrange(Pose(0.0, 0.0, 5.0), rng, QUIET_MR) is None
    assert zrange(Pose(0.0, 0.0, 0.0), rng, QUIET_MR) == 0.0
    noisy = zrange(Pose(0.0, 0.0, 1.0), rng)
    assert noisy is not None
    assert noisy == pytest.approx(1.0, abs=0.1)
