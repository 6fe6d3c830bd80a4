"""SELECT and PLAN wait for the vehicle to slow down before they survey and plan."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from flightstack.core.types import Frontier, Pose, Twist
from flightstack.estimation.pose_filter import FilteredPose
from flightstack.mission.behaviors.explore import PlanBehavior, SelectBehavior
from flightstack.mission.states import MissionState
from flightstack.mission.termination import TerminationMonitor


def _airborne(make_harness: Callable[..., Any]) -> Any:
    h = make_harness()
    h.run_to(MissionState.SPIN_SCAN)  # armed, in the air, offboard running
    return h


def _moving(h: Any, speed: float, dx: float = 0.0) -> None:
    """Set the estimate: moving at ``speed`` along x, ``dx`` m from the held position."""
    hold = h.ctx.hold_position
    x, y = (hold[0], hold[1]) if hold is not None else (0.0, 0.0)
    h.ctx.estimate = FilteredPose(Pose(x + dx, y, 1.0), Twist(speed, 0.0, 0.0), 0.01)


def test_select_hovers_until_the_vehicle_is_slow(make_harness: Callable[..., Any]) -> None:
    h = _airborne(make_harness)
    ctx = h.ctx
    select = SelectBehavior(TerminationMonitor(ctx.config.budget))
    _moving(h, 0.9)
    select.on_enter(ctx)
    for _ in range(5):
        ctx.now_s += 0.05
        assert select.update(ctx, 0.05) is None  # still braking: no survey, no choice
    assert ctx.goal is None
    _moving(h, 0.1)
    assert select.update(ctx, 0.05) is not None  # settled: it decides


def test_the_wait_is_bounded(make_harness: Callable[..., Any]) -> None:
    h = _airborne(make_harness)
    ctx = h.ctx
    select = SelectBehavior(TerminationMonitor(ctx.config.budget))
    _moving(h, 0.9)
    select.on_enter(ctx)
    assert select.update(ctx, 0.05) is None
    ctx.now_s += ctx.config.settle_timeout_s
    assert select.update(ctx, 0.05) is not None  # never settles (gusts): decide anyway


def test_a_replan_waits_but_a_fresh_choice_does_not(make_harness: Callable[..., Any]) -> None:
    h = _airborne(make_harness)
    ctx = h.ctx
    plan = PlanBehavior()
    _moving(h, 0.9)
    ctx.goal = Frontier((10, 10), (0.5, 0.5), (0.5, 0.5), 3)
    ctx.committed_xy = (0.5, 0.5)
    plan.on_enter(ctx)
    assert plan.update(ctx, 0.05) is None  # a replan (nothing pending): settle first
    assert ctx.goal is not None
    _moving(h, 0.0)
    assert plan.update(ctx, 0.05) is not None


def test_slow_at_the_far_end_of_an_overshoot_is_not_settled(
    make_harness: Callable[..., Any],
) -> None:
    """Braking from speed, the vehicle passes its hold point and stops for an instant there."""
    h = _airborne(make_harness)
    ctx = h.ctx
    select = SelectBehavior(TerminationMonitor(ctx.config.budget))
    _moving(h, 1.0)
    ctx.capture_hold()  # the hold is taken at speed
    select.on_enter(ctx)
    _moving(h, 0.05, dx=0.45)  # turning point of the overshoot: slow, 0.45 m past the hold
    ctx.now_s += 0.5
    assert select.update(ctx, 0.05) is None  # it would plan from where it is about to leave
    assert ctx.goal is None
    _moving(h, 0.05, dx=ctx.config.settle_radius_m * 0.5)  # back at the hold point
    ctx.now_s += 0.5
    assert select.update(ctx, 0.05) is not None
    assert ctx.settle_timeouts == 0
    assert abs(ctx.settle_s_total - 1.0) < 1e-9  # 1 s of vehicle time spent waiting
