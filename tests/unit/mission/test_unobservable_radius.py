"""Which frontiers count as "still there" after a scan at the goal (issue 19)."""

from __future__ import annotations

import dataclasses
from types import SimpleNamespace
from typing import Any

import pytest

from flightstack.core.types import Frontier
from flightstack.mission.behaviors.explore import _drop_unobservable
from flightstack.mission.blacklist import FrontierBlacklist
from flightstack.mission.config import MissionConfig


@dataclasses.dataclass(frozen=True)
class _Survey:
    frontiers: list[Frontier]
    blacklisted: list[Frontier]


def _frontier(x: float, y: float) -> Frontier:
    return Frontier(goal_cell=(0, 0), goal_xy=(x, y), centroid_xy=(x, y), size_cells=10)


def _ctx(profile: str) -> Any:
    return SimpleNamespace(
        reached_xy=(0.0, 0.0),
        config=MissionConfig.for_profile(profile),
        blacklist=FrontierBlacklist(0.3, 30.0, 3),
        now_s=5.0,
        message=lambda *_a: None,
    )


def test_the_radius_follows_the_sensor_range() -> None:
    # 20 m forest, 3 m range: the stand-off reach (1.0 m) as before; arena, 1.07 m: 0.428 m
    assert MissionConfig.for_profile("default").unobservable_radius_m == pytest.approx(1.0)
    arena = MissionConfig.for_profile("arena")
    assert arena.sensor_range_m == pytest.approx(1.07)
    assert arena.unobservable_radius_m == pytest.approx(0.4 * 1.07)


def test_a_frontier_pushed_out_by_the_scan_is_not_taken_for_the_same_one() -> None:
    same, pushed = _frontier(0.1, 0.2), _frontier(0.7, 0.0)  # 0.22 m and 0.7 m away
    survey = _Survey([same, pushed], [])
    ctx = _ctx("arena")
    kept = _drop_unobservable(ctx, survey)
    assert kept.frontiers == [pushed]  # the arena's 1 m scan pushed it 0.7 m: progress
    assert kept.blacklisted == [same]
    assert ctx.blacklist.blocking(same.goal_xy, 6.0) is not None
    assert ctx.blacklist.blocking(pushed.goal_xy, 6.0) is None
    # with 3 m of range a frontier 0.7 m on is one the scan should have cleared
    forest = _drop_unobservable(_ctx("default"), survey)
    assert forest.frontiers == []
    assert forest.blacklisted == [same, pushed]
