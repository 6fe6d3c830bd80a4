"""Emulator-side sampling of the vehicle's sensors on the vehicle clock.

* ``MocapSystem``: a motion-capture system (OptiTrack-like) at ``rate_hz`` (100 Hz): every
  frame measures the true pose with Gaussian noise, is delivered ``latency_s`` (plus jitter)
  later, in order, and may be lost: random bursty dropouts (a two-state Markov chain with the
  configured long-run loss fraction and mean burst length) and whole loss windows (occlusion,
  fault injection).
* ``Odometry``: onboard velocity/position odometry whose velocity carries white noise plus a
  random-walk bias, so its integrated position drifts (what a flow deck or VIO gives).
* ``RangeSampler``: the Multi-ranger deck (``sim_hil.sensors.MultiRanger``), the flow deck's
  down ranger and the optional 360° lidar, each sampled at its own rate, with the injected
  sensor faults (per-beam dropouts read as out of range, spikes, dead windows).

All randomness comes from the generator given to each object.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Final

import numpy as np

from flightstack.core.errors import ConfigError
from flightstack.core.frames import wrap_angle
from flightstack.core.types import Pose, RangeScan
from sim_hil.dynamics import RigidBodyState
from sim_hil.fault_specs import BEAM_NAMES, SensorFaultConfig, Window, in_any_window
from sim_hil.sensors import Lidar, MultiRanger, MultiRangerReading, zrange
from sim_hil.world import World

_MAX_QUEUE: Final[int] = 1000


@dataclass(frozen=True)
class MocapConfig:
    """A motion-capture system.

    Attributes:
        rate_hz: Frame rate, Hz.
        position_noise_m: Standard deviation of the position noise per axis, m.
        yaw_noise_rad: Standard deviation of the yaw noise, rad.
        latency_s: Mean delivery latency, s.
        latency_jitter_s: Standard deviation of the latency (clipped at zero extra), s.
        dropout_fraction: Long-run fraction of frames lost at random, 0..1.
        burst_mean_frames: Mean length of a random dropout burst, frames (>= 1).
        loss_windows: Vehicle-time windows in which every frame is lost.
    """

    rate_hz: float = 100.0
    position_noise_m: float = 0.0005
    yaw_noise_rad: float = 0.002
    latency_s: float = 0.010
    latency_jitter_s: float = 0.002
    dropout_fraction: float = 0.005
    burst_mean_frames: float = 3.0
    loss_windows: tuple[Window, ...] = ()

    def __post_init__(self) -> None:
        """Validate."""
        if not 1.0 <= self.rate_hz <= 1000.0:
            raise ConfigError(f"mocap rate_hz must be in [1, 1000], got {self.rate_hz}")
        for key in ("position_noise_m", "yaw_noise_rad", "latency_s", "latency_jitter_s"):
            if not (math.isfinite(getattr(self, key)) and getattr(self, key) >= 0.0):
                raise ConfigError(f"mocap {key} must be finite and >= 0")
        if not 0.0 <= self.dropout_fraction < 1.0:
            raise ConfigError(
                f"mocap dropout_fraction must be in [0, 1), got {self.dropout_fraction}"
            )
        if not self.burst_mean_frames >= 1.0:
            raise ConfigError("mocap burst_mean_frames must be >= 1")


@dataclass(frozen=True, slots=True)
class MocapSample:
    """One delivered mocap frame.

    Attributes:
        pose: Measured pose (ENU); ``timestamp_s`` is the time of validity.
        delivery_s: Vehicle time at which the frame arrives, s.
    """

    pose: Pose
    delivery_s: float


class MocapSystem:
    """Timestamped, noisy, delayed mocap frames with dropouts."""

    def __init__(self, config: MocapConfig, rng: np.random.Generator) -> None:
        self.config = config
        self._rng = rng
        self._period_s = 1.0 / config.rate_hz
        self._next_frame_s = 0.0
        self._in_burst = False
        f, b = config.dropout_fraction, config.burst_mean_frames
        self._p_start = f / (b * (1.0 - f)) if f > 0.0 else 0.0
        self._p_stay = 1.0 - 1.0 / b
        self._queue: list[MocapSample] = []
        self._last_delivery_s = 0.0
        self.frames = 0
        self.dropped = 0
        self.delivered = 0

    @property
    def next_event_s(self) -> float:
        """Vehicle time of the next frame capture or delivery, s (call ``update`` then)."""
        if self._queue:
            return min(self._next_frame_s, self._queue[0].delivery_s)
        return self._next_frame_s

    def update(self, now_s: float, truth: RigidBodyState) -> list[MocapSample]:
        """Capture a frame if one is due, and return the frames arriving by ``now_s``.

        Args:
            now_s: Vehicle time, s (call at least at the frame rate).
            truth: The true state at ``now_s``.

        Returns:
            Delivered frames, oldest first.
        """
        if now_s >= self._next_frame_s - 1e-9:
            self._next_frame_s += self._period_s * max(
                1.0, math.floor((now_s - self._next_frame_s) / self._period_s + 1e-9) + 1.0
            )
            self._capture(now_s, truth)
        if not self._queue or self._queue[0].delivery_s > now_s:
            return []
        out = [s for s in self._queue if s.delivery_s <= now_s]
        self._queue = self._queue[len(out) :]
        self.delivered += len(out)
        return out

    def _capture(self, now_s: float, truth: RigidBodyState) -> None:
        cfg, rng = self.config, self._rng
        self.frames += 1
        u = float(rng.random())
        self._in_burst = u < (self._p_stay if self._in_burst else self._p_start)
        if self._in_burst or in_any_window(cfg.loss_windows, now_s):
            self.dropped += 1
            return
        n = rng.standard_normal(5).tolist()  # Python floats downstream, not numpy scalars
        sp = cfg.position_noise_m
        pose = Pose(
            truth.x + sp * n[0],
            truth.y + sp * n[1],
            truth.z + sp * n[2],
            wrap_angle(truth.yaw + cfg.yaw_noise_rad * n[3]),
            truth.roll,
            truth.pitch,
            now_s,
        )
        latency = cfg.latency_s + max(cfg.latency_jitter_s * n[4], -cfg.latency_s)
        delivery = max(now_s + latency, self._last_delivery_s)
        self._last_delivery_s = delivery
        if len(self._queue) < _MAX_QUEUE:
            self._queue.append(MocapSample(pose, delivery))


@dataclass(frozen=True)
class OdometryConfig:
    """Onboard odometry.

    Attributes:
        velocity_noise_m_s: White noise on each velocity axis, m/s.
        bias_walk_m_s_per_sqrt_s: Random-walk intensity of the velocity bias, m/s/sqrt(s).
        bias_limit_m_s: Clamp on each bias component, m/s.
        yaw_drift_rad_per_sqrt_s: Random-walk intensity of the heading error, rad/sqrt(s).
    """

    velocity_noise_m_s: float = 0.01
    bias_walk_m_s_per_sqrt_s: float = 0.004
    bias_limit_m_s: float = 0.05
    yaw_drift_rad_per_sqrt_s: float = 0.001

    def __post_init__(self) -> None:
        """All intensities finite and >= 0."""
        for key, value in self.__dict__.items():
            if not (math.isfinite(value) and value >= 0.0):
                raise ConfigError(f"odometry {key} must be finite and >= 0")


@dataclass(frozen=True, slots=True)
class OdometrySample:
    """Onboard odometry output.

    Attributes:
        velocity: Measured ENU velocity (vx, vy, vz), m/s.
        position: Integrated position (x, y, z), m; drifts.
        yaw_rad: Heading with drift, rad.
    """

    velocity: tuple[float, float, float]
    position: tuple[float, float, float]
    yaw_rad: float


class Odometry:
    """Velocity odometry with a random-walk bias; its integral drifts."""

    def __init__(self, config: OdometryConfig, rng: np.random.Generator, start: Pose) -> None:
        self.config = config
        self._rng = rng
        self._bias = [0.0, 0.0, 0.0]
        self._pos = [start.x, start.y, 0.0]
        self._yaw_err = 0.0
        self._last = OdometrySample((0.0, 0.0, 0.0), (start.x, start.y, 0.0), start.yaw)

    @property
    def latest(self) -> OdometrySample:
        """The most recent sample."""
        return self._last

    def update(self, dt_s: float, truth: RigidBodyState) -> OdometrySample:
        """Advance ``dt_s`` seconds with the true state and return the new sample."""
        cfg = self.config
        n = self._rng.standard_normal(7).tolist()
        walk = cfg.bias_walk_m_s_per_sqrt_s * math.sqrt(max(dt_s, 0.0))
        lim = cfg.bias_limit_m_s
        true_v = (truth.vx, truth.vy, truth.vz)
        vel = [0.0, 0.0, 0.0]
        for i in range(3):
            self._bias[i] = min(max(self._bias[i] + walk * n[i], -lim), lim)
            vel[i] = true_v[i] + self._bias[i] + cfg.velocity_noise_m_s * n[3 + i]
            self._pos[i] += vel[i] * dt_s
        self._yaw_err += cfg.yaw_drift_rad_per_sqrt_s * math.sqrt(max(dt_s, 0.0)) * n[6]
        self._last = OdometrySample(
            (vel[0], vel[1], vel[2]),
            (self._pos[0], self._pos[1], self._pos[2]),
            wrap_angle(truth.yaw + self._yaw_err),
        )
        return self._last


@dataclass(frozen=True)
class RangeSamplerConfig:
    """Which range sensors are fitted and how fast they are sampled.

    Attributes:
        multiranger: The Multi-ranger deck is fitted.
        multiranger_rate_hz: Its sample rate, Hz (the deck runs 10-20 Hz).
        zranger: The flow deck's down ranger is fitted.
        lidar: The optional 360° lidar is fitted.
        lidar_rate_hz: Its scan rate, Hz.
    """

    multiranger: bool = True
    multiranger_rate_hz: float = 20.0
    zranger: bool = True
    lidar: bool = False
    lidar_rate_hz: float = 10.0

    def __post_init__(self) -> None:
        """Rates in range."""
        if not 1.0 <= self.multiranger_rate_hz <= 100.0:
            raise ConfigError("multiranger_rate_hz must be in [1, 100]")
        if not 0.5 <= self.lidar_rate_hz <= 50.0:
            raise ConfigError("lidar_rate_hz must be in [0.5, 50]")


@dataclass(frozen=True, slots=True)
class RangeUpdate:
    """Readings taken at one instant (None = no new reading of that sensor).

    Attributes:
        time_s: Vehicle time of the readings, s.
        ranges: New Multi-ranger reading.
        zrange_m: New down range, m (None when out of range or not sampled).
        zrange_sampled: True when ``zrange_m`` is a new sample.
        scan: New lidar scan.
    """

    time_s: float
    ranges: MultiRangerReading | None = None
    zrange_m: float | None = None
    zrange_sampled: bool = False
    scan: RangeScan | None = None


@dataclass
class _Schedule:
    period_s: float
    next_s: float = 0.0

    def due(self, now_s: float) -> bool:
        if now_s < self.next_s - 1e-9:
            return False
        self.next_s = max(self.next_s + self.period_s, now_s)
        return True


@dataclass
class RangeSampler:
    """Samples the range sensors on the vehicle clock and applies sensor faults."""

    world: World
    config: RangeSamplerConfig
    rng: np.random.Generator
    multiranger: MultiRanger | None = None
    lidar: Lidar | None = None
    faults: SensorFaultConfig = field(default_factory=SensorFaultConfig)
    lidar_faults: SensorFaultConfig = field(default_factory=SensorFaultConfig)
    samples: int = 0
    dropped_beams: int = 0
    spikes: int = 0

    def __post_init__(self) -> None:
        self._mr = _Schedule(1.0 / self.config.multiranger_rate_hz)
        self._lidar = _Schedule(1.0 / self.config.lidar_rate_hz)

    @property
    def next_due_s(self) -> float:
        """Vehicle time of the next sample of any fitted sensor, s."""
        cfg = self.config
        mr = self._mr.next_s if (cfg.multiranger or cfg.zranger) else math.inf
        return min(mr, self._lidar.next_s) if cfg.lidar else mr

    def update(self, now_s: float, pose: Pose) -> RangeUpdate | None:
        """Take the readings that are due at ``now_s`` from the true ``pose``."""
        cfg = self.config
        reading: MultiRangerReading | None = None
        z: float | None = None
        z_new = False
        scan: RangeScan | None = None
        if (cfg.multiranger or cfg.zranger) and self._mr.due(now_s):
            dead = in_any_window(self.faults.dead_windows, now_s)
            if cfg.multiranger and self.multiranger is not None and not dead:
                reading = self._faulty(self.multiranger.read(self.world, pose, self.rng))
                self.samples += 1
            if cfg.zranger and not dead:
                cfg_mr = self.multiranger.config if self.multiranger is not None else None
                z, z_new = zrange(pose, self.rng, cfg_mr), True
        lidar_due = cfg.lidar and self.lidar is not None and self._lidar.due(now_s)
        dead = in_any_window(self.lidar_faults.dead_windows, now_s)
        if lidar_due and self.lidar is not None and not dead:
            scan = self._faulty_scan(self.lidar.scan(self.world, pose, self.rng, now_s))
        if reading is None and not z_new and scan is None:
            return None
        return RangeUpdate(now_s, reading, z, z_new, scan)

    def _faulty(self, r: MultiRangerReading) -> MultiRangerReading:
        f = self.faults
        if f.dropout_pct <= 0.0 and f.spike_pct <= 0.0 and not f.dead_beams:
            return r
        values = [r.front_m, r.back_m, r.left_m, r.right_m, r.up_m]
        for i, name in enumerate(BEAM_NAMES):
            if name in f.dead_beams:
                values[i] = None  # a dead sensor: no reading, as a dropout
        u = self.rng.random((len(values), 2))
        max_m = self.multiranger.config.max_range_m if self.multiranger is not None else 4.0
        for i in range(len(values)):
            if BEAM_NAMES[i] in f.dead_beams:
                continue
            if u[i, 0] * 100.0 < f.dropout_pct:
                values[i] = None
                self.dropped_beams += 1
            elif u[i, 1] * 100.0 < f.spike_pct:
                values[i] = round(float(self.rng.uniform(0.02, max_m * 0.999)), 3)
                self.spikes += 1
        return MultiRangerReading(*values)

    def _faulty_scan(self, scan: RangeScan) -> RangeScan:
        f = self.lidar_faults
        if f.dropout_pct <= 0.0 and f.spike_pct <= 0.0:
            return scan
        n = scan.size
        raw = np.where(scan.hit, scan.ranges_m, np.inf)
        u = self.rng.random((n, 2))
        spike = u[:, 1] * 100.0 < f.spike_pct
        raw = np.where(spike, self.rng.uniform(scan.min_range_m, scan.max_range_m, n), raw)
        raw = np.where(u[:, 0] * 100.0 < f.dropout_pct, np.nan, raw)
        return RangeScan.from_readings(
            scan.angles_rad, raw, scan.max_range_m, scan.min_range_m, scan.timestamp_s
        )
