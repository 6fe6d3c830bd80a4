"""``MavlinkVehicle``: the ``Vehicle`` interface over a MAVLink autopilot (ArduPilot or PX4).

URIs (``flightstack.app.wiring`` strips the ``mavlink:`` scheme): ``mavlink:udpin:0.0.0.0:14550``,
``mavlink:udpout:HOST:PORT``, ``mavlink:tcp:HOST:PORT``, ``mavlink:/dev/ttyUSB0:57600``.

``connect()`` waits for the vehicle's HEARTBEAT, tells ArduPilot from PX4 by its ``autopilot``
field, and asks for its message rates with SET_MESSAGE_INTERVAL. ``link.wait_ready()`` then
waits until it can fly (a local position estimate, EKF position, pre-arm checks), saying what
it still waits for. Offboard control uses GUIDED on ArduPilot and OFFBOARD on PX4 (which needs
setpoints flowing before it accepts the switch). Setpoints go out as
SET_POSITION_TARGET_LOCAL_NED, one per ``offboard.send()``; the autopilot's own offboard-loss
failsafe covers a stalled caller. Mocap goes out as ATT_POS_MOCAP (or VISION_POSITION_ESTIMATE),
with SET_GPS_GLOBAL_ORIGIN sent first when the vehicle has no GPS. Refusals carry the
COMMAND_ACK result and the vehicle's STATUSTEXT.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from collections.abc import Callable
from types import TracebackType
from typing import Any

from firmware_bridge.mavlink import codec
from firmware_bridge.mavlink.codec import HOLD_MODE, OFFBOARD_MODE, Flavour, M
from firmware_bridge.mavlink.config import MavlinkConfig, load_signing_key
from firmware_bridge.mavlink.connection import parse_target
from firmware_bridge.mavlink.failsafe import FS_GCS_TIMEOUT_S, gcs_failsafe_senders
from firmware_bridge.mavlink.link import Ack, MavlinkLink, command_sender
from firmware_bridge.mavlink.offboard import MavlinkMocap, MavlinkOffboard
from firmware_bridge.mavlink.state import MavlinkState
from flightstack.core.errors import CommandRejected, LinkTimeout, TransportError
from flightstack.core.types import Setpoint
from flightstack.transport.errors import LinkLost, NotConnected, NotReady, UnsupportedLink
from flightstack.transport.store import EventQueue, TelemetryStore
from flightstack.transport.timing import LinkClock
from flightstack.transport.vehicle import (
    FlightPhase,
    LinkEvent,
    LinkStatus,
    Readiness,
    VehicleInfo,
)

logger = logging.getLogger(__name__)

FORCE_DISARM_MAGIC = 21196.0
_NAN = math.nan
_CLOCK_RATE_WAIT_S = 1.0  # at most this long for the link clock's first rate, s
_CLIMBING_M = 0.1  # above the ground: a take-off under way, m


class MavlinkVehicle:
    """A MAVLink vehicle (see the module docstring).

    Args:
        target: The URI after ``mavlink:``.
        config: Bridge configuration.
        **overrides: ``MavlinkConfig`` fields to override (e.g. ``signing_key_file``).
    """

    def __init__(
        self, target: str, *, config: MavlinkConfig | None = None, **overrides: Any
    ) -> None:
        cfg = config or MavlinkConfig()
        try:
            cfg = dataclasses.replace(cfg, **overrides) if overrides else cfg
        except TypeError as e:
            raise UnsupportedLink(f"mavlink: unknown option in {sorted(overrides)}: {e}") from e
        self.config = cfg
        self._uri = f"mavlink:{target}"
        self._endpoint = parse_target(target, cfg.baud)
        key = load_signing_key(cfg.signing_key_file) if cfg.signing_key_file else None
        self._clock = LinkClock()
        self.store = TelemetryStore()
        self.events = EventQueue()
        self.state = MavlinkState(self.store, self.events, self._clock, cfg.range_beam_timeout_s)
        self.io = MavlinkLink(self._endpoint, cfg, key, self.state, self._clock, self.events)
        self.io.on_reconnect = self._request_rates_nowait
        self.connected = False
        self.link = _MavLink(self)
        self.action = _MavActions(self)
        self.offboard = MavlinkOffboard(self)
        self.mocap = MavlinkMocap(self)

    @property
    def telemetry(self) -> TelemetryStore:
        """Latest-value telemetry (ENU, timestamps on ``clock``)."""
        return self.store

    @property
    def clock(self) -> LinkClock:
        """Vehicle time, estimated from the vehicle's ``time_boot_ms``."""
        return self._clock

    @property
    def flavour(self) -> Flavour:
        """ArduPilot or PX4.

        Raises:
            NotConnected: Before the first HEARTBEAT.
        """
        if self.state.flavour is None:
            raise NotConnected(f"{self._uri}: no HEARTBEAT yet (call connect() first)")
        return self.state.flavour

    @property
    def info(self) -> VehicleInfo:
        """What is connected."""
        flavour = self.state.flavour
        target = self.state.target
        desc = "not connected"
        if target is not None:
            desc = f"system {target[0]} component {target[1]}, mode {self.state.mode or '?'}"
        return VehicleInfo(
            "mavlink",
            flavour.value if flavour is not None else "unknown",
            self._uri,
            has_rangefinders=True if self.store.ranges() is not None else None,
            setpoint_min_rate_hz=10.0,
            description=desc,
        )

    def connect(self, timeout_s: float = 10.0) -> None:
        """Open the link, wait for a vehicle HEARTBEAT and request the message rates.

        Raises:
            ConnectFailed: The port cannot be opened.
            LinkTimeout: No HEARTBEAT within ``timeout_s``.
        """
        start = time.monotonic()
        self.io.open(timeout_s)
        if not self.io.wait_heartbeat(max(0.0, timeout_s - (time.monotonic() - start))):
            self.io.close()
            raise LinkTimeout(
                f"{self._uri}: no HEARTBEAT from a vehicle within {timeout_s:.1f} s "
                f"({_hint(self._endpoint.kind)})"
            )
        self.connected = True
        logger.info("%s: %s", self._uri, self.info.description)
        self._wait_clock_rate(min(_CLOCK_RATE_WAIT_S, timeout_s - (time.monotonic() - start)))
        remaining = timeout_s - (time.monotonic() - start)
        self._request_rates(max(0.2, min(3.0, remaining)))
        if self.state.flavour is Flavour.ARDUPILOT and self.config.gcs_failsafe:
            self._enable_gcs_failsafe()

    def _wait_clock_rate(self, budget_s: float) -> None:
        """Until the link clock has measured the vehicle's rate (a few hundred ms at most).

        Command retries and timeouts are paced in vehicle time: with the rate still at its
        initial 1.0, a 10x SITL's first commands (rates, arm) would wait 10 vehicle seconds
        for a retry, and ArduCopter disarms 10 s after arming without a take-off.
        """
        deadline = time.monotonic() + max(0.0, budget_s)
        while not self._clock.rate_measured and time.monotonic() < deadline:
            time.sleep(0.01)

    def _enable_gcs_failsafe(self) -> None:
        """Have the vehicle land by itself if we go silent (``failsafe`` module docstring)."""
        sysid, compid = self.io.target()
        try:
            for encode in gcs_failsafe_senders(sysid, compid):
                self.io.send(encode)
        except LinkLost as e:
            logger.warning("%s: GCS failsafe not set: %s", self._uri, e)
            return
        logger.info("%s: GCS failsafe set: land after %.0f s of silence", self._uri,
                    FS_GCS_TIMEOUT_S)  # fmt: skip

    def _request_rates(self, budget_s: float) -> None:
        """SET_MESSAGE_INTERVAL for every configured message, waiting for each ACK."""
        deadline = time.monotonic() + budget_s
        requests = [*self._interval_requests(), self._home_request()]
        for params in requests:
            remaining = deadline - time.monotonic()
            if remaining <= 0.0:
                logger.warning("%s: message-rate requests ran out of time", self._uri)
                return
            command = int(params[0])
            try:
                ack = self.io.command(command, params[1], min(1.0, remaining))
            except LinkTimeout:
                logger.warning("%s: no ACK for %s", self._uri, codec.command_name(command))
                continue
            if not ack.accepted:
                logger.warning(
                    "%s: %s refused: %s",
                    self._uri,
                    codec.command_name(command),
                    codec.result_name(ack.result),
                )

    def _interval_requests(
        self,
    ) -> list[tuple[float, tuple[float, float, float, float, float, float, float]]]:
        out = []
        for name, rate_hz in self.config.message_rates_hz.items():
            msg_id = float(codec.message_id(name))
            out.append(
                (
                    float(M.MAV_CMD_SET_MESSAGE_INTERVAL),
                    (msg_id, 1e6 / rate_hz, 0.0, 0.0, 0.0, 0.0, 0.0),
                )
            )
        return out

    def _home_request(self) -> tuple[float, tuple[float, float, float, float, float, float, float]]:
        # MAV_CMD_GET_HOME_POSITION: older than REQUEST_MESSAGE, but every autopilot answers it.
        return (float(M.MAV_CMD_GET_HOME_POSITION), (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))

    def _request_rates_nowait(self) -> None:
        """Re-request the rates after a reconnect (on the link thread: no ACK waits)."""
        sysid, compid = self.io.target()
        for command, params in self._interval_requests():
            self.io.send(command_sender(sysid, compid, int(command), 0, params))

    def close(self) -> None:
        """Close the link (idempotent)."""
        self.connected = False
        self.io.close()

    def __enter__(self) -> MavlinkVehicle:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def require_link(self, command: str) -> None:
        """Raise unless commands can reach the vehicle now."""
        if not self.connected:
            raise NotConnected(f"{command}: {self._uri} not connected (call connect() first)")
        if self.io.is_lost:
            raise LinkLost(f"{command}: link lost ({self.io.status().detail})")

    def run_command(
        self,
        label: str,
        command: int,
        params: tuple[float, float, float, float, float, float, float],
        timeout_s: float,
        keepalive: Any = None,
        done_anyway: Callable[[Ack], bool] | None = None,
    ) -> Ack:
        """Send a command and raise ``CommandRejected`` with the vehicle's reason if refused.

        ``done_anyway`` may say a refusal means the command took effect (a retry refused
        because its first copy, whose ACK was lost, was carried out).
        """
        self.require_link(label)
        ack = self.io.command(command, params, timeout_s, keepalive)
        if not ack.accepted and not (done_anyway is not None and done_anyway(ack)):
            raise CommandRejected(label, refusal_reason(ack))
        return ack

    def ensure_mode(self, name: str, timeout_s: float, keepalive: Any = None) -> None:
        """Switch to mode ``name`` and wait for the HEARTBEAT to show it.

        Raises:
            CommandRejected: The vehicle refused the mode (with its reason).
            LinkTimeout: The mode did not show up within ``timeout_s``.
        """
        if self.state.snapshot_mode()[0] == name:
            return
        start = time.monotonic()
        main, sub = codec.mode_numbers(self.flavour, name)
        flags = float(M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
        params = (flags, float(main), float(sub), 0.0, 0.0, 0.0, 0.0)
        self.run_command(f"set_mode({name})", M.MAV_CMD_DO_SET_MODE, params, timeout_s, keepalive)
        while self.state.snapshot_mode()[0] != name:
            if time.monotonic() - start > timeout_s:
                shown = self.state.snapshot_mode()[0]
                raise LinkTimeout(
                    f"set_mode({name}): accepted, but the vehicle still shows {shown}"
                )
            if keepalive is not None:
                keepalive()
            time.sleep(0.02)


def refusal_reason(ack: Ack) -> str:
    """The vehicle's words for a refusal: its STATUSTEXTs, then the MAV_RESULT."""
    texts = [t.text for t in ack.texts if t.severity <= 6]
    result = codec.result_name(ack.result)
    return f"{'; '.join(texts)} ({result})" if texts else result


def _hint(kind: str) -> str:
    return {
        "udpin": "is the autopilot sending to this address and port?",
        "udpout": "is the autopilot listening on that host and port?",
        "tcp": "the TCP connection opened but nothing spoke MAVLink",
        "serial": "check the baud rate and the wiring",
    }[kind]


class _MavLink:
    def __init__(self, vehicle: MavlinkVehicle) -> None:
        self._v = vehicle

    def status(self) -> LinkStatus:
        return self._v.io.status()

    def readiness(self) -> Readiness:
        v = self._v
        if v.io.is_lost:
            missing = [f"the link ({v.io.status().detail})"]
        elif not v.connected:
            missing = ["connect()"]
        else:
            missing = v.state.waiting_for(v.config.position_timeout_s)
        return Readiness(not missing, tuple(missing), v.clock.now_s())

    def wait_ready(self, timeout_s: float) -> None:
        start = time.monotonic()
        next_log = start + 5.0
        while True:
            ready = self.readiness()
            if ready.ready:
                return
            self._v.require_link("wait_ready()")
            now = time.monotonic()
            if now - start > timeout_s:
                missing = ", ".join(ready.waiting_for)
                raise NotReady(f"vehicle not ready after {timeout_s:.1f} s: waiting for {missing}")
            if now >= next_log:
                logger.info("%s: waiting for %s", self._v.info.uri, ", ".join(ready.waiting_for))
                next_log = now + 5.0
            time.sleep(0.05)

    def poll_events(self) -> list[LinkEvent]:
        return self._v.events.drain()

    def stats(self) -> dict[str, int]:
        """Link statistics: dropped inbound packets by kind (see ``MavlinkLink.rx_stats``)."""
        return self._v.io.rx_stats()


class _MavActions:
    def __init__(self, vehicle: MavlinkVehicle) -> None:
        self._v = vehicle

    def arm(self, timeout_s: float = 5.0) -> None:
        v = self._v
        v.require_link("arm()")
        if v.flavour is Flavour.ARDUPILOT:
            try:
                v.ensure_mode("GUIDED", timeout_s)
            except CommandRejected as e:
                raise CommandRejected("arm()", f"GUIDED refused: {e.reason}") from e
        params = (1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        v.run_command("arm()", M.MAV_CMD_COMPONENT_ARM_DISARM, params, timeout_s)

    def disarm(self, timeout_s: float = 5.0, force: bool = False) -> None:
        params = (0.0, FORCE_DISARM_MAGIC if force else 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        self._v.offboard.deactivate()
        self._v.run_command("disarm()", M.MAV_CMD_COMPONENT_ARM_DISARM, params, timeout_s)

    def takeoff(self, height_m: float, timeout_s: float = 5.0) -> None:
        v = self._v
        label = f"takeoff({height_m:.2f})"
        v.require_link(label)
        if v.flavour is Flavour.ARDUPILOT:
            v.ensure_mode("GUIDED", timeout_s)
            altitude = height_m
        else:
            home = v.state.home_amsl_m
            if home is None:
                raise CommandRejected(label, "home altitude unknown (no HOME_POSITION yet)")
            altitude = home + height_m
        params = (0.0, 0.0, 0.0, _NAN, _NAN, _NAN, altitude)
        # A refused retry of a take-off whose first ACK was lost: the vehicle took the first
        # copy and refuses the second ("already flying"). That is the take-off.
        v.run_command(label, M.MAV_CMD_NAV_TAKEOFF, params, timeout_s,
                      done_anyway=lambda ack: ack.sends > 1 and _taking_off(v))  # fmt: skip

    def land(self, timeout_s: float = 5.0) -> None:
        v = self._v
        v.offboard.deactivate()
        here = 0.0 if v.flavour is Flavour.ARDUPILOT else _NAN  # ArduPilot: lat/lon 0 = here
        params = (0.0, 0.0, 0.0, _NAN, here, here, 0.0)
        v.run_command("land()", M.MAV_CMD_NAV_LAND, params, timeout_s)

    def hold(self, timeout_s: float = 5.0) -> None:
        v = self._v
        v.require_link("hold()")
        v.offboard.deactivate()
        pose = v.store.pose()
        if v.flavour is Flavour.ARDUPILOT and pose is not None:
            # ArduCopter's LOITER flies the RC sticks: with no pilot (offboard flight, or
            # SITL's default RC with the throttle at its minimum) it descends. GUIDED holds
            # a position target for ever, so hold where the vehicle is, in GUIDED.
            v.ensure_mode("GUIDED", timeout_s)
            v.offboard.transmit(Setpoint(pose.x, pose.y, pose.z, pose.yaw))
            return
        v.ensure_mode(HOLD_MODE[v.flavour], timeout_s)


def _taking_off(vehicle: MavlinkVehicle) -> bool:
    """Whether the vehicle says it left the ground (EXTENDED_SYS_STATE), or climbs."""
    state = vehicle.store.state()
    if state is not None and state.phase in (FlightPhase.TAKING_OFF, FlightPhase.IN_AIR):
        return vehicle.state.has_landed_state
    pose = vehicle.store.pose()
    return state is not None and state.armed and pose is not None and pose.z > _CLIMBING_M


def offboard_mode(vehicle: MavlinkVehicle) -> str:
    """The vehicle's offboard mode name (GUIDED or OFFBOARD)."""
    return OFFBOARD_MODE[vehicle.flavour]


__all__ = ["MavlinkVehicle", "TransportError", "offboard_mode", "refusal_reason"]
