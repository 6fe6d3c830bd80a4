"""``FakeVehicle``: an in-process ``Vehicle`` for unit tests, driven by a ``ManualClock``.

Physics and firmware are in ``fake_model`` (first-order position response, setpoint
watchdog that holds then lands). The world the rangefinders see is a callback
``(Pose) -> RangeScan`` (e.g. ``fake_world.RoomWorld``). Faults are injected through
``FakeVehicle.faults``: refuse arm with a reason, lose the link, freeze telemetry, stay not
ready. Nothing sleeps: a call that would block on a real link advances the manual clock.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from types import TracebackType

from flightstack.core.clock import ManualClock
from flightstack.core.errors import CommandRejected, LinkTimeout
from flightstack.core.types import Pose, RangeScan, Setpoint, SetpointKind, Twist
from flightstack.transport.errors import LinkLost, NotConnected, NotReady
from flightstack.transport.fake_model import FakeConfig, FakeModel
from flightstack.transport.store import EventQueue
from flightstack.transport.timing import ManualVehicleClock, SetpointMeter
from flightstack.transport.vehicle import (
    BatteryLevel,
    BatteryState,
    FlightPhase,
    LinkEvent,
    LinkEventKind,
    LinkState,
    LinkStatus,
    Readiness,
    SetpointStats,
    VehicleInfo,
    VehicleState,
)

RangeModel = Callable[[Pose], RangeScan | None]


@dataclass
class FakeFaults:
    """Injectable faults (mutable on purpose: tests flip them mid-run).

    Attributes:
        refuse_arm: When set, ``arm()`` is rejected with this reason.
        refuse_takeoff: When set, ``takeoff()`` is rejected with this reason.
        link_lost_at_s: Time the link was lost (``lose_link``), None while up.
        telemetry_frozen_at_s: Time telemetry froze (``freeze_telemetry``), None otherwise.
        not_ready: Conditions the vehicle still waits for; empty when ready.
    """

    refuse_arm: str | None = None
    refuse_takeoff: str | None = None
    link_lost_at_s: float | None = None
    telemetry_frozen_at_s: float | None = None
    not_ready: tuple[str, ...] = ()


class FakeVehicle:
    """An in-memory vehicle implementing every capability of ``Vehicle``."""

    def __init__(
        self,
        clock: ManualClock | None = None,
        config: FakeConfig | None = None,
        range_model: RangeModel | None = None,
        uri: str = "fake:",
    ) -> None:
        self._manual = clock if clock is not None else ManualClock()
        self._clock = ManualVehicleClock(self._manual)
        self.config = config if config is not None else FakeConfig()
        self.faults = FakeFaults()
        self.model = FakeModel.create(self.config, self._manual.now_s())
        self._range_model = range_model
        self._uri = uri
        self._connected = False
        self._events = EventQueue()
        self._meter = SetpointMeter()
        self._offboard_active = False
        self._frozen: tuple[Pose, Twist, RangeScan | None, VehicleState, BatteryState] | None
        self._frozen = None
        self._last_external_pose_s: float | None = None
        self._lost_reported = False
        self.link = _FakeLink(self)
        self.action = _FakeActions(self)
        self.offboard = _FakeOffboard(self)
        self.telemetry = _FakeTelemetry(self)
        self.mocap = _FakeMocap(self)

    @property
    def info(self) -> VehicleInfo:
        """What is connected."""
        return VehicleInfo(
            "fake",
            "fake",
            self._uri,
            has_rangefinders=self._range_model is not None,
            setpoint_min_rate_hz=self.config.setpoint_min_rate_hz,
            description="in-process first-order kinematic fake",
        )

    @property
    def clock(self) -> ManualVehicleClock:
        """The manual clock (``sleep_s`` advances it)."""
        return self._clock

    def connect(self, timeout_s: float = 10.0) -> None:
        """Connect (fails with ``LinkTimeout`` while a link loss is injected)."""
        if self.faults.link_lost_at_s is not None:
            self._clock.sleep_s(timeout_s)
            raise LinkTimeout(f"fake: no answer from the vehicle within {timeout_s:.1f} s")
        self._connected = True
        self._events.push(LinkEvent(LinkEventKind.CONNECTED, self._now(), self._uri))

    def close(self) -> None:
        """Close (idempotent)."""
        self._connected = False
        self._offboard_active = False

    def __enter__(self) -> FakeVehicle:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def lose_link(self) -> None:
        """Inject a link loss now: commands stop arriving, telemetry stops updating."""
        self._sync()
        self.faults.link_lost_at_s = self._now()
        self._frozen = self._snapshot()
        self._lost_reported = False

    def restore_link(self) -> None:
        """End an injected link loss."""
        self._sync()
        self.faults.link_lost_at_s = None
        self._frozen = None if self.faults.telemetry_frozen_at_s is None else self._frozen
        self._events.push(LinkEvent(LinkEventKind.RECONNECTED, self._now(), "fake link restored"))

    def freeze_telemetry(self) -> None:
        """Inject stale telemetry: values and timestamps stop updating, the link stays up."""
        self._sync()
        self.faults.telemetry_frozen_at_s = self._now()
        self._frozen = self._snapshot()

    def unfreeze_telemetry(self) -> None:
        """End an injected telemetry freeze."""
        self.faults.telemetry_frozen_at_s = None
        if self.faults.link_lost_at_s is None:
            self._frozen = None

    def _now(self) -> float:
        return self._manual.now_s()

    def _sync(self) -> None:
        """Integrate the model up to now and publish what the firmware has to say."""
        self.model.advance(self._now())
        for notice in self.model.notices:
            self._events.push(LinkEvent(LinkEventKind.FAILSAFE, self.model.t_s, notice, 4))
        self.model.notices.clear()
        if self.model.mode != "OFFBOARD" and self.faults.link_lost_at_s is None:
            self._offboard_active = False  # seen through telemetry, so not while the link is down
        if self._link_state() is LinkState.LOST and not self._lost_reported:
            self._lost_reported = True
            self._events.push(LinkEvent(LinkEventKind.LOST, self._now(), self._lost_detail(), 2))

    def _link_state(self) -> LinkState:
        if not self._connected:
            return LinkState.DISCONNECTED
        lost_at = self.faults.link_lost_at_s
        if lost_at is None:
            return LinkState.CONNECTED
        if self._now() - lost_at >= self.config.link_timeout_s:
            return LinkState.LOST
        return LinkState.CONNECTED

    def _lost_detail(self) -> str:
        lost_at = self.faults.link_lost_at_s
        silent = 0.0 if lost_at is None else self._now() - lost_at
        return f"fake: no packet from the vehicle for {silent:.2f} s"

    def _require_link(self, command: str, timeout_s: float) -> None:
        """Raise as a real bridge would when a command cannot reach the vehicle."""
        if not self._connected:
            raise NotConnected(f"{command}: vehicle not connected (call connect() first)")
        self._sync()
        if self.faults.link_lost_at_s is None:
            return
        if self._link_state() is LinkState.LOST:
            raise LinkLost(f"{command}: link lost ({self._lost_detail()})")
        self._clock.sleep_s(timeout_s)
        self._sync()
        raise LinkTimeout(f"{command}: no answer within {timeout_s:.1f} s")

    def _snapshot(self) -> tuple[Pose, Twist, RangeScan | None, VehicleState, BatteryState]:
        m = self.model
        state = VehicleState(m.armed, m.phase, m.mode, m.t_s, can_arm=not self._arm_blockers())
        return (m.pose(), m.twist(), self._scan(m.pose()), state, self._battery())

    def _scan(self, pose: Pose) -> RangeScan | None:
        return None if self._range_model is None else self._range_model(pose)

    def _battery(self) -> BatteryState:
        volts = self.model.battery_v
        level = BatteryLevel.OK
        if volts < self.config.battery_critical_v:
            level = BatteryLevel.CRITICAL
        elif volts < self.config.battery_low_v:
            level = BatteryLevel.LOW
        return BatteryState(volts, None, level, self.model.t_s)

    def _readiness(self) -> Readiness:
        return Readiness(not self._arm_blockers(), self._arm_blockers(), self._now())

    def _arm_blockers(self) -> tuple[str, ...]:
        waiting = list(self.faults.not_ready)
        if self.config.requires_external_pose:
            last = self._last_external_pose_s
            if last is None or self._now() - last > self.config.external_pose_timeout_s:
                waiting.append("external pose (mocap)")
        if self.model.battery_v < self.config.battery_critical_v:
            waiting.append(f"battery above {self.config.battery_critical_v:.2f} V")
        return tuple(waiting)


class _FakeLink:
    def __init__(self, fake: FakeVehicle) -> None:
        self._fake = fake

    def status(self) -> LinkStatus:
        fake = self._fake
        fake._sync()
        state = fake._link_state()
        detail = fake._lost_detail() if state is LinkState.LOST else ""
        last_rx = fake._frozen[3].timestamp_s if fake._frozen else fake._now()
        return LinkStatus(
            state, 1.0 if state.value == "connected" else 0.0, last_rx, detail, fake._now()
        )

    def readiness(self) -> Readiness:
        self._fake._sync()
        return self._fake._readiness()

    def wait_ready(self, timeout_s: float) -> None:
        fake = self._fake
        fake._require_link("wait_ready()", timeout_s)
        deadline = fake._now() + timeout_s
        while not fake._readiness().ready:
            if fake._now() >= deadline:
                missing = ", ".join(fake._readiness().waiting_for)
                raise NotReady(f"vehicle not ready after {timeout_s:.1f} s: waiting for {missing}")
            fake.clock.sleep_s(min(0.05, deadline - fake._now()))
            fake._sync()

    def poll_events(self) -> list[LinkEvent]:
        self._fake._sync()
        return self._fake._events.drain()


class _FakeActions:
    def __init__(self, fake: FakeVehicle) -> None:
        self._fake = fake

    def arm(self, timeout_s: float = 5.0) -> None:
        fake = self._fake
        fake._require_link("arm()", timeout_s)
        if fake.faults.refuse_arm is not None:
            raise CommandRejected("arm()", fake.faults.refuse_arm)
        blockers = fake._arm_blockers()
        if blockers:
            raise CommandRejected("arm()", "not ready: waiting for " + ", ".join(blockers))
        fake.model.armed = True

    def disarm(self, timeout_s: float = 5.0, force: bool = False) -> None:
        fake = self._fake
        fake._require_link("disarm()", timeout_s)
        if fake.model.phase is not FlightPhase.ON_GROUND and not force:
            raise CommandRejected("disarm()", "vehicle is flying (use force=True to drop it)")
        fake.model.armed = False
        fake.model.phase = FlightPhase.ON_GROUND
        fake.model.z = 0.0
        fake.model.mode = "IDLE"

    def takeoff(self, height_m: float, timeout_s: float = 5.0) -> None:
        fake = self._fake
        command = f"takeoff({height_m:.2f})"
        fake._require_link(command, timeout_s)
        if fake.faults.refuse_takeoff is not None:
            raise CommandRejected(command, fake.faults.refuse_takeoff)
        if not fake.model.armed:
            raise CommandRejected(command, "not armed")
        if not 0.1 <= height_m <= 10.0:
            raise CommandRejected(command, "height must be in [0.1, 10] m")
        m = fake.model
        m.mode = "TAKEOFF"
        m.target = Setpoint(m.x, m.y, height_m, m.yaw)
        m.phase = FlightPhase.TAKING_OFF

    def land(self, timeout_s: float = 5.0) -> None:
        self._fake._require_link("land()", timeout_s)
        self._fake.model.start_landing()
        self._fake._offboard_active = False

    def hold(self, timeout_s: float = 5.0) -> None:
        self._fake._require_link("hold()", timeout_s)
        self._fake.model.hold_here()
        self._fake._offboard_active = False


class _FakeOffboard:
    def __init__(self, fake: FakeVehicle) -> None:
        self._fake = fake

    def start(self, setpoint: Setpoint, timeout_s: float = 5.0) -> None:
        fake = self._fake
        fake._require_link("offboard.start()", timeout_s)
        if not fake.model.armed:
            raise CommandRejected("offboard.start()", "not armed")
        fake._meter.reset()
        fake.model.mode = "OFFBOARD"
        fake._offboard_active = True
        self._deliver(setpoint)

    def send(self, setpoint: Setpoint) -> None:
        fake = self._fake
        fake._sync()
        if fake._link_state() is LinkState.LOST:
            raise LinkLost(f"offboard.send(): link lost ({fake._lost_detail()})")
        if not fake._offboard_active:
            if fake.model.mode in ("FAILSAFE", "LAND") and fake.model.last_setpoint_s is not None:
                raise CommandRejected(
                    "offboard.send()", f"vehicle left offboard control (mode {fake.model.mode})"
                )
            raise NotConnected("offboard.send() before offboard.start()")
        self._deliver(setpoint)

    def _deliver(self, setpoint: Setpoint) -> None:
        fake = self._fake
        fake._meter.record(fake._now())
        if fake.faults.link_lost_at_s is not None:
            return
        m = fake.model
        if m.phase is FlightPhase.ON_GROUND and setpoint.z > m.z + 0.05:
            m.phase = FlightPhase.TAKING_OFF
        if setpoint.kind is SetpointKind.VELOCITY:
            # A velocity setpoint moves the target from where it is (or from the vehicle).
            base = m.target if m.target.kind is SetpointKind.VELOCITY else None
            x, y, yaw = (base.x, base.y, base.yaw) if base else (m.x, m.y, m.yaw)
            sp = setpoint
            setpoint = Setpoint(x, y, sp.z, yaw, sp.vx, sp.vy, 0.0, sp.yaw_rate, sp.kind)
        m.target = setpoint
        m.last_setpoint_s = fake._now()

    def stop(self) -> None:
        fake = self._fake
        fake._sync()
        if fake._offboard_active and fake.faults.link_lost_at_s is None:
            fake.model.hold_here()
        fake._offboard_active = False

    @property
    def is_active(self) -> bool:
        self._fake._sync()
        return self._fake._offboard_active

    def stats(self) -> SetpointStats:
        return self._fake._meter.stats()


class _FakeTelemetry:
    def __init__(self, fake: FakeVehicle) -> None:
        self._fake = fake
        self._last_scan_t: float | None = None

    def _current(self) -> tuple[Pose, Twist, RangeScan | None, VehicleState, BatteryState]:
        fake = self._fake
        fake._sync()
        return fake._frozen if fake._frozen is not None else fake._snapshot()

    def pose(self) -> Pose | None:
        return self._current()[0]

    def velocity(self) -> Twist | None:
        return self._current()[1]

    def ranges(self) -> RangeScan | None:
        return self._current()[2]

    def new_ranges(self) -> list[RangeScan]:
        # The fake steps its world on each read: the current scan is the only new one.
        scan = self._current()[2]
        if scan is None or scan.timestamp_s == self._last_scan_t:
            return []
        self._last_scan_t = scan.timestamp_s
        return [scan]

    def state(self) -> VehicleState | None:
        return self._current()[3]

    def battery(self) -> BatteryState | None:
        return self._current()[4]


class _FakeMocap:
    def __init__(self, fake: FakeVehicle) -> None:
        self._fake = fake

    def send_external_pose(self, pose: Pose) -> None:
        fake = self._fake
        if fake.faults.link_lost_at_s is None and fake._connected:
            fake._last_external_pose_s = fake._now()
