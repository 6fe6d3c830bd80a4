"""PoseFilter: convergence on noisy constant-velocity data, outlier gating, latency, staleness."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flightstack.core.errors import ConfigError, InvalidInput
from flightstack.core.types import Pose, Twist
from flightstack.estimation import PoseFilter, PoseFilterConfig, PoseSource

RATE_HZ = 100.0


def _truth(t: float) -> tuple[float, float, float, float]:
    # Constant velocity along x and y, constant height, slowly turning yaw.
    return (0.5 * t - 1.0, -0.3 * t + 0.5, 1.0, 0.2 * t)


def _noisy(rng: np.random.Generator, t: float, sigma: float) -> Pose:
    x, y, z, yaw = _truth(t)
    n = rng.normal(0.0, sigma, 4)
    return Pose(x + n[0], y + n[1], z + n[2], yaw + n[3] * 0.5, timestamp_s=t)


def _err(pose: Pose, t: float) -> float:
    x, y, _, _ = _truth(t)
    return math.hypot(pose.x - x, pose.y - y)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_filter_halves_rms_error_of_raw_mocap(seed: int) -> None:
    # Arrange: default configuration, mocap noise as configured (0.01 m).
    rng = np.random.default_rng(seed)
    f = PoseFilter()
    sigma = f.config.mocap_pos_sigma_m
    raw_err, filt_err = [], []
    # Act
    for k in range(1000):
        t = k / RATE_HZ
        fix = _noisy(rng, t, sigma)
        f.update_pose(fix, PoseSource.MOCAP)
        est = f.estimate(t)
        assert est is not None
        if k > 100:  # after convergence
            raw_err.append(_err(fix, t))
            filt_err.append(_err(est.pose, t))
    # Assert
    raw_rms = math.sqrt(np.mean(np.square(raw_err)))
    filt_rms = math.sqrt(np.mean(np.square(filt_err)))
    print(f"raw RMS {raw_rms:.4f} m, filtered RMS {filt_rms:.4f} m")
    assert filt_rms * 2.0 <= raw_rms, (raw_rms, filt_rms)
    est = f.estimate(10.0)
    assert est is not None
    assert est.twist.vx == pytest.approx(0.5, abs=0.15)
    assert est.twist.vy == pytest.approx(-0.3, abs=0.15)


def test_filter_rejects_a_one_metre_outlier() -> None:
    rng = np.random.default_rng(2)
    f = PoseFilter()
    for k in range(300):
        t = k / RATE_HZ
        f.update_pose(_noisy(rng, t, 0.01))
    t = 300 / RATE_HZ
    x, y, z, yaw = _truth(t)
    before = f.stats().rejected
    # Act
    accepted = f.update_pose(Pose(x + 1.0, y, z, yaw, timestamp_s=t))
    # Assert
    assert not accepted
    assert f.stats().rejected == before + 1
    assert f.stats().accepted >= 295  # the gate lets genuine noise through
    est = f.estimate(t)
    assert est is not None
    assert _err(est.pose, t) < 0.05
    # and the next good fix is accepted again
    assert f.update_pose(_noisy(rng, t + 0.01, 0.01))


def test_persistent_jump_reinitialises_instead_of_locking_out() -> None:
    rng = np.random.default_rng(3)
    f = PoseFilter(PoseFilterConfig(reinit_after_s=0.2))
    for k in range(100):
        f.update_pose(_noisy(rng, k / RATE_HZ, 0.01))
    for k in range(100, 140):
        x, y, z, yaw = _truth(k / RATE_HZ)
        f.update_pose(Pose(x + 2.0, y, z, yaw, timestamp_s=k / RATE_HZ))
    est = f.estimate(1.4)
    assert est is not None
    assert f.stats().reinits == 1
    assert est.pose.x == pytest.approx(_truth(1.39)[0] + 2.0, abs=0.05)


def test_late_fix_is_fused_at_its_own_time() -> None:
    # Arrange: velocity-only knowledge would drift; a late, exact fix corrects the past.
    f = PoseFilter()
    f.update_pose(Pose(0.0, 0.0, 1.0, 0.0, timestamp_s=0.0))
    for k in range(1, 50):
        f.update_velocity(Twist(1.0, 0.0, 0.0, 0.0, timestamp_s=k * 0.01))
    # Act: a fix valid at t=0.30 s arrives after the t=0.49 s odometry.
    accepted = f.update_pose(Pose(0.30, 0.0, 1.0, 0.0, timestamp_s=0.30))
    # Assert
    assert accepted
    assert f.stats().rewinds == 1
    est = f.estimate(0.49)
    assert est is not None
    assert est.pose.x == pytest.approx(0.49, abs=0.03)
    past = f.pose_at(0.30)
    assert past is not None
    assert past.x == pytest.approx(0.30, abs=0.02)


def test_fix_older_than_history_is_dropped() -> None:
    f = PoseFilter(PoseFilterConfig(history_s=0.2))
    for k in range(100):
        f.update_pose(Pose(0.0, 0.0, 1.0, timestamp_s=k * 0.01))
    assert not f.update_pose(Pose(0.0, 0.0, 1.0, timestamp_s=0.5))
    assert f.stats().dropped_late == 1


def test_staleness() -> None:
    f = PoseFilter(PoseFilterConfig(stale_after_s=0.5))
    assert f.is_stale(0.0)
    f.update_pose(Pose(0.0, 0.0, 1.0, timestamp_s=1.0))
    assert not f.is_stale(1.4)
    assert f.is_stale(1.6)


def test_a_fast_turn_costs_no_position_fix() -> None:
    f = PoseFilter()
    for k in range(100):
        f.update_pose(Pose(0.0, 0.0, 1.0, 0.0, timestamp_s=k * 0.01))
    # the heading jumps by 1 rad (a turn the model did not expect); the position is fine
    assert f.update_pose(Pose(0.0, 0.0, 1.0, 1.0, timestamp_s=1.0))
    assert f.stats().yaw_rejected == 1
    for k in range(1, 40):
        f.update_pose(Pose(0.0, 0.0, 1.0, 1.0, timestamp_s=1.0 + k * 0.01))
    est = f.estimate(1.4)
    assert est is not None
    assert est.pose.yaw == pytest.approx(1.0, abs=0.05)  # re-initialised on the new heading


def test_velocity_before_first_fix_is_ignored_and_bad_input_raises() -> None:
    f = PoseFilter()
    assert not f.update_velocity(Twist(1.0, 0.0, timestamp_s=0.0))
    assert f.estimate(0.0) is None
    assert f.pose_at(0.0) is None
    with pytest.raises(InvalidInput):
        f.update_pose(Pose(0.0, 0.0, timestamp_s=math.nan))


def test_config_validation() -> None:
    with pytest.raises(ConfigError):
        PoseFilterConfig(gate_chi2=0.0)
    with pytest.raises(ConfigError):
        PoseFilterConfig(mocap_pos_sigma_m=math.inf)


@settings(max_examples=25, deadline=None)
@given(yaw0=st.floats(-3.1, 3.1), rate=st.floats(-1.5, 1.5))
def test_yaw_wraps_without_jumps(yaw0: float, rate: float) -> None:
    # Property: a yaw sequence crossing +-pi is tracked without a 2 pi jump.
    f = PoseFilter(PoseFilterConfig(mocap_yaw_sigma_rad=0.01))
    for k in range(200):
        t = k / RATE_HZ
        yaw = math.atan2(math.sin(yaw0 + rate * t), math.cos(yaw0 + rate * t))
        assert f.update_pose(Pose(0.0, 0.0, 1.0, yaw, timestamp_s=t))
    est = f.estimate(1.99)
    assert est is not None
    true_yaw = yaw0 + rate * 1.99
    assert abs(math.remainder(est.pose.yaw - true_yaw, 2 * math.pi)) < 0.05
    assert est.twist.yaw_rate == pytest.approx(rate, abs=0.1)
