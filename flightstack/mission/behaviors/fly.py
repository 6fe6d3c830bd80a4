"""Flying behaviours: FLY (to the goal) and RETURN_HOME, over one shared path tracker.

Each tick the tracker runs the path follower and the PID and checks, in this order:

1. arrival (within the follower's tolerance of the last waypoint);
2. proximity: a range reading below ``safety_distance_m`` on a beam pointing along the
   commanded motion, or a mapped obstacle that close ahead (the 4 beams do not see
   diagonals), stops the vehicle (it holds where it is) and asks for a replan. When every
   motion along the path is stopped so, a crawl at ``crawl_speed_m_s`` is allowed while the
   path ahead keeps ``crawl_floor_m`` (the way out of a gap between a pole row and the
   geofence). The measured velocity is judged by the same rules as the command: a heavy
   vehicle's momentum can carry it where the command does not point;
3. the map: every ``replan_check_period_s``, if the map changed, the rest of the path is
   tested against the current flight mask (planner radius less ``path_check_margin_m``); a
   blocked segment asks for a replan.

Heading (``MissionConfig.flight_yaw``): ``path`` turns the vehicle (slewed at
``flight_yaw_rate_rad_s``) to face the look-ahead point, so the front beam looks where the
vehicle goes (it sees an obstacle hidden in unknown space 3 m ahead, which is then mapped and
makes the path check replan) while the side beams paint strips; ``keep`` holds the heading of
the start of the path (the reference's ``follow_path_with_keep_yaw``); ``sweep`` turns at
``flight_yaw_rate_rad_s`` all the way, so the beams sweep the ground passed. Readings are fused
either way.
"""

from __future__ import annotations

import dataclasses
import enum
import logging
import math

import numpy as np

from flightstack.control import FollowCommand, PathFollower, Target
from flightstack.core.errors import NoPathFound
from flightstack.core.frames import wrap_angle
from flightstack.exploration.frontiers import frontier_cells_near
from flightstack.mapping import CellState
from flightstack.mission.behaviors.base import BaseBehavior
from flightstack.mission.blacklist import BlacklistReason
from flightstack.mission.context import MissionContext
from flightstack.mission.decision import (
    path_stays_clear,
    plan_home,
    segment_is_safe,
)
from flightstack.mission.states import Outcome

_MOTION_COS = 0.3
_FACE_MIN_M = 0.2
_YAW_LEAD_S = 0.5
_MOVING_M_S = 0.05
_MAX_HOME_REPLANS = 10
_MAX_STOP_EXTRA_M = 2.0
"""The stopping distance beyond the safety distance is looked for this far at most, m."""
_DRIFT_M_S = 0.15
"""Below this measured speed the measured motion is not checked against the map, m/s."""
_SAME_MOTION_COS = math.cos(math.radians(20.0))
"""A measured motion this close in direction to the command is covered by its check."""
_CRAWL_LEAD_S = 1.0
"""A crawl's position setpoint lies this many seconds of crawl speed ahead (a position loop
of about 1/s gain then flies it at about the crawl speed), s."""
_CRAWL_CHECK_M = 0.3
"""A crawl checks this much of the path ahead against its floor, m."""
_CRAWL_SAMPLE_M = 0.02
"""Spacing of the points a crawl checks along the path ahead, m."""
_CLOSER_M = 0.005
"""A line of motion passing an obstacle this much nearer than the vehicle's present clearance
still counts as keeping it (rounding, and a path's slight slant along a wall), m."""


class Track(enum.Enum):
    """What the tracker saw on one tick."""

    RUNNING = "running"
    ARRIVED = "arrived"
    PROXIMITY = "proximity"
    BLOCKED = "blocked"


class _MapChangeGate:
    """Lets a map check run at most every ``replan_check_period_s``, and only on a new map."""

    def __init__(self) -> None:
        self._next_s = 0.0
        self._version = -1

    def arm(self, ctx: MissionContext) -> None:
        """Start counting from now: the present map counts as checked."""
        self._next_s = ctx.now_s + ctx.config.replan_check_period_s
        self._version = ctx.grid.version

    def due(self, ctx: MissionContext, force: bool = False) -> bool:
        """True when a check should run now (always when ``force``); re-arms when it does."""
        if not force and (ctx.now_s < self._next_s or ctx.grid.version == self._version):
            return False
        self.arm(ctx)
        return True


class PathTracker:
    """Flies ``ctx.follower`` (see the module docstring)."""

    def __init__(self) -> None:
        self._map_check = _MapChangeGate()
        self._yaw = 0.0
        self._obstacle: tuple[float, float, float] | None = None
        self.detail = ""

    def start(self, ctx: MissionContext) -> None:
        """Keep the present heading; check the map from the next period on."""
        self._yaw = ctx.pose.yaw
        self._map_check.arm(ctx)

    def step(self, ctx: MissionContext) -> Track:
        """One tick of tracking."""
        follower = ctx.follower
        if follower is None:
            self.detail = "no path to follow"
            return Track.BLOCKED
        pose = ctx.pose
        cmd = follower.update(pose.x, pose.y)
        if cmd.arrived:
            if ctx.config.hold_at_goal:
                # Within the arrival tolerance, still short of the end: go on to it while
                # the next state (spin, settle) holds there.
                gx, gy = follower.goal_xy
                ctx.pin_hold(gx, gy, self._yaw)
            else:
                ctx.capture_hold(yaw=self._yaw)
            ctx.hover()
            return Track.ARRIVED
        safe = self._safe_command(ctx, follower, cmd)
        if safe is None:
            self._back_off(ctx)
            ctx.hover()
            return Track.PROXIMITY
        cmd = safe
        if self._map_blocks(ctx):
            ctx.capture_hold(yaw=self._yaw)
            ctx.hover()
            return Track.BLOCKED
        # Velocity output: the PID pulls towards the projection while the feed-forward carries
        # the vehicle along. Position output: the vehicle's own loop flies to the look-ahead
        # point on the path (where it stops if the setpoint stream stalls).
        velocity_out = ctx.config.controller.output == "velocity"
        rx, ry = cmd.reference_xy if velocity_out else cmd.carrot_xy
        vx, vy = cmd.velocity_xy
        scan = ctx.tel.scan
        offset = None if scan is None else ctx.beam_health.forward_offset_rad(scan.angles_rad)
        if ctx.config.flight_yaw == "path" or offset is not None:
            # Face along the path (projection -> carrot), not at the carrot from the vehicle:
            # near the goal the latter swings around and would spin the vehicle. With the
            # front beam dead, a live one faces along the path (beam_health).
            dx = cmd.carrot_xy[0] - cmd.reference_xy[0]
            dy = cmd.carrot_xy[1] - cmd.reference_xy[1]
            if math.hypot(dx, dy) > _FACE_MIN_M:
                # Slew the heading target at the flight yaw rate, and keep it within a bounded
                # lead of the measured heading: a fast yaw shakes a multirotor off its path.
                rate = ctx.config.flight_yaw_rate_rad_s
                step = max(
                    -rate * ctx.dt_s,
                    min(
                        rate * ctx.dt_s,
                        wrap_angle(math.atan2(dy, dx) - (offset or 0.0) - self._yaw),
                    ),
                )
                ahead = wrap_angle(self._yaw + step - pose.yaw)
                lead = rate * _YAW_LEAD_S
                self._yaw = wrap_angle(pose.yaw + max(-lead, min(lead, ahead)))
        yaw_rate = 0.0
        if ctx.config.flight_yaw == "sweep":
            # Turn steadily while flying, so the four beams sweep the ground passed instead
            # of painting four strips; the target stays a bounded lead ahead of the measured
            # heading, as in the spin-scan.
            yaw_rate = ctx.config.flight_yaw_rate_rad_s
            ahead = wrap_angle(self._yaw + yaw_rate * ctx.dt_s - pose.yaw)
            self._yaw = wrap_angle(pose.yaw + min(ahead, yaw_rate * _YAW_LEAD_S))
        ctx.track(Target(rx, ry, ctx.cruise_z, self._yaw, vx, vy, yaw_rate=yaw_rate))
        return Track.RUNNING

    def _safe_command(
        self, ctx: MissionContext, follower: PathFollower, cmd: FollowCommand
    ) -> FollowCommand | None:
        """The command to fly this tick, or None when the vehicle must stop (rule 2).

        The follower's command; else the path's own segment; else a crawl along it. Whichever
        it is, the measured motion must keep clear too (at the crawl's floor when crawling).
        """
        floor = None
        if self._too_close(ctx, cmd.velocity_xy):
            # The carrot may lie past the next corner, so the command cuts it; near an
            # obstacle that line can pass closer than the planned path does. Follow the
            # path itself (the carrot kept on the current segment) if that motion is clear:
            # a vehicle between a pole and the geofence otherwise never leaves.
            tight = follower.update(ctx.pose.x, ctx.pose.y, corner_m=0.0)
            if tight.velocity_xy != cmd.velocity_xy and not self._too_close(ctx, tight.velocity_xy):
                cmd = tight
            else:
                crawl = self._crawl(ctx, tight)
                if crawl is None:
                    return None
                cmd, floor = crawl, ctx.config.failsafe.crawl_floor_m
        if self._drifting_in(ctx, cmd.velocity_xy, floor):
            return None
        return cmd

    def _too_close(
        self, ctx: MissionContext, velocity_xy: tuple[float, float], floor: float | None = None
    ) -> bool:
        """True when moving along ``velocity_xy`` (m/s, world) would come too near.

        ``floor`` (m) replaces the safety distance in every rule (a crawl's hard floor).
        """
        self._obstacle = None
        return self._beam_too_close(ctx, velocity_xy, floor) or self._map_too_close(
            ctx, velocity_xy, floor
        )

    def _crawl(self, ctx: MissionContext, tight: FollowCommand) -> FollowCommand | None:
        """The path's own motion at crawl speed, if it keeps ``crawl_floor_m``; else None.

        The safety distance is a margin, not the airframe: a vehicle standing between a pole
        row and the geofence, whose only way out passes the poles a few centimetres inside
        it, would otherwise land there with the map unexplored (``default`` high, generic
        airframe, CRTP seed 1: 23 % known). Slow, its stopping distance is a few
        centimetres, so the floor can sit just outside the airframe.
        """
        fs = ctx.config.failsafe
        floor = fs.crawl_floor_m
        if floor <= 0.0 or self._beam_too_close(ctx, tight.velocity_xy, floor):
            return None
        # The path itself, not the line of motion: the line runs on past the segment's end
        # for the stopping distance, where a way out that slants in and then runs along the
        # row turns away from it.
        ahead = _polyline_ahead(ctx.pose.xy, ctx.follower, _CRAWL_CHECK_M)
        if _nearest_obstacle_m(ctx, ahead, floor + _CRAWL_CHECK_M) < floor:
            return None
        pose = ctx.pose
        vx, vy = tight.velocity_xy
        speed = math.hypot(vx, vy)
        scale = min(1.0, fs.crawl_speed_m_s / speed) if speed > 1e-9 else 0.0
        # Position output: the vehicle's own loop flies to the setpoint, so a near one is a
        # slow one; velocity output: the feed-forward is cut to the crawl speed.
        cx, cy = tight.carrot_xy[0] - pose.x, tight.carrot_xy[1] - pose.y
        lead = math.hypot(cx, cy)
        near = min(1.0, fs.crawl_speed_m_s * _CRAWL_LEAD_S / lead) if lead > 1e-9 else 0.0
        self.detail = "crawling past an obstacle inside the safety distance"
        return dataclasses.replace(
            tight,
            carrot_xy=(pose.x + cx * near, pose.y + cy * near),
            velocity_xy=(vx * scale, vy * scale),
        )

    def _drifting_in(
        self, ctx: MissionContext, command_xy: tuple[float, float], floor: float | None
    ) -> bool:
        """True when the measured motion, not the commanded one, heads into an obstacle.

        A heavy vehicle carries its momentum: after a reversal it went on sliding towards a
        pole while the new path's setpoint lay the other way, and hit it at 0.6 m/s (the
        generic airframe, MAVLink seed 8). The commanded motion passed the rules; the
        measured one, judged by the same rules, is what decides whether it comes too near.
        Checked only when the vehicle moves and its motion differs from the command.
        """
        est = ctx.estimate
        if est is None:
            return False
        measured = (est.twist.vx, est.twist.vy)
        speed = math.hypot(*measured)
        if speed < _DRIFT_M_S:
            return False
        cmd_speed = math.hypot(*command_xy)
        if cmd_speed > 1e-9:
            cos = (measured[0] * command_xy[0] + measured[1] * command_xy[1]) / (speed * cmd_speed)
            if cos > _SAME_MOTION_COS:
                return False  # the command's own check covered this motion
        if not self._too_close(ctx, measured, floor):
            return False
        self.detail = f"measured motion ({speed:.2f} m/s): {self.detail}"
        return True

    def _back_off(self, ctx: MissionContext) -> None:
        """Hold at the safety distance from the obstacle that stopped us (not at it)."""
        pose = ctx.pose
        x, y = pose.x, pose.y
        if self._obstacle is not None:
            ox, oy, dist = self._obstacle
            gap = ctx.config.failsafe.safety_distance_m - dist
            if gap > 0.0 and dist > 1e-6:
                x, y = x - ox / dist * gap, y - oy / dist * gap
        ctx.pin_hold(x, y, self._yaw)

    def _map_too_close(
        self, ctx: MissionContext, velocity_xy: tuple[float, float], floor: float | None = None
    ) -> bool:
        """A mapped obstacle within the safety distance ahead (the 4 beams miss diagonals).

        Moving fast, the vehicle needs more than the safety distance to stop: an obstacle on
        its line of motion inside the stopping distance of ``FailsafeConfig``'s model stops
        it too when the line passes it within the safety distance and nearer than the
        nearest mapped obstacle is now (less ``_CLOSER_M``). A vehicle already within the
        safety distance of a wall or pole may so move along or away from it (holding there
        would leave one between a pole and the geofence stuck for good), not closer.
        """
        speed = math.hypot(*velocity_xy)
        if speed < _MOVING_M_S:
            return False
        fs = ctx.config.failsafe
        safety = fs.safety_distance_m if floor is None else floor
        pose = ctx.pose
        est = ctx.estimate
        v = math.hypot(est.twist.vx, est.twist.vy) if est is not None else speed
        stop_m = safety + v * fs.stop_reaction_s + v * v / (2.0 * fs.brake_decel_m_s2)
        reach = min(stop_m, safety + _MAX_STOP_EXTRA_M)
        x, y = _occupied_near(ctx, reach)
        if x.size == 0:
            return False
        dx, dy = x - pose.x, y - pose.y
        dist = np.hypot(dx, dy)
        along = (dx * velocity_xy[0] + dy * velocity_xy[1]) / speed
        ahead = along / np.maximum(dist, 1e-6)
        lateral = np.abs(dx * velocity_xy[1] - dy * velocity_xy[0]) / speed
        near = (dist < safety) & (ahead > _MOTION_COS)
        passing = min(safety, float(dist.min()) - _CLOSER_M)
        near |= (along > 0.0) & (along < reach) & (lateral < passing)
        if np.any(near):
            k = int(np.argmin(np.where(near, dist, np.inf)))
            self._obstacle = (float(dx[k]), float(dy[k]), float(dist[k]))
            self.detail = f"mapped obstacle {float(dist[near].min()):.2f} m away along the motion"
            return True
        return False

    def _beam_too_close(
        self, ctx: MissionContext, velocity_xy: tuple[float, float], floor: float | None = None
    ) -> bool:
        scan = ctx.tel.scan
        safety = ctx.config.failsafe.safety_distance_m if floor is None else floor
        if scan is None or ctx.tel.min_range_m >= safety:
            return False
        speed = math.hypot(*velocity_xy)
        yaw = ctx.pose.yaw
        for angle, rng, hit, valid in zip(
            scan.angles_rad, scan.ranges_m, scan.hit, scan.valid, strict=True
        ):
            if not (hit and valid and rng < safety):
                continue
            d = (math.cos(yaw + angle), math.sin(yaw + angle))
            along = (d[0] * velocity_xy[0] + d[1] * velocity_xy[1]) / speed if speed > 1e-6 else 1.0
            if along > _MOTION_COS:
                self._obstacle = (d[0] * float(rng), d[1] * float(rng), float(rng))
                self.detail = f"obstacle {rng:.2f} m away along the motion"
                return True
        return False

    def _map_blocks(self, ctx: MissionContext) -> bool:
        if not self._map_check.due(ctx):
            return False
        follower = ctx.follower
        if follower is None:
            return False
        cfg = ctx.config
        # Checked with the planner's radius less a margin: a vehicle that starts inside the
        # full inflation ring (escaping it) must not read its own way out as blocked.
        radius = max(0.0, cfg.planner.robot_radius_m - cfg.path_check_margin_m)
        clear, segment = path_stays_clear(
            ctx.grid.states(),
            ctx.spec,
            dataclasses.replace(cfg.planner, robot_radius_m=radius),
            follower.remaining_waypoints(),
            ctx.fence_mask,
            cfg.obstacle_shadow_m,
        )
        if not clear:
            self.detail = f"the map now blocks the path (segment {segment})"
        return not clear


def _occupied_near(ctx: MissionContext, radius_m: float) -> tuple[np.ndarray, np.ndarray]:
    """World centres (x, y), m, of the occupied cells near the vehicle.

    The cells of the square of half-side ``radius_m`` around it (whole cells, clipped to the
    grid).
    """
    spec = ctx.spec
    r = math.ceil(radius_m / spec.resolution_m)
    row, col = spec.cell_of(ctx.pose.x, ctx.pose.y)
    r0, c0 = max(0, row - r), max(0, col - r)
    window = ctx.grid.states()[r0 : row + r + 1, c0 : col + r + 1]
    rows, cols = np.nonzero(window == CellState.OCCUPIED)
    x, y = spec.cell_to_world(rows + r0, cols + c0)
    return np.asarray(x, dtype=float), np.asarray(y, dtype=float)


def _polyline_ahead(
    start_xy: tuple[float, float], follower: PathFollower | None, length_m: float
) -> np.ndarray:
    """Points along the path ahead, (k, 2), world frame, m.

    Every ``_CRAWL_SAMPLE_M`` along vehicle -> projection -> the waypoints ahead, for
    ``length_m`` at most.
    """
    pts = np.asarray([start_xy], dtype=float)
    if follower is not None:
        pts = np.vstack([pts, follower.remaining_waypoints()])
    seg = np.hypot(*np.diff(pts, axis=0).T)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    s = np.arange(0.0, min(length_m, float(cum[-1])) + 1e-9, _CRAWL_SAMPLE_M)
    return np.column_stack([np.interp(s, cum, pts[:, 0]), np.interp(s, cum, pts[:, 1])])


def _nearest_obstacle_m(ctx: MissionContext, points: np.ndarray, radius_m: float) -> float:
    """Distance from ``points`` (k, 2) to the nearest occupied cell centre, m.

    Only cells within ``radius_m`` of the vehicle count (inf when there is none).
    """
    x, y = _occupied_near(ctx, radius_m)
    if x.size == 0:
        return math.inf
    d = np.hypot(points[:, 0, None] - x[None, :], points[:, 1, None] - y[None, :])
    return float(d.min())


class FlyBehavior(BaseBehavior):
    """Fly the planned path to the goal."""

    def __init__(self) -> None:
        self._tracker = PathTracker()
        self._goal_check = _MapChangeGate()
        self._reach_check = _MapChangeGate()
        self._reached_past = False

    def on_enter(self, ctx: MissionContext) -> None:
        """Start tracking."""
        self._tracker.start(ctx)
        self._goal_check.arm(ctx)
        self._reach_check.arm(ctx)
        self._reached_past = False

    def update(self, ctx: MissionContext, dt_s: float) -> Outcome | None:
        """SUCCEEDED on arrival; BLOCKED to replan; UNREACHABLE when the goal is given up."""
        goal = ctx.goal
        if goal is None:
            return Outcome.UNREACHABLE
        track = self._tracker.step(ctx)
        if track in (Track.RUNNING, Track.ARRIVED) and self._fly_past_standoff(
            ctx, goal.goal_xy, arrived=track is Track.ARRIVED
        ):
            return None
        if track is Track.RUNNING and self._goal_seen(ctx, goal.goal_xy):
            # Mapped on the way (the beams sweep ahead): flying on would find nothing new, so
            # scan here and choose again. The scan matters: a choice made straight from the
            # flight's map had up to 5 m2 unseen around the vehicle that a turn maps (the
            # policy was trained on maps taken after a full scan at the decision point).
            ctx.message(logging.INFO, f"goal {goal.goal_xy} seen on the way: scanning here")
            ctx.goal = ctx.committed_xy = None
            ctx.capture_hold()
            return Outcome.SEEN
        if track is Track.ARRIVED:
            ctx.blacklist.forget(goal.goal_xy)
            ctx.reached_xy = goal.goal_xy
            ctx.arrivals += 1
            ctx.goal = ctx.committed_xy = None
            return Outcome.SUCCEEDED
        if track in (Track.PROXIMITY, Track.BLOCKED):
            ctx.replans += 1
            ctx.message(logging.INFO, f"replan #{ctx.replans}: {self._tracker.detail}")
            if ctx.replans > ctx.config.selection.max_replans:
                return _give_up(ctx, BlacklistReason.BLOCKED, "blocked too often")
            return Outcome.BLOCKED
        if ctx.now_s > ctx.goal_deadline_s:
            return _give_up(ctx, BlacklistReason.TIMEOUT, "goal not reached in time")
        return None

    def _fly_past_standoff(
        self, ctx: MissionContext, goal_xy: tuple[float, float], *, arrived: bool
    ) -> bool:
        """Extend a path that ends at a stand-off to the frontier goal once that is safe.

        The path was planned to the safe cell nearest the goal because unknown space lay
        next to it; the beams map that space on the way. Once the straight hop from the
        stand-off to the goal keeps the planner's radius from obstacles and the path
        clearance from unknown cells, the vehicle flies on and scans from the goal itself, as
        the training env's robot does (it stands on the frontier cell). Checked on map
        changes, every ``replan_check_period_s``, and on arrival at the stand-off; once per
        goal.
        """
        cfg = ctx.config
        follower = ctx.follower
        if self._reached_past or not cfg.fly_past_standoff or follower is None:
            return False
        end = follower.goal_xy
        if math.dist(end, goal_xy) < 0.5 * ctx.spec.resolution_m:
            return False
        if not self._reach_check.due(ctx, force=arrived):
            return False
        if not segment_is_safe(
            ctx.grid.states(), ctx.spec, end, goal_xy, cfg.planner.robot_radius_m,
            cfg.path_clearance_m, ctx.fence_mask,
        ):  # fmt: skip
            return False
        ahead = np.vstack([follower.remaining_waypoints(), np.asarray([goal_xy])])
        ctx.follower = PathFollower(ahead, follower.config)
        ctx.hold_position = None
        self._reached_past = True
        ctx.message(logging.DEBUG, f"goal {goal_xy} safe now: flying past the stand-off {end}")
        return True

    def _goal_seen(self, ctx: MissionContext, goal_xy: tuple[float, float]) -> bool:
        """True when no frontier cell is left near the goal (checked on map changes only)."""
        if not self._goal_check.due(ctx):
            return False
        cfg = ctx.config
        return not frontier_cells_near(
            ctx.grid.states(),
            ctx.spec,
            goal_xy,
            cfg.selection.oscillation_radius_m,
            cfg.frontier.obstacle_clearance_m,
        )


def _give_up(ctx: MissionContext, reason: BlacklistReason, why: str) -> Outcome:
    goal = ctx.goal
    if goal is not None:
        entry = ctx.blacklist.add(goal.goal_xy, reason, ctx.now_s)
        ctx.message(logging.INFO, f"{why}: goal blacklisted ({reason.value}, x{entry.attempts})")
    ctx.goal = ctx.committed_xy = None
    ctx.capture_hold()
    ctx.hover()
    return Outcome.UNREACHABLE


class ReturnHomeBehavior(BaseBehavior):
    """Fly home over known-free cells (replanning when blocked), then hand over to LAND."""

    def __init__(self) -> None:
        self._tracker = PathTracker()
        self._failed = ""
        self._deadline_s = math.inf
        self._replans = 0

    def timeout_s(self, ctx: MissionContext) -> float:
        """Generous: the goal-timeout rule applied to the way home."""
        return self._deadline_s

    def on_enter(self, ctx: MissionContext) -> None:
        """Plan home."""
        self._failed = ""
        home = ctx.home
        if home is None:
            self._failed = "home unknown"
            return
        cfg = ctx.config
        s = ctx.survey()
        try:
            path = plan_home(s, home.xy, cfg.planner)
        except NoPathFound as e:
            self._failed = f"no way home over known-free cells: {e}"
            return
        ctx.start_path(path)
        ctx.home_path_m = path.length_m
        sel = cfg.selection
        self._deadline_s = sel.goal_timeout_factor * path.length_m / cfg.follower.speed_m_s
        self._deadline_s += sel.goal_timeout_slack_s
        self._tracker.start(ctx)
        ctx.message(logging.INFO, f"returning home: {path.length_m:.1f} m")

    def update(self, ctx: MissionContext, dt_s: float) -> Outcome | None:
        """SUCCEEDED at home; BLOCKED re-enters (replans); UNREACHABLE lands where it is."""
        if self._failed:
            ctx.message(logging.WARNING, self._failed)
            ctx.capture_hold()
            ctx.hover()
            return Outcome.UNREACHABLE
        track = self._tracker.step(ctx)
        if track is Track.ARRIVED:
            return Outcome.SUCCEEDED
        if track in (Track.PROXIMITY, Track.BLOCKED):
            self._replans += 1
            ctx.message(logging.INFO, f"way home replan #{self._replans}: {self._tracker.detail}")
            return Outcome.UNREACHABLE if self._replans > _MAX_HOME_REPLANS else Outcome.BLOCKED
        return None
