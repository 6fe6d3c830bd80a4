"""A tiny analytic world for the fake vehicle's rangefinders: a rectangular room with poles.

``RoomWorld`` is a callable ``(Pose) -> RangeScan``, the shape ``FakeVehicle`` takes as its
range model. Rays are cast exactly (ray/segment and ray/circle intersections), so tests can
compute the readings a pose must produce.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from flightstack.core.errors import ConfigError
from flightstack.core.types import Pose, RangeScan

MULTIRANGER_ANGLES_RAD = (0.0, math.pi / 2.0, math.pi, -math.pi / 2.0)
"""Front, left, back, right beams of a 4-beam Multi-ranger deck, body frame (FLU)."""


@dataclass(frozen=True)
class RoomWorld:
    """An axis-aligned room ``[x_min, x_max] x [y_min, y_max]`` with circular poles.

    Attributes:
        x_min: West wall, m (ENU x).
        x_max: East wall, m.
        y_min: South wall, m (ENU y).
        y_max: North wall, m.
        poles: (x, y, radius) of each pole, m.
        beam_angles_rad: Beam directions in the body frame, rad.
        max_range_m: Sensor range, m; farther obstacles are reported as no hit.
    """

    x_min: float = -2.5
    x_max: float = 2.5
    y_min: float = -2.5
    y_max: float = 2.5
    poles: tuple[tuple[float, float, float], ...] = ()
    beam_angles_rad: Sequence[float] = MULTIRANGER_ANGLES_RAD
    max_range_m: float = 4.0

    def __post_init__(self) -> None:
        """Validate the geometry."""
        if not (self.x_min < self.x_max and self.y_min < self.y_max):
            raise ConfigError("RoomWorld needs x_min < x_max and y_min < y_max")
        if self.max_range_m <= 0.0:
            raise ConfigError(f"RoomWorld.max_range_m must be > 0, got {self.max_range_m}")
        if any(r <= 0.0 for _, _, r in self.poles):
            raise ConfigError("RoomWorld pole radii must be > 0")

    def distance(self, x: float, y: float, heading_rad: float) -> float:
        """Distance from (x, y) along the world heading to the first obstacle, m (inf: none)."""
        dx, dy = math.cos(heading_rad), math.sin(heading_rad)
        best = math.inf
        for wall_t in self._wall_hits(x, y, dx, dy):
            best = min(best, wall_t)
        for px, py, r in self.poles:
            best = min(best, _ray_circle(x - px, y - py, dx, dy, r))
        return best

    def _wall_hits(self, x: float, y: float, dx: float, dy: float) -> list[float]:
        hits: list[float] = []
        if dx > 1e-12:
            hits.append((self.x_max - x) / dx)
        elif dx < -1e-12:
            hits.append((self.x_min - x) / dx)
        if dy > 1e-12:
            hits.append((self.y_max - y) / dy)
        elif dy < -1e-12:
            hits.append((self.y_min - y) / dy)
        return [t for t in hits if t >= 0.0]

    def __call__(self, pose: Pose) -> RangeScan:
        """The exact scan at ``pose`` (readings beyond ``max_range_m`` are no hit)."""
        angles = np.asarray(self.beam_angles_rad, dtype=np.float64)
        readings = [self.distance(pose.x, pose.y, pose.yaw + float(a)) for a in angles]
        return RangeScan.from_readings(
            angles, readings, self.max_range_m, timestamp_s=pose.timestamp_s
        )


def _ray_circle(ox: float, oy: float, dx: float, dy: float, r: float) -> float:
    """First t >= 0 where origin (ox, oy) + t (dx, dy) meets a circle of radius r at 0."""
    b = ox * dx + oy * dy
    c = ox * ox + oy * oy - r * r
    disc = b * b - c
    if disc < 0.0:
        return math.inf
    root = math.sqrt(disc)
    for t in (-b - root, -b + root):
        if t >= 0.0:
            return t
    return math.inf
