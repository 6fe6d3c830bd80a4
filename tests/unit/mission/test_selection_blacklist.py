"""Blacklist (reasons, retry, give-up), goal selection (fallback, commitment, oscillation guard)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace
from typing import Any, cast

import numpy as np
import pytest

from flightstack.core.errors import ConfigError, PolicyError
from flightstack.core.types import Frontier, GridSpec, Pose
from flightstack.exploration.observation import Observation, ObservationSpec
from flightstack.exploration.selectors import DetourRule, SelectionContext
from flightstack.mission.behaviors.explore import _end_without_frontiers
from flightstack.mission.blacklist import BlacklistReason, FrontierBlacklist
from flightstack.mission.config import SelectionConfig
from flightstack.mission.decision import (
    Survey,
    flight_distance_m,
    flight_mask,
    path_is_clear,
    path_stays_clear,
    with_shadows,
)
from flightstack.mission.selection import GoalSelector, load_selector, run_selector
from flightstack.planning import PlannerConfig
from flightstack.policy.registry import make_selector

SPEC = GridSpec.centered(4.0, 0.1)


def _frontier(x: float, y: float) -> Frontier:
    return Frontier(SPEC.cell_of(x, y), SPEC.center_of(*SPEC.cell_of(x, y)), (x, y), 12)


ORIGIN = Pose(0.0, 0.0, 1.0)


def _survey(frontiers: list[Frontier], pose: Pose = ORIGIN) -> Survey:
    states = np.zeros(SPEC.shape, dtype=np.int8)
    trav = np.ones(SPEC.shape, dtype=bool)
    return Survey(
        0.0, pose, states, SPEC, trav, trav, SPEC.cell_of(0, 0), frontiers, [], len(frontiers), 1.0
    )


def test_blacklist_blocks_then_retries_with_doubling_delay_then_gives_up() -> None:
    bl = FrontierBlacklist(radius_m=0.3, retry_s=10.0, max_attempts=3)
    e1 = bl.add((1.0, 1.0), BlacklistReason.UNREACHABLE, now_s=0.0)
    assert e1.attempts == 1
    assert e1.retry_at_s == 10.0
    assert e1.reason is BlacklistReason.UNREACHABLE
    assert bl.blocking((1.1, 1.0), 5.0) is not None  # within the radius
    assert bl.blocking((1.5, 1.0), 5.0) is None
    assert bl.blocking((1.0, 1.0), 10.0) is None  # retry time reached
    e2 = bl.add((1.05, 1.0), BlacklistReason.TIMEOUT, now_s=20.0)
    assert e2.attempts == 2
    assert e2.retry_at_s == 40.0
    assert len(bl.entries) == 1
    e3 = bl.add((1.0, 1.0), BlacklistReason.BLOCKED, now_s=50.0)
    assert e3.is_permanent
    assert bl.blocking((1.0, 1.0), 1e9) is not None
    assert e3.to_dict()["retry_at_s"] is None
    assert e3.to_dict()["reason"] == "blocked"


def test_release_retryable_and_forget() -> None:
    bl = FrontierBlacklist(0.3, 10.0, 2)
    bl.add((0.0, 0.0), BlacklistReason.UNREACHABLE, 0.0)
    bl.add((2.0, 0.0), BlacklistReason.UNREACHABLE, 0.0)
    bl.add((2.0, 0.0), BlacklistReason.UNREACHABLE, 1.0)  # second failure: given up
    frontiers = [_frontier(0.0, 0.0), _frontier(2.0 - 0.05, 0.0), _frontier(1.0, 1.0)]
    allowed, blocked = bl.split(frontiers, 2.0)
    assert allowed == [frontiers[2]]
    assert len(blocked) == 2
    assert bl.release_retryable(2.0) == 1  # the permanent one stays
    allowed, blocked = bl.split(frontiers, 2.0)
    assert len(allowed) == 2
    assert len(blocked) == 1
    assert bl.forget((0.05, 0.0))
    assert not bl.forget((5.0, 5.0))
    with pytest.raises(ConfigError):
        FrontierBlacklist(0.0, 1.0, 1)


def test_an_unobservable_frontier_is_given_up_despite_arrivals() -> None:
    """Release, fly there, arrive, scan, still there: the attempts add up to give it up.

    Arrival used to forget the entry, so the count never passed 1 and the mission retried the
    frontier until the coverage plateau ended it (SITL crazyflie seed 3).
    """
    bl = FrontierBlacklist(0.3, 30.0, 3)
    now = 0.0
    for attempt in range(1, 4):
        entry = bl.add((-9.45, 2.95), BlacklistReason.UNOBSERVABLE, now)
        assert entry.attempts == attempt
        if entry.is_permanent:
            break
        assert bl.release_retryable(now) == 1
        assert not bl.forget((-9.45, 2.95))  # arriving there again proves nothing
        now += 5.0
    assert entry.is_permanent
    assert entry.attempts == 3
    assert bl.release_retryable(now) == 0
    # Other reasons are disproved by an arrival, and forgotten.
    bl.add((4.0, 4.0), BlacklistReason.TIMEOUT, now)
    assert bl.forget((4.0, 4.05))


@dataclass
class Scripted:
    """A selector that answers a fixed sequence of goal positions."""

    answers: list[tuple[float, float]]
    name: str = "scripted"
    calls: list[int] = field(default_factory=list)

    def select(self, ctx: SelectionContext) -> int:
        xy = self.answers[len(self.calls) % len(self.answers)]
        self.calls.append(1)
        return int(np.argmin([math.dist(f.goal_xy, xy) for f in ctx.frontiers]))


def _selector(
    primary: Scripted, cfg: SelectionConfig | None = None
) -> tuple[GoalSelector, list[str]]:
    made: list[str] = []

    def factory(name: str, **kw: object):
        made.append(name)
        return primary if name == "scripted_primary" else make_selector(name)

    cfg = cfg or SelectionConfig(selector="nearest", model_path=None)
    sel = GoalSelector(
        cfg, ObservationSpec(), PlannerConfig(), 3.0, np.random.default_rng(0), factory
    )
    sel.primary = primary
    return sel, made


def test_oscillation_guard_falls_back_to_nearest_by_path() -> None:
    a, b, near = _frontier(1.5, 0.0), _frontier(-1.5, 0.0), _frontier(0.3, 0.3)
    s = _survey([a, b, near])
    sel, _ = _selector(Scripted([a.goal_xy, b.goal_xy]))
    names = [sel.choose(s).selector for _ in range(7)]
    # A, B, A, B detected after the 4th choice: the next three go to nearest_path
    assert names[:4] == ["scripted"] * 4
    assert names[4:7] == ["nearest_path"] * 3
    guarded = sel.choose(s)
    assert guarded.selector == "scripted"


def test_commitment_keeps_the_goal_while_its_frontier_lasts() -> None:
    a, b = _frontier(1.5, 0.0), _frontier(-1.5, 0.0)
    sel, _ = _selector(Scripted([b.goal_xy]))
    kept = sel.choose(_survey([a, b]), committed_xy=(1.45, 0.05))
    assert kept.frontier == a
    assert kept.selector == "committed"
    fresh = sel.choose(_survey([b]), committed_xy=(1.45, 0.05))
    assert fresh.frontier == b
    assert fresh.selector == "scripted"


def test_missing_damaged_or_mismatched_model_falls_back_to_nearest(tmp_path: Path) -> None:
    damaged = tmp_path / "damaged.onnx"
    damaged.write_bytes(b"not an onnx model")
    for path in (tmp_path / "missing.onnx", damaged, None):
        sel, note = load_selector(SelectionConfig(model_path=path), ObservationSpec())
        assert sel.name == "nearest"
        assert "policy unavailable" in note
        assert "flying with 'nearest'" in note


def test_the_configured_view_count_reaches_the_policy_and_a_bad_one_is_refused() -> None:
    seen: list[dict[str, object]] = []

    def factory(name: str, **kw: object):
        seen.append({"name": name, **kw})
        return make_selector("nearest")

    cfg = SelectionConfig(model_path=Path("m.onnx"), policy_views=8)
    load_selector(cfg, ObservationSpec(), factory)
    assert seen == [{"name": "policy", "model_path": Path("m.onnx"),
                     "obs_spec": ObservationSpec(), "views": 8,
                     "detour": DetourRule(5.0, 10.0)}]  # fmt: skip
    assert SelectionConfig().policy_views == 2
    with pytest.raises(ConfigError, match=r"SelectionConfig\.policy_views"):
        SelectionConfig(policy_views=3)


def test_the_detour_rule_is_configured_turned_off_with_zero_and_checked_by_name() -> None:
    assert SelectionConfig().detour_rule == DetourRule(5.0, 10.0)
    assert SelectionConfig(detour_factor=3.0, detour_margin_m=2.0).detour_rule == DetourRule(
        3.0, 2.0
    )
    assert SelectionConfig(detour_factor=0.0).detour_rule is None
    for bad in ({"detour_factor": 0.5}, {"detour_margin_m": -1.0}, {"detour_factor": math.nan}):
        with pytest.raises(ConfigError, match=r"SelectionConfig\.detour_factor"):
            SelectionConfig(**bad)


def test_policy_failing_in_flight_switches_to_the_fallback_for_good() -> None:
    class Broken:
        name = "policy"

        def select(self, ctx: SelectionContext) -> int:
            raise PolicyError("inference failed")

    a, b = _frontier(1.5, 0.0), _frontier(0.2, 0.0)
    sel, _ = _selector(Scripted([a.goal_xy]))
    sel.primary = Broken()  # type: ignore[assignment]
    choice = sel.choose(_survey([a, b]))
    assert choice.selector == "nearest"
    assert choice.frontier == b
    assert "policy failed in flight" in choice.note
    assert sel.choose(_survey([a, b])).selector == "nearest"


def test_shadows_fence_and_local_path_check() -> None:
    states = np.full(SPEC.shape, -1, dtype=np.int8)
    states[:, :20] = 0  # west half known free
    states[20, 19] = 1  # one seen hit at the boundary
    shadowed = with_shadows(states, SPEC, 0.3)
    assert shadowed[20, 21] == 1
    assert shadowed[20, 25] == -1
    assert shadowed[20, 10] == 0  # known cells keep their state
    cfg = PlannerConfig(robot_radius_m=0.1)
    fence = np.zeros(SPEC.shape, dtype=bool)
    fence[5:35, 5:35] = True
    robot = (2, 10)  # outside the fence: a way in is opened
    trav = flight_mask(states, SPEC, cfg, robot, fence, 0.3)
    assert trav[robot]
    assert trav[4, 10]
    assert not trav[2, 12]
    wp = np.array([SPEC.center_of(10, 5), SPEC.center_of(30, 15)])
    assert path_stays_clear(states, SPEC, cfg, wp, fence, 0.3) == path_is_clear(
        wp, SPEC, flight_mask(states, SPEC, cfg, SPEC.cell_of(*wp[0]), fence, 0.3)
    )
    blocked = np.array([SPEC.center_of(20, 5), SPEC.center_of(20, 19)])
    assert path_stays_clear(states, SPEC, cfg, blocked, fence, 0.3)[0] is False


def test_the_paper_mission_flies_the_plain_argmax_the_others_defer_detours() -> None:
    from flightstack.mission.config import MissionConfig

    assert MissionConfig.for_profile("paper").selection.detour_rule is None
    for profile in ("default", "arena"):
        assert MissionConfig.for_profile(profile).selection.detour_rule == DetourRule()


@dataclass
class ScoredByList:
    """A scoring policy (the ``ScoringPolicy`` protocol) with fixed per-frontier scores."""

    scores: list[float]
    detour: DetourRule | None
    name: str = "policy"
    obs_spec: ObservationSpec = field(default_factory=ObservationSpec)

    def evaluate(self, observation: Observation) -> tuple[np.ndarray, float]:
        logits = np.full(observation.mask.shape, -np.inf, dtype=np.float32)
        for slot, j in enumerate(observation.frontier_index):
            if j >= 0 and observation.mask[slot]:
                logits[slot] = self.scores[j]
        return logits, 0.0

    def select(self, ctx: SelectionContext) -> int:
        raise AssertionError("the mission scores through evaluate")


def _walled_survey(frontiers: list[Frontier]) -> Survey:
    """Free map (the env's mask); the flight's safe mask has a wall at x = 0.25 m, open above 1.5 m.

    A goal at (0.5, 0) is 0.5 m from the robot at the origin for the env, over 3 m round
    the wall's end for the flight.
    """
    states = np.zeros(SPEC.shape, dtype=np.int8)
    trav = np.ones(SPEC.shape, dtype=bool)
    safe = trav.copy()
    _, wall_col = SPEC.cell_of(0.25, 0.0)
    top_row, _ = SPEC.cell_of(0.0, 1.5)
    rows = np.arange(SPEC.rows)
    safe[rows[rows < top_row], wall_col] = False  # rows grow with y
    return Survey(
        0.0,
        ORIGIN,
        states,
        SPEC,
        trav,
        safe,
        SPEC.cell_of(0, 0),
        frontiers,
        [],
        len(frontiers),
        1.0,
    )


def test_flight_distance_is_the_path_plan_flies_on_the_safe_mask() -> None:
    behind, open_ = _frontier(0.5, 0.0), _frontier(-1.5, 0.0)
    s = _walled_survey([behind, open_])
    planner = PlannerConfig()
    assert flight_distance_m(s, behind.goal_xy, planner, 1.0) > 3.0  # round the wall's end
    assert flight_distance_m(s, open_.goal_xy, planner, 1.0) == pytest.approx(1.5, abs=0.11)
    boxed = dataclasses.replace(s, safe=np.zeros(SPEC.shape, dtype=bool))
    boxed.safe[s.robot_cell] = True  # nothing safe but where the robot is: no path, no stand-off
    assert flight_distance_m(boxed, open_.goal_xy, planner, 1.0) == math.inf


def test_the_mission_measures_detours_on_the_path_it_would_fly() -> None:
    behind, open_ = _frontier(0.5, 0.0), _frontier(-1.5, 0.0)
    s = _walled_survey([behind, open_])
    policy = ScoredByList([1.0, 0.0], DetourRule(factor=2.0, margin_m=1.0))
    sel, _ = _selector(Scripted([]))
    sel.primary = policy  # type: ignore[assignment]
    # The env's measure (the context's free mask): 0.5 m, no detour, the best score is flown.
    assert run_selector(policy, sel.context(s))[0] == 0
    # The mission's: 3.3 m of flight path is a detour under this rule.
    choice = sel.choose(s)
    assert choice.frontier == open_
    assert choice.note.startswith("deferred 1 frontier(s) reached only by a detour (")
    assert "m of path for 0.6 m)" in choice.note  # cell centres: 0.6 m apart


@pytest.mark.parametrize(
    ("reasons", "expected"),
    [
        ((), "complete"),
        ((BlacklistReason.UNOBSERVABLE,), "complete"),
        ((BlacklistReason.UNOBSERVABLE, BlacklistReason.BLOCKED), "frontiers unreachable"),
        ((BlacklistReason.UNREACHABLE,), "frontiers unreachable"),
        ((BlacklistReason.TIMEOUT,), "frontiers unreachable"),
    ],
)
def test_an_end_with_frontiers_held_back_for_a_failure_is_not_called_complete(
    reasons: tuple[BlacklistReason, ...], expected: str
) -> None:
    """SITL (generic airframe, high density): every path of a vehicle squeezed between a
    pole and the fence stayed blocked, its 4 frontiers were blacklisted and the mission
    said "complete" at 23 % known."""
    blacklist = FrontierBlacklist(0.3, 30.0, 3)
    held = [_frontier(-1.0 + 0.5 * i, 1.0) for i in range(len(reasons))]
    for f, reason in zip(held, reasons, strict=True):
        blacklist.add(f.goal_xy, reason, 10.0)
    ctx = SimpleNamespace(blacklist=blacklist, now_s=11.0)
    survey = SimpleNamespace(blacklisted=held, frontiers=[])
    assert _end_without_frontiers(cast(Any, ctx), cast(Any, survey)) == expected
