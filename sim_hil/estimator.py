"""The emulated flight controller's state estimator: inertial prediction + external position.

A second-order complementary observer, the shape of what the Crazyflie's Kalman filter and
ArduPilot's EKF do with an external position source:

* predict at the control rate with the onboard velocity (IMU/odometry, which drifts): the
  position integrates ``v_odom - b`` where ``b`` is the estimated velocity bias;
* correct on every external position sample (mocap, extpos, ATT_POS_MOCAP) against the
  estimate *at the sample's time of validity* (a short history compensates the latency):
  ``p += (1 - exp(-L1 dt)) * innovation`` and ``b -= L2 * dt * innovation`` with ``dt`` the
  time since the previous sample. The error dynamics are ``s^2 + L1 s + L2``: critically
  damped at the defaults (L1 = 10 1/s, L2 = 25 1/s^2, both poles at -5 1/s), so a constant
  odometry bias is learnt in about a second and leaves no steady position error.

Attitude comes from the vehicle's own attitude estimate (taken as exact: the emulator's
attitude loop needs it and real attitude estimates are good); yaw follows the external yaw
when one is given. The position is *valid* while samples keep arriving (``timeout_s``).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from flightstack.core.errors import ConfigError


@dataclass(frozen=True)
class EstimatorConfig:
    """Observer gains and validity.

    Attributes:
        pos_gain_1_s: Position correction bandwidth L1, 1/s.
        bias_gain_1_s2: Velocity-bias gain L2, 1/s^2.
        timeout_s: The position stays valid this long after the last sample, s.
        history_s: Length of the latency-compensation history, s.
        max_innovation_m: Innovations larger than this reset the estimate to the sample
            (a re-initialisation, as after a long dropout), m.
    """

    pos_gain_1_s: float = 10.0
    bias_gain_1_s2: float = 25.0
    timeout_s: float = 1.0
    history_s: float = 0.5
    max_innovation_m: float = 1.0

    def __post_init__(self) -> None:
        """Validate the gains."""
        keys = ("pos_gain_1_s", "bias_gain_1_s2", "timeout_s", "history_s", "max_innovation_m")
        for key in keys:
            if not getattr(self, key) > 0.0:
                raise ConfigError(f"estimator {key} must be > 0, got {getattr(self, key)}")


@dataclass(frozen=True, slots=True)
class Estimate:
    """The estimator's output, ENU world frame.

    Attributes:
        x: East, m.
        y: North, m.
        z: Up, m.
        vx: East velocity, m/s.
        vy: North velocity, m/s.
        vz: Up velocity, m/s.
        yaw: Heading, rad.
        position_valid: True while external position samples keep arriving.
    """

    x: float
    y: float
    z: float
    vx: float
    vy: float
    vz: float
    yaw: float
    position_valid: bool


class Estimator:
    """Position/velocity observer fusing onboard velocity with external position samples."""

    def __init__(self, config: EstimatorConfig | None = None) -> None:
        self.config = config if config is not None else EstimatorConfig()
        self._p = [0.0, 0.0, 0.0]
        self._v = [0.0, 0.0, 0.0]
        self._b = [0.0, 0.0, 0.0]
        self._yaw = 0.0
        self._yaw_offset = 0.0
        self._t = 0.0
        self._last_sample_s: float | None = None
        self._history: deque[tuple[float, float, float, float]] = deque()
        self._initialised = False

    @property
    def last_sample_s(self) -> float | None:
        """Time of the last external position sample received, s (None = never)."""
        return self._last_sample_s

    def position_valid(self, now_s: float) -> bool:
        """True when a sample arrived within ``timeout_s`` of ``now_s``."""
        last = self._last_sample_s
        return last is not None and now_s - last <= self.config.timeout_s

    def reset(self, x: float, y: float, z: float) -> None:
        """Re-initialise the position (``kalman.resetEstimation``); biases to zero."""
        self._p = [x, y, z]
        self._b = [0.0, 0.0, 0.0]
        self._history.clear()

    def predict(self, now_s: float, v_odom: tuple[float, float, float], yaw_rad: float) -> None:
        """Propagate to ``now_s`` with the onboard velocity.

        Args:
            now_s: Vehicle time, s.
            v_odom: Onboard velocity estimate (IMU/odometry), ENU, m/s.
            yaw_rad: Onboard heading, rad.
        """
        dt = max(now_s - self._t, 0.0)
        self._t = now_s
        p, b = self._p, self._b
        for i in range(3):
            self._v[i] = v_odom[i] - b[i]
            p[i] += self._v[i] * dt
        self._yaw = _wrap(yaw_rad + self._yaw_offset)
        hist = self._history
        hist.append((now_s, p[0], p[1], p[2]))
        while hist and hist[0][0] < now_s - self.config.history_s:
            hist.popleft()

    def correct(
        self, x: float, y: float, z: float, time_s: float, yaw_rad: float | None = None
    ) -> None:
        """Fuse one external position sample valid at ``time_s``.

        Args:
            x: East, m.
            y: North, m.
            z: Up, m.
            time_s: Time of validity on the vehicle clock, s (<= now).
            yaw_rad: External heading, rad, if the source gives one.
        """
        cfg = self.config
        past = self._position_at(time_s)
        innov = (x - past[0], y - past[1], z - past[2])
        if not self._initialised or max(abs(v) for v in innov) > cfg.max_innovation_m:
            self.reset(x, y, z)
            self._initialised = True
        else:
            gap = 0.1 if self._last_sample_s is None else time_s - self._last_sample_s
            gap = min(max(gap, 0.0), 0.1)
            k_pos = 1.0 - math.exp(-cfg.pos_gain_1_s * gap)
            k_bias = cfg.bias_gain_1_s2 * gap
            for i in range(3):
                self._p[i] += k_pos * innov[i]
                self._b[i] -= k_bias * innov[i]
        if yaw_rad is not None:
            self._yaw_offset += 0.2 * _wrap(yaw_rad - self._yaw)
        self._last_sample_s = (
            time_s if self._last_sample_s is None else max(self._last_sample_s, time_s)
        )

    def estimate(self, now_s: float) -> Estimate:
        """The present estimate."""
        p, v = self._p, self._v
        return Estimate(p[0], p[1], p[2], v[0], v[1], v[2], self._yaw, self.position_valid(now_s))

    def _position_at(self, time_s: float) -> tuple[float, float, float]:
        """Estimated position at a past time (nearest history entry at or before it)."""
        best = (self._p[0], self._p[1], self._p[2])
        for t, x, y, z in reversed(self._history):
            best = (x, y, z)
            if t <= time_s:
                break
        return best


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi
