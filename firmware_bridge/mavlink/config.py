"""Configuration of the MAVLink bridge (identity, rates, timeouts, mocap, signing)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from flightstack.core.errors import ConfigError

# Message rates we ask for with SET_MESSAGE_INTERVAL, Hz (message name -> rate).
DEFAULT_MESSAGE_RATES_HZ: dict[str, float] = {
    "LOCAL_POSITION_NED": 30.0,
    "ATTITUDE": 30.0,
    "DISTANCE_SENSOR": 10.0,
    "SYS_STATUS": 2.0,
    "EXTENDED_SYS_STATE": 2.0,
    "GLOBAL_POSITION_INT": 2.0,
}


@dataclass(frozen=True)
class MavlinkConfig:
    """How the bridge presents itself and what it waits for.

    Attributes:
        system_id: Our MAVLink system id (255: the ground-station default ArduPilot trusts).
        component_id: Our component id (191: MAV_COMP_ID_ONBOARD_COMPUTER).
        heartbeat_period_s: Our HEARTBEAT period, s (host time).
        heartbeat_timeout_s: The vehicle's silence after which the link is LOST, s (vehicle time).
        min_silence_host_s: ...and at least this much host time (protects a fast SITL), s.
        message_rates_hz: SET_MESSAGE_INTERVAL requests made on connect, Hz.
        command_retry_s: COMMAND_LONG retransmission period while no ACK arrived, s (vehicle
            time: shorter in host time on a SITL vehicle faster than real time).
        position_timeout_s: A LOCAL_POSITION_NED older than this is no position estimate, s.
        range_beam_timeout_s: A DISTANCE_SENSOR beam older than this leaves the scan, s.
        px4_prestream_s: Setpoints streamed before asking PX4 for OFFBOARD, s (vehicle time).
        mocap_message: "att_pos_mocap" or "vision_position_estimate".
        set_origin_without_gps: Send SET_GPS_GLOBAL_ORIGIN with the first external pose when
            the vehicle reports no GPS fix (mocap-only vehicles need an EKF origin).
        origin_lat_deg: EKF origin latitude, deg.
        origin_lon_deg: EKF origin longitude, deg.
        origin_alt_m: EKF origin altitude AMSL, m.
        signing_key_file: File holding the MAVLink 2 signing key (32 raw bytes or 64 hex digits).
        signing_link_id: Our signing link id (0..255).
        reconnect_period_s: Retry period for re-opening a dropped TCP or serial link, s.
        baud: Serial baud rate (a ``:BAUD`` suffix in the URI overrides it).
        gcs_failsafe: On ArduPilot, set the GCS heartbeat failsafe to land on connect
            (``firmware_bridge.mavlink.failsafe``): the vehicle lands by itself if we die.
    """

    system_id: int = 255
    component_id: int = 191
    heartbeat_period_s: float = 1.0
    heartbeat_timeout_s: float = 3.0
    min_silence_host_s: float = 1.0
    message_rates_hz: dict[str, float] = field(
        default_factory=lambda: dict(DEFAULT_MESSAGE_RATES_HZ)
    )
    command_retry_s: float = 1.0
    position_timeout_s: float = 1.0
    range_beam_timeout_s: float = 0.5
    px4_prestream_s: float = 1.0
    mocap_message: str = "att_pos_mocap"
    set_origin_without_gps: bool = True
    origin_lat_deg: float = 47.397742
    origin_lon_deg: float = 8.545594
    origin_alt_m: float = 488.0
    signing_key_file: Path | None = None
    signing_link_id: int = 1
    reconnect_period_s: float = 1.0
    baud: int = 57600
    gcs_failsafe: bool = True

    def __post_init__(self) -> None:
        """Validate ids, periods and the mocap message."""
        if not 1 <= self.system_id <= 255 or not 1 <= self.component_id <= 255:
            raise ConfigError("MAVLink system_id and component_id must be in 1..255")
        for name in (
            "heartbeat_period_s",
            "heartbeat_timeout_s",
            "min_silence_host_s",
            "command_retry_s",
            "position_timeout_s",
            "range_beam_timeout_s",
            "px4_prestream_s",
            "reconnect_period_s",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ConfigError(f"MavlinkConfig.{name} must be > 0, got {value}")
        if self.mocap_message not in ("att_pos_mocap", "vision_position_estimate"):
            raise ConfigError(f"unknown mocap_message {self.mocap_message!r}")
        for name, rate in self.message_rates_hz.items():
            if not (math.isfinite(rate) and 0.0 < rate <= 500.0):
                raise ConfigError(f"message rate for {name} must be in (0, 500] Hz, got {rate}")
        if not 0 <= self.signing_link_id <= 255:
            raise ConfigError("signing_link_id must be in 0..255")
        if self.baud <= 0:
            raise ConfigError(f"baud must be > 0, got {self.baud}")
        if not (-90.0 <= self.origin_lat_deg <= 90.0 and -180.0 <= self.origin_lon_deg <= 180.0):
            raise ConfigError("EKF origin latitude/longitude out of range")


def load_signing_key(path: Path) -> bytes:
    """Read a 32-byte MAVLink 2 signing key: 32 raw bytes, or 64 hex digits in a text file.

    Raises:
        ConfigError: The file is missing or holds neither form.
    """
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise ConfigError(f"cannot read signing key file {path}: {e}") from e
    if len(raw) == 32:
        return raw
    text = raw.decode("ascii", errors="replace").strip()
    if len(text) == 64:
        try:
            return bytes.fromhex(text)
        except ValueError:
            pass
    raise ConfigError(
        f"signing key file {path} must hold 32 raw bytes or 64 hex digits, got {len(raw)} bytes"
    )
