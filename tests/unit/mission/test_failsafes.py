"""Failsafe monitor: the priority order and the battery reserve the way home needs."""

from __future__ import annotations

import pytest

from flightstack.core.clock import ManualClock
from flightstack.core.types import Pose, Twist
from flightstack.estimation import FilteredPose
from flightstack.mission import MissionConfig, MissionContext, Outcome
from flightstack.mission.config import BudgetConfig, FailsafeConfig, SelectionConfig
from flightstack.mission.failsafes import BatteryTracker, FailsafeMonitor
from flightstack.mission.termination import PLATEAU, TerminationMonitor
from flightstack.transport.fake import FakeVehicle
from flightstack.transport.vehicle import (
    BatteryLevel,
    BatteryState,
    FlightPhase,
    LinkState,
    LinkStatus,
    VehicleState,
)


def _ctx(x: float = 0.0, y: float = 0.0) -> MissionContext:
    cfg = MissionConfig.for_profile(
        "default", selection=SelectionConfig(selector="nearest", model_path=None)
    )
    ctx = MissionContext(cfg, FakeVehicle(ManualClock()))
    ctx.now_s = 100.0
    ctx.filter.update_pose(Pose(x, y, 1.0, timestamp_s=100.0))
    ctx.estimate = FilteredPose(Pose(x, y, 1.0, timestamp_s=100.0), Twist(), 0.01)
    ctx.tel.link = LinkStatus(LinkState.CONNECTED)
    ctx.tel.state = VehicleState(True, FlightPhase.IN_AIR)
    ctx.tel.battery = BatteryState(4.0, 0.9, BatteryLevel.OK)
    ctx.home = Pose(0.0, 0.0)
    return ctx


def _monitor(ctx: MissionContext) -> FailsafeMonitor:
    return FailsafeMonitor(ctx.config.failsafe, ctx.config.follower.speed_m_s)


def test_all_clear() -> None:
    ctx = _ctx()
    assert _monitor(ctx).check(ctx) is None


def test_critical_battery_wins_over_every_other_failsafe() -> None:
    ctx = _ctx(x=ctx_fence_x(0.5))
    ctx.tel.battery = BatteryState(3.0, 0.05, BatteryLevel.CRITICAL)
    ctx.tel.link = LinkStatus(LinkState.LOST, detail="silent")
    verdict = _monitor(ctx).check(ctx)
    assert verdict is not None
    assert verdict.outcome is Outcome.LAND_NOW
    assert verdict.cause == "battery_critical"


def ctx_fence_x(breach: float) -> float:
    cfg = MissionConfig.for_profile("default")
    return cfg.map.side_m / 2 - cfg.failsafe.geofence_margin_m + breach


def test_priority_order_link_before_tracking_before_geofence_return() -> None:
    ctx = _ctx(x=ctx_fence_x(0.5))
    m = _monitor(ctx)
    assert m.check(ctx).cause == "geofence"
    assert m.check(ctx).outcome is Outcome.RETURN_REQUIRED
    ctx.now_s = 200.0  # no fix for 100 s: tracking lost
    assert m.check(ctx).cause == "tracking"
    ctx.tel.link = LinkStatus(LinkState.LOST)
    assert m.check(ctx).cause == "link"
    assert m.check(ctx).outcome is Outcome.HOLD_REQUIRED
    far = _ctx(x=ctx_fence_x(1.5))
    assert _monitor(far).check(far).outcome is Outcome.LAND_NOW


def test_disarmed_in_the_air_lands() -> None:
    ctx = _ctx()
    ctx.tel.state = VehicleState(False, FlightPhase.ON_GROUND)
    assert _monitor(ctx).check(ctx).cause == "disarmed"


def test_reserve_is_the_charge_the_way_home_needs() -> None:
    ctx = _ctx(x=8.0, y=0.0)
    m = _monitor(ctx)
    ctx.home_path_m = 12.0  # the planned way home is longer than the straight 8 m

    def sample(t: float) -> None:  # 0.5 % of charge per second
        ctx.now_s = t
        ctx.filter.update_pose(Pose(8.0, 0.0, 1.0, timestamp_s=t))
        ctx.tel.battery = BatteryState(3.9, 0.9 - 0.005 * (t - 100.0), BatteryLevel.OK)

    for k in range(5):
        sample(100.0 + 10.0 * k)
        assert m.check(ctx) is None
    assert m.battery.rate_per_s() == pytest.approx(0.005)
    fs: FailsafeConfig = ctx.config.failsafe
    seconds = 12.0 / ctx.config.follower.speed_m_s + 1.0 / 0.3 + 5.0
    needed = fs.battery_reserve_frac + 0.005 * seconds * fs.battery_margin
    assert m.reserve_needed(ctx) == pytest.approx(needed)
    sample(100.0 + (0.9 - needed - 0.01) / 0.005)  # charge 1 % above the reserve
    assert m.check(ctx) is None
    sample(100.0 + (0.9 - needed + 0.01) / 0.005)  # charge 1 % below it
    verdict = m.check(ctx)
    assert verdict is not None
    assert verdict.cause == "battery_reserve"
    assert verdict.outcome is Outcome.RETURN_REQUIRED


def test_vehicle_low_flag_returns_without_a_state_of_charge() -> None:
    ctx = _ctx()
    ctx.tel.battery = BatteryState(3.4, None, BatteryLevel.LOW)
    assert _monitor(ctx).check(ctx).cause == "battery_reserve"


def test_vehicle_low_flag_returns_even_when_the_counted_charge_is_high() -> None:
    # A voltage sag (aged pack) the coulomb count cannot see: 85 % counted, the vehicle LOW.
    ctx = _ctx()
    m = _monitor(ctx)
    for k in range(4):  # long enough for a consumption rate
        ctx.now_s = 100.0 + 10.0 * k
        ctx.filter.update_pose(Pose(0.0, 0.0, 1.0, timestamp_s=ctx.now_s))
        ctx.tel.battery = BatteryState(15.8, 0.9 - 0.01 * k, BatteryLevel.OK)
        assert m.check(ctx) is None
    assert m.battery.rate_per_s() is not None
    ctx.tel.battery = BatteryState(14.1, 0.85, BatteryLevel.LOW)
    verdict = m.check(ctx)
    assert verdict is not None
    assert verdict.outcome is Outcome.RETURN_REQUIRED
    assert verdict.cause == "battery_reserve"


def test_battery_tracker_needs_time_before_a_rate() -> None:
    t = BatteryTracker()
    t.record(0.0, 1.0)
    t.record(5.0, 0.99)
    assert t.rate_per_s() is None
    t.record(30.0, 0.97)
    assert t.rate_per_s() == pytest.approx(0.001)


def test_termination_budgets_and_plateau() -> None:
    ctx = _ctx()
    mon = TerminationMonitor(
        BudgetConfig(max_flight_time_s=50.0, plateau_decisions=3, plateau_min_gain=0.01)
    )
    ctx.takeoff_s = 90.0

    def flown(known: float) -> str:
        ctx.distance_m += 2.0  # a decision after a flight
        return mon.check(ctx, known)

    assert mon.check(ctx, 0.1) == ""
    assert flown(0.2) == ""
    assert flown(0.201) == ""
    assert flown(0.205) == ""  # window of 4 values: gain 0.105
    for _ in range(5):  # rejected at once (nothing flown): not a plateau sample
        assert mon.check(ctx, 0.205) == ""
    assert flown(0.206) == PLATEAU  # gain 0.006 over the last 3 flown decisions
    mon2 = TerminationMonitor(
        BudgetConfig(max_flight_time_s=500.0, plateau_decisions=3, plateau_min_gain=0.01)
    )
    verdicts = []
    for _ in range(5):  # goals reached where the vehicle already is: they count
        ctx.arrivals += 1
        verdicts.append(mon2.check(ctx, 0.3))
    assert verdicts[-1] == PLATEAU
    ctx.now_s = 141.0
    assert mon.check(ctx, 0.5).startswith("time budget")


def test_a_stale_estimate_past_the_fence_is_tracking_s_to_judge_not_the_geofence_s() -> None:
    ctx = _ctx(x=ctx_fence_x(0.3))
    m = _monitor(ctx)
    assert m.check(ctx).cause == "geofence"  # a fresh fix outside: return
    ctx.now_s = 100.4  # no fix for 0.4 s, the estimate coasted past the fence
    assert m.check(ctx) is None  # not yet stale (0.5 s), and no geofence verdict on dead reckoning
    ctx.now_s = 100.6
    assert m.check(ctx).cause == "tracking"
