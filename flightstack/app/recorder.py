"""``FlightRecorder``: the flight log, an MCAP file with JSON channels, viewable in Foxglove.

Channels (schemas in ``schemas``; log time = vehicle time):

=================  ========================  ==============================================
topic              schema                    content
=================  ========================  ==============================================
``/pose``          foxglove.PoseInFrame      filtered pose, every tick
``/vehicle_pose``  foxglove.PoseInFrame      the raw fix the filter fused
``/scan``          foxglove.LaserScan        every fused range reading, at its pose
``/map``           foxglove.Grid             map snapshots (periodic and at each decision)
``/decision/scene`` foxglove.SceneUpdate     frontiers (coloured by score), goal, path
``/decision``      flightstack.Decision      map, pose, frontiers, scores, choice, timings
``/state``         flightstack.MissionState  transitions with outcome and reason
``/setpoint``      flightstack.Setpoint      setpoints sent
``/log``           foxglove.Log              messages
``/summary``       flightstack.Summary       the run's summary, last
``/config``        flightstack.Config        the mission configuration, first
=================  ========================  ==============================================

The recorder also keeps what the summary and the PNG need (trajectory, decision timings,
last map) in memory. ``close()`` finishes the file; it is idempotent and safe in ``finally``.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import queue
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np
import numpy.typing as npt
from mcap.writer import CompressionType, Writer

from flightstack.app import schemas
from flightstack.core.types import GridSpec, Pose, RangeScan, Setpoint
from flightstack.estimation import FilteredPose
from flightstack.mapping import OccupancyGrid
from flightstack.mission.config import MissionConfig
from flightstack.mission.events import DecisionRecord
from flightstack.mission.runner import TickStats
from flightstack.mission.states import MissionState, Outcome

logger = logging.getLogger(__name__)

_TOPICS = {
    "/pose": "foxglove.PoseInFrame",
    "/vehicle_pose": "foxglove.PoseInFrame",
    "/scan": "foxglove.LaserScan",
    "/map": "foxglove.Grid",
    "/decision/scene": "foxglove.SceneUpdate",
    "/decision": "flightstack.Decision",
    "/state": "flightstack.MissionState",
    "/setpoint": "flightstack.Setpoint",
    "/log": "foxglove.Log",
    "/summary": "flightstack.Summary",
    "/config": "flightstack.Config",
}


@dataclass
class DecisionTiming:
    """Per-decision latencies, ms."""

    map_ms: float
    frontiers_ms: float
    select_ms: float
    plan_ms: float
    total_ms: float
    cpu_ms: float = 0.0


@dataclass
class FlightMemory:
    """What the recorder keeps in memory for the summary and the plot."""

    trajectory: list[tuple[float, float, float, float]] = field(default_factory=list)
    timings: list[DecisionTiming] = field(default_factory=list)
    states: list[tuple[float, str, str, str, str]] = field(default_factory=list)
    goals: list[tuple[float, float]] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    last_states: npt.NDArray[np.int8] | None = None
    spec: GridSpec | None = None
    selectors: dict[str, int] = field(default_factory=dict)


class FlightRecorder:
    """Writes the flight log (see the module docstring); a ``MissionObserver``.

    Args:
        path: The ``.mcap`` file to write.
        map_period_s: Map snapshot period, s (vehicle time).
        cruise_z: Height at which frontier markers are drawn, m.
        background: Encode and write messages on a writer thread (the tick only queues
            them, so JSON encoding, map images and MCAP chunk compression and I/O stay out of
            the tick path); ``close()`` drains the queue.
    """

    def __init__(
        self,
        path: Path,
        map_period_s: float = 2.0,
        cruise_z: float = 1.0,
        background: bool = False,
    ) -> None:
        self.path = path
        self._stream: IO[bytes] = path.open("wb")
        self._writer = Writer(self._stream, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library="flightstack")
        schema_ids = {
            n: self._writer.register_schema(n, "jsonschema", d) for n, d in schemas.SCHEMAS.items()
        }
        self._channels = {
            topic: self._writer.register_channel(topic, "json", schema_ids[name])
            for topic, name in _TOPICS.items()
        }
        self._map_period = map_period_s
        self._next_map_s = 0.0
        self._z = cruise_z
        self._closed = False
        self.memory = FlightMemory()
        self.ticks = TickStats()
        self._queue: queue.SimpleQueue[_Item | None] | None = None
        self._thread: threading.Thread | None = None
        if background:
            self._queue = queue.SimpleQueue()
            self._thread = threading.Thread(target=self._drain, name="recorder", daemon=True)
            self._thread.start()

    def _write(self, topic: str, t_s: float, message: _Message) -> None:
        """Write (or, in the background mode, queue) one message; a callable is called first."""
        if self._closed:
            return
        if self._queue is not None:
            self._queue.put((topic, t_s, message))
            return
        self._encode_and_add(topic, t_s, message)

    def _encode_and_add(self, topic: str, t_s: float, message: _Message) -> None:
        body = message() if callable(message) else message
        ns = int(max(0.0, t_s) * 1e9)
        data = json.dumps(body, separators=(",", ":"), allow_nan=False, default=_jsonable)
        self._writer.add_message(self._channels[topic], ns, data.encode(), ns)

    def _drain(self) -> None:
        """Writer thread: encode and add queued messages until the end marker."""
        q = self._queue
        if q is None:
            return
        while (item := q.get()) is not None:
            try:
                self._encode_and_add(*item)
            except Exception:  # a bad message must not stop the log
                logger.exception("flight log: message on %s not written", item[0])

    def on_state(
        self, t_s: float, old: MissionState, new: MissionState, outcome: Outcome, reason: str
    ) -> None:
        """Log a transition."""
        self.memory.states.append((t_s, old.value, new.value, outcome.value, reason))
        self._write("/state", t_s, {"t": t_s, "from": old.value, "to": new.value,
                                    "outcome": outcome.value, "reason": reason})  # fmt: skip

    def on_pose(self, t_s: float, estimate: FilteredPose, raw: Pose | None) -> None:
        """Log the filtered pose and the raw fix."""
        p = estimate.pose
        self.memory.trajectory.append((t_s, p.x, p.y, p.z))
        self._write("/pose", t_s, schemas.pose_in_frame(t_s, p))
        if raw is not None:
            self._write("/vehicle_pose", t_s, schemas.pose_in_frame(raw.timestamp_s, raw))

    def on_scan(self, t_s: float, scan: RangeScan, pose: Pose) -> None:
        """Log a fused range reading."""
        message = schemas.laser_scan(scan.timestamp_s, scan, pose)
        if message is not None:
            self._write("/scan", t_s, message)

    def on_map(self, t_s: float, grid: OccupancyGrid) -> None:
        """Log a map snapshot when one is due."""
        if t_s < self._next_map_s:
            return
        self._next_map_s = t_s + self._map_period
        self._snapshot(t_s, grid.states(), grid.spec)

    def _snapshot(self, t_s: float, states: npt.NDArray[np.int8], spec: GridSpec) -> None:
        self.memory.last_states = states
        self.memory.spec = spec
        # ``states`` is an immutable snapshot: the image can be built later (writer thread).
        self._write("/map", t_s, lambda: schemas.grid(t_s, states, spec))

    def on_decision(self, record: DecisionRecord) -> None:
        """Log a decision (map, frontiers, scores, choice, path, timings)."""
        s, c = record.survey, record.choice
        t = s.time_s
        path = record.path
        timing = DecisionTiming(record.map_ms, s.frontiers_ms, c.select_ms,
                                path.plan_ms if path else 0.0, record.total_ms,
                                record.cpu_ms)  # fmt: skip
        self.memory.timings.append(timing)
        self.memory.goals.append(c.frontier.goal_xy)
        self.memory.selectors[c.selector] = self.memory.selectors.get(c.selector, 0) + 1
        self._snapshot(t, s.states, s.spec)
        # Encoded later (writer thread): everything it reads is immutable.
        self._write("/decision", t, lambda: {
            "t": t, "index": record.index,
            "pose": {"x": s.pose.x, "y": s.pose.y, "z": s.pose.z, "yaw": s.pose.yaw},
            "spec": schemas.spec_json(s.spec), "states": schemas.pack_states(s.states),
            "frontiers": [schemas.frontier_json(f) for f in s.frontiers],
            "blacklisted": [schemas.frontier_json(f) for f in s.blacklisted],
            "detected": s.detected, "chosen": c.index, "selector": c.selector,
            "scores": _finite_or_none(c.scores), "note": c.note,
            "goal_xy": list(c.frontier.goal_xy),
            "path": path.waypoints.tolist() if path else None,
            "path_length_m": path.length_m if path else None,
            "known_fraction": record.known_fraction, "failure": record.failure,
            "timing_ms": timing.__dict__,
        })  # fmt: skip
        waypoints = path.waypoints if path else None
        frontiers = list(s.frontiers)
        self._write("/decision/scene", t, lambda: schemas.decision_scene(
            t, frontiers, c.scores, c.index, waypoints, self._z))  # fmt: skip

    def on_setpoint(self, t_s: float, setpoint: Setpoint) -> None:
        """Log a setpoint."""
        sp = setpoint
        self._write("/setpoint", t_s, {"t": t_s, "kind": sp.kind.value, "x": sp.x, "y": sp.y,
                                       "z": sp.z, "yaw": sp.yaw, "vx": sp.vx, "vy": sp.vy,
                                       "vz": sp.vz, "yaw_rate": sp.yaw_rate})  # fmt: skip

    def on_message(self, t_s: float, level: int, text: str) -> None:
        """Log a message."""
        if level >= logging.WARNING:
            self.memory.warnings.append(text)
        self._write("/log", t_s, {"timestamp": schemas.stamp(t_s),
                                  "level": schemas.LOG_LEVELS.get(level, 2), "message": text,
                                  "name": "mission", "file": "", "line": 0})  # fmt: skip

    def write_config(self, config: MissionConfig) -> None:
        """Log the mission configuration (first message; replay reads the planner set-up)."""
        self._write("/config", 0.0, _plain(dataclasses.asdict(config)))

    def write_summary(self, t_s: float, summary: dict[str, Any]) -> None:
        """Log the run's summary (last message)."""
        self._write("/summary", t_s, summary)

    def close(self) -> None:
        """Finish the MCAP file (idempotent)."""
        if self._closed:
            return
        if self._queue is not None and self._thread is not None:
            self._queue.put(None)
            self._thread.join(timeout=_DRAIN_TIMEOUT_S)
            if self._thread.is_alive():
                logger.error("flight log writer still busy after %.0f s", _DRAIN_TIMEOUT_S)
        self._closed = True
        try:
            self._writer.finish()  # type: ignore[no-untyped-call]
        finally:
            self._stream.close()


_Message = dict[str, Any] | Callable[[], dict[str, Any]]
_Item = tuple[str, float, _Message]
_DRAIN_TIMEOUT_S = 30.0
"""How long ``close()`` waits for the writer thread to empty its queue, s."""


def _plain(value: Any) -> Any:
    """Dataclass dicts with paths and infinities made JSON-safe."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _finite_or_none(values: tuple[float, ...] | None) -> list[float | None] | None:
    if values is None:
        return None
    return [v if math.isfinite(v) else None for v in values]


def _jsonable(value: object) -> object:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")
