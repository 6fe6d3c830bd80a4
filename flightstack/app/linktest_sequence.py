"""The link-test flight sequence, run against any ``Vehicle`` (the contract suite reuses it).

connect -> ready -> telemetry -> arm -> take off to 1 m -> hold within 0.1 m for 5 s ->
read ranges, pick the most open direction -> move 1 m there and arrive within 0.1 m ->
ranges consistent with the world -> setpoint stream rate -> setpoint-to-telemetry latency ->
land -> disarm.

Everything runs on ``vehicle.clock`` (vehicle time: a SITL at N x real time runs the sequence
N x faster). Setpoints are sent by this loop's tick only, one per tick. A failed step lands the
vehicle (when it was armed) and marks the remaining flight steps "not run". On a vehicle
without rangefinders the range steps are SKIP and the move goes along the vehicle's heading.

Latency is measured on the move's setpoint ramp: from the setpoint passing
``latency_threshold_m`` along the path to the first telemetry pose (by its own timestamp)
passing the same distance, so it includes transport, estimator and control lag.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np

from flightstack.app.linktest_checks import (
    CheckResult,
    CheckStatus,
    LinktestConfig,
    SequenceOutcome,
    Settle,
    StepFailed,
    Ticker,
    WorldModel,
    beam_name,
    check_against_world,
    check_self_consistent,
    describe_scan,
    open_ranges,
    required,
    setpoint_distance,
)
from flightstack.core.errors import FlightstackError
from flightstack.core.types import Pose, RangeScan, Setpoint
from flightstack.transport.vehicle import FlightPhase, Vehicle

Step = Callable[[], tuple[CheckStatus, str]]
_LAND_STEPS = ("land", "disarm")


def run_sequence(
    vehicle: Vehicle,
    config: LinktestConfig | None = None,
    *,
    world: WorldModel | None = None,
    connect_timeout_s: float = 10.0,
) -> SequenceOutcome:
    """Fly the link-test sequence on an unconnected ``vehicle`` and report every check.

    Args:
        vehicle: The vehicle (``connect()`` is the first step).
        config: Sequence parameters.
        world: Ground truth for the range check; without it the ranges are checked for
            self-consistency along the move.
        connect_timeout_s: Connect timeout, s.

    Returns:
        The outcome; the vehicle is left connected (the caller closes it).
    """
    steps = SequenceSteps(vehicle, config or LinktestConfig(), world, connect_timeout_s)
    outcome = SequenceOutcome()
    failed = False
    for name, step in steps.steps():
        if failed and (name not in _LAND_STEPS or not steps.armed_once):
            outcome.checks.append(CheckResult(name, CheckStatus.NOT_RUN, "earlier step failed"))
            continue
        # The vehicle clock starts with the link, so the connect step is timed on the host.
        now = time.monotonic if name == "connect" else vehicle.clock.now_s
        t0 = now()
        try:
            status, detail = step()
        except FlightstackError as e:
            status, detail = CheckStatus.FAIL, f"{type(e).__name__}: {e}"
        outcome.checks.append(CheckResult(name, status, detail, now() - t0))
        failed = failed or status is CheckStatus.FAIL
    outcome.setpoint_rate_hz, outcome.setpoint_max_gap_s = steps.stream_rate()
    outcome.latency_s = steps.latency_s
    outcome.messages = steps.messages
    outcome.protocol, outcome.autopilot = vehicle.info.protocol, vehicle.info.autopilot
    return outcome


class SequenceSteps:
    """The steps of one run and the state they share (hold point, move direction, scans)."""

    def __init__(
        self,
        vehicle: Vehicle,
        config: LinktestConfig,
        world: WorldModel | None,
        connect_timeout_s: float,
    ) -> None:
        self.v = vehicle
        self.cfg = config
        self.world = world
        self.connect_timeout_s = connect_timeout_s
        self.messages: list[str] = []
        self.ticker = Ticker(vehicle, config.tick_hz, self.messages)
        self.armed_once = False
        self.latency_s: float | None = None
        self._sent_s: list[float] = []
        self._hold: Setpoint | None = None
        self._goal: Setpoint | None = None
        self._move_heading: float | None = None
        self._scan_before: tuple[Pose, RangeScan] | None = None

    def steps(self) -> list[tuple[str, Step]]:
        """The named steps, in order."""
        return [
            ("connect", self.connect),
            ("ready", self.ready),
            ("telemetry", self.telemetry),
            ("arm", self.arm),
            ("takeoff", self.takeoff),
            ("hold", self.hold),
            ("ranges", self.ranges),
            ("move", self.move),
            ("ranges_consistent", self.ranges_consistent),
            ("setpoint_stream", self.setpoint_stream),
            ("latency", self.latency),
            ("land", self.land),
            ("disarm", self.disarm),
        ]

    def stream_rate(self) -> tuple[float | None, float | None]:
        """Mean rate (Hz) and largest gap (s) of the setpoints this run sent."""
        times = self._sent_s
        if len(times) < 2 or times[-1] <= times[0]:
            return None, None
        gaps = np.diff(np.asarray(times))
        return (len(times) - 1) / (times[-1] - times[0]), float(gaps.max())

    def _pose(self) -> Pose:
        """A fresh pose, or StepFailed saying how stale it is."""
        pose = self.v.telemetry.pose()
        now = self.v.clock.now_s()
        if pose is None:
            raise StepFailed("no pose telemetry")
        if now - pose.timestamp_s > self.cfg.stale_s:
            raise StepFailed(
                f"pose telemetry stale: last sample {now - pose.timestamp_s:.2f} s old"
            )
        return pose

    def _send(self, setpoint: Setpoint, now: float) -> None:
        self.v.offboard.send(setpoint)
        self._sent_s.append(now)

    def _wait(self, done: Callable[[], bool], timeout_s: float, what: str) -> float:
        """Tick (without setpoints) until ``done()``; returns the time it took."""
        t0 = self.ticker.tick()
        now = t0
        while not done():
            if now - t0 > timeout_s:
                raise StepFailed(f"{what} not reached within {timeout_s:.1f} s")
            now = self.ticker.tick()
        return now - t0

    def _stream(
        self, target: Callable[[float], Setpoint], done: Callable[[float], bool], timeout_s: float
    ) -> float:
        """Send ``target(t)`` every tick until ``done(t)``; returns the time it took."""
        t0 = self.ticker.tick()
        now = t0
        while True:
            self._send(target(now), now)
            if done(now):
                return now - t0
            if now - t0 > timeout_s:
                raise StepFailed(f"not reached within {timeout_s:.1f} s")
            now = self.ticker.tick()

    def connect(self) -> tuple[CheckStatus, str]:
        """Open the link."""
        self.v.connect(timeout_s=self.connect_timeout_s)
        self.ticker.restart()
        info = self.v.info
        return CheckStatus.PASS, f"{info.protocol} link to {info.autopilot} ({info.description})"

    def ready(self) -> tuple[CheckStatus, str]:
        """Wait until the vehicle can fly."""
        t0 = self.v.clock.now_s()
        self.v.link.wait_ready(self.cfg.ready_timeout_s)
        self.ticker.restart()
        return CheckStatus.PASS, f"ready after {self.v.clock.now_s() - t0:.1f} s"

    def telemetry(self) -> tuple[CheckStatus, str]:
        """Pose and state arrive and are fresh."""

        def fresh() -> bool:
            pose, state = self.v.telemetry.pose(), self.v.telemetry.state()
            now = self.v.clock.now_s()
            return (
                pose is not None
                and state is not None
                and now - pose.timestamp_s <= self.cfg.stale_s
                and now - state.timestamp_s <= self.cfg.stale_s
            )

        self._wait(fresh, 5.0, "fresh pose and state telemetry")
        pose = self._pose()
        battery = self.v.telemetry.battery()
        volts = "no battery telemetry" if battery is None else f"battery {battery.voltage_v:.2f} V"
        age = self.v.clock.now_s() - pose.timestamp_s
        return (
            CheckStatus.PASS,
            f"pose ({pose.x:.2f}, {pose.y:.2f}, {pose.z:.2f}) m, {age * 1e3:.0f} ms old; {volts}",
        )

    def arm(self) -> tuple[CheckStatus, str]:
        """Arm and see the armed state in telemetry."""
        self.v.action.arm(timeout_s=5.0)
        self.ticker.restart()
        self.armed_once = True

        def armed() -> bool:
            state = self.v.telemetry.state()
            return state is not None and state.armed

        took = self._wait(armed, 3.0, "armed state in telemetry")
        return CheckStatus.PASS, f"armed (telemetry confirmed after {took:.2f} s)"

    def takeoff(self) -> tuple[CheckStatus, str]:
        """Take off and settle at the take-off height."""
        height = self.cfg.takeoff_height_m
        start = self._pose()
        self.v.action.takeoff(height, timeout_s=5.0)
        self.ticker.restart()
        settle = Settle(self.cfg.arrive_settle_s)

        def at_height() -> bool:
            pose = self._pose()
            return settle.update(abs(pose.z - height) <= self.cfg.hold_tolerance_m, pose)

        took = self._wait(at_height, self.cfg.step_timeout_s, f"height {height:.2f} m")
        self._hold = Setpoint(start.x, start.y, height, yaw=start.yaw)
        return CheckStatus.PASS, f"at {self._pose().z:.2f} m after {took:.1f} s"

    def hold(self) -> tuple[CheckStatus, str]:
        """Stream the hold point and stay within tolerance for ``hold_s``."""
        hold = required(self._hold, "hold point")
        self.v.offboard.start(hold, timeout_s=5.0)
        self.ticker.restart()
        tol = self.cfg.hold_tolerance_m
        settle = Settle(self.cfg.arrive_settle_s)

        def settled(_now: float) -> bool:
            pose = self._pose()
            return settle.update(setpoint_distance(pose, hold) <= tol, pose)

        self._stream(lambda _t: hold, settled, self.cfg.step_timeout_s)
        worst = 0.0
        t_start = self.v.clock.now_s()

        def held(now: float) -> bool:
            nonlocal worst
            worst = max(worst, setpoint_distance(self._pose(), hold))
            if worst > tol:
                raise StepFailed(f"left the hold point by {worst:.3f} m (> {tol:.2f} m)")
            return now - t_start >= self.cfg.hold_s

        self._stream(lambda _t: hold, held, self.cfg.hold_s + self.cfg.step_timeout_s)
        return CheckStatus.PASS, f"max deviation {worst:.3f} m over {self.cfg.hold_s:.1f} s"

    def _fresh_scan(self, setpoint: Setpoint, after_s: float) -> RangeScan | None:
        """Hold ``setpoint`` until a scan newer than ``after_s`` arrives (None: no ranges)."""
        scan: RangeScan | None = None

        def got(now: float) -> bool:
            nonlocal scan
            scan = self.v.telemetry.ranges()
            return scan is not None and scan.timestamp_s > after_s

        try:
            self._stream(lambda _t: setpoint, got, 2.0)
        except StepFailed:
            return None
        return scan

    def ranges(self) -> tuple[CheckStatus, str]:
        """Read the beams and pick the most open direction."""
        hold = required(self._hold, "hold point")
        pose = self._pose()
        if self.v.info.has_rangefinders is False:
            self._move_heading = pose.yaw
            return CheckStatus.SKIP, "vehicle has no rangefinders; moving along its heading"
        scan = self._fresh_scan(hold, self.v.clock.now_s() - self.cfg.stale_s)
        if scan is None:
            self._move_heading = pose.yaw
            return CheckStatus.SKIP, "no range telemetry; moving along the vehicle's heading"
        free = open_ranges(scan)
        if not np.any(free >= 0.0):
            raise StepFailed(f"every beam invalid: {describe_scan(scan)}")
        best = int(np.argmax(free))
        need = self.cfg.move_m + self.cfg.clearance_margin_m
        name = beam_name(float(scan.angles_rad[best]))
        if free[best] < need:
            raise StepFailed(f"most open direction {name} has {free[best]:.2f} m < {need:.2f} m")
        self._move_heading = pose.yaw + float(scan.angles_rad[best])
        self._scan_before = (self._pose(), scan)
        return CheckStatus.PASS, f"{describe_scan(scan)}; most open: {name}"

    def move(self) -> tuple[CheckStatus, str]:
        """Ramp the setpoint ``move_m`` along the chosen heading and arrive within tolerance."""
        hold = required(self._hold, "hold point")
        heading = required(self._move_heading, "move direction")
        cfg = self.cfg
        ux, uy = math.cos(heading), math.sin(heading)
        goal = Setpoint(hold.x + cfg.move_m * ux, hold.y + cfg.move_m * uy, hold.z, hold.yaw)
        self._goal = goal
        start = self._pose()
        t0 = self.v.clock.now_s()
        sp_cross: float | None = None
        settle = Settle(cfg.arrive_settle_s)

        def target(now: float) -> Setpoint:
            nonlocal sp_cross
            s = min(cfg.move_m, cfg.move_speed_m_s * (now - t0))
            if sp_cross is None and s >= cfg.latency_threshold_m:
                sp_cross = now
            v = cfg.move_speed_m_s if s < cfg.move_m else 0.0
            return Setpoint(hold.x + s * ux, hold.y + s * uy, hold.z, hold.yaw, v * ux, v * uy)

        def arrived(_now: float) -> bool:
            pose = self._pose()
            along = (pose.x - start.x) * ux + (pose.y - start.y) * uy
            if sp_cross is not None and self.latency_s is None and along >= cfg.latency_threshold_m:
                self.latency_s = max(0.0, pose.timestamp_s - sp_cross)
            return settle.update(setpoint_distance(pose, goal) <= cfg.arrive_tolerance_m, pose)

        took = self._stream(target, arrived, cfg.move_m / cfg.move_speed_m_s + cfg.step_timeout_s)
        error = setpoint_distance(self._pose(), goal)
        return CheckStatus.PASS, f"arrived within {error:.3f} m after {took:.1f} s"

    def ranges_consistent(self) -> tuple[CheckStatus, str]:
        """Compare the beams at the goal with the world (or with the beams before the move)."""
        goal = required(self._goal, "goal")
        if self._scan_before is None:
            return CheckStatus.SKIP, "no rangefinders"
        scan = self._fresh_scan(goal, self.v.clock.now_s())
        if scan is None:
            raise StepFailed("no fresh range scan at the goal")
        pose = self._pose()
        if self.world is not None:
            return check_against_world(scan, self.world(pose), self.cfg.range_tolerance_m)
        before_pose, before = self._scan_before
        return check_self_consistent(before, before_pose, scan, pose, self.cfg.range_tolerance_m)

    def setpoint_stream(self) -> tuple[CheckStatus, str]:
        """The stream met the vehicle's rate and had no gap its watchdog would act on."""
        rate, gap = self.stream_rate()
        if rate is None or gap is None:
            raise StepFailed("no setpoints were streamed")
        need = self.v.info.setpoint_min_rate_hz
        detail = f"{rate:.1f} Hz mean (need >= {need:.0f} Hz), worst gap {gap * 1e3:.0f} ms"
        bridge = self.v.offboard.stats()
        if bridge.sent < len(self._sent_s):
            raise StepFailed(f"bridge sent {bridge.sent} of {len(self._sent_s)} setpoints")
        if rate < need or gap > self.cfg.max_setpoint_gap_s:
            raise StepFailed(detail)
        return CheckStatus.PASS, detail

    def latency(self) -> tuple[CheckStatus, str]:
        """Setpoint-to-telemetry latency, measured during the move."""
        if self.latency_s is None:
            raise StepFailed("not measured (the pose never followed the setpoint ramp)")
        detail = f"{self.latency_s * 1e3:.0f} ms (limit {self.cfg.max_latency_s * 1e3:.0f} ms)"
        if self.latency_s > self.cfg.max_latency_s:
            raise StepFailed(detail)
        return CheckStatus.PASS, detail

    def land(self) -> tuple[CheckStatus, str]:
        """Stop streaming, land, and see the vehicle on the ground."""
        if self.v.offboard.is_active:
            self.v.offboard.stop()
        self.v.action.land(timeout_s=5.0)
        self.ticker.restart()

        def landed() -> bool:
            state = self.v.telemetry.state()
            pose = self.v.telemetry.pose()
            on_ground = state is not None and state.phase is FlightPhase.ON_GROUND
            return on_ground and pose is not None and pose.z < 0.15

        took = self._wait(landed, self.cfg.step_timeout_s, "on the ground")
        return CheckStatus.PASS, f"on the ground after {took:.1f} s"

    def disarm(self) -> tuple[CheckStatus, str]:
        """Disarm (or confirm the vehicle disarmed itself after landing)."""
        state = self.v.telemetry.state()
        if state is not None and not state.armed:
            return CheckStatus.PASS, "vehicle disarmed itself after landing"
        self.v.action.disarm(timeout_s=5.0)
        self.ticker.restart()

        def disarmed() -> bool:
            state = self.v.telemetry.state()
            return state is not None and not state.armed

        self._wait(disarmed, 3.0, "disarmed state in telemetry")
        return CheckStatus.PASS, "disarmed"
