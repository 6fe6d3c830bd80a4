"""Offboard setpoints and external pose of the MAVLink bridge.

``MavlinkOffboard.send`` encodes one SET_POSITION_TARGET_LOCAL_NED per call on the caller's
thread; nothing resends it. ``start`` enters GUIDED (ArduPilot) or OFFBOARD (PX4); PX4 refuses
OFFBOARD unless setpoints are already flowing, so ``start`` streams the initial setpoint at
20 Hz for ``px4_prestream_s`` (vehicle time) and keeps it flowing until the mode shows.

``MavlinkMocap.send_external_pose`` sends ATT_POS_MOCAP or VISION_POSITION_ESTIMATE (NED), and
SET_GPS_GLOBAL_ORIGIN (every 2 s until the vehicle echoes GPS_GLOBAL_ORIGIN) when the vehicle
reports no GPS fix, because an EKF fusing mocap alone needs an origin.
"""

from __future__ import annotations

import logging
import time
from typing import TYPE_CHECKING, Any

from firmware_bridge.mavlink import codec
from firmware_bridge.mavlink.codec import HOLD_MODE, OFFBOARD_MODE, Flavour
from flightstack.core.errors import CommandRejected, TransportError
from flightstack.core.types import Pose, Setpoint
from flightstack.transport.errors import NotConnected
from flightstack.transport.timing import SetpointMeter
from flightstack.transport.vehicle import SetpointStats

if TYPE_CHECKING:
    from firmware_bridge.mavlink.vehicle import MavlinkVehicle

logger = logging.getLogger(__name__)
_STAMP_MAX_LEAD_S = 0.05
"""How far past the newest vehicle timestamp an external pose may be stamped, s (vehicle
time): the extrapolation between two telemetry messages (every 35 ms or less at 28 Hz)."""

_MODE_GRACE_S = 0.5
_ORIGIN_PERIOD_S = 2.0


class MavlinkOffboard:
    """The setpoint stream over SET_POSITION_TARGET_LOCAL_NED."""

    def __init__(self, vehicle: MavlinkVehicle) -> None:
        self._v = vehicle
        self._meter = SetpointMeter()
        self._active = False
        self._started_host_s = 0.0

    @property
    def is_active(self) -> bool:
        """True between ``start()`` and ``stop()`` (or until the vehicle left the mode)."""
        return self._active

    def stats(self) -> SetpointStats:
        """What the stream has sent."""
        return self._meter.stats()

    def deactivate(self) -> None:
        """Forget the stream without touching the vehicle (before land/hold/disarm)."""
        self._active = False

    def start(self, setpoint: Setpoint, timeout_s: float = 5.0) -> None:
        """Enter GUIDED / OFFBOARD with ``setpoint`` as the first target.

        Raises:
            CommandRejected: The vehicle refused the mode.
            LinkTimeout: No answer within ``timeout_s``.
        """
        v = self._v
        v.require_link("offboard.start()")
        self._meter.reset()
        mode = OFFBOARD_MODE[v.flavour]
        if v.flavour is Flavour.PX4:
            end = v.clock.now_s() + v.config.px4_prestream_s
            while v.clock.now_s() < end:
                self._transmit(setpoint)
                v.clock.sleep_s(0.05)
        else:
            self._transmit(setpoint)
        try:
            v.ensure_mode(mode, timeout_s, keepalive=lambda: self._transmit(setpoint))
        except CommandRejected as e:
            raise CommandRejected("offboard.start()", e.reason) from e
        self._active = True
        self._started_host_s = time.monotonic()
        self._transmit(setpoint)

    def send(self, setpoint: Setpoint) -> None:
        """Send one setpoint now.

        Raises:
            NotConnected: The stream is not started.
            LinkLost: The link is down.
            CommandRejected: The vehicle left the offboard mode on its own (failsafe, RC).
        """
        v = self._v
        if not self._active:
            raise NotConnected("offboard.send() before offboard.start() (or after stop())")
        v.require_link("offboard.send()")
        mode, _, hb_host = v.state.snapshot_mode()
        expected = OFFBOARD_MODE[v.flavour]
        if (
            hb_host is not None
            and hb_host > self._started_host_s + _MODE_GRACE_S
            and mode != expected
        ):
            self._active = False
            raise CommandRejected("offboard.send()", f"vehicle left {expected} (now {mode})")
        self._transmit(setpoint)

    def transmit(self, setpoint: Setpoint) -> None:
        """Send one setpoint whatever the stream's state (the bridge's own hold uses it)."""
        self._transmit(setpoint)

    def _transmit(self, setpoint: Setpoint) -> None:
        v = self._v
        t = codec.setpoint_to_target(setpoint)
        sysid, compid = v.io.target()
        boot_ms = int((time.monotonic() - v.io.boot_host_s) * 1000.0) & 0xFFFFFFFF

        def encode(mav: Any) -> None:
            mav.set_position_target_local_ned_send(
                boot_ms, sysid, compid, t.frame, t.type_mask, t.x, t.y, t.z,
                t.vx, t.vy, t.vz, 0.0, 0.0, 0.0, t.yaw, t.yaw_rate,
            )  # fmt: skip

        v.io.send(encode)
        self._meter.record(v.clock.now_s())

    def stop(self) -> None:
        """Stop streaming. ArduPilot holds the last GUIDED target; PX4 is put in AUTO.LOITER."""
        was_active, self._active = self._active, False
        v = self._v
        if not was_active or v.flavour is not Flavour.PX4:
            return
        try:
            v.ensure_mode(HOLD_MODE[Flavour.PX4], 2.0)
        except TransportError as e:
            logger.warning("offboard.stop(): could not switch PX4 to hold: %s", e)


class MavlinkMocap:
    """External pose input over ATT_POS_MOCAP / VISION_POSITION_ESTIMATE."""

    def __init__(self, vehicle: MavlinkVehicle) -> None:
        self._v = vehicle
        self._next_origin_s = 0.0

    def send_external_pose(self, pose: Pose) -> None:
        """Forward one mocap pose (ENU) to the vehicle's estimator.

        Raises:
            NotConnected: Before ``connect()``.
            LinkLost: The link is down.
        """
        v = self._v
        v.require_link("send_external_pose()")
        self._maybe_send_origin()
        usec = self._stamp_usec()
        if v.config.mocap_message == "att_pos_mocap":
            q, n, e, d = codec.mocap_fields(pose)
            v.io.send(lambda mav: mav.att_pos_mocap_send(usec, q, n, e, d))
        else:
            fields = codec.vision_fields(pose)
            v.io.send(lambda mav: mav.vision_position_estimate_send(usec, *fields))

    def _stamp_usec(self) -> int:
        """The pose's time on the vehicle's clock, us (host time before any telemetry).

        ArduPilot maps the stamp onto its own clock with a jitter filter that assumes both
        clocks run at the same rate; stamped with host time, a 10x SITL saw every pose up
        to 500 ms old (the filter's clamp), the EKF rejected the innovations of a moving
        vehicle and dead-reckoned away from it.
        """
        v = self._v
        now = v.clock.now_s()
        if now > 0.0:
            # Never from the vehicle's future: a stamp ahead of its clock (ours extrapolates
            # up to max_lead_s, 0.5 s, past a stalled lockstep SITL) is taken by ArduPilot's
            # jitter filter as a shorter link lag, and for its next 100 samples every pose
            # then looks that much older (0.49 s after a 0.1 s host stall at 5x: the EKF's
            # LOCAL_POSITION_NED jumped 0.15 m while the vehicle hovered still).
            now = min(now, v.clock.newest_s() + _STAMP_MAX_LEAD_S)
            return int(now * 1e6)
        return int((time.monotonic() - v.io.boot_host_s) * 1e6)

    def _maybe_send_origin(self) -> None:
        v = self._v
        state = v.state
        if not v.config.set_origin_without_gps or state.has_gps or state.origin_confirmed:
            return
        now = time.monotonic()
        if now < self._next_origin_s:
            return
        self._next_origin_s = now + _ORIGIN_PERIOD_S
        sysid, _ = v.io.target()
        cfg = v.config
        lat, lon = round(cfg.origin_lat_deg * 1e7), round(cfg.origin_lon_deg * 1e7)
        alt_mm = round(cfg.origin_alt_m * 1000.0)
        usec = int((now - v.io.boot_host_s) * 1e6)
        v.io.send(lambda mav: mav.set_gps_global_origin_send(sysid, lat, lon, alt_mm, usec))
        logger.info("%s: no GPS; sent SET_GPS_GLOBAL_ORIGIN", v.info.uri)


__all__ = ["MavlinkMocap", "MavlinkOffboard", "NotConnected"]
