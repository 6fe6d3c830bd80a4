"""On arrival the vehicle holds, spins and chooses again at the goal, not short of it.

The follower reports arrival within ``arrival_tolerance_m`` (0.15 m) of the path's end. The
arena's flights held and scanned right there, up to 0.15 m short of where the training env
scans, with a 1 m range; ``MissionConfig.hold_at_goal`` makes the hold the path's end.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from flightstack.control import PathFollower, Target
from flightstack.core.types import Pose, Twist
from flightstack.estimation.pose_filter import FilteredPose
from flightstack.mission.behaviors.explore import SpinScanBehavior
from flightstack.mission.behaviors.fly import PathTracker, Track
from flightstack.mission.config import MissionConfig
from tests.unit.mission.conftest import mission_config


def _arriving(make_harness: Callable[..., Any], hold_at_goal: bool) -> Any:
    h = make_harness(mission_config(hold_at_goal=hold_at_goal))
    h.ctx.estimate = FilteredPose(Pose(0.88, 0.0, 1.0, 0.3), Twist(0.0, 0.0, 0.0), 0.01)
    h.ctx.follower = PathFollower(np.array([[0.0, 0.0], [1.0, 0.0]]), h.ctx.config.follower)
    targets: list[Target] = []
    h.ctx.track = targets.append
    h.ctx.hover = lambda: None
    return h


@pytest.mark.parametrize("hold_at_goal", [True, False])
def test_arrival_holds_at_the_path_end_or_where_the_vehicle_is(
    make_harness: Callable[..., Any], hold_at_goal: bool
) -> None:
    h = _arriving(make_harness, hold_at_goal)
    assert h.ctx.config.follower.arrival_tolerance_m > 0.12  # 0.12 m short counts as there
    tracker = PathTracker()
    tracker.start(h.ctx)
    assert tracker.step(h.ctx) is Track.ARRIVED
    x, y, _z, _yaw = h.ctx.hold_position
    assert (x, y) == pytest.approx((1.0, 0.0) if hold_at_goal else (0.88, 0.0))
    assert h.ctx.hold_pinned is hold_at_goal


def test_the_spin_keeps_a_pinned_hold_and_turns_there(make_harness: Callable[..., Any]) -> None:
    h = _arriving(make_harness, True)
    targets: list[Target] = []
    h.ctx.track = targets.append
    tracker = PathTracker()
    tracker.start(h.ctx)
    assert tracker.step(h.ctx) is Track.ARRIVED
    spin = SpinScanBehavior()
    spin.on_enter(h.ctx)
    assert h.ctx.hold_pinned
    assert spin.update(h.ctx, 0.04) is None  # turning
    assert (targets[-1].x, targets[-1].y) == pytest.approx((1.0, 0.0))
    assert targets[-1].yaw_rate > 0.0


def test_only_the_arena_holds_at_the_goal() -> None:
    assert MissionConfig.for_profile("arena").hold_at_goal
    assert not MissionConfig.for_profile("default").hold_at_goal
    assert not MissionConfig.for_profile("paper").hold_at_goal
