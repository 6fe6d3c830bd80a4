"""``PoseFilter``: a Kalman filter fusing mocap with the vehicle's odometry / onboard estimate.

The only module of the project that imports ``filterpy`` (DESIGN.md). State (ENU world frame,
SI units), a constant-velocity model per axis driven by white acceleration noise::

    x = [x, y, z, yaw, vx, vy, vz, yaw_rate]

Measurements carry their own time of validity:

* ``update_pose(pose, source)``: a position + yaw fix. ``source`` picks its noise: ``mocap``
  (about 100 Hz, millimetre noise) or ``vehicle`` (the vehicle's own estimate, a noisier and
  possibly lagging fix used when no mocap reaches the flight computer, e.g. in SITL);
* ``update_velocity(twist)``: the vehicle's odometry (linear velocity; the yaw rate is left
  to the heading fixes, since bridges that do not report it leave it at 0).

Latency compensation: a measurement older than the filter's present (a late mocap packet,
a vehicle estimate overtaken by a fresher mocap fix) rewinds the filter to the snapshot
just before its time of validity and re-applies every later measurement in time order
("retrodiction by re-filtering"), within a bounded ``history_s`` window. ``estimate(now_s)``
predicts the posterior forward to ``now_s`` without changing it, so consumers get the pose
*now*, not the pose when the last packet was taken.

Gating: each position fix is tested against the prediction with the squared Mahalanobis
distance ``y' S^-1 y`` (3 degrees of freedom) and rejected above ``gate_chi2``; its heading is
gated and fused on its own (``yaw_gate_chi2``), so a fast turn never costs a position. Fixes that
keep being rejected for ``reinit_after_s`` re-initialise the filter (the tracking really
jumped, e.g. a mocap re-calibration), because a gate must not lock the filter out forever.

Tracking is *stale* when no position fix has been accepted for ``stale_after_s``; the mission
turns that into HOLD and, after a timeout, LAND.

References: Bar-Shalom, Li, Kirubarajan, "Estimation with Applications to Tracking and
Navigation" (2001), ch. 6 (white-noise acceleration model) and 5.4 (gating).
"""

from __future__ import annotations

import bisect
import enum
import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from filterpy.kalman import KalmanFilter

from flightstack.core.errors import ConfigError, InvalidInput
from flightstack.core.frames import wrap_angle
from flightstack.core.types import Pose, Twist

FloatArray = npt.NDArray[np.float64]

_DIM_X = 8
_H_POS = np.hstack([np.eye(3), np.zeros((3, 5))])
_H_YAW = np.zeros((1, _DIM_X))
_H_YAW[0, 3] = 1.0
_H_VEL = np.hstack([np.zeros((3, 4)), np.eye(3), np.zeros((3, 1))])


class PoseSource(enum.Enum):
    """Where a position fix comes from (sets its measurement noise)."""

    MOCAP = "mocap"
    VEHICLE = "vehicle"


@dataclass(frozen=True, slots=True)
class PoseFilterConfig:
    """Noise model, gating and staleness of the pose filter.

    Attributes:
        accel_noise_m_s2: Std of the white acceleration driving x, y, z, m/s^2.
        yaw_accel_noise_rad_s2: Std of the white yaw acceleration, rad/s^2.
        mocap_pos_sigma_m: Mocap position noise std, m.
        mocap_yaw_sigma_rad: Mocap yaw noise std, rad.
        vehicle_pos_sigma_m: Vehicle-estimate position noise std, m.
        vehicle_yaw_sigma_rad: Vehicle-estimate yaw noise std, rad.
        velocity_sigma_m_s: Odometry velocity noise std, m/s.
        gate_chi2: Squared-Mahalanobis gate of a position fix (3 dof; 16.27 = 99.9 %).
        yaw_gate_chi2: Squared-Mahalanobis gate of its heading (1 dof; 10.83 = 99.9 %).
        reinit_after_s: Consecutive rejections for this long re-initialise the filter, s
            (below ``stale_after_s``).
        stale_after_s: Tracking is stale when no fix was accepted for this long, s.
        history_s: How far back a late measurement can still be fused, s.
        initial_pos_sigma_m: Position std right after initialisation, m.
        initial_vel_sigma_m_s: Velocity std right after initialisation, m/s.
    """

    accel_noise_m_s2: float = 0.5
    yaw_accel_noise_rad_s2: float = 2.0
    mocap_pos_sigma_m: float = 0.01
    mocap_yaw_sigma_rad: float = 0.02
    vehicle_pos_sigma_m: float = 0.03
    vehicle_yaw_sigma_rad: float = 0.03
    velocity_sigma_m_s: float = 0.1
    gate_chi2: float = 16.27
    yaw_gate_chi2: float = 10.83
    reinit_after_s: float = 0.3
    stale_after_s: float = 0.5
    history_s: float = 0.5
    initial_pos_sigma_m: float = 0.1
    initial_vel_sigma_m_s: float = 0.5

    def __post_init__(self) -> None:
        """Every field must be finite and > 0."""
        for name in self.__dataclass_fields__:
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0.0):
                raise ConfigError(f"PoseFilterConfig.{name} must be finite and > 0, got {value!r}")
        if self.reinit_after_s >= self.stale_after_s:
            # A jump must re-initialise the filter before it looks like lost tracking.
            raise ConfigError("PoseFilterConfig.reinit_after_s must be below stale_after_s")


@dataclass(frozen=True, slots=True)
class FilteredPose:
    """The filter's estimate at one time.

    Attributes:
        pose: Position and yaw (wrapped), ENU world frame.
        twist: Velocity and yaw rate, ENU world frame.
        pos_sigma_m: Largest horizontal position std, m.
    """

    pose: Pose
    twist: Twist
    pos_sigma_m: float


@dataclass(frozen=True, slots=True)
class FilterStats:
    """Counters for the flight log.

    Attributes:
        accepted: Position fixes fused.
        rejected: Position fixes rejected by the gate.
        velocity_updates: Odometry updates fused.
        rewinds: Late measurements that made the filter re-filter its history.
        dropped_late: Measurements older than the history window (ignored).
        reinits: Re-initialisations after persistent rejections.
        yaw_rejected: Headings rejected by the yaw gate (their positions may be fused).
    """

    accepted: int = 0
    rejected: int = 0
    velocity_updates: int = 0
    rewinds: int = 0
    dropped_late: int = 0
    reinits: int = 0
    yaw_rejected: int = 0


@dataclass(frozen=True, slots=True)
class _Measurement:
    t_s: float
    z: FloatArray  # (4, 1), yaw as measured (wrapped)
    is_pose: bool
    source: PoseSource


@dataclass(frozen=True, slots=True)
class _Snapshot:
    t_s: float
    x: FloatArray
    P: FloatArray


def _transition(dt: float) -> FloatArray:
    F = np.eye(_DIM_X)
    F[0:4, 4:8] = np.eye(4) * dt
    return F


def _process_noise(dt: float, sigma_acc: float, sigma_yaw_acc: float) -> FloatArray:
    """Discrete white-noise-acceleration Q for the [p; v] blocks (Bar-Shalom 6.2.2)."""
    q = np.array([sigma_acc**2] * 3 + [sigma_yaw_acc**2])
    Q = np.zeros((_DIM_X, _DIM_X))
    Q[0:4, 0:4] = np.diag(q * dt**3 / 3.0)
    Q[0:4, 4:8] = np.diag(q * dt**2 / 2.0)
    Q[4:8, 0:4] = np.diag(q * dt**2 / 2.0)
    Q[4:8, 4:8] = np.diag(q * dt)
    return Q


class PoseFilter:
    """Kalman filter over [position, yaw, velocity, yaw rate] (see the module docstring).

    Args:
        config: Noise model, gate and staleness; defaults when None.
    """

    def __init__(self, config: PoseFilterConfig | None = None) -> None:
        self.config = config if config is not None else PoseFilterConfig()
        self._kf = KalmanFilter(dim_x=_DIM_X, dim_z=4)
        self._t_s: float | None = None
        self._snapshots: list[_Snapshot] = []
        self._measurements: list[_Measurement] = []
        self._last_accept_s: float | None = None
        self._first_reject_s: float | None = None
        self._first_yaw_reject_s: float | None = None
        self._counts = {k: 0 for k in FilterStats.__dataclass_fields__}
        cfg = self.config
        self._r_pose = {
            PoseSource.MOCAP: np.diag(
                [cfg.mocap_pos_sigma_m**2] * 3 + [cfg.mocap_yaw_sigma_rad**2]
            ),
            PoseSource.VEHICLE: np.diag(
                [cfg.vehicle_pos_sigma_m**2] * 3 + [cfg.vehicle_yaw_sigma_rad**2]
            ),
        }
        self._r_vel = np.diag([cfg.velocity_sigma_m_s**2] * 3)

    @property
    def is_initialised(self) -> bool:
        """True once a first position fix has been fused."""
        return self._t_s is not None

    @property
    def time_s(self) -> float | None:
        """Time of validity of the posterior, s (None before the first fix)."""
        return self._t_s

    @property
    def last_fix_s(self) -> float | None:
        """Time of the last accepted position fix, s."""
        return self._last_accept_s

    def stats(self) -> FilterStats:
        """Counters since construction."""
        return FilterStats(**self._counts)

    def is_stale(self, now_s: float) -> bool:
        """True when no position fix was accepted within ``stale_after_s`` of ``now_s``."""
        last = self._last_accept_s
        return last is None or now_s - last > self.config.stale_after_s

    def update_pose(self, pose: Pose, source: PoseSource = PoseSource.MOCAP) -> bool:
        """Fuse a position + yaw fix taken at ``pose.timestamp_s``.

        Args:
            pose: The fix, ENU world frame; its timestamp is its time of validity.
            source: Mocap or the vehicle's own estimate (sets the noise).

        Returns:
            True when the fix was fused, False when it was gated out or too late.
        """
        z = np.array([[pose.x], [pose.y], [pose.z], [pose.yaw]])
        return self._add(_Measurement(pose.timestamp_s, z, True, source))

    def update_velocity(self, twist: Twist) -> bool:
        """Fuse an odometry velocity (ENU; the yaw rate is not used) taken at ``twist.timestamp_s``.

        Returns:
            True when fused; False before initialisation or when too late.
        """
        z = np.array([[twist.vx], [twist.vy], [twist.vz], [twist.yaw_rate]])
        return self._add(_Measurement(twist.timestamp_s, z, False, PoseSource.VEHICLE))

    def _add(self, m: _Measurement) -> bool:
        if not np.all(np.isfinite(m.z)) or not math.isfinite(m.t_s):
            raise InvalidInput(f"pose filter measurement is not finite: {m.z.ravel()}")
        if self._t_s is None:
            if not m.is_pose:
                return False
            self._initialise(m)
            return True
        if m.t_s < self._t_s - self.config.history_s:
            self._counts["dropped_late"] += 1
            return False
        if m.t_s >= self._t_s:
            accepted = self._apply(m)
            self._remember(m)
            self._trim()
            return accepted
        return self._rewind_and_apply(m)

    def _initialise(self, m: _Measurement) -> None:
        cfg = self.config
        x = np.zeros((_DIM_X, 1))
        x[0:4] = m.z
        self._kf.x = x
        self._kf.P = np.diag(
            [cfg.initial_pos_sigma_m**2] * 3
            + [cfg.mocap_yaw_sigma_rad**2 * 100.0]
            + [cfg.initial_vel_sigma_m_s**2] * 4
        )
        self._t_s = m.t_s
        self._last_accept_s = m.t_s
        self._first_reject_s = None
        self._snapshots = [_Snapshot(m.t_s, x.copy(), self._kf.P.copy())]
        self._measurements = [m]
        self._counts["accepted"] += 1

    def _predict_to(self, t_s: float) -> None:
        assert self._t_s is not None  # internal invariant: only called once initialised
        dt = t_s - self._t_s
        if dt > 0.0:
            cfg = self.config
            Q = _process_noise(dt, cfg.accel_noise_m_s2, cfg.yaw_accel_noise_rad_s2)
            self._kf.predict(F=_transition(dt), Q=Q)
            self._t_s = t_s

    def _apply(self, m: _Measurement) -> bool:
        """Predict to the measurement and fuse it (gated when it is a position fix)."""
        self._predict_to(m.t_s)
        kf = self._kf
        if not m.is_pose:
            kf.update(m.z[0:3], R=self._r_vel, H=_H_VEL)
            self._counts["velocity_updates"] += 1
            self._snapshot()
            return True
        z = m.z.copy()
        z[3, 0] = float(kf.x[3, 0]) + wrap_angle(float(z[3, 0]) - float(kf.x[3, 0]))
        R = self._r_pose[m.source]
        self._fuse_yaw(m, z, R)
        if self._mahalanobis2(z[0:3], _H_POS, R[0:3, 0:3]) > self.config.gate_chi2:
            return self._reject(m)
        kf.update(z[0:3], R=R[0:3, 0:3], H=_H_POS)
        last = self._last_accept_s
        self._last_accept_s = m.t_s if last is None else max(last, m.t_s)
        self._first_reject_s = None
        self._counts["accepted"] += 1
        self._snapshot()
        return True

    def _mahalanobis2(self, z: FloatArray, H: FloatArray, R: FloatArray) -> float:
        kf = self._kf
        y = z - H @ kf.x
        S = H @ kf.P @ H.T + R
        return float((y.T @ np.linalg.solve(S, y))[0, 0])

    def _fuse_yaw(self, m: _Measurement, z: FloatArray, R: FloatArray) -> None:
        """Gate and fuse the heading on its own, so a fast turn never discards a position."""
        zy, Ry = z[3:4], R[3:4, 3:4]
        if self._mahalanobis2(zy, _H_YAW, Ry) <= self.config.yaw_gate_chi2:
            self._kf.update(zy, R=Ry, H=_H_YAW)
            self._first_yaw_reject_s = None
            return
        self._counts["yaw_rejected"] += 1
        if self._first_yaw_reject_s is None:
            self._first_yaw_reject_s = m.t_s
        elif m.t_s - self._first_yaw_reject_s >= self.config.reinit_after_s:
            # The heading really is elsewhere: take it, with an uncertain yaw rate.
            self._kf.x[3, 0] = float(zy[0, 0])
            self._kf.P[3, :] = 0.0
            self._kf.P[:, 3] = 0.0
            self._kf.P[3, 3] = float(Ry[0, 0])
            self._kf.P[7, 7] = max(float(self._kf.P[7, 7]), 1.0)
            self._first_yaw_reject_s = None

    def _reject(self, m: _Measurement) -> bool:
        self._counts["rejected"] += 1
        if self._first_reject_s is None:
            self._first_reject_s = m.t_s
        elif m.t_s - self._first_reject_s >= self.config.reinit_after_s:
            self._counts["reinits"] += 1
            self._initialise(m)
            return True
        self._snapshot()
        return False

    def _snapshot(self) -> None:
        assert self._t_s is not None
        self._snapshots.append(_Snapshot(self._t_s, self._kf.x.copy(), self._kf.P.copy()))

    def _remember(self, m: _Measurement) -> None:
        self._measurements.append(m)

    def _trim(self) -> None:
        assert self._t_s is not None
        horizon = self._t_s - self.config.history_s
        keep = bisect.bisect_left([s.t_s for s in self._snapshots], horizon)
        # Keep one snapshot at or before the horizon to rewind to.
        keep = max(0, keep - 1)
        if keep:
            self._snapshots = self._snapshots[keep:]
            first_t = self._snapshots[0].t_s
            self._measurements = [m for m in self._measurements if m.t_s > first_t]

    def _rewind_and_apply(self, m: _Measurement) -> bool:
        """Rewind to the last snapshot before ``m`` and re-filter every later measurement."""
        times = [s.t_s for s in self._snapshots]
        index = bisect.bisect_right(times, m.t_s) - 1
        if index < 0:
            self._counts["dropped_late"] += 1
            return False
        self._counts["rewinds"] += 1
        base = self._snapshots[index]
        later = [x for x in self._measurements if x.t_s > base.t_s]
        self._snapshots = self._snapshots[: index + 1]
        self._measurements = [x for x in self._measurements if x.t_s <= base.t_s]
        self._kf.x = base.x.copy()
        self._kf.P = base.P.copy()
        self._t_s = base.t_s
        accepted = False
        before = dict(self._counts)
        delta: dict[str, int] = {}
        for item in sorted([*later, m], key=lambda x: x.t_s):
            ahead = dict(self._counts)
            ok = self._apply(item)
            if item is m:
                accepted = ok
                delta = {k: self._counts[k] - ahead[k] for k in ahead}
            self._remember(item)
        # Re-filtered measurements were counted when they first arrived: count only ``m``.
        self._counts = {k: before[k] + delta.get(k, 0) for k in before}
        return accepted

    def estimate(self, now_s: float) -> FilteredPose | None:
        """The estimate predicted to ``now_s`` (the posterior is not changed).

        Args:
            now_s: Time to predict to, s; earlier than the posterior gives the posterior's
                time (use ``pose_at`` for the past).

        Returns:
            The estimate, or None before the first fix.
        """
        if self._t_s is None:
            return None
        return self._state_at(self._kf.x, self._kf.P, self._t_s, max(now_s, self._t_s))

    def pose_at(self, t_s: float) -> Pose | None:
        """Best pose at a past (or present) time: the snapshot before ``t_s`` predicted to it.

        This is what range readings are fused with, so each reading gets the pose of its
        own timestamp, not the latest one.
        """
        if self._t_s is None:
            return None
        times = [s.t_s for s in self._snapshots]
        index = bisect.bisect_right(times, t_s) - 1
        if index < 0:
            snap = self._snapshots[0]
            return self._state_at(snap.x, snap.P, snap.t_s, snap.t_s).pose
        if t_s >= self._t_s:
            return self._state_at(self._kf.x, self._kf.P, self._t_s, t_s).pose
        snap = self._snapshots[index]
        return self._state_at(snap.x, snap.P, snap.t_s, t_s).pose

    def _state_at(self, x: FloatArray, P: FloatArray, t0: float, t1: float) -> FilteredPose:
        F = _transition(t1 - t0)
        xs = F @ x
        Ps = F @ P @ F.T
        v = xs[:, 0]
        pose = Pose(float(v[0]), float(v[1]), float(v[2]), wrap_angle(float(v[3])), timestamp_s=t1)
        twist = Twist(float(v[4]), float(v[5]), float(v[6]), float(v[7]), timestamp_s=t1)
        sigma = math.sqrt(max(float(Ps[0, 0]), float(Ps[1, 1])))
        return FilteredPose(pose, twist, sigma)
