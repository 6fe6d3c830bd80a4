"""``MissionContext``: the state the behaviours share, and the one way setpoints leave.

Single-threaded: only the executive's tick touches it. It owns the shared exploration
objects (occupancy grid, pose filter, controller, blacklist, goal selector) and the mission's
running facts (home, goal, path, distance flown, termination reason). Every setpoint goes
through ``send``, which clamps it into the geofence and starts offboard control when needed.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import numpy.typing as npt

from flightstack.control import FollowerConfig, Geofence, PathFollower, PositionController, Target
from flightstack.core.errors import InvalidInput, LinkTimeout
from flightstack.core.types import Frontier, GridSpec, Pose, RangeScan, Setpoint
from flightstack.estimation import FilteredPose, PoseFilter
from flightstack.mapping import OccupancyGrid
from flightstack.mission.beam_health import BeamHealth
from flightstack.mission.blacklist import FrontierBlacklist
from flightstack.mission.config import MissionConfig
from flightstack.mission.decision import FlightPath, Survey, fence_cells, survey
from flightstack.mission.events import MissionObserver, NullObserver
from flightstack.mission.selection import Choice, GoalSelector, SelectorFactory
from flightstack.policy.registry import make_selector
from flightstack.transport.vehicle import BatteryState, LinkStatus, Vehicle, VehicleState

logger = logging.getLogger(__name__)


class PoseFeed(Protocol):
    """External pose fixes (mocap) with timestamps on the vehicle clock."""

    def latest(self) -> Pose | None:
        """The newest fix, or None."""
        ...


@dataclass
class Telemetry:
    """What the vehicle said on this tick (mutable; refreshed by ``Perception``).

    Attributes:
        vehicle_pose: The vehicle's own estimate.
        state: Armed / flying state.
        battery: Battery state.
        link: Link status.
        scan: Latest range reading.
        min_range_m: Shortest valid hit of the latest reading, m (inf: none).
    """

    vehicle_pose: Pose | None = None
    state: VehicleState | None = None
    battery: BatteryState | None = None
    link: LinkStatus | None = None
    scan: RangeScan | None = None
    min_range_m: float = math.inf


def geofence_for(config: MissionConfig, spec: GridSpec) -> tuple[Geofence, npt.NDArray[np.bool_]]:
    """The map square shrunk by the margin, and the mask of the cells whose centre is in it."""
    m = config.map
    half = m.side_m / 2.0 - config.failsafe.geofence_margin_m
    fence = Geofence(m.center_x - half, m.center_x + half, m.center_y - half, m.center_y + half)
    return fence, fence_cells(spec, fence.x_min, fence.x_max, fence.y_min, fence.y_max)


def mission_survey(
    config: MissionConfig,
    grid: OccupancyGrid,
    pose: Pose,
    blacklist: FrontierBlacklist,
    now_s: float,
    fence: npt.NDArray[np.bool_] | None,
) -> Survey:
    """The survey a decision of this mission makes (``MissionContext.survey``; replays too)."""
    return survey(
        grid,
        pose,
        config.frontier,
        config.planner,
        blacklist,
        now_s,
        fence,
        unknown_clearance_m=config.path_clearance_m,
        safe_shadow_m=config.obstacle_shadow_m,
    )


class MissionContext:
    """Shared mission state (see the module docstring).

    Args:
        config: The mission configuration.
        vehicle: The connected vehicle.
        observer: Receives the log stream; ignored when None.
        mocap: External pose fixes; the vehicle's own estimate is fused when None.
        selector_factory: Builds selectors by name (tests inject fakes).
    """

    def __init__(
        self,
        config: MissionConfig,
        vehicle: Vehicle,
        observer: MissionObserver | None = None,
        mocap: PoseFeed | None = None,
        selector_factory: SelectorFactory = make_selector,
    ) -> None:
        self.config = config
        self.vehicle = vehicle
        self.observer: MissionObserver = observer if observer is not None else NullObserver()
        self.mocap = mocap
        m = config.map
        self.spec = GridSpec.centered(m.side_m, m.resolution_m, (m.center_x, m.center_y))
        self.grid = OccupancyGrid(self.spec, config.mapper)
        self.filter = PoseFilter(config.pose_filter)
        self.controller = PositionController(config.controller)
        self.geofence, self.fence_mask = geofence_for(config, self.spec)
        sel = config.selection
        self.blacklist = FrontierBlacklist(
            sel.blacklist_radius_m, sel.blacklist_retry_s, sel.blacklist_max_attempts
        )
        self.rng = np.random.default_rng(sel.seed)
        self.selector = GoalSelector(
            sel,
            config.observation,
            config.planner,
            config.sensor_range_m,
            self.rng,
            selector_factory,
            standoff_max_m=config.standoff_max_m,
        )
        self.tel = Telemetry()
        self.now_s = 0.0
        self.dt_s = 0.0
        self.estimate: FilteredPose | None = None
        self.home: Pose | None = None
        self.takeoff_s: float | None = None
        self.goal: Frontier | None = None
        self.committed_xy: tuple[float, float] | None = None
        self.reached_xy: tuple[float, float] | None = None
        self.arrivals = 0
        self.path: FlightPath | None = None
        self.follower: PathFollower | None = None
        self.replans = 0
        self.decisions = 0
        self.distance_m = 0.0
        self.distance_raw_m = 0.0
        self.exploration_distance_m: float | None = None
        self.home_path_m = 0.0
        self.termination_reason = ""
        self.hold_cause = ""
        self.failure = ""
        self._hold: tuple[float, float, float, float] | None = None
        self._hold_pinned = False
        self.pending: tuple[Survey, Choice] | None = None
        # Wall and thread CPU time of the pending decision's survey + choice, ms.
        self.pending_wall_ms = 0.0
        self.pending_cpu_ms = 0.0
        self.goal_deadline_s = math.inf
        self.scan_ms_total = 0.0
        self.scans_since_decision = 0
        self.scans_fused = 0
        self.settle_s_total = 0.0
        """Vehicle time SELECT and PLAN spent waiting for the vehicle to settle, s."""
        self.settle_timeouts = 0
        """Settling waits that ended on ``settle_timeout_s`` rather than settled."""
        self.fill_rays_fused = 0
        """Free rays the sweep fill added between successive readings of a beam."""
        self.reading_interval_s: float | None = None
        """Measured time between range readings, s (None until two arrived)."""
        self.beam_health = BeamHealth()
        """No-returns that contradict the map are withheld; dead beams (``beam_health``)."""
        self._undelivered = 0

    @property
    def pose(self) -> Pose:
        """The filtered pose now.

        Raises:
            InvalidInput: No estimate yet (no tracking since start-up).
        """
        if self.estimate is None:
            raise InvalidInput("no pose estimate yet (no tracking)")
        return self.estimate.pose

    @property
    def cruise_z(self) -> float:
        """Flight height, m."""
        return self.config.cruise_height_m

    @property
    def flight_time_s(self) -> float:
        """Time since take-off, s (0 before)."""
        return 0.0 if self.takeoff_s is None else self.now_s - self.takeoff_s

    def message(self, level: int, text: str) -> None:
        """Log a line and hand it to the observer."""
        logger.log(level, "%s", text)
        self.observer.on_message(self.now_s, level, text)

    def send(self, setpoint: Setpoint) -> Setpoint:
        """Clamp into the geofence and send (starting offboard control if needed)."""
        pose = self.estimate.pose if self.estimate is not None else None
        x, y = (pose.x, pose.y) if pose is not None else (setpoint.x, setpoint.y)
        sp = self.geofence.clamp_setpoint(setpoint, x, y)
        offboard = self.vehicle.offboard
        try:
            if offboard.is_active:
                offboard.send(sp)
            else:
                self.controller.reset()
                offboard.start(sp, timeout_s=self.config.command_timeout_s)
        except LinkTimeout as e:
            # A silent link is the link failsafe's business (hold, then land), not a fault
            # of the behaviour that tried to send.
            self._undelivered += 1
            if self._undelivered == 1:
                self.message(logging.WARNING, f"setpoint not delivered: {e}")
            return sp
        self._undelivered = 0
        self.observer.on_setpoint(self.now_s, sp)
        return sp

    def capture_hold(self, yaw: float | None = None) -> tuple[float, float, float, float]:
        """Hold where the vehicle is now (at cruise height), with ``yaw`` or the present one."""
        pose = self.pose
        hold = (pose.x, pose.y, self.cruise_z, pose.yaw if yaw is None else yaw)
        self.hold_position = hold
        return hold

    @property
    def hold_position(self) -> tuple[float, float, float, float] | None:
        """Where ``hover`` holds: (x, y, z, yaw), m and rad, ENU; None = capture on use."""
        return self._hold

    @hold_position.setter
    def hold_position(self, hold: tuple[float, float, float, float] | None) -> None:
        self._hold = hold
        self._hold_pinned = False  # a new hold is a stop point unless pinned

    @property
    def hold_pinned(self) -> bool:
        """True when the hold is a place to go to, not just where the vehicle was told to stop.

        Set by ``pin_hold`` (a back-off from an obstacle): settling waits to be back there.
        """
        return self._hold_pinned

    def pin_hold(self, x: float, y: float, yaw: float) -> None:
        """Hold at (x, y), m (at cruise height, heading ``yaw``, rad): a place to go to."""
        self.hold_position = (x, y, self.cruise_z, yaw)
        self._hold_pinned = True

    def hover(self) -> Setpoint:
        """Send one station-keeping setpoint at the held position (captured when unset)."""
        x, y, z, yaw = self.hold_position if self.hold_position is not None else self.capture_hold()
        return self.track(Target(x, y, z, yaw))

    def track(self, target: Target) -> Setpoint:
        """Run the PID towards ``target`` and send the result."""
        sp = self.controller.update(self.pose, target, self.dt_s, self.now_s)
        return self.send(sp)

    def start_path(self, path: FlightPath, follower_cfg: FollowerConfig | None = None) -> None:
        """Make ``path`` the one the follower flies."""
        self.path = path
        self.follower = PathFollower(path.waypoints, follower_cfg or self.config.follower)
        self.hold_position = None

    def survey(self) -> Survey:
        """The map as a decision sees it now (inside the geofence)."""
        return mission_survey(
            self.config, self.grid, self.pose, self.blacklist, self.now_s, self.fence_mask
        )

    def stop_offboard(self) -> None:
        """Stop the setpoint stream if it runs (the vehicle holds)."""
        if self.vehicle.offboard.is_active:
            self.vehicle.offboard.stop()
