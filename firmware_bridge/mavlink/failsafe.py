"""The vehicle's own failsafe for a flight stack that goes silent (ArduPilot's GCS failsafe).

A velocity or position target sent in GUIDED never lands an ArduCopter by itself: when the
stream stops, GUIDED holds the last target (``GUID_TIMEOUT``) for as long as the battery
lasts. If the flight stack dies in the air (``kill -9``, a crash of the host, a link lost for
good) the vehicle must come down on its own, so on connect the bridge sets ArduPilot's GCS
heartbeat failsafe to LAND (``FS_GCS_ENABLE = 5``) with a timeout longer than the mission's
hold timeout (``FS_GCS_TIMEOUT``), so a link that comes back while the mission holds is the
mission's to handle. Our HEARTBEATs (sent as system 255, ArduPilot's default
``MAV_GCS_SYSID``) are what the failsafe watches; ``heartbeat_period_host_s`` sends them at
least once per second of *vehicle* time, so a SITL vehicle at 10x real time does not see a
silence in the gaps. LAND, not RTL: the straight way home may cross obstacles.

PX4 needs nothing: its offboard-loss failsafe (``COM_OF_LOSS_T``, then ``COM_OBL_RC_ACT``)
already lands when the setpoint stream stops.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from typing import Any

from firmware_bridge.mavlink.codec import M

logger = logging.getLogger(__name__)

FS_GCS_LAND = 5
"""``FS_GCS_ENABLE`` value: land."""
FS_GCS_TIMEOUT_S = 10.0
"""``FS_GCS_TIMEOUT``: above the mission's 8 s hold timeout, s (vehicle time)."""
VEHICLE_HEARTBEAT_PERIOD_S = 1.0
"""Longest gap between our HEARTBEATs in vehicle time, s."""
MAX_HOST_PERIOD_S = 0.25
"""Longest gap in host time, s: the clock's rate is not known for the first second or so,
and a 10x vehicle would see 1 s of host time as a 10 s silence."""


def heartbeat_period_host_s(period_host_s: float, clock_rate: float) -> float:
    """Our HEARTBEAT period in host time: the configured one, or shorter on a fast clock.

    Args:
        period_host_s: The configured period, s (host time).
        clock_rate: Vehicle seconds per host second (NaN or <= 0: unknown, taken as 1).
    """
    rate = clock_rate if math.isfinite(clock_rate) and clock_rate > 0.0 else 1.0
    return min(period_host_s, MAX_HOST_PERIOD_S, VEHICLE_HEARTBEAT_PERIOD_S / rate)


def gcs_failsafe_senders(sysid: int, compid: int) -> list[Callable[[Any], None]]:
    """PARAM_SET encoders that turn on ArduPilot's GCS failsafe (land) for ``sysid``."""

    def param(name: str, value: float, kind: int) -> Callable[[Any], None]:
        def encode(mav: Any) -> None:
            mav.param_set_send(sysid, compid, name.encode("ascii"), value, kind)

        return encode

    return [
        param("FS_GCS_TIMEOUT", FS_GCS_TIMEOUT_S, M.MAV_PARAM_TYPE_REAL32),
        param("FS_GCS_ENABLE", float(FS_GCS_LAND), M.MAV_PARAM_TYPE_INT8),
    ]
