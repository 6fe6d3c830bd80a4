"""Geofence: an axis-aligned box the vehicle must stay in; setpoints are clamped into it.

Two uses:

* ``clamp_setpoint``: every setpoint goes through it before it reaches the vehicle. A
  position setpoint is moved inside the box; a velocity setpoint keeps only the part of the
  velocity that stays inside over ``horizon_s`` (and, from outside, points back in).
* ``breach_m``: how far outside the box a position is (0 inside). The mission's failsafe
  turns a breach into "return inside" and a large one into "land".
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from flightstack.core.errors import ConfigError
from flightstack.core.types import Setpoint, SetpointKind


@dataclass(frozen=True, slots=True)
class Geofence:
    """An axis-aligned box in the ENU world frame.

    Attributes:
        x_min: West edge, m.
        x_max: East edge, m.
        y_min: South edge, m.
        y_max: North edge, m.
        z_max: Ceiling, m.
        horizon_s: Velocity setpoints are limited so the position in this time stays inside, s.
    """

    x_min: float
    x_max: float
    y_min: float
    y_max: float
    z_max: float = 2.5
    horizon_s: float = 0.5

    def __post_init__(self) -> None:
        """The box must be non-empty and finite."""
        values = (self.x_min, self.x_max, self.y_min, self.y_max, self.z_max, self.horizon_s)
        if not all(math.isfinite(v) for v in values):
            raise ConfigError(f"Geofence values must be finite: {values}")
        if not (self.x_min < self.x_max and self.y_min < self.y_max):
            raise ConfigError("Geofence needs x_min < x_max and y_min < y_max")
        if self.z_max <= 0.0 or self.horizon_s <= 0.0:
            raise ConfigError("Geofence.z_max and horizon_s must be > 0")

    @classmethod
    def square(cls, side_m: float, margin_m: float, z_max: float = 2.5) -> Geofence:
        """A square of side ``side_m`` centred on the origin, shrunk by ``margin_m``."""
        half = side_m / 2.0 - margin_m
        if half <= 0.0:
            raise ConfigError(f"Geofence margin {margin_m} m leaves nothing of a {side_m} m side")
        return cls(-half, half, -half, half, z_max)

    def contains(self, x: float, y: float, z: float = 0.0) -> bool:
        """True inside the box (edges included)."""
        return self.breach_m(x, y, z) == 0.0

    def breach_m(self, x: float, y: float, z: float = 0.0) -> float:
        """Distance outside the box, m (0 inside)."""
        dx = max(self.x_min - x, 0.0, x - self.x_max)
        dy = max(self.y_min - y, 0.0, y - self.y_max)
        dz = max(0.0, z - self.z_max)
        return math.sqrt(dx * dx + dy * dy + dz * dz)

    def clamp_xy(self, x: float, y: float) -> tuple[float, float]:
        """The nearest point inside the box, m."""
        return (min(max(x, self.x_min), self.x_max), min(max(y, self.y_min), self.y_max))

    def clamp_setpoint(self, sp: Setpoint, x: float, y: float) -> Setpoint:
        """Clamp a setpoint into the box.

        Args:
            sp: The setpoint.
            x: Present east position, m (velocity setpoints are limited from here).
            y: Present north position, m.

        Returns:
            The setpoint, unchanged when it keeps the vehicle inside.
        """
        z = min(sp.z, self.z_max)
        if sp.kind is SetpointKind.POSITION:
            cx, cy = self.clamp_xy(sp.x, sp.y)
            if (cx, cy, z) == (sp.x, sp.y, sp.z):
                return sp
            return replace(
                sp,
                x=cx,
                y=cy,
                z=z,
                vx=0.0 if cx != sp.x else sp.vx,
                vy=0.0 if cy != sp.y else sp.vy,
            )
        h = self.horizon_s
        px, py = self.clamp_xy(x + sp.vx * h, y + sp.vy * h)
        vx, vy = (px - x) / h, (py - y) / h
        if abs(vx - sp.vx) < 1e-12 and abs(vy - sp.vy) < 1e-12 and z == sp.z:
            return sp
        return replace(sp, vx=vx, vy=vy, z=z)
