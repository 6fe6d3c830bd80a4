"""Perception, run on every tick: telemetry -> pose filter -> occupancy grid.

* Position fixes: mocap when a feed is given (the vehicle's own estimate otherwise); the
  vehicle's velocity is fused as odometry. Only *new* samples (a new timestamp) are fused.
* Every new range reading is fused into the grid with the filter's pose **at the reading's
  own timestamp** (``PoseFilter.pose_at``), in every state in the air above
  ``min_mapping_height_m`` — during spins, but also while flying.
* The distance flown is integrated from the filtered pose.
* The wedges between successive readings of a turning beam are filled as free space when
  the profile allows it (``flightstack.mapping.sweep``; ``MissionConfig.sweep_fill``).
* A no-return reading whose ray crosses a confirmed obstacle is not mapped, and a beam that
  keeps doing so is declared dead (``flightstack.mission.beam_health``): a dead sensor
  reads as open space and would erase the mapped poles.
* The time between successive range readings is measured (the median of the latest
  ``READING_WINDOW``, in ``ctx.reading_interval_s``), so the spin can turn no faster than
  the readings can cover.
"""

from __future__ import annotations

import collections
import logging
import math
import statistics
import time

import numpy as np

from flightstack.core.errors import InvalidInput
from flightstack.core.types import Pose, RangeScan
from flightstack.estimation import PoseSource
from flightstack.mapping.sweep import sweep_fill
from flightstack.mission.context import MissionContext
from flightstack.transport.vehicle import LinkEventKind

_BENIGN = frozenset(
    {
        LinkEventKind.CONNECTED,
        LinkEventKind.RECONNECTED,
        LinkEventKind.QUALITY_RESTORED,
        LinkEventKind.VEHICLE_MESSAGE,
    }
)


READING_WINDOW = 21
"""Range-reading intervals the measured reading interval is the median of."""
_MAX_READING_INTERVAL_S = 2.0
"""Longer gaps between readings (a link drop-out, the ground) are not a reading rate, s."""


class Perception:
    """Per-tick sensing (see the module docstring)."""

    def __init__(self) -> None:
        self._last_fix_t: float | None = None
        self._last_mocap_t: float | None = None
        self._last_twist_t: float | None = None
        self._last_scan_t: float | None = None
        self._last_xy: tuple[float, float] | None = None
        self._anchor_xy: tuple[float, float] | None = None
        self._intervals: collections.deque[float] = collections.deque(maxlen=READING_WINDOW)
        self._prev_reading: tuple[RangeScan, Pose] | None = None

    def update(self, ctx: MissionContext, airborne: bool) -> None:
        """Read telemetry, update the filter, fuse new ranges (when ``airborne``)."""
        vehicle = ctx.vehicle
        tel = vehicle.telemetry
        ctx.tel.state = tel.state()
        ctx.tel.battery = tel.battery()
        ctx.tel.link = vehicle.link.status()
        for event in vehicle.link.poll_events():
            level = logging.INFO if event.kind in _BENIGN else logging.WARNING
            ctx.message(level, f"vehicle {event.kind.value}: {event.detail}")
        raw = self._fuse_pose(ctx)
        ctx.estimate = ctx.filter.estimate(ctx.now_s)
        if ctx.estimate is not None:
            ctx.observer.on_pose(ctx.now_s, ctx.estimate, raw)
            self._integrate_distance(ctx, airborne)
        # Every scan since the last tick, not only the latest: a late tick must not lose
        # the slices of the map between (see flightstack.transport.store).
        for reading in tel.new_ranges():
            if reading.timestamp_s == self._last_scan_t:
                continue
            self._measure_interval(ctx, reading.timestamp_s)
            if airborne:
                self._fuse_scan(ctx, reading)
            else:
                self._prev_reading = None
        latest = tel.ranges()
        ctx.tel.scan = latest
        ctx.tel.min_range_m = _min_range(latest)

    def _measure_interval(self, ctx: MissionContext, stamp_s: float) -> None:
        last, self._last_scan_t = self._last_scan_t, stamp_s
        if last is None:
            return
        dt = stamp_s - last
        if 0.0 < dt <= _MAX_READING_INTERVAL_S:
            self._intervals.append(dt)
            ctx.reading_interval_s = statistics.median(self._intervals)

    def _fuse_pose(self, ctx: MissionContext) -> Pose | None:
        tel = ctx.vehicle.telemetry
        vpose = tel.pose()
        ctx.tel.vehicle_pose = vpose
        raw: Pose | None = None
        if ctx.mocap is not None:
            fix = ctx.mocap.latest()
            if fix is not None and fix.timestamp_s != self._last_mocap_t:
                self._last_mocap_t = fix.timestamp_s
                ctx.filter.update_pose(fix, PoseSource.MOCAP)
                raw = fix
        elif vpose is not None and vpose.timestamp_s != self._last_fix_t:
            self._last_fix_t = vpose.timestamp_s
            ctx.filter.update_pose(vpose, PoseSource.VEHICLE)
            raw = vpose
        twist = tel.velocity()
        if twist is not None and twist.timestamp_s != self._last_twist_t:
            self._last_twist_t = twist.timestamp_s
            ctx.filter.update_velocity(twist)
        return raw

    def _integrate_distance(self, ctx: MissionContext, airborne: bool) -> None:
        """The odometer: horizontal distance flown, in steps of at least the deadband.

        Summing every 20 Hz pose difference would also count mocap noise and the few
        centimetres a hovering vehicle wanders during a spin (about 10 % of a mission's
        total in SITL), which is not path. A step is counted only once the vehicle is
        ``odometry_deadband_m`` from the last counted point; a straight flight loses less
        than one deadband. ``distance_raw_m`` keeps the plain sum.
        """
        pose = ctx.pose
        if not airborne:
            self._last_xy = self._anchor_xy = None
            return
        if self._last_xy is not None:
            ctx.distance_raw_m += math.dist(self._last_xy, pose.xy)
        self._last_xy = pose.xy
        if self._anchor_xy is None:
            self._anchor_xy = pose.xy
            return
        step = math.dist(self._anchor_xy, pose.xy)
        if step >= ctx.config.odometry_deadband_m:
            ctx.distance_m += step
            self._anchor_xy = pose.xy

    def _fuse_scan(self, ctx: MissionContext, scan: RangeScan) -> None:
        pose = ctx.filter.pose_at(scan.timestamp_s)
        prev, self._prev_reading = self._prev_reading, None
        if pose is None or pose.z < ctx.config.min_mapping_height_m:
            return
        t0 = time.perf_counter()
        scan = self._screen(ctx, scan, pose)
        try:
            ctx.grid.integrate(scan, pose)
        except InvalidInput as e:
            ctx.message(logging.WARNING, f"range reading not fused: {e}")
            return
        self._prev_reading = (scan, pose)
        if prev is not None and ctx.config.sweep_fill.enabled:
            self._fill_wedges(ctx, prev, scan, pose)
        ctx.scan_ms_total += (time.perf_counter() - t0) * 1e3
        ctx.scans_since_decision += 1
        ctx.scans_fused += 1
        ctx.observer.on_scan(ctx.now_s, scan, pose)

    def _screen(self, ctx: MissionContext, scan: RangeScan, pose: Pose) -> RangeScan:
        """Withhold the no-returns that contradict the map (``beam_health``)."""
        # Every reading goes through, returns too: they revive dead beams and are the
        # witnesses of the silent-beam rule.
        clip = ctx.config.mapper.max_range_m
        screened, events = ctx.beam_health.screen(
            scan, pose, ctx.grid.log_odds(), ctx.spec, math.inf if clip is None else clip
        )
        for e in events:
            where = f"rangefinder beam at {math.degrees(e.angle_rad):+.0f} deg (body)"
            if e.dead:
                ctx.message(logging.WARNING, f"{where} declared dead: {e.reason}; its "
                            "no-returns are no longer mapped")  # fmt: skip
            else:
                ctx.message(logging.INFO, f"{where} returned again: mapped again")
        return screened

    def _fill_wedges(
        self, ctx: MissionContext, prev: tuple[RangeScan, Pose], scan: RangeScan, pose: Pose
    ) -> None:
        cfg = ctx.config
        fill = sweep_fill(
            prev[0], prev[1], scan, pose, cfg.sweep_fill, ctx.spec.resolution_m,
            cfg.mapper.max_range_m,
        )  # fmt: skip
        if fill is not None:
            ctx.grid.integrate(fill, pose)
            ctx.fill_rays_fused += fill.size


def _min_range(scan: RangeScan | None) -> float:
    if scan is None:
        return math.inf
    hits = scan.hit & scan.valid
    return float(np.min(scan.ranges_m[hits])) if np.any(hits) else math.inf
