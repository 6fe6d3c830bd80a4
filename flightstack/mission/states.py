"""Mission states, behaviour outcomes and THE transition table.

``TRANSITIONS[(state, outcome)] -> state`` is total (every pair has an entry; a unit test
walks it) and safe: every failure edge of a state in the air leads to ``LAND`` (or to
``EMERGENCY_LAND`` when landing itself failed), ``DONE`` is entered from the air only through
a landing that succeeded (or an emergency landing that ran out of time, see below), and a
failsafe of lower priority can never pull the vehicle out of a landing.

Nominal flow::

    PREFLIGHT -> ARM -> TAKEOFF -> SPIN_SCAN -> SELECT -> PLAN -> FLY -> SPIN_SCAN -> ...
    SELECT --EXPLORED--> RETURN_HOME -> LAND -> DONE

Outcomes come from the running behaviour or from the failsafe monitor (battery, link,
tracking, geofence), whichever is more severe (``SEVERITY``). A failsafe outcome whose edge
is a self-loop (e.g. ``HOLD_REQUIRED`` while holding) is ignored by the executive; a
behaviour's self-loop re-enters the behaviour (e.g. ``RETURN_HOME --BLOCKED-->`` replans).

``EMERGENCY_LAND`` is the last resort: it keeps commanding a descent and disarms near the
ground; its only exits are ``SUCCEEDED`` (on the ground) and ``TIMED_OUT`` (the link is gone
and the vehicle's own setpoint watchdog, which lands it, has had its time).
"""

from __future__ import annotations

import enum
from collections.abc import Mapping
from types import MappingProxyType
from typing import Final


class MissionState(enum.Enum):
    """The executive's states."""

    PREFLIGHT = "preflight"
    ARM = "arm"
    TAKEOFF = "takeoff"
    SPIN_SCAN = "spin_scan"
    SELECT = "select"
    PLAN = "plan"
    FLY = "fly"
    RETURN_HOME = "return_home"
    LAND = "land"
    DONE = "done"
    HOLD = "hold"
    EMERGENCY_LAND = "emergency_land"


class Outcome(enum.Enum):
    """What a behaviour (or the failsafe monitor) reports; closed set."""

    SUCCEEDED = "succeeded"
    FAILED = "failed"
    TIMED_OUT = "timed_out"
    ABORTED = "aborted"
    EXPLORED = "explored"
    BLOCKED = "blocked"
    UNREACHABLE = "unreachable"
    SEEN = "seen"
    RESUMED = "resumed"
    RETURN_REQUIRED = "return_required"
    HOLD_REQUIRED = "hold_required"
    LAND_NOW = "land_now"


S = MissionState
O = Outcome  # noqa: E741 (a table reads better with one-letter names)

GROUND_STATES: Final = frozenset({S.PREFLIGHT, S.ARM, S.DONE})
"""States in which the vehicle has not left the ground (or is back on it)."""

AIRBORNE_STATES: Final = frozenset(set(S) - GROUND_STATES)
"""States in which the vehicle may be in the air."""

LANDING_STATES: Final = frozenset({S.LAND, S.EMERGENCY_LAND})
"""States that bring the vehicle down."""

FAILURE_OUTCOMES: Final = frozenset({O.FAILED, O.TIMED_OUT, O.ABORTED, O.LAND_NOW})
"""Outcomes after which the mission must end on the ground."""

FAILSAFE_OUTCOMES: Final = frozenset({O.LAND_NOW, O.HOLD_REQUIRED, O.RETURN_REQUIRED})
"""Outcomes the failsafe monitor emits, most severe first in ``SEVERITY``."""

SEVERITY: Final[Mapping[Outcome, int]] = MappingProxyType(
    {
        O.LAND_NOW: 100,
        O.ABORTED: 90,
        O.FAILED: 80,
        O.TIMED_OUT: 70,
        O.HOLD_REQUIRED: 60,
        O.RETURN_REQUIRED: 50,
        O.EXPLORED: 40,
        O.BLOCKED: 30,
        O.UNREACHABLE: 20,
        O.SEEN: 15,
        O.RESUMED: 10,
        O.SUCCEEDED: 0,
    }
)
"""When a behaviour and the failsafe monitor both report, the higher severity wins."""


def _ground(state: MissionState, success: MissionState) -> dict[tuple[S, O], S]:
    """On the ground: success moves on, anything else ends the mission (never flew)."""
    return {(state, o): (success if o is O.SUCCEEDED else S.DONE) for o in O}


def _airborne(state: MissionState, edges: dict[Outcome, MissionState]) -> dict[tuple[S, O], S]:
    """In the air: failures land, failsafes hold / return / land, unexpected outcomes land."""
    defaults = {
        O.FAILED: S.LAND,
        O.TIMED_OUT: S.LAND,
        O.ABORTED: S.LAND,
        O.LAND_NOW: S.LAND,
        O.HOLD_REQUIRED: S.HOLD,
        O.RETURN_REQUIRED: S.RETURN_HOME,
    }
    table = {(state, o): S.LAND for o in O}
    table.update({(state, o): target for o, target in defaults.items()})
    table.update({(state, o): target for o, target in edges.items()})
    return table


def _build() -> dict[tuple[MissionState, Outcome], MissionState]:
    table: dict[tuple[S, O], S] = {}
    table.update(_ground(S.PREFLIGHT, S.ARM))
    table.update(_ground(S.ARM, S.TAKEOFF))
    table.update(_airborne(S.TAKEOFF, {O.SUCCEEDED: S.SPIN_SCAN, O.RETURN_REQUIRED: S.LAND}))
    table.update(_airborne(S.SPIN_SCAN, {O.SUCCEEDED: S.SELECT, O.EXPLORED: S.RETURN_HOME}))
    table.update(_airborne(S.SELECT, {O.SUCCEEDED: S.PLAN, O.EXPLORED: S.RETURN_HOME}))
    table.update(
        _airborne(
            S.PLAN,
            {O.SUCCEEDED: S.FLY, O.UNREACHABLE: S.SELECT, O.EXPLORED: S.RETURN_HOME},
        )
    )
    table.update(
        _airborne(
            S.FLY,
            {
                O.SUCCEEDED: S.SPIN_SCAN,
                O.BLOCKED: S.PLAN,
                O.UNREACHABLE: S.SELECT,
                O.SEEN: S.SPIN_SCAN,
                O.EXPLORED: S.RETURN_HOME,
            },
        )
    )
    table.update(
        _airborne(
            S.RETURN_HOME,
            {O.SUCCEEDED: S.LAND, O.BLOCKED: S.RETURN_HOME, O.UNREACHABLE: S.LAND},
        )
    )
    table.update(
        _airborne(
            S.HOLD,
            {O.RESUMED: S.SELECT, O.HOLD_REQUIRED: S.HOLD, O.RETURN_REQUIRED: S.HOLD},
        )
    )
    # Landing: nothing but success leaves it, and a failure escalates.
    table.update({(S.LAND, o): S.EMERGENCY_LAND for o in O})
    table.update({(S.LAND, o): S.LAND for o in (O.LAND_NOW, O.HOLD_REQUIRED, O.RETURN_REQUIRED)})
    table[(S.LAND, O.SUCCEEDED)] = S.DONE
    table.update({(S.EMERGENCY_LAND, o): S.EMERGENCY_LAND for o in O})
    table[(S.EMERGENCY_LAND, O.SUCCEEDED)] = S.DONE
    table[(S.EMERGENCY_LAND, O.TIMED_OUT)] = S.DONE
    table.update({(S.DONE, o): S.DONE for o in O})
    return table


TRANSITIONS: Final[Mapping[tuple[MissionState, Outcome], MissionState]] = MappingProxyType(_build())
"""The one transition table: (state, outcome) -> next state; total over both enums."""


def next_state(state: MissionState, outcome: Outcome) -> MissionState:
    """Look the successor up in ``TRANSITIONS``."""
    return TRANSITIONS[(state, outcome)]


def more_severe(a: Outcome | None, b: Outcome | None) -> Outcome | None:
    """The more severe of two outcomes (None counts as "nothing to report")."""
    if a is None:
        return b
    if b is None:
        return a
    return a if SEVERITY[a] >= SEVERITY[b] else b


def transition_table_rows() -> list[tuple[str, str, str]]:
    """The table as (state, outcome, next) rows for documentation and the report."""
    return [(s.name, o.name, TRANSITIONS[(s, o)].name) for s in S for o in O]
