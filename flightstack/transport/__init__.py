"""The vehicle interface (capabilities), its data types and errors, and an in-process fake.

Bridges to real vehicles implement ``Vehicle`` in ``firmware_bridge``; ``flightstack.app.wiring``
picks one by the link URI's scheme.
"""

from flightstack.transport.errors import (
    CapabilityUnavailable,
    ConnectFailed,
    DependencyMissing,
    LinkLost,
    NotConnected,
    NotReady,
    UnsupportedLink,
)
from flightstack.transport.mocap import MocapSource
from flightstack.transport.ranges import RangeSource
from flightstack.transport.vehicle import (
    Actions,
    BatteryLevel,
    BatteryState,
    ExternalPoseInput,
    FlightPhase,
    Link,
    LinkEvent,
    LinkEventKind,
    LinkState,
    LinkStatus,
    Offboard,
    Readiness,
    SetpointStats,
    Telemetry,
    Vehicle,
    VehicleClock,
    VehicleInfo,
    VehicleState,
)

__all__ = [
    "Actions",
    "BatteryLevel",
    "BatteryState",
    "CapabilityUnavailable",
    "ConnectFailed",
    "DependencyMissing",
    "ExternalPoseInput",
    "FlightPhase",
    "Link",
    "LinkEvent",
    "LinkEventKind",
    "LinkLost",
    "LinkState",
    "LinkStatus",
    "MocapSource",
    "NotConnected",
    "NotReady",
    "Offboard",
    "RangeSource",
    "Readiness",
    "SetpointStats",
    "Telemetry",
    "UnsupportedLink",
    "Vehicle",
    "VehicleClock",
    "VehicleInfo",
    "VehicleState",
]
