"""Environment configuration per profile: one frozen ``EnvConfig`` gathers every component's.

A profile is data, not a fork of code (DESIGN.md): ``EnvConfig.for_profile(name)`` takes each
component's own ``for_profile`` and adds the environment's rules.

* ``paper`` reproduces the reference's training and evaluation loop (reference_spec.md 5):
  unreachable frontiers are shown to the agent, choosing one costs -1 and leaves the drone
  where it is; the path length omits the first segment (5.3); the mapper fuses each stop's
  scan three times (its ``fusions_per_scan``, the "3 identical-pose scans" of 2.7, which
  makes obstacles permanent as in the reference).
* ``default`` is our corrected loop: frontiers the planner cannot reach are masked out
  before the agent sees them, the whole path is counted.
* ``arena`` is the 5x5 m real-flight arena (1 m range), otherwise as ``default``.

Every profile: one lidar scan per stop, the reward ``-L / (sqrt(2) S)`` with ``L`` the planned
path length and ``S`` the arena side, both in metres (the paper's Eq. 2), a step cap.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from flightstack.core.errors import ConfigError
from flightstack.core.profiles import check_profile
from flightstack.exploration.frontiers import FrontierConfig
from flightstack.exploration.observation import ObservationSpec
from flightstack.mapping import MapperConfig
from flightstack.mission.config import MissionConfig
from flightstack.planning import PlannerConfig
from sim_hil.sensors import LidarConfig
from sim_hil.world import WorldProfile


@dataclass(frozen=True)
class EnvConfig:
    """Everything that defines the frontier-selection environment.

    Attributes:
        profile: ``paper``, ``default`` or ``arena``.
        world: How worlds are drawn (arena side, poles, start rules).
        lidar: The simulated 360° lidar.
        mapper: The occupancy-grid update.
        frontier: Frontier detection.
        planner: Inflation and cost model of the path planner.
        observation: The encoder's spec (map size S, max frontiers K).
        resolution_m: Map cell side, m.
        max_steps: Step cap (truncation); every decision counts, failed ones too.
        mask_unreachable: Hide frontiers the planner cannot reach (``default``); if False
            (``paper``) they are offered and cost ``unreachable_penalty``.
        unreachable_penalty: Reward for choosing an unreachable frontier (no move).
        invalid_action_penalty: Reward for choosing a padded or masked slot (no move).
        count_first_segment: Count the path segment leaving the start cell; the reference
            drops it (reference_spec.md 5.3).
        scans_per_stop: Lidar scans taken (each with fresh noise) at every stop.
        max_reset_attempts: Worlds tried at reset until one offers a reachable frontier.
        standoff_max_m: Stop where the flight stops (``arena``): at the goal's stand-off, the
            cell nearest the frontier goal (within this, m) that keeps the planner's robot
            radius from unknown space, reached by A* over such cells, as
            ``flightstack.mission.decision.plan_path`` flies it; 0 teleports onto the goal
            cell itself (the reference's move). In the 5x5 m arena with its 1 m range the
            0.2-0.3 m a stand-off stops short is a quarter of what a scan can reveal: the
            flights took 19-22 decisions where the teleporting env took 15-16 (issue 19).
        standoff_clearance_m: How far the stand-off's safe mask keeps from unknown space, m (the
            flight's ``MissionConfig.path_clearance_m``; SITL's Crazyflie flies 0.20 m); None:
            the planner's robot radius (every profile).
        standoff_shadow_m: The unseen side of seen obstacles that the stand-off's safe mask
            keeps clear of (the flight's ``obstacle_shadow_m``), m.
        path_measure: How a move's length counts: ``cells``, the A* cell path's (the
            reference's); ``flown``, the line-of-sight waypoints the flight's follower flies
            (``flightstack.planning.shortcut`` over the mask the path was planned on, from the
            robot's position).
        route_beams: Range beams read along each move, evenly spread round the body (0: none,
            the reference's move, mapped only where it stops; the Crazyflie's Multi-ranger
            has 4). The flight keeps its heading along a leg (``flight_yaw = "keep"``), so
            they look along fixed world directions.
        route_spacing_m: Path distance between two readings of the route beams, m (the
            follower's speed over the deck's rate).
        route_turn_rad: How far the heading turns at each stop, rad (the flight's spin).
        route_seen_radius_m: Stop a move where no frontier cell is left within this of its
            goal, m, as the flight does when its beams map the goal on the way
            (``oscillation_radius_m``); 0: fly every move to its end.
        route_check_m: Path distance between two such tests, m (the flight's
            ``replan_check_period_s`` at its speed).
        fence_margin_m: The flight's geofence (``FailsafeConfig.geofence_margin_m``): goals and
            paths keep to the cells whose centre lies this far inside the map's edge, m, as
            ``flightstack.mission.decision.flight_mask`` keeps the flight's; 0: no fence (the
            reference, and every profile). In the 5x5 m arena the flight's 0.2 m margin
            leaves 15 % of the map outside; with it the arena env's policy / Nearest reads
            0.943 / 0.950 / 0.934 (0.916 / 0.947 / 0.914 without, ``docs/arena.md``, session 17):
            Nearest gains more from the detours it no longer makes.
        escape_pockets: When new readings close the inflation over the robot and leave it in
            a pocket of the traversable mask, open a straight way out over known-free cells
            (``flightstack.planning.connect_pocket``, as the flight does); otherwise (``paper``,
            as the reference) the episode ends there as if the map were complete.
    """

    profile: str
    world: WorldProfile
    lidar: LidarConfig
    mapper: MapperConfig
    frontier: FrontierConfig
    planner: PlannerConfig
    observation: ObservationSpec
    resolution_m: float = 0.1
    max_steps: int = 300
    mask_unreachable: bool = True
    unreachable_penalty: float = -1.0
    invalid_action_penalty: float = -1.0
    count_first_segment: bool = True
    scans_per_stop: int = 1
    max_reset_attempts: int = 20
    standoff_max_m: float = 0.0
    standoff_shadow_m: float = 0.0
    standoff_clearance_m: float | None = None
    fence_margin_m: float = 0.0
    escape_pockets: bool = True
    path_measure: str = "cells"
    route_beams: int = 0
    route_spacing_m: float = 0.05
    route_turn_rad: float = 0.0
    route_seen_radius_m: float = 0.0
    route_check_m: float = 0.125

    def __post_init__(self) -> None:
        """Validate the environment's own fields."""
        check_profile(self.profile)
        if not (math.isfinite(self.resolution_m) and self.resolution_m > 0):
            raise ConfigError(f"EnvConfig.resolution_m must be > 0, got {self.resolution_m}")
        if self.max_steps < 1:
            raise ConfigError(f"EnvConfig.max_steps must be >= 1, got {self.max_steps}")
        if self.scans_per_stop < 1 or self.max_reset_attempts < 1:
            raise ConfigError("EnvConfig.scans_per_stop and max_reset_attempts must be >= 1")
        for name in ("unreachable_penalty", "invalid_action_penalty"):
            if not math.isfinite(getattr(self, name)):
                raise ConfigError(f"EnvConfig.{name} must be finite")
        nonneg = ("standoff_max_m", "standoff_shadow_m", "route_seen_radius_m", "fence_margin_m")
        for name in nonneg:
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ConfigError(f"EnvConfig.{name} must be finite and >= 0, got {value}")
        clearance = self.standoff_clearance_m
        if clearance is not None and not (math.isfinite(clearance) and clearance >= 0.0):
            raise ConfigError(f"EnvConfig.standoff_clearance_m must be >= 0, got {clearance}")
        self._check_move_fields()

    def _check_move_fields(self) -> None:
        """Validate how a move is measured and what it senses on the way."""
        if self.path_measure not in ("cells", "flown"):
            raise ConfigError(
                f"EnvConfig.path_measure must be 'cells' or 'flown', got {self.path_measure!r}"
            )
        if self.route_beams < 0:
            raise ConfigError(f"EnvConfig.route_beams must be >= 0, got {self.route_beams}")
        for name in ("route_spacing_m", "route_check_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ConfigError(f"EnvConfig.{name} must be finite and > 0, got {value}")
        if not math.isfinite(self.route_turn_rad):
            raise ConfigError("EnvConfig.route_turn_rad must be finite")

    @property
    def max_frontiers(self) -> int:
        """K, the number of action slots."""
        return int(self.observation.max_frontiers)

    @property
    def reward_scale_m(self) -> float:
        """The normaliser sqrt(2) * S of Eq. 2, m (S = arena side)."""
        return math.sqrt(2.0) * self.world.arena_side_m

    @property
    def sensor_range_m(self) -> float:
        """The effective mapping range, m (the mapper's clip if any, else the lidar's)."""
        clip = self.mapper.max_range_m
        return min(clip, self.lidar.max_range_m) if clip is not None else self.lidar.max_range_m

    @classmethod
    def for_profile(cls, name: str = "default", **overrides: Any) -> EnvConfig:
        """The configuration of a profile, with optional field overrides.

        Args:
            name: ``paper``, ``default`` or ``arena``.
            **overrides: ``EnvConfig`` fields to replace (e.g. ``max_steps=50``).

        Returns:
            The validated configuration.

        Raises:
            ConfigError: Unknown profile or bad field.
        """
        profile = check_profile(name)
        base = cls(
            profile=profile,
            world=WorldProfile.for_profile(profile),
            lidar=LidarConfig.for_profile(profile),
            mapper=MapperConfig.for_profile(profile),
            frontier=FrontierConfig.for_profile(profile),
            planner=PlannerConfig.for_profile(profile),
            observation=ObservationSpec(),
            mask_unreachable=profile != "paper",
            count_first_segment=profile != "paper",
            escape_pockets=profile != "paper",
        )
        if profile == "arena":  # the flight's own stand-off rule (MissionConfig's numbers)
            mission = MissionConfig.for_profile(profile)
            base = dataclasses.replace(
                base,
                standoff_max_m=mission.standoff_max_m,
                standoff_shadow_m=mission.obstacle_shadow_m,
            )
        try:
            return dataclasses.replace(base, **overrides)
        except TypeError as e:
            raise ConfigError(f"bad EnvConfig override: {e}") from e
