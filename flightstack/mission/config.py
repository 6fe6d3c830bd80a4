"""Mission configuration: frozen dataclasses with defaults, validation and profiles.

``MissionConfig.for_profile(name)`` gathers the shared exploration core's configs (the same
``MapperConfig`` / ``FrontierConfig`` / ``PlannerConfig`` / ``ObservationSpec`` the training
env uses for that profile) and the flight-only ones (spin, follower, PID, filter, budgets,
failsafes, selection). ``flightstack.app.config`` builds it from TOML; nothing here reads files.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from pathlib import Path

from flightstack.control import FollowerConfig, PositionControllerConfig
from flightstack.core.errors import ConfigError
from flightstack.core.profiles import check_profile
from flightstack.estimation import PoseFilterConfig
from flightstack.exploration.frontiers import FrontierConfig
from flightstack.exploration.observation import DEFAULT_VIEWS, ObservationSpec, check_views
from flightstack.exploration.selectors import (
    DETOUR_FACTOR,
    DETOUR_MARGIN_M,
    DetourRule,
)
from flightstack.mapping import MapperConfig
from flightstack.mapping.sweep import SweepFillConfig
from flightstack.planning import PlannerConfig
from flightstack.policy.registry import SELECTOR_NAMES

# Reference spin (reference_spec.md 2.3 / 9.1): goal = yaw + pi/2 + 0.02 rad, stop within
# 0.15 rad (real config). Stopping 0.15 rad short of pi/2 + 0.02 sweeps only 82.5 degrees
# with 4 beams, so our default turns 0.15 rad further: the sweep is >= 91.15 degrees.
REFERENCE_SPIN_RAD = math.pi / 2.0 + 0.02
REFERENCE_SPIN_THRESHOLD_RAD = 0.15
# The widest wedge between a beam's successive rays that may be filled as free, m: the
# forest's poles have 0.25 m radius, so none hides in a 0.2 m wedge. The spin turns no faster
# than keeps its wedges this narrow at the sensor range, and the sweep fill uses the same
# bound for the wedges flown past.
FOREST_WEDGE_M = 0.2


def _positive(obj: object, *names: str) -> None:
    for name in names:
        value = getattr(obj, name)
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{type(obj).__name__}.{name} must be a number, got {value!r}")
        if not (math.isfinite(value) and value > 0.0):
            raise ConfigError(f"{type(obj).__name__}.{name} must be finite and > 0, got {value}")


DEFAULT_MODEL = Path("models/frontier_policy.onnx")
"""The shipped policy (``models/MODEL_CARD.md``), relative to the working directory."""
PROFILE_MODELS: dict[str, Path] = {}
"""Models shipped for one profile, beside ``DEFAULT_MODEL`` (``models/MODEL_CARD.md``)."""


def shipped_model(profile: str) -> Path:
    """The shipped ONNX model the missions of ``profile`` fly by default."""
    return PROFILE_MODELS.get(profile, DEFAULT_MODEL)


@dataclass(frozen=True, slots=True)
class SpinConfig:
    """Spin-scan: turn in place so the 4 beams sweep the full circle.

    Attributes:
        angle_rad: Commanded turn, rad (a little over 90 degrees plus the stop threshold).
        yaw_rate_rad_s: Turn rate, rad/s (slow enough that successive 10 Hz readings are
            closer than one cell at the mapping range).
        stop_threshold_rad: Done when the heading is this close to the goal, rad.
        timeout_s: Deadline, s.
        skip_if_known_frac: Skip the spin when at least this fraction of the cells within the
            mapping range is already known (the turn would show nothing new); 1.0 never skips.
        max_ray_gap_m: Largest arc between the same beam's successive readings at the mapping
            range, m (about one cell leaves no unknown wedges between rays): the turn rate is
            capped at ``max_ray_gap_m / range * reading_rate`` with the reading rate measured
            on the link; 0 turns at ``yaw_rate_rad_s`` whatever the reading rate.
        min_yaw_rate_rad_s: That cap never goes below this, rad/s (a very slow link would
            otherwise make spins take minutes).
    """

    angle_rad: float = REFERENCE_SPIN_RAD + REFERENCE_SPIN_THRESHOLD_RAD
    yaw_rate_rad_s: float = 0.35
    stop_threshold_rad: float = REFERENCE_SPIN_THRESHOLD_RAD
    timeout_s: float = 30.0
    skip_if_known_frac: float = 1.0
    max_ray_gap_m: float = 0.0
    min_yaw_rate_rad_s: float = 0.1

    def __post_init__(self) -> None:
        """Validate."""
        _positive(self, "angle_rad", "yaw_rate_rad_s", "stop_threshold_rad", "timeout_s")
        _positive(self, "min_yaw_rate_rad_s")
        if not 0.0 < self.skip_if_known_frac <= 1.0:
            raise ConfigError("SpinConfig.skip_if_known_frac must lie in (0, 1]")
        if not (math.isfinite(self.max_ray_gap_m) and self.max_ray_gap_m >= 0.0):
            raise ConfigError("SpinConfig.max_ray_gap_m must be finite and >= 0")
        if self.min_yaw_rate_rad_s > self.yaw_rate_rad_s:
            raise ConfigError("SpinConfig.min_yaw_rate_rad_s must not exceed yaw_rate_rad_s")
        if self.angle_rad / self.min_yaw_rate_rad_s >= self.timeout_s:
            raise ConfigError("SpinConfig: the slowest turn would not end before timeout_s")
        if self.stop_threshold_rad >= self.angle_rad:
            raise ConfigError("SpinConfig.stop_threshold_rad must be below angle_rad")

    def turn_rate(self, range_m: float, reading_interval_s: float | None) -> float:
        """The turn rate for readings every ``reading_interval_s`` (None: not measured), rad/s.

        Args:
            range_m: Mapping range, m.
            reading_interval_s: Measured time between range readings, s.

        Returns:
            ``yaw_rate_rad_s`` capped so a beam's successive readings at ``range_m`` lie at
            most ``max_ray_gap_m`` apart, but not below ``min_yaw_rate_rad_s``.
        """
        if self.max_ray_gap_m <= 0.0 or reading_interval_s is None or reading_interval_s <= 0.0:
            return self.yaw_rate_rad_s
        cap = self.max_ray_gap_m / (max(range_m, 1e-3) * reading_interval_s)
        return max(self.min_yaw_rate_rad_s, min(self.yaw_rate_rad_s, cap))


@dataclass(frozen=True, slots=True)
class BudgetConfig:
    """When exploration stops (besides "no reachable frontier").

    Attributes:
        max_flight_time_s: Time budget from take-off, s (vehicle clock).
        max_distance_m: Distance budget, m.
        min_battery_frac: Stop exploring below this state of charge (0..1).
        plateau_decisions: Coverage plateau window, in decisions.
        plateau_min_gain: Known-fraction gain below which the window is a plateau.
    """

    max_flight_time_s: float = 1500.0
    max_distance_m: float = 1000.0
    min_battery_frac: float = 0.12
    plateau_decisions: int = 20
    plateau_min_gain: float = 0.0005

    def __post_init__(self) -> None:
        """Validate."""
        _positive(self, "max_flight_time_s", "max_distance_m", "plateau_decisions")
        if not 0.0 <= self.min_battery_frac < 1.0 or not 0.0 <= self.plateau_min_gain < 1.0:
            raise ConfigError("BudgetConfig fractions must lie in [0, 1)")


@dataclass(frozen=True, slots=True)
class FailsafeConfig:
    """Failsafe thresholds and timeouts.

    Attributes:
        hold_timeout_s: Land after holding this long (link or tracking loss), s.
        resume_after_s: Resume once the cause has been clear this long, s.
        geofence_margin_m: The fence lies this far inside the map edge, m.
        geofence_breach_m: Outside the fence by more than this: return inside, m.
        geofence_land_m: Outside the fence by more than this: land at once, m.
        battery_reserve_frac: State of charge always kept on top of the way home (0..1).
        battery_margin: Safety factor on the energy the way home needs.
        safety_distance_m: A range reading below this stops the vehicle and replans, m.
        stop_reaction_s: Stopping model, linear term: time from a map update to the vehicle
            braking (tick, link) plus the lag of its position loop, s. A mapped obstacle on
            the line of motion closer than ``safety_distance_m + v * stop_reaction_s +
            v^2 / (2 * brake_decel_m_s2)`` stops the vehicle. The defaults cover the
            Crazyflie airframe in ``sim_hil`` on both firmwares (measured stopping distances
            in ``tests/unit/app/test_stopping_model.py``); measure a real vehicle's.
        brake_decel_m_s2: Stopping model, quadratic term: the deceleration, m/s^2.
        crawl_floor_m: The hard floor of a crawl, m (0: no crawl). When every motion along
            the path is stopped for passing within ``safety_distance_m`` (a vehicle standing
            between a pole row and the geofence, whose only way out runs nearer the poles),
            the tracker creeps along the path at ``crawl_speed_m_s`` as long as no mapped
            obstacle or beam reading comes within this floor ahead; below
            ``safety_distance_m``, above the airframe's radius.
        crawl_speed_m_s: Speed of such a crawl, m/s.
        land_timeout_s: Deadline for a normal landing, s.
        emergency_timeout_s: Give up on a lost vehicle after this long, s.
        emergency_descent_m_s: Descent rate commanded by the emergency landing, m/s.
        disarm_height_m: The emergency landing disarms below this height, m.
    """

    hold_timeout_s: float = 8.0
    resume_after_s: float = 1.0
    geofence_margin_m: float = 0.3
    geofence_breach_m: float = 0.3
    geofence_land_m: float = 1.0
    battery_reserve_frac: float = 0.1
    battery_margin: float = 1.5
    safety_distance_m: float = 0.12
    stop_reaction_s: float = 0.4
    brake_decel_m_s2: float = 1.6
    crawl_floor_m: float = 0.0
    crawl_speed_m_s: float = 0.15
    land_timeout_s: float = 25.0
    emergency_timeout_s: float = 30.0
    emergency_descent_m_s: float = 0.3
    disarm_height_m: float = 0.12

    def __post_init__(self) -> None:
        """Validate."""
        _positive(
            self,
            "hold_timeout_s",
            "resume_after_s",
            "geofence_breach_m",
            "geofence_land_m",
            "battery_margin",
            "safety_distance_m",
            "stop_reaction_s",
            "brake_decel_m_s2",
            "crawl_speed_m_s",
            "land_timeout_s",
            "emergency_timeout_s",
            "emergency_descent_m_s",
            "disarm_height_m",
        )
        if self.geofence_land_m <= self.geofence_breach_m:
            raise ConfigError("FailsafeConfig.geofence_land_m must exceed geofence_breach_m")
        if not 0.0 <= self.battery_reserve_frac < 1.0 or self.geofence_margin_m < 0.0:
            raise ConfigError("FailsafeConfig: reserve must be in [0, 1), margin >= 0")
        if not 0.0 <= self.crawl_floor_m < self.safety_distance_m:
            raise ConfigError(
                f"FailsafeConfig.crawl_floor_m must be in [0, safety_distance_m = "
                f"{self.safety_distance_m}), got {self.crawl_floor_m}"
            )


@dataclass(frozen=True, slots=True)
class SelectionConfig:
    """How goals are chosen, committed to and given up.

    Attributes:
        selector: Method name (``flightstack.policy.registry.SELECTOR_NAMES``).
        model_path: ONNX model for ``policy``.
        policy_views: Symmetric views the policy averages its logits over (1, 2, 4 or 8;
            ``flightstack.exploration.observation.VIEW_SETS``).
        detour_factor: The policy passes over a frontier whose planned path is longer than
            ``detour_factor`` times its straight distance plus ``detour_margin_m`` while
            another remains (``DetourRule``); 0 turns the rule off.
        detour_margin_m: See ``detour_factor``, m.
        fallback: Selector used when the policy cannot be loaded or fails.
        oscillation_selector: Selector used while the oscillation guard is active.
        oscillation_window: Goals looked at to detect back-and-forth (>= 4).
        oscillation_radius_m: Two goals this close count as the same place, m.
        oscillation_hold_decisions: Decisions the guard keeps the fallback for.
        blacklist_radius_m: A frontier goal this close to a blacklisted one is skipped, m.
        blacklist_retry_s: First retry delay of a blacklisted goal, s (doubles per failure).
        blacklist_max_attempts: After this many failures a goal is given up for good.
        max_replans: Replans of one goal (blocked path) before it is blacklisted.
        goal_timeout_factor: A goal times out after factor * (path length / speed) + slack.
        goal_timeout_slack_s: The slack of that deadline, s.
        seed: Seed of the generator handed to selectors (``random``).
    """

    selector: str = "policy"
    model_path: Path | None = DEFAULT_MODEL
    policy_views: int = DEFAULT_VIEWS
    detour_factor: float = DETOUR_FACTOR
    detour_margin_m: float = DETOUR_MARGIN_M
    fallback: str = "nearest"
    oscillation_selector: str = "nearest_path"
    oscillation_window: int = 4
    oscillation_radius_m: float = 0.5
    oscillation_hold_decisions: int = 3
    blacklist_radius_m: float = 0.3
    blacklist_retry_s: float = 30.0
    blacklist_max_attempts: int = 3
    max_replans: int = 6
    goal_timeout_factor: float = 3.0
    goal_timeout_slack_s: float = 10.0
    seed: int = 0

    def __post_init__(self) -> None:
        """Validate."""
        check_views(self.policy_views, "SelectionConfig.policy_views")
        for name in ("selector", "fallback", "oscillation_selector"):
            if getattr(self, name) not in SELECTOR_NAMES:
                raise ConfigError(
                    f"SelectionConfig.{name}={getattr(self, name)!r} is not one of "
                    f"{', '.join(SELECTOR_NAMES)}"
                )
        if self.fallback == "policy" or self.oscillation_selector == "policy":
            raise ConfigError("the fallback selectors must not be the policy itself")
        _positive(
            self,
            "oscillation_radius_m",
            "oscillation_hold_decisions",
            "blacklist_radius_m",
            "blacklist_retry_s",
            "blacklist_max_attempts",
            "max_replans",
            "goal_timeout_factor",
            "goal_timeout_slack_s",
        )
        if self.oscillation_window < 4:
            raise ConfigError("SelectionConfig.oscillation_window must be >= 4")
        try:
            self.detour_rule  # noqa: B018 (validates the two settings together)
        except ConfigError as e:
            raise ConfigError(f"SelectionConfig.detour_factor/detour_margin_m: {e}") from e

    @property
    def detour_rule(self) -> DetourRule | None:
        """The policy's detour rule, None when ``detour_factor`` is 0."""
        return DetourRule.from_settings(self.detour_factor, self.detour_margin_m)


UNOBSERVABLE_RANGE_FRACTION = 0.4
"""Cap of ``MissionConfig.unobservable_radius_m`` as a fraction of the mapping range."""


@dataclass(frozen=True, slots=True)
class MapConfig:
    """Geometry of the mission map (a square centred on ``center_xy``, ENU).

    Attributes:
        side_m: Side of the mapped square, m (the arena).
        resolution_m: Cell side, m.
        center_x: East coordinate of the centre, m.
        center_y: North coordinate of the centre, m.
    """

    side_m: float = 20.0
    resolution_m: float = 0.1
    center_x: float = 0.0
    center_y: float = 0.0

    def __post_init__(self) -> None:
        """Validate."""
        _positive(self, "side_m", "resolution_m")
        if not (math.isfinite(self.center_x) and math.isfinite(self.center_y)):
            raise ConfigError("MapConfig centre must be finite")


@dataclass(frozen=True)
class MissionConfig:
    """Everything the executive needs (see the module docstring).

    Attributes:
        profile: Profile the exploration-core configs come from.
        map: Mission map geometry.
        mapper: Occupancy update (the training env's for the profile).
        frontier: Frontier detection (the training env's).
        planner: Planner inflation and cost (the training env's).
        observation: Policy observation spec (the training env's).
        controller: PID position / yaw controller.
        follower: Path follower.
        pose_filter: Pose filter.
        spin: Spin-scan.
        sweep_fill: Free wedges between successive readings of a turning beam
            (``flightstack.mapping.sweep``); off unless the profile knows its obstacles' size.
        budget: Exploration budgets.
        failsafe: Failsafes.
        selection: Goal selection.
        cruise_height_m: Take-off and flight height, m.
        flight_yaw: ``path`` (face the look-ahead point), ``keep`` (hold the heading)
            or ``sweep`` (turn steadily at ``flight_yaw_rate_rad_s``).
        flight_yaw_rate_rad_s: Slew rate of the heading target in flight, rad/s.
        obstacle_shadow_m: Unknown cells this close to a seen obstacle count as occupied for
            flight paths (the unseen side of a pole), m; 0 disables.
        unknown_clearance_m: Flight paths keep this far from unknown cells (an unseen pole
            may stand on the first one), m; None = the planner's robot radius, 0 disables.
        standoff_max_m: A frontier goal too close to unknown space is flown to the nearest
            safe cell at most this far from it, m.
        fly_past_standoff: Fly on from the stand-off to the goal itself once the map shows
            the hop safe (the unknown space next to it was mapped on the way).
        hold_at_goal: On arrival, hold (and spin, and choose again) at the path's end, not
            where the follower's ``arrival_tolerance_m`` was first met, up to that much
            short. The training env scans from the goal itself: with the arena's 1 m range
            the 0.15 m short were 15 % of a scan's reach, and its flights took 9-10 % more
            decisions than their env.
        odometry_deadband_m: The path odometer counts steps of at least this, m
            (``perception``: hover jitter and mocap noise are not path).
        tick_rate_hz: Executive rate on the vehicle clock, Hz. Each tick sends one setpoint;
            25 Hz keeps the stream above the 20 Hz a load test asks for with a tick or two
            lost to the host (at 20 Hz one late tick made a 19-setpoint second).
        height_tolerance_m: Take-off is complete within this of the cruise height, m.
        min_mapping_height_m: Ranges are fused only above this height, m.
        sensor_range_m: Mapping range for selectors (IG radius), m.
        replan_check_period_s: How often the flown path is re-checked against the map, s.
        path_check_margin_m: That check uses the planner radius less this margin, m.
        settle_speed_m_s: SELECT and PLAN hover until the vehicle's horizontal speed is below
            this before they survey and plan, m/s: a path planned while the vehicle still
            carries its old path's speed starts where it no longer is, and the braking
            overshoot plus the look-ahead's corner cut eat the planner's clearance.
        settle_radius_m: ... and until it is within this of its hold point, m (``Settle``:
            a heavy vehicle braking hard is slowest at the far end of its overshoot).
        settle_timeout_s: They wait for that at most this long, s.
        preflight_timeout_s: Deadline for the preflight checks, s.
        arm_timeout_s: Deadline for arming, s.
        takeoff_timeout_s: Deadline for take-off, s.
        command_timeout_s: Timeout of each vehicle command, s.
        map_snapshot_period_s: Map snapshots to the observer at this period, s.
    """

    profile: str = "default"
    map: MapConfig = field(default_factory=MapConfig)
    mapper: MapperConfig = field(default_factory=MapperConfig)
    frontier: FrontierConfig = field(default_factory=FrontierConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    observation: ObservationSpec = field(default_factory=ObservationSpec)
    controller: PositionControllerConfig = field(default_factory=PositionControllerConfig)
    follower: FollowerConfig = field(default_factory=FollowerConfig)
    pose_filter: PoseFilterConfig = field(default_factory=PoseFilterConfig)
    spin: SpinConfig = field(default_factory=SpinConfig)
    sweep_fill: SweepFillConfig = field(default_factory=SweepFillConfig)
    budget: BudgetConfig = field(default_factory=BudgetConfig)
    failsafe: FailsafeConfig = field(default_factory=FailsafeConfig)
    selection: SelectionConfig = field(default_factory=SelectionConfig)
    cruise_height_m: float = 1.0
    flight_yaw: str = "keep"
    flight_yaw_rate_rad_s: float = 0.6
    obstacle_shadow_m: float = 0.5
    unknown_clearance_m: float | None = None
    standoff_max_m: float = 1.0
    fly_past_standoff: bool = True
    hold_at_goal: bool = False
    odometry_deadband_m: float = 0.1
    tick_rate_hz: float = 25.0
    height_tolerance_m: float = 0.15
    min_mapping_height_m: float = 0.5
    sensor_range_m: float = 3.0
    replan_check_period_s: float = 0.25
    path_check_margin_m: float = 0.1
    settle_speed_m_s: float = 0.2
    settle_radius_m: float = 0.15
    settle_timeout_s: float = 3.0
    preflight_timeout_s: float = 30.0
    arm_timeout_s: float = 10.0
    takeoff_timeout_s: float = 20.0
    command_timeout_s: float = 3.0
    map_snapshot_period_s: float = 2.0

    @property
    def unobservable_radius_m(self) -> float:
        """A frontier this close to the goal just reached and scanned "stays", m.

        The scan was taken from the goal's stand-off, up to ``standoff_max_m`` from the
        goal: a frontier still there within that reach is one the sensor cannot see from
        here (it is blacklisted). But a scan only clears what lies within the sensor's
        range, so the frontier it pushes outwards lands about ``sensor_range_m`` less the
        stand-off beyond the scan point: with the arena's 1 m clip that new frontier lay
        within 1 m of the old goal, was taken for the same one and blacklisted after
        almost every decision, and the mission zigzagged to far frontiers and back
        (arena low seed 3: 17 of 18 decisions blacklisted their successor). The radius is
        therefore capped at ``UNOBSERVABLE_RANGE_FRACTION`` of the range (1.0 m in the
        20 m forest as before, 0.4 m in the arena).
        """
        radius = max(self.selection.oscillation_radius_m, self.standoff_max_m)
        return min(radius, UNOBSERVABLE_RANGE_FRACTION * self.sensor_range_m)

    @property
    def path_clearance_m(self) -> float:
        """The effective ``unknown_clearance_m``, m."""
        if self.unknown_clearance_m is None:
            return self.planner.robot_radius_m
        return self.unknown_clearance_m

    def __post_init__(self) -> None:
        """Validate the scalar fields and their consistency."""
        check_profile(self.profile)
        scalars = [
            f.name
            for f in fields(self)
            if f.type in ("float", float) and f.name != "obstacle_shadow_m"
        ]
        if not (math.isfinite(self.obstacle_shadow_m) and self.obstacle_shadow_m >= 0.0):
            raise ConfigError("MissionConfig.obstacle_shadow_m must be finite and >= 0")
        clearance = self.unknown_clearance_m
        if clearance is not None and not (math.isfinite(clearance) and clearance >= 0.0):
            raise ConfigError(f"MissionConfig.unknown_clearance_m must be >= 0, got {clearance}")
        _positive(self, *scalars)
        if self.flight_yaw not in ("path", "keep", "sweep"):
            raise ConfigError(
                f"MissionConfig.flight_yaw must be path, keep or sweep: {self.flight_yaw!r}"
            )
        if self.min_mapping_height_m >= self.cruise_height_m:
            raise ConfigError("MissionConfig.min_mapping_height_m must be below the cruise height")
        if self.failsafe.geofence_margin_m * 2.0 >= self.map.side_m:
            raise ConfigError("FailsafeConfig.geofence_margin_m leaves no room in the map")

    @classmethod
    def for_profile(cls, name: str = "default", **overrides: object) -> MissionConfig:
        """The mission set-up of a profile, sharing the training env's core configs.

        Args:
            name: ``paper``, ``default`` or ``arena``.
            **overrides: ``MissionConfig`` fields to replace.

        Raises:
            ConfigError: Unknown profile or bad override.
        """
        profile = check_profile(name)
        mapper = MapperConfig.for_profile(profile)
        side = 5.0 if profile == "arena" else 20.0
        # default: the 20 m simulated forest, a Crazyflie-sized battery; quick spins, no spin
        # where all is known. The wedges between a beam's successive rays are filled as free
        # (its poles have 0.25 m radius: none hides in a 0.2 m wedge), so the turn slows to
        # the link's reading rate only for 0.2 m between rays at 3 m (0.67 rad/s with the
        # Multi-ranger's 10 Hz; it was 0.33 rad/s for one cell, half a Crazyflie's battery).
        spin = SpinConfig(
            yaw_rate_rad_s=0.7,
            skip_if_known_frac=0.95,
            max_ray_gap_m=FOREST_WEDGE_M,
            min_yaw_rate_rad_s=0.15,
        )
        sweep = (
            SweepFillConfig(max_gap_m=FOREST_WEDGE_M) if profile == "default" else SweepFillConfig()
        )
        follower = FollowerConfig(speed_m_s=1.0, lookahead_m=1.0)
        if profile == "paper":
            spin = SpinConfig(angle_rad=REFERENCE_SPIN_RAD)
            base_yaw = "keep"  # the reference's follow_path_with_keep_yaw
        elif profile == "default":
            # The forest: turning while flying sweeps the four beams over the ground passed
            # instead of painting four strips. In SITL it flew about as far as ``keep``
            # (1.19x against 1.20x of the env's path, 19 complete missions each).
            base_yaw = "sweep"
        else:
            base_yaw = "keep"
        base_shadow = 0.0 if profile == "paper" else 0.5
        base: dict[str, object] = {
            "profile": profile,
            "map": MapConfig(side_m=side),
            "mapper": mapper,
            "frontier": FrontierConfig.for_profile(profile),
            "planner": PlannerConfig.for_profile(profile),
            "spin": spin,
            "sweep_fill": sweep,
            "follower": follower,
            "flight_yaw": base_yaw,
            "obstacle_shadow_m": base_shadow,
            "sensor_range_m": mapper.max_range_m or 3.0,
        }
        # The profile's shipped model; the reference's plain argmax in ``paper``.
        argmax = DetourRule.for_profile(profile) is None
        base["selection"] = SelectionConfig(
            model_path=shipped_model(profile), detour_factor=0.0 if argmax else DETOUR_FACTOR
        )
        if profile == "arena":
            base["follower"] = FollowerConfig(speed_m_s=0.5)
            base["spin"] = SpinConfig(yaw_rate_rad_s=0.5)
            base["failsafe"] = FailsafeConfig(geofence_margin_m=0.2)
            base["hold_at_goal"] = True
        base.update(overrides)
        try:
            return cls(**base)  # type: ignore[arg-type]
        except TypeError as e:
            raise ConfigError(f"bad MissionConfig override: {e}") from e
