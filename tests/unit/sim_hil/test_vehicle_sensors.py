"""Tests of the emulator-side sensor sampling (sim_hil.vehicle_sensors)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flightstack.core.errors import ConfigError
from flightstack.core.types import Pose
from sim_hil.dynamics import RigidBodyState
from sim_hil.faults import FaultConfig, SensorFaultConfig
from sim_hil.sensors import Lidar, LidarConfig, MultiRanger, MultiRangerConfig
from sim_hil.vehicle_sensors import (
    MocapConfig,
    MocapSample,
    MocapSystem,
    Odometry,
    OdometryConfig,
    RangeSampler,
    RangeSamplerConfig,
    RangeUpdate,
)
from sim_hil.world import World


def _truth(t: float, x: float = 1.0, vx: float = 0.0, z: float = 1.0) -> RigidBodyState:
    return RigidBodyState(t, x + vx * t, 2.0, z, vx, 0.0, 0.0, 0.0, 0.0, 0.5, 0, 0, 0,
                          (0.0, 0.0, 0.0, 0.0), False, False)  # fmt: skip


def _run_mocap(
    cfg: MocapConfig, seconds: float, seed: int = 1, tick_s: float = 0.002
) -> tuple[MocapSystem, list[tuple[float, MocapSample]]]:
    mocap = MocapSystem(cfg, np.random.default_rng(seed))
    out = []
    for i in range(1, round(seconds / tick_s) + 1):
        t = i * tick_s
        for s in mocap.update(t, _truth(t, vx=0.5)):
            out.append((t, s))
    return mocap, out


def test_mocap_rate_latency_and_noise_statistics() -> None:
    cfg = MocapConfig(position_noise_m=0.001, latency_s=0.02, latency_jitter_s=0.003,
                      dropout_fraction=0.0)  # fmt: skip
    mocap, out = _run_mocap(cfg, 20.0)
    assert mocap.frames == pytest.approx(2000, abs=2)
    assert len(out) == pytest.approx(2000, abs=5)
    latency = np.array([s.delivery_s - s.pose.timestamp_s for _, s in out])
    assert latency.mean() == pytest.approx(0.02, abs=0.0005)
    assert latency.std() == pytest.approx(0.003, rel=0.15)
    arrival = np.array([t for t, _ in out])
    assert np.all(arrival >= np.array([s.delivery_s for _, s in out]) - 1e-12)
    assert np.all(np.diff(arrival) >= 0.0)  # in order
    err_x = np.array([s.pose.x - (1.0 + 0.5 * s.pose.timestamp_s) for _, s in out])
    err_y = np.array([s.pose.y - 2.0 for _, s in out])
    assert err_x.mean() == pytest.approx(0.0, abs=1e-4)  # measured at the time of validity
    assert err_x.std() == pytest.approx(0.001, rel=0.1)
    assert err_y.std() == pytest.approx(0.001, rel=0.1)


def test_mocap_dropouts_have_the_configured_fraction_and_burst_length() -> None:
    cfg = MocapConfig(rate_hz=500.0, dropout_fraction=0.1, burst_mean_frames=4.0)
    mocap, out = _run_mocap(cfg, 60.0)
    assert mocap.dropped / mocap.frames == pytest.approx(0.1, abs=0.02)
    stamps = np.array([s.pose.timestamp_s for _, s in out])
    gaps = np.round(np.diff(stamps) * 500.0).astype(int) - 1
    bursts = gaps[gaps > 0]
    assert bursts.mean() == pytest.approx(4.0, rel=0.2)


def test_mocap_loss_windows_lose_every_frame() -> None:
    cfg = MocapConfig(dropout_fraction=0.0, loss_windows=((1.0, 2.0), (3.0, 3.5)))
    _, out = _run_mocap(cfg, 4.0)
    stamps = np.array([s.pose.timestamp_s for _, s in out])
    assert not np.any((stamps >= 1.0) & (stamps < 2.0))
    assert not np.any((stamps >= 3.0) & (stamps < 3.5))
    assert np.sum(stamps < 1.0) == pytest.approx(100, abs=1)


def test_mocap_is_deterministic_per_seed() -> None:
    cfg = MocapConfig(dropout_fraction=0.05)
    _, a = _run_mocap(cfg, 2.0, seed=3)
    _, b = _run_mocap(cfg, 2.0, seed=3)
    _, c = _run_mocap(cfg, 2.0, seed=4)
    assert [s.pose for _, s in a] == [s.pose for _, s in b]
    assert [s.pose for _, s in a] != [s.pose for _, s in c]


def test_mocap_config_is_validated() -> None:
    with pytest.raises(ConfigError, match="dropout_fraction"):
        MocapConfig(dropout_fraction=1.0)
    with pytest.raises(ConfigError, match="rate_hz"):
        MocapConfig(rate_hz=0.0)


def test_odometry_drifts_as_a_random_walk() -> None:
    cfg = OdometryConfig(velocity_noise_m_s=0.01, bias_walk_m_s_per_sqrt_s=0.01,
                         bias_limit_m_s=1.0)  # fmt: skip
    finals = []
    for seed in range(40):
        odo = Odometry(cfg, np.random.default_rng(seed), Pose(1.0, 2.0))
        for i in range(1, 1001):  # 10 s at 100 Hz, true vehicle at rest
            sample = odo.update(0.01, _truth(i * 0.01))
        finals.append(sample.position[0] - 1.0)
    drift = np.array(finals)
    # Integral of a random walk: std = q * T^1.5 / sqrt(3) = 0.01 * 31.6 / 1.73 = 0.18 m.
    assert drift.std() == pytest.approx(0.01 * 10.0**1.5 / math.sqrt(3.0), rel=0.35)
    assert abs(drift.mean()) < 0.15


def test_odometry_velocity_follows_the_truth() -> None:
    odo = Odometry(
        OdometryConfig(bias_walk_m_s_per_sqrt_s=0.0), np.random.default_rng(0), Pose(0, 0)
    )
    v = [odo.update(0.01, _truth(0.0, vx=0.7)).velocity[0] for _ in range(500)]
    assert np.mean(v) == pytest.approx(0.7, abs=0.002)
    assert np.std(v) == pytest.approx(0.01, rel=0.15)


def _sampler(faults: SensorFaultConfig | None = None, lidar: bool = False) -> RangeSampler:
    world = World(20.0, np.array([[2.0, 0.0]]), 0.25, Pose(0, 0, 1.0), "default", "low")
    return RangeSampler(
        world,
        RangeSamplerConfig(multiranger_rate_hz=20.0, lidar=lidar, lidar_rate_hz=10.0),
        np.random.default_rng(2),
        MultiRanger(MultiRangerConfig()),
        Lidar(LidarConfig()) if lidar else None,
        faults or SensorFaultConfig(),
    )


def _sample(sampler: RangeSampler, seconds: float) -> list[RangeUpdate]:
    out = []
    for i in range(1, round(seconds / 0.002) + 1):
        t = i * 0.002
        if t >= sampler.next_due_s - 1e-9:
            u = sampler.update(t, Pose(0.0, 0.0, 1.0))
            if u is not None:
                out.append(u)
    return out


def test_multiranger_is_sampled_at_its_rate_and_reports_out_of_range_as_none() -> None:
    updates = [u for u in _sample(_sampler(), 5.0) if u.ranges is not None]
    assert len(updates) == pytest.approx(100, abs=1)
    times = np.array([u.time_s for u in updates])
    assert np.diff(times) == pytest.approx(0.05, abs=0.0021)
    r = updates[-1].ranges
    assert r is not None
    assert r.front_m == pytest.approx(1.75, abs=0.05)  # pole surface 1.75 m ahead
    assert r.back_m is None
    assert r.left_m is None
    assert r.up_m is None
    assert updates[-1].zrange_m == pytest.approx(1.0, abs=0.05)


def test_multiranger_dropouts_spikes_and_dead_windows() -> None:
    faults = SensorFaultConfig(dropout_pct=20.0, spike_pct=10.0, dead_windows=((1.0, 2.0),))
    sampler = _sampler(faults)
    updates = [u for u in _sample(sampler, 20.0) if u.ranges is not None]
    assert not any(1.0 <= u.time_s < 2.0 for u in updates)
    front = [u.ranges.front_m for u in updates if u.ranges is not None]
    none_frac = sum(v is None for v in front) / len(front)
    assert none_frac == pytest.approx(0.2, abs=0.05)
    spikes = [v for v in front if v is not None and abs(v - 1.75) > 0.1]
    assert len(spikes) / len(front) == pytest.approx(0.8 * 0.1, abs=0.04)
    assert sampler.dropped_beams > 0
    assert sampler.spikes > 0


def test_a_dead_beam_never_reads_and_the_others_are_untouched() -> None:
    faults = SensorFaultConfig(spike_pct=50.0, dead_beams=("front",))
    updates = [u.ranges for u in _sample(_sampler(faults), 5.0) if u.ranges is not None]
    assert updates
    assert all(r.front_m is None for r in updates)  # not even a spike revives it
    assert any(r.back_m is not None for r in updates)  # spikes still reach the others


def test_dead_beams_must_name_beams() -> None:
    with pytest.raises(ConfigError, match="dead_beams"):
        SensorFaultConfig(dead_beams=("sideways",))
    cfg = FaultConfig.from_toml('[multiranger]\ndead_beams = ["front", "up"]\n')
    assert cfg.multiranger.dead_beams == ("front", "up")


def test_lidar_scans_at_its_rate() -> None:
    scans = [u.scan for u in _sample(_sampler(lidar=True), 3.0) if u.scan is not None]
    assert len(scans) == pytest.approx(30, abs=1)
    scan = scans[-1]
    assert scan.size == 720
    assert scan.hit.any()
    assert scan.ranges_m[scan.hit].min() == pytest.approx(1.75, abs=0.05)
