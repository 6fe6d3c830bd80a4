"""Rangefinder "no return" readings that contradict the map: withheld, and a dead beam named.

A dead sensor of a Multi-ranger deck (or a DISTANCE_SENSOR stuck at "no return") reads as
open space: each reading clears its whole ray in the map, so it erases the poles the other
beams and the spins mapped, and the vehicle may fly into one (the fault matrix's
``rangefinder_dead`` row hit a pole on MAVLink seed 2). One reading cannot tell a dead beam
from open space, but the map can: a no-return whose ray crosses a *confirmed* obstacle (log
odds at least ``CONFIRMED_LOG_ODDS``: returns from at least two readings) contradicts it.

* A contradicting no-return is withheld from the map: a no-return never erases a confirmed
  obstacle (a beam's own returns still clear the cells in front of what it hits). A single
  spike (one return) is not confirmed, so a healthy beam still clears it.
* A beam is declared dead after ``DEAD_AFTER`` contradictions with no return in between (and
  ``QUIET_READINGS`` readings since its last return), or
  when it has never returned in ``SILENT_READINGS`` readings while at least two other beams
  returned ``WITNESS_HITS`` times each (the spins turn every beam through every bearing, so a
  forest the others see is not open space for it alone). Every no-return of a dead beam is
  withheld from then on, and one return revives it (a loose connector, a dirty lens). The
  flight then faces a live beam along the path (``forward_offset_rad``): the map may still
  hold the free space the beam painted before it was found out.

Beams are told apart by their direction in the body frame (rad, to 0.01).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import numpy.typing as npt

from flightstack.core.types import GridSpec, Pose, RangeScan

CONFIRMED_LOG_ODDS = 1.5
"""A cell at least this sure is a confirmed obstacle (two returns: 2 x 0.85 log odds)."""
DEAD_AFTER = 8
"""Contradicting no-returns, with no return between, that declare a beam dead..."""
QUIET_READINGS = 30
"""...once it has also gone this many readings without a return: a healthy beam sweeping
along a pole's edge contradicts the map 8 times now and then, and returns a few readings
later (6 of 20 healthy acceptance missions declared a beam dead for under 0.6 s without it)."""
SILENT_READINGS = 60
"""Readings without a single return that, against witnesses, declare a beam dead."""
WITNESS_HITS = 20
"""Returns each of two other beams must have had meanwhile."""
_NEAR_M = 0.15
"""Cells closer than this to the sensor are not checked (the vehicle's own cell), m."""
_FAR_FRAC = 0.9
"""Only the first 90 % of the range is checked: a pole at the range limit may be missed."""


def _key(angle_rad: float) -> float:
    return round(float(angle_rad), 2)


@dataclasses.dataclass
class _Tally:
    readings: int = 0
    hits: int = 0
    last_hit_at: int = 0  # ``readings`` at the last return
    strikes: int = 0  # contradicting no-returns since the last return


@dataclasses.dataclass(frozen=True)
class BeamEvent:
    """A beam declared dead (``dead``) or revived by a return, and why."""

    angle_rad: float
    dead: bool
    reason: str = ""


class BeamHealth:
    """Per-beam contradictions; the beams declared dead (see the module docstring)."""

    def __init__(self) -> None:
        self._tally: dict[float, _Tally] = {}
        self.dead: set[float] = set()
        """Body-frame directions (rad, rounded to 0.01) of the beams declared dead."""
        self.withheld = 0
        """No-return readings kept out of the map."""

    def screen(
        self,
        scan: RangeScan,
        pose: Pose,
        log_odds: npt.NDArray[np.float32],
        spec: GridSpec,
        map_range_m: float = math.inf,
    ) -> tuple[RangeScan, list[BeamEvent]]:
        """``scan`` with its contradicting or dead no-returns invalid, and what changed.

        Args:
            scan: A reading, body frame.
            pose: The vehicle's pose at the reading's time (world frame).
            log_odds: The map's values now, (rows, cols).
            spec: The map's geometry.
            map_range_m: The mapper's range clip, m (a no-return clears this far).
        """
        events: list[BeamEvent] = []
        keep = scan.valid.copy()
        reach = min(scan.max_range_m, map_range_m) * _FAR_FRAC
        for i, angle in enumerate(scan.angles_rad):
            if not scan.valid[i]:
                continue
            key = _key(angle)
            tally = self._tally.setdefault(key, _Tally())
            tally.readings += 1
            if scan.hit[i]:
                tally.hits += 1
                tally.last_hit_at = tally.readings
                tally.strikes = 0
                if key in self.dead:
                    self.dead.discard(key)
                    self._tally[key] = _Tally(1, 1, 1)
                    events.append(BeamEvent(key, dead=False, reason="a return"))
                continue
            if key not in self.dead and self._silent(key):
                self.dead.add(key)
                why = f"no return in {tally.readings} readings while two other beams returned"
                events.append(BeamEvent(key, dead=True, reason=why))
            contradicted = _crosses_obstacle(pose, pose.yaw + float(angle), reach, log_odds, spec)
            if contradicted:
                tally.strikes += 1
                quiet = tally.readings - tally.last_hit_at >= QUIET_READINGS
                if tally.strikes >= DEAD_AFTER and quiet and key not in self.dead:
                    self.dead.add(key)
                    why = f"{tally.strikes} readings of no return through mapped obstacles"
                    events.append(BeamEvent(key, dead=True, reason=why))
            if contradicted or key in self.dead:
                keep[i] = False
                self.withheld += 1
        if np.array_equal(keep, scan.valid):
            return scan, events
        return dataclasses.replace(scan, valid=keep), events

    def _silent(self, key: float) -> bool:
        mine = self._tally[key]
        if mine.hits > 0 or mine.readings < SILENT_READINGS:
            return False
        witnesses = sum(1 for k, t in self._tally.items() if k != key and t.hits >= WITNESS_HITS)
        return witnesses >= 2

    def forward_offset_rad(self, angles_rad: npt.ArrayLike) -> float | None:
        """The body angle of the live beam to face along the path, or None (all is well).

        None while no beam is dead or the front one (0 rad) lives; else the live beam nearest
        the front, rad (the vehicle then flies with its heading at path - offset).
        """
        if not self.dead:
            return None
        live = [float(a) for a in np.asarray(angles_rad) if _key(a) not in self.dead]
        if not live or min(abs(a) for a in live) < 1e-3:
            return None
        return min(live, key=abs)


def _crosses_obstacle(
    pose: Pose,
    heading_rad: float,
    reach_m: float,
    log_odds: npt.NDArray[np.float32],
    spec: GridSpec,
) -> bool:
    """Whether the ray from ``pose`` along ``heading_rad`` meets a confirmed obstacle."""
    if reach_m <= _NEAR_M:
        return False
    step = spec.resolution_m / 2.0
    d = np.arange(_NEAR_M, reach_m, step)
    rows, cols = spec.world_to_cell(pose.x + d * math.cos(heading_rad),
                                    pose.y + d * math.sin(heading_rad))  # fmt: skip
    inside = (rows >= 0) & (rows < spec.rows) & (cols >= 0) & (cols < spec.cols)
    if not np.any(inside):
        return False
    return bool(np.any(log_odds[rows[inside], cols[inside]] >= CONFIRMED_LOG_ODDS))
