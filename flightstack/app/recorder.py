"""``FlightRecorder``: the flight log, an MCAP file viewable in Foxglove, and the live view.

Channels (log time = vehicle time; publish time = host wall time, ns since the epoch):

==================  ========================  ==============================================
topic               schema                    content
==================  ========================  ==============================================
``/pose``           foxglove.PoseInFrame      filtered pose, every tick
``/vehicle_pose``   foxglove.PoseInFrame      the raw fix the filter fused
``/trajectory``     foxglove.PosesInFrame     the flown path so far (at most 200 poses), every
                                              5 s
``/scan``           foxglove.LaserScan        every fused range reading, at its pose
``/map``            foxglove.Grid             map snapshots (periodic and at each decision)
``/decision/scene`` foxglove.SceneUpdate      frontiers (coloured, labelled by score), goal,
                                              path
``/decision``       flightstack.Decision      map, pose, frontiers, scores, choice, timings
``/state``          flightstack.MissionState  transitions with outcome and reason
``/status``         flightstack.Status        state, known fraction, battery, twice a second
``/setpoint``       flightstack.Setpoint      setpoints sent
``/log``            foxglove.Log              messages
``/summary``        flightstack.Summary       the run's summary, last
``/config``         flightstack.Config        the mission configuration, first
==================  ========================  ==============================================

``foxglove.*`` channels are foxglove-sdk's typed messages, protobuf-encoded by the SDK
(``foxglove_io``); ``flightstack.*`` channels are JSON (``schemas``). With a ``LiveServer``
every message written is also served live, the same bytes on the same topics.

Crash safety: the writer finishes its chunk and hands the file to the OS at least every
``FLUSH_PERIOD_S`` of vehicle time and of wall time, so a ``kill -9`` loses at most that much
(and what was queued); ``flightlog`` reads such a log, and ``flightstack recover`` rewrites it
whole. The recorder also keeps what the summary and the PNG need (trajectory, decision timings,
last map) in memory. ``close()`` finishes the file; it is idempotent and safe in ``finally``.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt
from mcap.writer import CompressionType, Writer

from flightstack.app import foxglove_io as fx
from flightstack.app import schemas
from flightstack.core.types import GridSpec, Pose, RangeScan, Setpoint
from flightstack.estimation import FilteredPose
from flightstack.mapping import OccupancyGrid
from flightstack.mission.config import MissionConfig
from flightstack.mission.events import DecisionRecord, Progress
from flightstack.mission.runner import TickStats
from flightstack.mission.states import MissionState, Outcome

if TYPE_CHECKING:
    from flightstack.mission import MissionExecutive

logger = logging.getLogger(__name__)

FLUSH_PERIOD_S = 0.25
"""The writer finishes its chunk at least this often, in vehicle and in wall time, s: a kill
loses at most this plus what is queued (0.25 s keeps the worst measured loss, 0.85 s of vehicle
time at 0.5 s, well inside 1 s; each chunk costs about 0.6 kB of index)."""
STATUS_PERIOD_S = 0.5
"""``/status`` period, s (vehicle time)."""
TRAJECTORY_STEP_M = 0.1
"""``/trajectory`` keeps a pose each time the vehicle has moved this far, m (at first)."""
TRAJECTORY_MAX_POSES = 200
"""When ``/trajectory`` would hold more poses, every other one is dropped and the step doubles:
each message stays small (a whole path in every message, so a viewer joining late sees it)."""
TRAJECTORY_PERIOD_S = 5.0
"""``/trajectory`` period, s (vehicle time)."""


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
            them, so encoding, map images and MCAP chunk compression and I/O stay out of
            the tick path); ``close()`` drains the queue.
        live: ``HOST:PORT`` of a live view (``foxglove_io.LiveServer``) that gets every
            message too, started here and stopped by ``close()``; port 0 picks a free one.

    Raises:
        ConfigError: ``live`` is malformed or cannot be listened on.
    """

    def __init__(
        self,
        path: Path,
        map_period_s: float = 2.0,
        cruise_z: float = 1.0,
        background: bool = False,
        live: str | None = None,
    ) -> None:
        self.path = path
        self.live = fx.open_live(live, schemas.channel_schemas()) if live is not None else None
        self._stream: IO[bytes] = path.open("wb")
        self._writer = Writer(self._stream, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library="flightstack")
        self._channels: dict[str, int] = {}
        for topic, c in schemas.channel_schemas().items():
            sid = self._writer.register_schema(c.name, c.encoding, c.data)
            self._channels[topic] = self._writer.register_channel(topic, c.message_encoding, sid)
        # The header reaches the file at once (the schema and channel records go out with
        # the first chunk): a log killed before its first message is still an MCAP file.
        self._writer.flush()  # type: ignore[no-untyped-call]
        self._map_period = map_period_s
        self._next_map_s = 0.0
        self._next_status_s = 0.0
        self._flushed_t = 0.0
        self._flushed_wall = time.monotonic()
        self._dirty = False
        self._path_xyz: list[tuple[float, float, float]] = []
        self._path_step_m = TRAJECTORY_STEP_M
        self._next_path_s = 0.0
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
        item = (topic, t_s, time.time_ns(), message)
        if self._queue is not None:
            self._queue.put(item)
            return
        self._encode_and_add(*item)

    def _encode_and_add(self, topic: str, t_s: float, wall_ns: int, message: _Message) -> None:
        body = message() if callable(message) else message
        if body is not None:
            ns = int(max(0.0, t_s) * 1e9)
            if isinstance(body, bytes):
                data = body
            else:
                text = json.dumps(body, separators=(",", ":"), allow_nan=False, default=_jsonable)
                data = text.encode()
            self._writer.add_message(self._channels[topic], ns, data, wall_ns)
            self._dirty = True
            if self.live is not None:
                self.live.publish(topic, wall_ns, data)
        self._maybe_flush(t_s)

    def _maybe_flush(self, t_s: float) -> None:
        """Finish the chunk when ``FLUSH_PERIOD_S`` of vehicle or wall time has passed."""
        if not self._dirty:
            return
        wall = time.monotonic()
        if t_s - self._flushed_t < FLUSH_PERIOD_S and wall - self._flushed_wall < FLUSH_PERIOD_S:
            return
        self._writer.flush()  # type: ignore[no-untyped-call]
        self._flushed_t, self._flushed_wall, self._dirty = t_s, wall, False

    def _drain(self) -> None:
        """Writer thread: encode and add queued messages until the end marker."""
        q = self._queue
        if q is None:
            return
        while True:
            try:
                item = q.get(timeout=FLUSH_PERIOD_S)
            except queue.Empty:  # a quiet spell: what is written reaches the OS anyway
                self._maybe_flush(self._flushed_t)
                continue
            if item is None:
                return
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
        self._extend_path(t_s, p)
        self._write("/pose", t_s, lambda: fx.pose_in_frame(t_s, p))
        if raw is not None:
            self._write("/vehicle_pose", t_s, lambda: fx.pose_in_frame(raw.timestamp_s, raw))

    def _extend_path(self, t_s: float, p: Pose) -> None:
        """Keep the path for ``/trajectory`` (bounded), and log it when due."""
        last = self._path_xyz[-1] if self._path_xyz else None
        if last is None or math.dist(last, (p.x, p.y, p.z)) >= self._path_step_m:
            self._path_xyz.append((p.x, p.y, p.z))
            if len(self._path_xyz) > TRAJECTORY_MAX_POSES:
                self._path_xyz = self._path_xyz[::2]
                self._path_step_m *= 2.0
        if t_s >= self._next_path_s:
            self._next_path_s = t_s + TRAJECTORY_PERIOD_S
            path = [*self._path_xyz, (p.x, p.y, p.z)]  # a copy ending at the vehicle
            self._write("/trajectory", t_s, lambda: fx.poses_in_frame(t_s, path))

    def on_scan(self, t_s: float, scan: RangeScan, pose: Pose) -> None:
        """Log a fused range reading."""
        self._write("/scan", t_s, lambda: fx.laser_scan(scan.timestamp_s, scan, pose))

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
        self._write("/map", t_s, lambda: fx.grid(t_s, states, spec))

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
        self._write("/decision/scene", t, lambda: fx.decision_scene(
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
        self._write("/log", t_s, lambda: fx.log_message(t_s, level, text))

    def on_tick(self, executive: MissionExecutive) -> None:
        """Log the mission's status (state, known fraction, battery) when one is due."""
        t_s = executive.ctx.now_s
        if t_s < self._next_status_s:
            return
        self._next_status_s = t_s + STATUS_PERIOD_S
        self.on_progress(executive.progress())

    def ticker(
        self, progress: Callable[[Progress], None] | None = None
    ) -> Callable[[MissionExecutive], None]:
        """A ``run_mission`` ``on_tick``: logs the status, then shows ``progress`` if given."""

        def on_tick(executive: MissionExecutive) -> None:
            self.on_tick(executive)
            if progress is not None:
                progress(executive.progress())

        return on_tick

    def on_progress(self, p: Progress) -> None:
        """Log one status message."""
        self._write("/status", p.time_s, {
            "t": p.time_s, "state": p.state.value, "known_fraction": p.known_fraction,
            "path_length_m": p.path_length_m, "battery_frac": p.battery_frac,
            "battery_v": p.battery_v, "decisions": p.decisions, "selector": p.selector,
        })  # fmt: skip

    def write_config(self, config: MissionConfig) -> None:
        """Log the mission configuration (first message; replay reads the planner set-up)."""
        self._write("/config", 0.0, _plain(dataclasses.asdict(config)))

    def write_summary(self, t_s: float, summary: dict[str, Any]) -> None:
        """Log the run's summary (last message)."""
        self._write("/summary", t_s, summary)

    def close(self) -> None:
        """Finish the MCAP file and stop the live view (idempotent)."""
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
            if self.live is not None:
                self.live.close()


_Body = dict[str, Any] | bytes | None
_Message = _Body | Callable[[], _Body]
_Item = tuple[str, float, int, _Message]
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
