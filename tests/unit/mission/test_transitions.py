"""The transition table is total, and every failure path ends on the ground."""

from __future__ import annotations

import itertools

from hypothesis import given, settings
from hypothesis import strategies as st

from flightstack.mission.states import (
    AIRBORNE_STATES,
    FAILURE_OUTCOMES,
    GROUND_STATES,
    LANDING_STATES,
    SEVERITY,
    TRANSITIONS,
    MissionState,
    Outcome,
    more_severe,
    transition_table_rows,
)

S, O = MissionState, Outcome  # noqa: E741 (table names)


def test_table_is_total_over_states_and_outcomes() -> None:
    assert set(TRANSITIONS) == set(itertools.product(S, O))
    assert all(isinstance(v, MissionState) for v in TRANSITIONS.values())
    assert len(transition_table_rows()) == len(S) * len(O)


def test_done_is_absorbing() -> None:
    assert all(TRANSITIONS[(S.DONE, o)] is S.DONE for o in O)


def test_done_is_entered_from_the_air_only_through_a_landing() -> None:
    entries = {(s, o) for (s, o), t in TRANSITIONS.items() if t is S.DONE and s is not S.DONE}
    from_air = {(s, o) for s, o in entries if s in AIRBORNE_STATES}
    assert from_air == {
        (S.LAND, O.SUCCEEDED),
        (S.EMERGENCY_LAND, O.SUCCEEDED),
        (S.EMERGENCY_LAND, O.TIMED_OUT),
    }
    # from the ground any non-success ends the mission without flying
    assert all(s in GROUND_STATES for s, o in entries - from_air)


def test_every_failure_edge_in_the_air_lands() -> None:
    for s in AIRBORNE_STATES:
        for o in FAILURE_OUTCOMES:
            assert TRANSITIONS[(s, o)] in LANDING_STATES | {S.DONE}, (s, o)


def _reachable_by_failures(start: MissionState) -> set[MissionState]:
    seen, todo = set(), [start]
    while todo:
        s = todo.pop()
        for o in FAILURE_OUTCOMES:
            t = TRANSITIONS[(s, o)]
            if t not in seen:
                seen.add(t)
                todo.append(t)
    return seen


def test_failure_walks_only_descend_and_end_on_the_ground() -> None:
    # Walking failure outcomes from any state visits only landing states and DONE ...
    for s in S:
        assert _reachable_by_failures(s) <= LANDING_STATES | {S.DONE}, s
    # ... and DONE is reachable from every state of that walk (no failure trap in the air).
    for s in LANDING_STATES:
        assert S.DONE in {TRANSITIONS[(s, o)] for o in O}


def test_lower_priority_failsafes_never_leave_a_landing() -> None:
    for o in (O.HOLD_REQUIRED, O.RETURN_REQUIRED, O.LAND_NOW, O.BLOCKED, O.RESUMED):
        assert TRANSITIONS[(S.LAND, o)] in LANDING_STATES
        assert TRANSITIONS[(S.EMERGENCY_LAND, o)] is S.EMERGENCY_LAND
    # critical battery beats a geofence return and a hold when both fire
    assert more_severe(O.RETURN_REQUIRED, O.LAND_NOW) is O.LAND_NOW
    assert more_severe(O.LAND_NOW, O.HOLD_REQUIRED) is O.LAND_NOW
    assert SEVERITY[O.LAND_NOW] == max(SEVERITY.values())


def test_every_state_is_reachable_from_preflight() -> None:
    seen, todo = {S.PREFLIGHT}, [S.PREFLIGHT]
    while todo:
        s = todo.pop()
        for o in O:
            t = TRANSITIONS[(s, o)]
            if t not in seen:
                seen.add(t)
                todo.append(t)
    assert seen == set(S)


def test_nominal_mission_flow() -> None:
    flow = [
        (S.PREFLIGHT, O.SUCCEEDED, S.ARM),
        (S.ARM, O.SUCCEEDED, S.TAKEOFF),
        (S.TAKEOFF, O.SUCCEEDED, S.SPIN_SCAN),
        (S.SPIN_SCAN, O.SUCCEEDED, S.SELECT),
        (S.SELECT, O.SUCCEEDED, S.PLAN),
        (S.PLAN, O.SUCCEEDED, S.FLY),
        (S.FLY, O.SUCCEEDED, S.SPIN_SCAN),
        (S.FLY, O.BLOCKED, S.PLAN),
        (S.FLY, O.SEEN, S.SPIN_SCAN),
        (S.PLAN, O.UNREACHABLE, S.SELECT),
        (S.SELECT, O.EXPLORED, S.RETURN_HOME),
        (S.RETURN_HOME, O.SUCCEEDED, S.LAND),
        (S.LAND, O.SUCCEEDED, S.DONE),
        (S.FLY, O.HOLD_REQUIRED, S.HOLD),
        (S.HOLD, O.RESUMED, S.SELECT),
        (S.HOLD, O.TIMED_OUT, S.LAND),
        (S.LAND, O.FAILED, S.EMERGENCY_LAND),
        (S.FLY, O.RETURN_REQUIRED, S.RETURN_HOME),
    ]
    for s, o, t in flow:
        assert TRANSITIONS[(s, o)] is t, (s, o)


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.sampled_from(list(O)), min_size=1, max_size=40),
    st.sampled_from(sorted(FAILURE_OUTCOMES, key=lambda o: o.value)),
)
def test_after_a_failure_in_the_air_the_mission_never_climbs_again(
    before: list[Outcome], failure: Outcome
) -> None:
    # Property: from any state reached by arbitrary outcomes, once a failure hits an
    # airborne state, any continuation of failures stays in {LAND, EMERGENCY_LAND, DONE}.
    state = S.PREFLIGHT
    for o in before:
        state = TRANSITIONS[(state, o)]
    if state not in AIRBORNE_STATES:
        return
    state = TRANSITIONS[(state, failure)]
    for _ in range(5):
        assert state in LANDING_STATES | {S.DONE}
        state = TRANSITIONS[(state, failure)]
