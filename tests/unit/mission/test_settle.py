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


def test_a_stop_overshot_is_held_where_the_braking_ended(
    make_harness: Callable[..., Any],
) -> None:
    """Braking from speed, the vehicle passes its hold point; slow there, it stays there.

    Planning from the far end of the overshoot while the hold pulls the vehicle back would
    start the path where the vehicle is not (the generic airframe's collision).
    """
    h = _airborne(make_harness)
    ctx = h.ctx
    select = SelectBehavior(TerminationMonitor(ctx.config.budget))
    _moving(h, 1.0)
    ctx.capture_hold()  # told to stop at speed
    select.on_enter(ctx)
    _moving(h, 0.5, dx=0.3)  # still braking, past the hold: wait
    ctx.now_s += 0.3
    assert select.update(ctx, 0.05) is None
    assert ctx.hold_position is not None
    assert abs(ctx.hold_position[0] - ctx.pose.x) > 0.25  # not moved while fast
    _moving(h, 0.05, dx=0.45)  # the turning point of the overshoot
    x_end = ctx.pose.x
    ctx.now_s += 0.2
    assert select.update(ctx, 0.05) is not None  # settled where it is
    assert ctx.hold_position[0] == x_end  # and held there, not pulled back 0.45 m
    assert ctx.settle_timeouts == 0
    assert abs(ctx.settle_s_total - 0.5) < 1e-9


def test_a_backed_off_hold_is_waited_for(make_harness: Callable[..., Any]) -> None:
    """After a proximity stop the hold lies back from the obstacle: go back there first."""
    h = _airborne(make_harness)
    ctx = h.ctx
    plan = PlanBehavior()
    ctx.goal = Frontier((10, 10), (0.5, 0.5), (0.5, 0.5), 3)
    ctx.committed_xy = (0.5, 0.5)
    pose = ctx.pose
    ctx.pin_hold(pose.x - 0.4, pose.y, pose.yaw)  # 0.4 m back from where it stopped
    back = ctx.hold_position
    plan.on_enter(ctx)
    _moving(h, 0.05, dx=0.4)  # slow, but still at the obstacle
    assert plan.update(ctx, 0.05) is None
    assert ctx.hold_position == back  # the back-off is kept
    _moving(h, 0.05, dx=0.05)
    assert plan.update(ctx, 0.05) is not None


def test_a_new_hold_is_not_pinned(make_harness: Callable[..., Any]) -> None:
    """The pin belongs to the hold it was set with: any other hold is a plain stop point."""
    h = _airborne(make_harness)
    ctx = h.ctx
    ctx.pin_hold(1.0, 2.0, 0.0)
    assert ctx.hold_pinned
    ctx.hold_position = (3.0, 4.0, ctx.cruise_z, 0.0)  # e.g. the take-off's hold at home
    assert not ctx.hold_pinned
    ctx.pin_hold(1.0, 2.0, 0.0)
    ctx.capture_hold()
    assert not ctx.hold_pinned
