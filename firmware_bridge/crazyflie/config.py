"""Configuration of the Crazyflie bridge."""

from __future__ import annotations

import math
from dataclasses import dataclass

from flightstack.core.errors import ConfigError


@dataclass(frozen=True)
class CrazyflieConfig:
    """Rates, checks and timeouts of the Crazyflie bridge.

    Attributes:
        pose_period_ms: Log period of the pose block, ms (10 ms steps, >= 10).
        status_period_ms: Log period of the ranges / battery / supervisor block, ms.
        required_decks: Deck-presence params (``deck.<name>``) that must read 1 before arming;
            a vehicle whose Multi-ranger is missing then refuses to arm with that reason.
        min_arm_voltage_v: Battery voltage below which arming is refused, V.
        low_voltage_v: Below this the battery level is LOW, V.
        critical_voltage_v: Below this the battery level is CRITICAL, V.
        range_max_m: Range the Multi-ranger is trusted to, m (its VL53L1x reads ~4 m).
        takeoff_speed_m_s: High-level take-off climb rate, m/s (sets the duration).
        land_speed_m_s: High-level landing descent rate, m/s.
        hold_duration_s: Duration of the high-level go-to used for ``hold()``, s.
        link_timeout_s: No log data for this long (vehicle time, and at least
            ``min_silence_host_s`` of host time) means the link is LOST, s.
        min_silence_host_s: Host-time floor of the silence above, s.
        quality_low: Radio link quality (0..1) below which QUALITY_LOW is raised.
        quality_ok: Link quality above which QUALITY_RESTORED is raised.
        external_pose_orientation: Send the mocap orientation too (extpose), not only extpos.
        keepalive_after_s: While streaming, a gap this long since the last setpoint (vehicle
            time) makes the bridge re-send the last one, brought to rest (cflib's
            ``MotionCommander`` re-sends from its own thread the same way), s.
        keepalive_max_s: ... but only this long after the caller's last real setpoint
            (vehicle time), so a hung flight stack still meets the firmware's watchdog, s.
        keepalive_poll_s: Host-time period of the keepalive thread, s.
        cache_dir: cflib TOC cache directory (None: no cache).
        link_watchdog: Enable the onboard link-watchdog app (``linkwd.enable``) on connecting
            when the firmware has it (``onboard_app/``): a lost stream hovers, a lost link
            lands, instead of the stock firmware's motor stop 2 s into the silence.
        max_position_var_m2: Above this ``kalman.varPX``/``varPY`` the vehicle's position is
            dead reckoning (no mocap, no extpos) and is not published as a pose, m^2.
    """

    pose_period_ms: int = 20
    status_period_ms: int = 100
    required_decks: tuple[str, ...] = ("bcMultiranger",)
    min_arm_voltage_v: float = 3.5
    low_voltage_v: float = 3.4
    critical_voltage_v: float = 3.2
    range_max_m: float = 4.0
    takeoff_speed_m_s: float = 0.5
    land_speed_m_s: float = 0.4
    hold_duration_s: float = 0.5
    link_timeout_s: float = 0.5
    min_silence_host_s: float = 0.5
    quality_low: float = 0.7
    quality_ok: float = 0.85
    external_pose_orientation: bool = True
    keepalive_after_s: float = 0.2
    keepalive_max_s: float = 1.5
    keepalive_poll_s: float = 0.01
    cache_dir: str | None = None
    link_watchdog: bool = True
    max_position_var_m2: float = 0.05

    def __post_init__(self) -> None:
        """Validate."""
        for name in ("pose_period_ms", "status_period_ms"):
            value = getattr(self, name)
            if not 10 <= value <= 2540 or value % 10:
                raise ConfigError(f"CrazyflieConfig.{name} must be a multiple of 10 in [10, 2540]")
        positive = (
            "min_arm_voltage_v",
            "low_voltage_v",
            "critical_voltage_v",
            "range_max_m",
            "takeoff_speed_m_s",
            "land_speed_m_s",
            "hold_duration_s",
            "link_timeout_s",
            "min_silence_host_s",
            "keepalive_after_s",
            "keepalive_max_s",
            "keepalive_poll_s",
            "max_position_var_m2",
        )
        for name in positive:
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ConfigError(f"CrazyflieConfig.{name} must be > 0, got {value}")
        if not 0.0 <= self.quality_low < self.quality_ok <= 1.0:
            raise ConfigError("CrazyflieConfig needs 0 <= quality_low < quality_ok <= 1")
