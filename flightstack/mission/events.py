"""What the executive tells the outside world: the observer protocol and its records.

The flight recorder (``flightstack.app.recorder``) and the CLI's progress line implement
``MissionObserver``; the mission never imports them. Every method gets the vehicle time.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

from flightstack.core.types import Pose, RangeScan, Setpoint
from flightstack.estimation import FilteredPose
from flightstack.mapping import OccupancyGrid
from flightstack.mission.decision import FlightPath, Survey
from flightstack.mission.selection import Choice
from flightstack.mission.states import MissionState, Outcome


@dataclass(frozen=True, eq=False)
class DecisionRecord:
    """One decision, with what it was based on (enough to replay it with another selector).

    Attributes:
        index: Decision number, from 0.
        survey: The map, pose and candidate frontiers.
        choice: The selection.
        path: The planned path (None when planning failed).
        map_ms: Mean time of one range-scan fusion since the previous decision, ms.
        known_fraction: Fraction of the map known at the decision.
        failure: Why planning failed ("" when it did not).
        wall_ms: Wall time of the whole decision, ms: both behaviours' updates (the
            stages plus what lies between them: the termination check, a re-survey after a
            blacklist release); 0 when not measured.
        cpu_ms: The mission thread's CPU time over the same span, ms (``time.thread_time``:
            wall time less preemption by other threads and processes, so a wall-time spike
            with no CPU-time spike is scheduling, not computation).
    """

    index: int
    survey: Survey
    choice: Choice
    path: FlightPath | None
    map_ms: float
    known_fraction: float
    failure: str = ""
    wall_ms: float = 0.0
    cpu_ms: float = 0.0

    @property
    def total_ms(self) -> float:
        """Map update + the whole decision (frontiers, selection, plan and the rest), ms.

        Without ``wall_ms``, the sum of the stages.
        """
        if self.wall_ms > 0.0:
            return self.map_ms + self.wall_ms
        plan_ms = self.path.plan_ms if self.path is not None else 0.0
        return self.map_ms + self.survey.frontiers_ms + self.choice.select_ms + plan_ms


@dataclass(frozen=True)
class Progress:
    """A snapshot for a progress display.

    Attributes:
        time_s: Vehicle time, s.
        state: Current state.
        known_fraction: Map known fraction (0..1).
        path_length_m: Distance flown so far, m.
        battery_frac: State of charge (0..1) or None.
        battery_v: Battery voltage, V, or None.
        decisions: Decisions taken.
        selector: Selector in charge.
        termination_reason: Why exploration ended ("" while it goes on).
    """

    time_s: float
    state: MissionState
    known_fraction: float
    path_length_m: float
    battery_frac: float | None
    battery_v: float | None
    decisions: int
    selector: str
    termination_reason: str = ""


class MissionObserver(Protocol):
    """Receives everything worth logging (all methods must be cheap and never raise)."""

    def on_state(
        self, t_s: float, old: MissionState, new: MissionState, outcome: Outcome, reason: str
    ) -> None:
        """A transition."""
        ...

    def on_pose(self, t_s: float, estimate: FilteredPose, raw: Pose | None) -> None:
        """The filtered pose (and the raw fix it used, if a new one came)."""
        ...

    def on_scan(self, t_s: float, scan: RangeScan, pose: Pose) -> None:
        """A fused range reading and the pose it was fused with."""
        ...

    def on_decision(self, record: DecisionRecord) -> None:
        """A decision."""
        ...

    def on_map(self, t_s: float, grid: OccupancyGrid) -> None:
        """A periodic map snapshot."""
        ...

    def on_setpoint(self, t_s: float, setpoint: Setpoint) -> None:
        """The setpoint sent this tick."""
        ...

    def on_message(self, t_s: float, level: int, text: str) -> None:
        """A log line (``logging`` levels)."""
        ...


class NullObserver:
    """An observer that ignores everything."""

    def on_state(
        self, t_s: float, old: MissionState, new: MissionState, outcome: Outcome, reason: str
    ) -> None:
        """Ignore."""

    def on_pose(self, t_s: float, estimate: FilteredPose, raw: Pose | None) -> None:
        """Ignore."""

    def on_scan(self, t_s: float, scan: RangeScan, pose: Pose) -> None:
        """Ignore."""

    def on_decision(self, record: DecisionRecord) -> None:
        """Ignore."""

    def on_map(self, t_s: float, grid: OccupancyGrid) -> None:
        """Ignore."""

    def on_setpoint(self, t_s: float, setpoint: Setpoint) -> None:
        """Ignore."""

    def on_message(self, t_s: float, level: int, text: str) -> None:
        """Ignore."""
