"""The shared kernel: value types, frames, clocks and errors used by every package."""

from flightstack.core.errors import (
    CommandRejected,
    ConfigError,
    FlightstackError,
    InvalidInput,
    LinkTimeout,
    NoPathFound,
    PlanningError,
    PolicyError,
    PolicySpecMismatch,
    TransportError,
)
from flightstack.core.types import (
    Frontier,
    GridSpec,
    Pose,
    RangeScan,
    Setpoint,
    SetpointKind,
    Twist,
)

__all__ = [
    "CommandRejected",
    "ConfigError",
    "FlightstackError",
    "Frontier",
    "GridSpec",
    "InvalidInput",
    "LinkTimeout",
    "NoPathFound",
    "PlanningError",
    "PolicyError",
    "PolicySpecMismatch",
    "Pose",
    "RangeScan",
    "Setpoint",
    "SetpointKind",
    "TransportError",
    "Twist",
]
