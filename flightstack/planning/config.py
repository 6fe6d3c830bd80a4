"""Planner configuration and its profiles."""

from __future__ import annotations

import math
from dataclasses import dataclass

from flightstack.core.errors import ConfigError
from flightstack.core.profiles import check_profile


@dataclass(frozen=True, slots=True)
class PlannerConfig:
    """How the grid planner treats the map and counts cost.

    Attributes:
        robot_radius_m: Obstacles (occupied cells) are inflated by a disc of this radius, m,
            measured between cell centres. 0 disables inflation.
        unknown_is_blocked: Unknown cells are not traversable (they are never inflated).
        uniform_cost: Every step, straight or diagonal, costs 1 (the reference's A*); the
            reported path length stays metric either way.
        allow_corner_cutting: Allow a diagonal move past a blocked orthogonal neighbour (the
            reference does not check it).
    """

    robot_radius_m: float = 0.2
    unknown_is_blocked: bool = True
    uniform_cost: bool = False
    allow_corner_cutting: bool = False

    def __post_init__(self) -> None:
        """Validate the fields."""
        radius = self.robot_radius_m
        if isinstance(radius, bool) or not isinstance(radius, int | float):
            raise ConfigError(f"PlannerConfig.robot_radius_m must be a number, got {radius!r}")
        if not math.isfinite(radius) or radius < 0.0:
            raise ConfigError(f"PlannerConfig.robot_radius_m must be finite and >= 0, got {radius}")
        for name in ("unknown_is_blocked", "uniform_cost", "allow_corner_cutting"):
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(f"PlannerConfig.{name} must be a bool")

    @classmethod
    def for_profile(cls, name: str) -> PlannerConfig:
        """The planner set-up of a profile.

        * ``paper``: no inflation, uniform step cost, corner cutting allowed (the reference's
          A*, reference_spec.md 5.2, without its inadmissible heuristic);
        * ``default``: 0.2 m robot radius, sqrt(2) diagonal cost, no corner cutting;
        * ``arena``: as ``default`` with a 0.25 m radius (the real-flight safety distance).

        Raises:
            ConfigError: Unknown profile name.
        """
        profile = check_profile(name)
        if profile == "paper":
            return cls(robot_radius_m=0.0, uniform_cost=True, allow_corner_cutting=True)
        if profile == "arena":
            return cls(robot_radius_m=0.25)
        return cls(robot_radius_m=0.2)
