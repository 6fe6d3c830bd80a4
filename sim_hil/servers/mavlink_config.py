"""Configuration of the emulator's MAVLink endpoint (identity, home, stream rates, ranges)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from flightstack.core.errors import ConfigError
from sim_hil.servers.common import check_telemetry_scale
from sim_hil.servers.mavlink_codec import GeoOrigin

# Default rates, Hz, as an ArduCopter sends them once a GCS has set its stream-rate params
# (MAVn_EXT_STAT = 2, MAVn_POSITION = 10, MAVn_EXTRA1 = 10, MAVn_EXTRA2 = 4, MAVn_EXTRA3 = 2
# with the rangefinder and position streams raised for mapping).
DEFAULT_RATES_HZ: dict[str, float] = {
    "HEARTBEAT": 1.0,
    "SYS_STATUS": 2.0,
    "EXTENDED_SYS_STATE": 2.0,
    "BATTERY_STATUS": 2.0,
    "ATTITUDE": 10.0,
    "LOCAL_POSITION_NED": 10.0,
    "GLOBAL_POSITION_INT": 10.0,
    "ODOMETRY": 10.0,
    "DISTANCE_SENSOR": 10.0,
    "VFR_HUD": 4.0,
    "SYSTEM_TIME": 1.0,
}

# REQUEST_DATA_STREAM groups (MAV_DATA_STREAM_*) -> the messages ArduCopter puts in them.
STREAM_GROUPS: dict[int, tuple[str, ...]] = {
    2: ("SYS_STATUS", "EXTENDED_SYS_STATE"),
    6: ("GLOBAL_POSITION_INT", "LOCAL_POSITION_NED"),
    10: ("ATTITUDE",),
    11: ("VFR_HUD",),
    12: ("DISTANCE_SENSOR", "SYSTEM_TIME", "BATTERY_STATUS"),
}


@dataclass(frozen=True)
class MavlinkServerConfig:
    """How the emulated autopilot presents itself over MAVLink.

    Attributes:
        system_id: Our MAVLink system id (ground stations expect 1).
        component_id: Our component id (MAV_COMP_ID_AUTOPILOT1 = 1).
        origin: Geodetic point of the local ENU origin (EKF origin); home is the snapshot's
            ``home_enu`` relative to it.
        rates_hz: Default stream rates by message name, Hz (0 = not streamed).
        range_min_m: DISTANCE_SENSOR ``min_distance``, m.
        range_max_m: DISTANCE_SENSOR ``max_distance``, m (a beam with no return reports
            ``max_distance + 1`` cm, above the valid range).
        zrange_max_m: Max range of the downward sensor, m.
        params_per_poll: PARAM_VALUE messages sent per poll while answering a list request.
        accept_from: The one (system id, component id) whose packets are handled (a ground
            station's or companion's); None handles every sender.
        telemetry_scale: Every stream rate (default or requested) times this: a load test's
            flood of real extra messages (1: the normal rates).
    """

    system_id: int = 1
    component_id: int = 1
    origin: GeoOrigin = field(default_factory=GeoOrigin)
    rates_hz: dict[str, float] = field(default_factory=lambda: dict(DEFAULT_RATES_HZ))
    range_min_m: float = 0.02
    range_max_m: float = 4.0
    zrange_max_m: float = 4.0
    params_per_poll: int = 10
    accept_from: tuple[int, int] | None = None
    telemetry_scale: float = 1.0

    def __post_init__(self) -> None:
        """Validate ids, rates and ranges."""
        if not 1 <= self.system_id <= 255 or not 1 <= self.component_id <= 255:
            raise ConfigError("MAVLink system/component ids must be in 1..255")
        for name, rate in self.rates_hz.items():
            if not math.isfinite(rate) or rate < 0.0 or rate > 500.0:
                raise ConfigError(f"stream rate for {name} must be in [0, 500] Hz, got {rate}")
        if not 0.0 <= self.range_min_m < self.range_max_m <= 600.0:
            raise ConfigError("need 0 <= range_min_m < range_max_m <= 600 m")
        if not 0.0 < self.zrange_max_m <= 600.0:
            raise ConfigError("zrange_max_m must be in (0, 600] m")
        if self.accept_from is not None and not all(0 <= i <= 255 for i in self.accept_from):
            raise ConfigError("accept_from needs a system and a component id in 0..255")
        check_telemetry_scale(self.telemetry_scale)
        if self.params_per_poll < 1:
            raise ConfigError("params_per_poll must be >= 1")
