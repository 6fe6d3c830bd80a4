"""``flightstack replay LOG``: re-run a flight log's decisions through another selector or model.

Each ``/decision`` message of the log holds the map, the pose and the candidate frontiers the
mission chose from. Replay rebuilds the decision's survey as the mission made it (the flight
masks from the logged mission set-up, the ``/config`` channel; the logged candidates), gives
the other selector the same ``SelectionContext`` and the policy's detour rule the same flight
paths, and reports where the choices differ and how far apart the two goals are. The
replayed selector sees the logged maps, not the maps its own choices would have produced: it
answers "what would it have chosen here", not "how would it have flown".
"""

from __future__ import annotations

import dataclasses
import math
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from flightstack.app import flightlog, schemas
from flightstack.app.config import mission_from_table
from flightstack.core.errors import ConfigError, InvalidInput
from flightstack.core.types import GridSpec, Pose
from flightstack.exploration.observation import ObservationSpec
from flightstack.exploration.selectors import DetourRule, FrontierSelector
from flightstack.mapping import OccupancyGrid
from flightstack.mission.blacklist import FrontierBlacklist
from flightstack.mission.config import MissionConfig
from flightstack.mission.context import geofence_for, mission_survey
from flightstack.mission.decision import Survey
from flightstack.mission.selection import flight_distances, run_selector, survey_context
from flightstack.policy.registry import make_selector


@dataclass(frozen=True)
class ReplayedDecision:
    """One decision, logged and replayed.

    Attributes:
        index: Decision number in the log.
        t_s: Vehicle time of the decision, s.
        frontiers: Number of candidates.
        logged: Index the flight chose.
        logged_selector: Selector that chose it in flight.
        replayed: Index the replayed selector chooses.
        goal_distance_m: Distance between the two chosen goals, m.
    """

    index: int
    t_s: float
    frontiers: int
    logged: int
    logged_selector: str
    replayed: int
    goal_distance_m: float

    @property
    def same(self) -> bool:
        """True when both chose the same frontier."""
        return self.logged == self.replayed


@dataclass(frozen=True)
class ReplayReport:
    """The comparison.

    Attributes:
        log: The flight log.
        selector: Name of the replayed selector (or the model path).
        decisions: Every replayed decision.
    """

    log: Path
    selector: str
    decisions: list[ReplayedDecision] = field(default_factory=list)

    @property
    def agreement(self) -> float:
        """Fraction of decisions where both chose the same frontier (1.0 without decisions)."""
        if not self.decisions:
            return 1.0
        return sum(d.same for d in self.decisions) / len(self.decisions)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready view."""
        return {
            "log": str(self.log),
            "selector": self.selector,
            "decisions": len(self.decisions),
            "agreement": self.agreement,
            "differences": [d.__dict__ for d in self.decisions if not d.same],
        }


def read_log(log: Path) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """The ``/config`` and the ``/decision`` messages of a flight log (a cut log: its whole part).

    Raises:
        ConfigError: The file cannot be read.
        InvalidInput: It is not a flight log, or holds no decision.
    """
    contents = flightlog.read_log(log, topics=["/config", "/decision"])
    decisions = contents.topic("/decision")
    if not decisions:
        raise flightlog.lacking(contents, "no decision to replay")
    flightlog.warn_if_incomplete(contents)
    configs = contents.topic("/config")
    return (configs[0] if configs else {}), decisions


def logged_mission(config: dict[str, Any]) -> MissionConfig:
    """The mission set-up of a log's ``/config``; the profile's own for a log it cannot read.

    Raises:
        ConfigError: Not even the logged profile is known.
    """
    try:
        return mission_from_table(config)
    except ConfigError:
        # A log of an older version whose keys have since changed: its profile's defaults.
        profile = config.get("profile", "default")
        return MissionConfig.for_profile(profile if isinstance(profile, str) else "default")


def logged_grid(d: dict[str, Any], mission: MissionConfig) -> tuple[OccupancyGrid, Pose]:
    """The map and pose of one logged decision."""
    s = d["spec"]
    spec = GridSpec(s["origin_x"], s["origin_y"], s["resolution_m"], s["rows"], s["cols"])
    states = schemas.unpack_states(d["states"], spec.rows, spec.cols)
    p = d["pose"]
    return OccupancyGrid.from_states(spec, states, mission.mapper), Pose(
        p["x"], p["y"], p["z"], p["yaw"]
    )


def logged_survey(d: dict[str, Any], mission: MissionConfig) -> Survey:
    """The survey the mission made at a logged decision (``MissionContext.survey``).

    Its candidates are the logged ones (the blacklist of the flight is not in the log).
    """
    grid, pose = logged_grid(d, mission)
    sel = mission.selection
    blacklist = FrontierBlacklist(
        sel.blacklist_radius_m, sel.blacklist_retry_s, sel.blacklist_max_attempts
    )
    fence = geofence_for(mission, grid.spec)[1]
    s = mission_survey(mission, grid, pose, blacklist, float(d["t"]), fence)
    frontiers = [schemas.frontier_from_json(f) for f in d["frontiers"]]
    return dataclasses.replace(s, frontiers=frontiers)


def _build(selector: str | None, model: Path | None, config: dict[str, Any]) -> FrontierSelector:
    if model is not None:
        spec_json = config.get("observation")
        obs = ObservationSpec(**spec_json) if isinstance(spec_json, dict) else ObservationSpec()
        # The flight's own view count; logs older than the setting were flown with one view.
        selection = config.get("selection")
        table = selection if isinstance(selection, dict) else {}
        views = table.get("policy_views", 1)
        # Logs older than the detour rule were flown without it (factor 0).
        detour = DetourRule.from_settings(
            float(table.get("detour_factor", 0.0)), float(table.get("detour_margin_m", 0.0))
        )
        return make_selector("policy", model_path=model, obs_spec=obs, views=views, detour=detour)
    if selector is None:
        raise ConfigError("replay needs --selector NAME or --model PATH")
    return make_selector(selector)


def replay(log: Path, selector: str | None = None, model: Path | None = None) -> ReplayReport:
    """Replay every decision of ``log`` (see the module docstring).

    Raises:
        ConfigError: Unreadable log, or no selector / model given.
        PolicyError: The model cannot be loaded.
        InvalidInput: The log holds no decision.
    """
    config, decisions = read_log(log)
    try:
        other = _build(selector, model, config)
        mission = logged_mission(config)
        rng = np.random.default_rng(int(config.get("selection", {}).get("seed", 0)))
    except (TypeError, ValueError, AttributeError, KeyError) as e:
        raise InvalidInput(f"{log}: its /config is malformed ({e!r})") from e
    out: list[ReplayedDecision] = []
    for n, d in enumerate(decisions):
        try:
            replayed = _replay_one(d, other, mission, rng)
        except (KeyError, TypeError, ValueError, IndexError, AttributeError, zlib.error) as e:
            raise InvalidInput(f"{log}: logged decision #{n} is malformed ({e!r})") from e
        if replayed is not None:
            out.append(replayed)
    name = str(model) if model is not None else other.name
    return ReplayReport(log, name, out)


def _replay_one(
    d: dict[str, Any], other: FrontierSelector, mission: MissionConfig, rng: np.random.Generator
) -> ReplayedDecision | None:
    if not d["frontiers"] or d.get("selector") == "committed":
        return None
    s = logged_survey(d, mission)
    ctx = survey_context(s, mission.planner, mission.sensor_range_m, rng)
    distance = flight_distances(s, mission.planner, mission.standoff_max_m)
    index, _scores, _note = run_selector(other, ctx, distance)
    a = ctx.frontiers[int(d["chosen"])].goal_xy
    b = ctx.frontiers[index].goal_xy
    return ReplayedDecision(int(d["index"]), float(d["t"]), len(ctx.frontiers),
                            int(d["chosen"]), str(d["selector"]), index,
                            math.dist(a, b))  # fmt: skip


def format_report(report: ReplayReport) -> str:
    """The report as text, one line per differing decision."""
    lines = [f"{report.log}: {len(report.decisions)} decisions replayed with {report.selector}; "
             f"same choice in {report.agreement:.0%}"]  # fmt: skip
    for d in report.decisions:
        if not d.same:
            lines.append(f"  decision {d.index:3d} at t={d.t_s:7.1f} s: flight chose #{d.logged} "
                         f"({d.logged_selector}), replay #{d.replayed} of {d.frontiers}; goals "
                         f"{d.goal_distance_m:.2f} m apart")  # fmt: skip
    return "\n".join(lines)


__all__ = ["ReplayReport", "ReplayedDecision", "format_report", "replay"]
