"""Link-test checks: configuration, results, pacing and scan helpers.

The sequence itself is in ``linktest_sequence``; this module holds what it reports and uses.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TypeVar

import numpy as np

from flightstack.core.errors import ConfigError, FlightstackError
from flightstack.core.types import Pose, RangeScan, Setpoint
from flightstack.transport.errors import LinkLost
from flightstack.transport.vehicle import LinkEventKind, Vehicle

_T = TypeVar("_T")

WorldModel = Callable[[Pose], RangeScan]
"""The scan an ideal sensor would read at a pose (body-frame beams, same angles)."""


class CheckStatus(enum.Enum):
    """Result of one check."""

    PASS = "pass"
    FAIL = "fail"
    SKIP = "skip"
    NOT_RUN = "not run"


@dataclass(frozen=True)
class CheckResult:
    """One line of the report.

    Attributes:
        name: Check name.
        status: Pass, fail, skip or not run.
        detail: What was measured, or why it failed.
        duration_s: Time the check took on the vehicle clock, s.
    """

    name: str
    status: CheckStatus
    detail: str = ""
    duration_s: float = 0.0


@dataclass(frozen=True)
class LinktestConfig:
    """Parameters of the sequence (defaults: the issue's pre-flight check).

    Attributes:
        takeoff_height_m: Take-off height, m.
        hold_s: Hold duration, s.
        hold_tolerance_m: Allowed 3D deviation from the hold point, m.
        move_m: Length of the move, m.
        move_speed_m_s: Speed of the setpoint ramp, m/s.
        arrive_tolerance_m: Arrival tolerance, m.
        arrive_settle_s: How long the vehicle must stay within tolerance to count as arrived, s.
        clearance_margin_m: Required free range beyond the move in the chosen direction, m.
        range_tolerance_m: Allowed range error against the world, m.
        tick_hz: Setpoint rate of this loop, Hz.
        stale_s: Telemetry older than this fails the step, s.
        ready_timeout_s: Time allowed to become ready to fly, s.
        step_timeout_s: Time allowed for each flight step beyond its nominal duration, s.
        latency_threshold_m: Distance along the move used to measure latency, m.
        max_latency_s: Latency above this fails, s.
        max_setpoint_gap_s: A gap between setpoints above this fails, s.
    """

    takeoff_height_m: float = 1.0
    hold_s: float = 5.0
    hold_tolerance_m: float = 0.1
    move_m: float = 1.0
    move_speed_m_s: float = 0.5
    arrive_tolerance_m: float = 0.1
    arrive_settle_s: float = 0.5
    clearance_margin_m: float = 0.3
    range_tolerance_m: float = 0.15
    tick_hz: float = 30.0
    stale_s: float = 1.0
    ready_timeout_s: float = 60.0
    step_timeout_s: float = 15.0
    latency_threshold_m: float = 0.05
    max_latency_s: float = 1.0
    max_setpoint_gap_s: float = 0.5

    def __post_init__(self) -> None:
        """Validate: every value must be positive and finite."""
        for name, value in self.__dict__.items():
            if not (isinstance(value, float | int) and math.isfinite(value) and value > 0):
                raise ConfigError(f"LinktestConfig.{name} must be a positive number, got {value}")
        if self.latency_threshold_m >= self.move_m:
            raise ConfigError("LinktestConfig.latency_threshold_m must be < move_m")


@dataclass
class SequenceOutcome:
    """Checks and measurements of one run.

    Attributes:
        checks: One result per step, in order.
        setpoint_rate_hz: Mean setpoint rate over the stream, Hz (None if not streamed).
        setpoint_max_gap_s: Largest gap between setpoints, s.
        latency_s: Setpoint-to-telemetry latency, s (None if not measured).
        messages: Vehicle messages and failsafe notices seen during the run.
        protocol: The vehicle's protocol.
        autopilot: The vehicle's autopilot.
    """

    checks: list[CheckResult] = field(default_factory=list)
    setpoint_rate_hz: float | None = None
    setpoint_max_gap_s: float | None = None
    latency_s: float | None = None
    messages: list[str] = field(default_factory=list)
    protocol: str = ""
    autopilot: str = ""

    @property
    def passed(self) -> bool:
        """True when every check passed or was skipped."""
        return all(c.status in (CheckStatus.PASS, CheckStatus.SKIP) for c in self.checks)


class StepFailed(FlightstackError):
    """A linktest step did not meet its criterion (the message says how)."""


class Ticker:
    """Paces a loop at a fixed rate on the vehicle clock and watches the link."""

    def __init__(self, vehicle: Vehicle, rate_hz: float, messages: list[str]) -> None:
        self._vehicle = vehicle
        self._period_s = 1.0 / rate_hz
        self._next_s: float | None = None
        self._messages = messages

    def tick(self) -> float:
        """Wait for the next tick, drain link events, and return the vehicle time.

        Raises:
            LinkLost: The vehicle reported the link lost.
        """
        clock = self._vehicle.clock
        now = clock.now_s()
        if self._next_s is not None and self._next_s > now:
            clock.sleep_s(self._next_s - now)
            now = clock.now_s()
        self._next_s = max(now, (self._next_s or now)) + self._period_s
        for event in self._vehicle.link.poll_events():
            if event.kind is LinkEventKind.LOST:
                raise LinkLost(f"link lost at t={event.time_s:.2f} s: {event.detail}")
            if event.detail:
                self._messages.append(f"[{event.time_s:8.2f}] {event.kind.value}: {event.detail}")
        return now

    def restart(self) -> None:
        """Forget the schedule (after a blocking call)."""
        self._next_s = None


def beam_name(angle_rad: float) -> str:
    """Name a body-frame beam: front, left, back, right, or its angle in degrees."""
    names = {0: "front", 90: "left", 180: "back", -180: "back", -90: "right"}
    degrees = math.degrees(math.atan2(math.sin(angle_rad), math.cos(angle_rad)))
    for deg, name in names.items():
        if abs(degrees - deg) < 5.0:
            return name
    return f"{degrees:+.0f} deg"


def describe_scan(scan: RangeScan) -> str:
    """One-line summary of a scan, e.g. ``front 1.23 m, left no hit (> 4.0 m)``."""
    parts = []
    for angle, r, hit, ok in zip(scan.angles_rad, scan.ranges_m, scan.hit, scan.valid, strict=True):
        name = beam_name(float(angle))
        if not ok:
            parts.append(f"{name} invalid")
        elif hit:
            parts.append(f"{name} {float(r):.2f} m")
        else:
            parts.append(f"{name} no hit (> {scan.max_range_m:.1f} m)")
    return ", ".join(parts)


def open_ranges(scan: RangeScan) -> np.ndarray:
    """Free distance per beam, m: the range for hits, max range for no hit, -1 for invalid."""
    free = np.where(scan.hit, scan.ranges_m, scan.max_range_m)
    return np.where(scan.valid, free, -1.0)


__all__ = [
    "CheckResult",
    "CheckStatus",
    "LinktestConfig",
    "SequenceOutcome",
    "StepFailed",
    "Ticker",
    "WorldModel",
    "beam_name",
    "describe_scan",
    "open_ranges",
]


def _match(angle: float, angles: np.ndarray) -> int | None:
    """Index of the beam in ``angles`` within 5 degrees of ``angle``."""
    diff = np.abs(np.angle(np.exp(1j * (angles - angle))))
    best = int(np.argmin(diff)) if diff.size else -1
    return best if best >= 0 and diff[best] < math.radians(5.0) else None


def check_against_world(
    measured: RangeScan, expected: RangeScan, tolerance_m: float
) -> tuple[CheckStatus, str]:
    """Compare each valid beam with the world's ideal reading at the same pose.

    A beam passes when both hit within ``tolerance_m``, when neither hits, or when the world's
    obstacle sits at the sensor's range limit (within tolerance).
    """
    errors: list[str] = []
    compared = 0
    worst = 0.0
    limit = measured.max_range_m - tolerance_m
    for i, angle in enumerate(measured.angles_rad):
        j = _match(float(angle), expected.angles_rad)
        if not measured.valid[i] or j is None or not expected.valid[j]:
            continue
        compared += 1
        name = beam_name(float(angle))
        r, e = float(measured.ranges_m[i]), float(expected.ranges_m[j])
        m_hit, e_hit = bool(measured.hit[i]), bool(expected.hit[j]) and e < measured.max_range_m
        if m_hit and e_hit:
            worst = max(worst, abs(r - e))
            if abs(r - e) > tolerance_m:
                errors.append(f"{name} reads {r:.2f} m, world {e:.2f} m")
        elif m_hit != e_hit and not ((e_hit and e >= limit) or (m_hit and r >= limit)):
            seen = f"{r:.2f} m" if m_hit else "no hit"
            truth = f"{e:.2f} m" if e_hit else "no hit"
            errors.append(f"{name} reads {seen}, world {truth}")
    if compared == 0:
        raise StepFailed("no beam could be compared with the world")
    if errors:
        raise StepFailed("; ".join(errors))
    return CheckStatus.PASS, f"{compared} beams match the world (worst error {worst:.3f} m)"


def check_self_consistent(
    before: RangeScan, before_pose: Pose, after: RangeScan, after_pose: Pose, tolerance_m: float
) -> tuple[CheckStatus, str]:
    """Without a world model: beams along the move must change by the distance moved.

    A beam parallel to the move (within 0.1 m laterally) that hit an obstacle before must read
    the old range minus the displacement along it; one pointing away from the move that saw
    nothing must still see nothing.
    """
    dx, dy = after_pose.x - before_pose.x, after_pose.y - before_pose.y
    checked: list[str] = []
    for i, angle in enumerate(after.angles_rad):
        j = _match(float(angle), before.angles_rad)
        if j is None or not after.valid[i] or not before.valid[j]:
            continue
        heading = after_pose.yaw + float(angle)
        along = dx * math.cos(heading) + dy * math.sin(heading)
        lateral = abs(-dx * math.sin(heading) + dy * math.cos(heading))
        if lateral > 0.1:
            continue
        name = beam_name(float(angle))
        r0, r1 = float(before.ranges_m[j]), float(after.ranges_m[i])
        if before.hit[j] and r0 - along < after.max_range_m - tolerance_m:
            if not after.hit[i] or abs(r1 - (r0 - along)) > tolerance_m:
                seen = f"{r1:.2f} m" if after.hit[i] else "no hit"
                raise StepFailed(f"{name}: {r0:.2f} m before, moved {along:.2f} m, reads {seen}")
            checked.append(f"{name} {r0:.2f} -> {r1:.2f} m")
        elif not before.hit[j] and along < 0.0:
            if after.hit[i] and r1 < after.max_range_m - tolerance_m:
                raise StepFailed(f"{name}: saw nothing before, reads {r1:.2f} m after moving away")
            checked.append(f"{name} still no hit")
    if not checked:
        return CheckStatus.PASS, "readings fresh; no beam verifiable along the move axis"
    return CheckStatus.PASS, "consistent with the move: " + ", ".join(checked)


class Settle:
    """True once a condition has held continuously for ``settle_s`` (on pose timestamps)."""

    def __init__(self, settle_s: float) -> None:
        self._settle_s = settle_s
        self._since: float | None = None

    def update(self, ok: bool, pose: Pose) -> bool:
        """Feed one observation; True once ``ok`` has held for ``settle_s`` of pose time."""
        if not ok:
            self._since = None
            return False
        if self._since is None:
            self._since = pose.timestamp_s
        return pose.timestamp_s - self._since >= self._settle_s


def setpoint_distance(pose: Pose, sp: Setpoint) -> float:
    """3D distance from a pose to a setpoint's position, m."""
    return math.sqrt((pose.x - sp.x) ** 2 + (pose.y - sp.y) ** 2 + (pose.z - sp.z) ** 2)


def required(value: _T | None, what: str) -> _T:
    """``value``, or StepFailed when an earlier step did not produce it."""
    if value is None:
        raise StepFailed(f"{what} unknown (an earlier step did not set it)")
    return value
