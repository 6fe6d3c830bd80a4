"""Flight control: PID position/yaw controller, path follower, geofence clamp."""

from flightstack.control.follower import FollowCommand, FollowerConfig, PathFollower
from flightstack.control.geofence import Geofence
from flightstack.control.pid import (
    Pid,
    PidGains,
    PositionController,
    PositionControllerConfig,
    Target,
)

__all__ = [
    "FollowCommand",
    "FollowerConfig",
    "Geofence",
    "PathFollower",
    "Pid",
    "PidGains",
    "PositionController",
    "PositionControllerConfig",
    "Target",
]
