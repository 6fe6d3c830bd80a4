"""Path follower: pure pursuit along a waypoint polyline with a speed profile and arrival test.

The planner's shortcut path (line-of-sight waypoints, world frame) is followed like this
(Coulter, "Implementation of the Pure Pursuit Path Tracking Algorithm", CMU-RI-TR-92-01):

1. project the vehicle onto the polyline, searching only forward from the last projection
   so progress is monotone (a path that doubles back cannot make it jump ahead or back);
2. the *carrot* is the point ``lookahead_m`` further along the path (the end, at most), but
   never more than ``corner_m`` past the end of the current segment, so a long look-ahead
   speeds the straights without cutting corners;
3. the feed-forward velocity points from the vehicle to the carrot, at a speed limited by
   ``speed_m_s`` and by a braking profile ``sqrt(2 a d)`` towards the last waypoint;
4. the *reference* handed to the PID is the projection itself, so the PID pulls the
   vehicle back onto the path (cross-track) while the feed-forward carries it along;
5. arrival: within ``arrival_tolerance_m`` of the last waypoint.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from flightstack.core.errors import ConfigError, InvalidInput

FloatArray = npt.NDArray[np.float64]

_MIN_SEGMENT_M = 1e-9


@dataclass(frozen=True, slots=True)
class FollowerConfig:
    """Path-following settings.

    Attributes:
        lookahead_m: Carrot distance ahead of the projection along the path, m.
        speed_m_s: Cruise speed limit, m/s.
        min_speed_m_s: Speed floor until arrival (so the braking profile never stalls), m/s.
        decel_m_s2: Braking deceleration towards the last waypoint, m/s^2.
        arrival_tolerance_m: Arrived within this distance of the last waypoint, m.
        corner_m: The carrot passes the end of the current segment by at most this much,
            m (so a long look-ahead never cuts a corner by more than about this).
    """

    lookahead_m: float = 0.5
    speed_m_s: float = 0.8
    min_speed_m_s: float = 0.1
    decel_m_s2: float = 0.6
    arrival_tolerance_m: float = 0.15
    corner_m: float = 0.25

    def __post_init__(self) -> None:
        """Every field must be finite and > 0; the floor below the cruise speed."""
        for name in self.__dataclass_fields__:
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ConfigError(f"FollowerConfig.{name} must be finite and > 0, got {value}")
        if self.min_speed_m_s > self.speed_m_s:
            raise ConfigError("FollowerConfig.min_speed_m_s must not exceed speed_m_s")


@dataclass(frozen=True, slots=True)
class FollowCommand:
    """What the follower wants now (ENU world frame).

    Attributes:
        reference_xy: The vehicle's projection on the path (the PID's target), m.
        carrot_xy: The look-ahead point, m.
        velocity_xy: Feed-forward velocity, m/s.
        remaining_m: Path length from the projection to the last waypoint, m.
        cross_track_m: Distance from the vehicle to the path, m.
        arrived: True within the arrival tolerance of the last waypoint.
        segment: Index of the segment the projection lies on.
    """

    reference_xy: tuple[float, float]
    carrot_xy: tuple[float, float]
    velocity_xy: tuple[float, float]
    remaining_m: float
    cross_track_m: float
    arrived: bool
    segment: int


class PathFollower:
    """Follow one waypoint polyline (see the module docstring).

    Args:
        waypoints: float (n, 2) world (x, y), m; n >= 1 (one point is a go-to).
        config: Settings; defaults when None.

    Raises:
        InvalidInput: Waypoints of the wrong shape or not finite.
    """

    def __init__(self, waypoints: npt.ArrayLike, config: FollowerConfig | None = None) -> None:
        pts = np.asarray(waypoints, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] < 1:
            raise InvalidInput(f"waypoints must be (n >= 1, 2), got {pts.shape}")
        if not np.all(np.isfinite(pts)):
            raise InvalidInput("waypoints must be finite")
        self.config = config if config is not None else FollowerConfig()
        self._pts = pts
        seg = np.diff(pts, axis=0)
        self._seg_len = np.hypot(seg[:, 0], seg[:, 1])
        self._cum = np.concatenate([[0.0], np.cumsum(self._seg_len)])
        self._segment = 0
        self._s = 0.0

    @property
    def waypoints(self) -> FloatArray:
        """The whole polyline, (n, 2), m."""
        return self._pts

    @property
    def length_m(self) -> float:
        """Total polyline length, m."""
        return float(self._cum[-1])

    @property
    def goal_xy(self) -> tuple[float, float]:
        """The last waypoint, m."""
        return (float(self._pts[-1, 0]), float(self._pts[-1, 1]))

    def remaining_waypoints(self) -> FloatArray:
        """The projection point followed by the waypoints still ahead, (k, 2), m."""
        ref = self._point_at(self._s)
        return np.vstack([ref[np.newaxis], self._pts[self._segment + 1 :]])

    def _point_at(self, s: float) -> FloatArray:
        if self._seg_len.size == 0:
            first: FloatArray = self._pts[0].copy()
            return first
        s = min(max(s, 0.0), float(self._cum[-1]))
        i = int(np.searchsorted(self._cum, s, side="right")) - 1
        i = min(max(i, 0), self._seg_len.size - 1)
        seg = self._seg_len[i]
        frac = 0.0 if seg < _MIN_SEGMENT_M else (s - self._cum[i]) / seg
        point: FloatArray = self._pts[i] + frac * (self._pts[i + 1] - self._pts[i])
        return point

    def _project(self, p: FloatArray) -> tuple[int, float, float]:
        """Closest point on the path at or ahead of the last projection: (segment, s, distance).

        Each segment is searched only from the last projection on, so a vehicle drifting
        backwards keeps its projection instead of jumping to a later segment.
        """
        best = (self._segment, self._s, math.inf)
        for i in range(self._segment, self._seg_len.size):
            a, length = self._pts[i], self._seg_len[i]
            if length < _MIN_SEGMENT_M:
                length = 0.0
            t_min = 0.0 if length == 0.0 else max(0.0, (self._s - self._cum[i]) / length)
            if length == 0.0 or t_min >= 1.0:
                t = min(t_min, 1.0)
            else:
                t = float(np.dot(p - a, self._pts[i + 1] - a)) / (length * length)
                t = min(max(t, t_min), 1.0)
            point = a + t * (self._pts[i + 1] - a)
            dist = float(np.hypot(*(point - p)))
            if dist < best[2] - 1e-9:
                best = (i, float(self._cum[i] + t * length), dist)
            # Segments far ahead of the lookahead cannot be closer in a sensible path.
            if self._cum[i] > self._s + 4.0 * self.config.lookahead_m + best[2]:
                break
        return best

    def update(self, x: float, y: float, corner_m: float | None = None) -> FollowCommand:
        """The command for a vehicle at (x, y), m, ENU.

        ``corner_m`` overrides ``FollowerConfig.corner_m`` for this command (0: the carrot
        stays on the current segment, so the motion follows the path without cutting the
        next corner). Calling again at the same position gives the same projection.
        """
        cfg = self.config
        corner_past = cfg.corner_m if corner_m is None else max(0.0, corner_m)
        p = np.array([x, y], dtype=np.float64)
        if self._seg_len.size:
            self._segment, self._s, cross = self._project(p)
        else:
            cross = float(np.hypot(*(self._pts[0] - p)))
        ref = self._point_at(self._s)
        corner = float(self._cum[min(self._segment + 1, self._cum.size - 1)]) + corner_past
        carrot = self._point_at(min(self._s + cfg.lookahead_m, max(corner, self._s)))
        goal = self._pts[-1]
        to_goal = float(np.hypot(*(goal - p)))
        remaining = float(self._cum[-1] - self._s)
        arrived = to_goal <= cfg.arrival_tolerance_m
        speed = min(cfg.speed_m_s, math.sqrt(2.0 * cfg.decel_m_s2 * max(remaining, to_goal)))
        speed = 0.0 if arrived else max(speed, cfg.min_speed_m_s)
        direction = carrot - p
        norm = float(np.hypot(*direction))
        vel = (
            (0.0, 0.0)
            if norm < 1e-9
            else (
                float(direction[0] / norm * speed),
                float(direction[1] / norm * speed),
            )
        )
        return FollowCommand(
            reference_xy=(float(ref[0]), float(ref[1])),
            carrot_xy=(float(carrot[0]), float(carrot[1])),
            velocity_xy=vel,
            remaining_m=remaining,
            cross_track_m=cross,
            arrived=arrived,
            segment=self._segment,
        )
