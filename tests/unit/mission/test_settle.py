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


def _moving(h: Any, speed: float) -> None:
    h.ctx.estimate = FilteredPose(Pose(0.0, 0.0, 1.0), Twist(speed, 0.0, 0.0), 0.01)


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
