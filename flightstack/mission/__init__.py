"""The mission executive: states, behaviours, failsafes, blacklist, goal selection.

Public API: ``MissionConfig``, ``MissionContext``, ``MissionExecutive``, ``run_mission``,
``MissionState``, ``Outcome``, ``TRANSITIONS``, ``MissionObserver``, ``DecisionRecord``.
"""

from flightstack.mission.config import MissionConfig
from flightstack.mission.context import MissionContext, PoseFeed
from flightstack.mission.events import DecisionRecord, MissionObserver, NullObserver, Progress
from flightstack.mission.executive import MissionExecutive
from flightstack.mission.runner import RunLimits, run_mission
from flightstack.mission.states import TRANSITIONS, MissionState, Outcome

__all__ = [
    "TRANSITIONS",
    "DecisionRecord",
    "MissionConfig",
    "MissionContext",
    "MissionExecutive",
    "MissionObserver",
    "MissionState",
    "NullObserver",
    "Outcome",
    "PoseFeed",
    "Progress",
    "RunLimits",
    "run_mission",
]
