"""The ``Vehicle`` interface: a vehicle is a set of small capabilities.

A ``Vehicle`` exposes

* ``link``: link state and health, readiness to fly, and an event queue (link lost, link
  quality low, vehicle messages) that the executive drains on each tick;
* ``action``: arm, disarm, take off, land, hold (each waits for the vehicle's answer, bounded
  by ``timeout_s``; completion is observed through telemetry);
* ``offboard``: a setpoint stream driven by the executive's tick. A bridge sends exactly one
  setpoint per ``send()`` and never resends on its own: when the executive stops ticking, the
  vehicle's own setpoint watchdog (PX4 offboard loss, Crazyflie commander watchdog, ArduPilot
  guided timeout) is what acts;
* ``telemetry``: latest-value snapshots (pose, velocity, ranges, battery, flight state), each
  carrying its ``timestamp_s`` on ``Vehicle.clock`` so the caller sees how stale it is;
* ``mocap``: external pose input (motion capture) for vehicles without their own positioning.

Frames and units are those of ``flightstack.core.types``: ENU world, FLU body, SI units.
Bridges (threads, sockets, protocol libraries) live in ``firmware_bridge``; nothing above a
bridge sees callbacks or threads.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from types import TracebackType
from typing import Protocol, runtime_checkable

from flightstack.core.types import Pose, RangeScan, Setpoint, Twist


class LinkState(enum.Enum):
    """Where a link stands."""

    DISCONNECTED = "disconnected"
    CONNECTING = "connecting"
    CONNECTED = "connected"
    DEGRADED = "degraded"
    LOST = "lost"
    CLOSED = "closed"


class LinkEventKind(enum.Enum):
    """What happened on a link."""

    CONNECTED = "connected"
    QUALITY_LOW = "quality_low"
    QUALITY_RESTORED = "quality_restored"
    LOST = "lost"
    RECONNECTED = "reconnected"
    VEHICLE_MESSAGE = "vehicle_message"
    FAILSAFE = "failsafe"


@dataclass(frozen=True, slots=True)
class LinkEvent:
    """One link event.

    Attributes:
        kind: What happened.
        time_s: When, on ``Vehicle.clock``, s.
        detail: Human-readable detail (the vehicle's text for ``VEHICLE_MESSAGE``).
        severity: MAVLink-style severity 0 (emergency) .. 7 (debug); 6 (info) by default.
    """

    kind: LinkEventKind
    time_s: float
    detail: str = ""
    severity: int = 6


@dataclass(frozen=True, slots=True)
class LinkStatus:
    """A snapshot of link health.

    Attributes:
        state: Link state.
        quality: Link quality in [0, 1] (radio ack rate), ``None`` when the link has no measure.
        last_rx_s: Time of the last packet received, on ``Vehicle.clock``, s; ``None`` if never.
        detail: Why the link is in this state (e.g. "no heartbeat for 1.6 s").
        timestamp_s: Time of this snapshot, s.
    """

    state: LinkState
    quality: float | None = None
    last_rx_s: float | None = None
    detail: str = ""
    timestamp_s: float = 0.0

    @property
    def is_up(self) -> bool:
        """True when commands can reach the vehicle (connected or degraded)."""
        return self.state in (LinkState.CONNECTED, LinkState.DEGRADED)


@dataclass(frozen=True, slots=True)
class Readiness:
    """Whether the vehicle can fly now, and if not, what it still waits for.

    Attributes:
        ready: True when arming and taking off can be attempted.
        waiting_for: Human-readable missing conditions, e.g. ("position estimate (EKF)",).
        timestamp_s: Time of this snapshot, s.
    """

    ready: bool
    waiting_for: tuple[str, ...] = ()
    timestamp_s: float = 0.0


class FlightPhase(enum.Enum):
    """The vehicle's own view of whether it is flying."""

    UNKNOWN = "unknown"
    ON_GROUND = "on_ground"
    TAKING_OFF = "taking_off"
    IN_AIR = "in_air"
    LANDING = "landing"


@dataclass(frozen=True, slots=True)
class VehicleState:
    """Armed and flying state as the vehicle reports it.

    Attributes:
        armed: Motors armed.
        phase: On ground, taking off, in air or landing.
        mode: The vehicle's flight-mode name (e.g. "GUIDED", "OFFBOARD", "HL", "FAILSAFE").
        timestamp_s: Time of validity, on ``Vehicle.clock``, s.
        can_arm: The vehicle's own pre-arm verdict, ``None`` when it does not report one.
    """

    armed: bool
    phase: FlightPhase
    mode: str = ""
    timestamp_s: float = 0.0
    can_arm: bool | None = None

    @property
    def is_flying(self) -> bool:
        """True while taking off, in the air or landing."""
        return self.phase in (FlightPhase.TAKING_OFF, FlightPhase.IN_AIR, FlightPhase.LANDING)


class BatteryLevel(enum.Enum):
    """Coarse battery level."""

    UNKNOWN = "unknown"
    OK = "ok"
    LOW = "low"
    CRITICAL = "critical"


@dataclass(frozen=True, slots=True)
class BatteryState:
    """Battery snapshot.

    Attributes:
        voltage_v: Pack voltage, V.
        remaining_frac: State of charge in [0, 1], ``None`` if unknown.
        level: Coarse level (the vehicle's own, or derived from the voltage).
        timestamp_s: Time of validity, on ``Vehicle.clock``, s.
    """

    voltage_v: float
    remaining_frac: float | None = None
    level: BatteryLevel = BatteryLevel.UNKNOWN
    timestamp_s: float = 0.0


@dataclass(frozen=True, slots=True)
class VehicleInfo:
    """What is connected.

    Attributes:
        protocol: "fake", "mavlink" or "crazyflie".
        autopilot: "fake", "ardupilot", "px4", "crazyflie" or "unknown".
        uri: The link URI the vehicle was opened with.
        has_rangefinders: True when the vehicle reports range beams, ``None`` before connect.
        setpoint_min_rate_hz: The setpoint rate the vehicle's watchdog needs, Hz.
        description: Free text (firmware, vehicle type).
    """

    protocol: str
    autopilot: str
    uri: str
    has_rangefinders: bool | None = None
    setpoint_min_rate_hz: float = 10.0
    description: str = ""


@dataclass(frozen=True, slots=True)
class SetpointStats:
    """What the offboard stream has actually sent.

    Attributes:
        sent: Setpoints sent since the stream started.
        rate_hz: Mean rate over the recent window, on ``Vehicle.clock``, Hz (0 when < 2 sent).
        max_gap_s: Largest gap between consecutive setpoints in that window, s.
        last_sent_s: Time of the last setpoint, on ``Vehicle.clock``, s; ``None`` if none.
    """

    sent: int = 0
    rate_hz: float = 0.0
    max_gap_s: float = 0.0
    last_sent_s: float | None = None


class VehicleClock(Protocol):
    """The clock telemetry timestamps are on: vehicle time (SITL may run faster than real)."""

    def now_s(self) -> float:
        """Current vehicle time, s."""
        ...

    def sleep_s(self, dt_s: float) -> None:
        """Block until the vehicle clock has advanced by ``dt_s`` seconds (>= 0).

        A manual (test) clock advances itself; a bridge's clock sleeps host time scaled by the
        vehicle's measured time rate.
        """
        ...


class Link(Protocol):
    """Link state, health and readiness."""

    def status(self) -> LinkStatus:
        """The current link status."""
        ...

    def readiness(self) -> Readiness:
        """Whether the vehicle can fly now, and what it still waits for."""
        ...

    def wait_ready(self, timeout_s: float) -> None:
        """Block until ``readiness().ready``.

        Raises:
            NotReady: Not ready within ``timeout_s``; the message lists what is missing.
            LinkLost: The link went down while waiting.
        """
        ...

    def poll_events(self) -> list[LinkEvent]:
        """Drain and return the events queued since the last call, oldest first."""
        ...


class Actions(Protocol):
    """Discrete commands; each waits for the vehicle's answer, not for the manoeuvre to end."""

    def arm(self, timeout_s: float = 5.0) -> None:
        """Arm the motors.

        Raises:
            CommandRejected: The vehicle refused; ``reason`` carries its words.
            LinkTimeout: No answer within ``timeout_s``.
        """
        ...

    def disarm(self, timeout_s: float = 5.0, force: bool = False) -> None:
        """Disarm (``force`` also in the air, which drops the vehicle)."""
        ...

    def takeoff(self, height_m: float, timeout_s: float = 5.0) -> None:
        """Start a climb to ``height_m`` above the take-off point, m."""
        ...

    def land(self, timeout_s: float = 5.0) -> None:
        """Start landing where the vehicle is."""
        ...

    def hold(self, timeout_s: float = 5.0) -> None:
        """Stop and hold the current position with the vehicle's own controller."""
        ...


class Offboard(Protocol):
    """A setpoint stream driven by the caller's tick."""

    def start(self, setpoint: Setpoint, timeout_s: float = 5.0) -> None:
        """Enter offboard control with an initial setpoint (switches mode where needed)."""
        ...

    def send(self, setpoint: Setpoint) -> None:
        """Send one setpoint now (non-blocking); call it on every tick at the vehicle's rate.

        Raises:
            NotConnected: ``start()`` was not called, or ``stop()`` was.
            LinkLost: The link is known to be down.
        """
        ...

    def stop(self) -> None:
        """Stop streaming and hand control back to the vehicle (it holds position)."""
        ...

    @property
    def is_active(self) -> bool:
        """True between ``start()`` and ``stop()``."""
        ...

    def stats(self) -> SetpointStats:
        """What the stream has sent so far."""
        ...


class Telemetry(Protocol):
    """Latest-value snapshots; ``None`` until the first sample arrived."""

    def pose(self) -> Pose | None:
        """Estimated pose, ENU world frame."""
        ...

    def velocity(self) -> Twist | None:
        """Estimated velocity, ENU world frame."""
        ...

    def ranges(self) -> RangeScan | None:
        """Latest rangefinder beams, body frame; ``None`` without rangefinders."""
        ...

    def new_ranges(self) -> list[RangeScan]:
        """Every scan received since the last call, oldest first (bounded).

        For mapping, which must not skip the scans that arrived between two reads.
        """
        ...

    def battery(self) -> BatteryState | None:
        """Battery state."""
        ...

    def state(self) -> VehicleState | None:
        """Armed / flying state."""
        ...


class ExternalPoseInput(Protocol):
    """External (motion-capture) pose input to the vehicle's estimator."""

    def send_external_pose(self, pose: Pose) -> None:
        """Forward one measured pose, ENU world frame (non-blocking)."""
        ...


@runtime_checkable
class Vehicle(Protocol):
    """A vehicle: connection lifecycle plus its capabilities."""

    @property
    def info(self) -> VehicleInfo:
        """What is connected."""
        ...

    @property
    def clock(self) -> VehicleClock:
        """The clock every timestamp of this vehicle is on."""
        ...

    @property
    def link(self) -> Link:
        """Link state and health."""
        ...

    @property
    def action(self) -> Actions:
        """Discrete commands."""
        ...

    @property
    def offboard(self) -> Offboard:
        """The setpoint stream."""
        ...

    @property
    def telemetry(self) -> Telemetry:
        """Latest-value telemetry."""
        ...

    @property
    def mocap(self) -> ExternalPoseInput:
        """External pose input."""
        ...

    def connect(self, timeout_s: float = 10.0) -> None:
        """Open the link and wait for the vehicle to answer.

        Raises:
            ConnectFailed: The link cannot be opened.
            LinkTimeout: The vehicle did not answer within ``timeout_s``.
        """
        ...

    def close(self) -> None:
        """Close the link and stop the bridge's threads (idempotent, bounded in time)."""
        ...

    def __enter__(self) -> Vehicle: ...

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None: ...
