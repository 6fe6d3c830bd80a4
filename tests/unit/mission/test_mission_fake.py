"""Whole missions and failsafes against the in-process FakeVehicle (ManualClock, no sleeping)."""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

import pytest

from flightstack.core.errors import CommandRejected
from flightstack.estimation import PoseFilterConfig
from flightstack.mission import MissionState, Outcome, RunLimits, run_mission
from flightstack.mission.config import BudgetConfig, FailsafeConfig, SelectionConfig
from flightstack.transport.fake_model import FakeConfig
from flightstack.transport.vehicle import FlightPhase

S = MissionState


def _on_ground(h) -> bool:
    return h.fake.model.phase is FlightPhase.ON_GROUND and not h.fake.model.armed


def test_full_mission_explores_the_room_and_lands_at_home(make_harness: Callable) -> None:
    # Arrange
    h = make_harness()
    # Act
    final = run_mission(h.ex, h.fake.clock, RunLimits(period_s=0.05, wall_timeout_s=60))
    # Assert
    assert final is S.DONE
    assert h.ctx.termination_reason == "complete"
    assert h.ctx.grid.known_fraction() > 0.9
    assert _on_ground(h)
    home = h.ctx.home
    assert home is not None
    assert math.dist(home.xy, (h.fake.model.x, h.fake.model.y)) < 0.3
    path = h.rec.path()
    assert path[:5] == [S.PREFLIGHT, S.ARM, S.TAKEOFF, S.SPIN_SCAN, S.SELECT]
    assert path[-3:] == [S.RETURN_HOME, S.LAND, S.DONE]
    assert S.EMERGENCY_LAND not in path
    assert S.HOLD not in path
    # readings are fused while spinning and while flying
    assert h.rec.scans_by_state.get("spin_scan", 0) > 20
    assert h.rec.scans_by_state.get("fly", 0) > 10
    assert len(h.rec.decisions) >= 2
    d = h.rec.decisions[0]
    assert d.path is not None
    assert d.choice.selector == "nearest"
    assert d.total_ms > 0.0


def test_spin_turns_a_little_over_a_quarter_and_stops_within_threshold(
    make_harness: Callable,
) -> None:
    h = make_harness()
    h.run_to(S.SPIN_SCAN)
    yaw0 = h.ctx.pose.yaw
    h.run_to(S.SELECT, max_s=30)
    turned = math.remainder(h.ctx.pose.yaw - yaw0, 2 * math.pi)
    spin = h.ctx.config.spin
    assert abs(turned - spin.angle_rad) <= spin.stop_threshold_rad + 1e-6
    assert turned > math.pi / 2  # the 4 beams, 90 degrees apart, swept the whole circle


def test_arm_refused_ends_on_the_ground_with_the_vehicles_reason(make_harness: Callable) -> None:
    h = make_harness()
    h.fake.faults.refuse_arm = "PreArm: mocap/position not available"
    h.run(max_s=20)
    assert h.ex.state is S.DONE
    assert h.rec.path() == [S.PREFLIGHT, S.ARM, S.DONE]
    assert "mocap/position not available" in h.ctx.failure
    assert h.fake.model.phase is FlightPhase.ON_GROUND


def test_not_ready_times_out_in_preflight_and_says_why(make_harness: Callable) -> None:
    h = make_harness()
    h.fake.faults.not_ready = ("position estimate (EKF)",)
    h.run(max_s=60)
    assert h.rec.path() == [S.PREFLIGHT, S.DONE]
    assert "position estimate (EKF)" in h.ctx.failure


def test_short_link_loss_holds_then_resumes(make_harness: Callable) -> None:
    h = make_harness()
    h.run_to(S.FLY)
    h.fake.lose_link()
    h.run_to(S.HOLD, max_s=5)
    h.fake.restore_link()
    h.run(max_s=400)
    path = h.rec.path()
    assert S.HOLD in path
    assert path[path.index(S.HOLD) + 1] is S.SELECT
    assert path[-1] is S.DONE
    assert S.EMERGENCY_LAND not in path
    assert h.ctx.termination_reason == "complete"
    assert _on_ground(h)


def test_permanent_link_loss_ends_on_the_ground_through_the_vehicles_watchdog(
    make_harness: Callable,
) -> None:
    h = make_harness()
    h.run_to(S.FLY)
    h.fake.lose_link()
    h.run(max_s=200)
    path = h.rec.path()
    i = path.index(S.HOLD)
    assert path[i:] == [S.HOLD, S.LAND, S.EMERGENCY_LAND, S.DONE]
    # the vehicle's own failsafe (no setpoints) landed it
    assert h.fake.model.phase is FlightPhase.ON_GROUND


def test_tracking_loss_holds_then_lands_after_the_timeout(make_harness: Callable) -> None:
    h = make_harness()
    h.run_to(S.FLY)
    h.fake.freeze_telemetry()
    h.run_to(S.HOLD, max_s=5)
    assert h.ctx.hold_cause == "tracking"
    h.run_to(S.LAND, max_s=h.ctx.config.failsafe.hold_timeout_s + 2)
    h.fake.unfreeze_telemetry()
    h.run(max_s=60)
    assert h.rec.path()[-4:] == [S.FLY, S.HOLD, S.LAND, S.DONE]
    assert _on_ground(h)


def test_critical_battery_lands_at_once_even_outside_the_geofence(make_harness: Callable) -> None:
    h = make_harness()
    h.run_to(S.FLY)
    # both at once: critical battery (land now) and a geofence breach (return)
    h.fake.model.battery_v = 3.0
    h.fake.model.x = h.ctx.geofence.x_max + 0.5
    h.run(max_s=60)
    path = h.rec.path()
    assert path[-3:] == [S.FLY, S.LAND, S.DONE]
    assert "battery critical" in h.rec.states[-2][4]
    assert _on_ground(h)


def test_geofence_breach_returns_inside_and_far_breach_lands(make_harness: Callable) -> None:
    from tests.unit.mission.conftest import mission_config

    # A fence well inside the room and a slow vehicle, so a pushed vehicle stays outside; the
    # pose gate is opened so that the filter (and the map) follow the push at once.
    fence = FailsafeConfig(geofence_margin_m=0.8, geofence_breach_m=0.3, geofence_land_m=0.6)
    slow = FakeConfig(start_x=-1.0, start_y=-1.0, max_speed_m_s=0.1)
    ungated = PoseFilterConfig(gate_chi2=1e12, yaw_gate_chi2=1e12)
    h = make_harness(mission_config(failsafe=fence, pose_filter=ungated), slow)
    h.run_to(S.FLY)
    # pushed out south, over ground the first spin has mapped
    h.fake.model.y = h.ctx.geofence.y_min - 0.45
    h.run_to(S.RETURN_HOME, max_s=3)
    assert h.ctx.termination_reason == "geofence"
    h.run(max_s=200)
    assert h.rec.path()[-3:] == [S.RETURN_HOME, S.LAND, S.DONE]
    assert h.ctx.geofence.contains(h.fake.model.x, h.fake.model.y)
    # far outside: land at once
    h2 = make_harness(mission_config(failsafe=fence, pose_filter=ungated), slow)
    h2.run_to(S.FLY)
    h2.fake.model.y = h2.ctx.geofence.y_min - 0.75
    h2.run(max_s=60)
    assert h2.rec.path()[-2:] == [S.LAND, S.DONE]
    landing = next(s for s in h2.rec.states if s[2] is S.LAND)
    assert landing[3] is Outcome.LAND_NOW
    assert "outside the geofence" in landing[4]


def test_low_battery_returns_home_and_lands(make_harness: Callable) -> None:
    h = make_harness()
    h.run_to(S.FLY)
    h.fake.model.battery_v = 3.4  # below low (3.5), above critical (3.2)
    h.run(max_s=200)
    path = h.rec.path()
    assert path[-3:] == [S.RETURN_HOME, S.LAND, S.DONE]
    assert h.ctx.termination_reason == "battery reserve"


def test_abort_mid_flight_lands(make_harness: Callable) -> None:
    h = make_harness()
    h.run_to(S.FLY)
    h.ex.abort("operator interrupt (Ctrl-C)")
    h.run(max_s=60)
    assert h.rec.path()[-3:] == [S.FLY, S.LAND, S.DONE]
    assert _on_ground(h)


def test_refused_landing_escalates_to_an_emergency_landing(
    make_harness: Callable, monkeypatch: pytest.MonkeyPatch
) -> None:
    h = make_harness()
    h.run_to(S.FLY)

    def refuse(timeout_s: float = 5.0) -> None:
        raise CommandRejected("land()", "denied")

    monkeypatch.setattr(h.fake.action, "land", refuse)
    h.ex.abort("test")
    h.run(max_s=120)
    assert h.rec.path()[-4:] == [S.FLY, S.LAND, S.EMERGENCY_LAND, S.DONE]
    assert h.fake.model.z < 0.2
    assert not h.fake.model.armed


def test_missing_model_flies_with_nearest_and_says_so(
    make_harness: Callable, tmp_path: Path
) -> None:
    from tests.unit.mission.conftest import mission_config

    cfg = mission_config(selection=SelectionConfig(model_path=tmp_path / "missing.onnx"))
    h = make_harness(cfg)
    assert h.ctx.selector.name == "nearest"
    assert "policy unavailable" in h.ctx.selector.load_note
    h.run_to(S.FLY)
    assert any("policy unavailable" in m for m in h.rec.messages)


def test_time_budget_ends_exploration_with_its_reason(make_harness: Callable) -> None:
    from tests.unit.mission.conftest import mission_config

    h = make_harness(mission_config(budget=BudgetConfig(max_flight_time_s=15.0)))
    h.run(max_s=200)
    assert h.ctx.termination_reason.startswith("time budget")
    assert h.rec.path()[-3:] == [S.RETURN_HOME, S.LAND, S.DONE]


def test_takeoff_refused_lands_and_ends(make_harness: Callable) -> None:
    h = make_harness()
    h.fake.faults.refuse_takeoff = "throttle not low"
    h.run(max_s=60)
    assert h.rec.path() == [S.PREFLIGHT, S.ARM, S.TAKEOFF, S.LAND, S.DONE]
    assert "throttle not low" in h.ctx.failure
