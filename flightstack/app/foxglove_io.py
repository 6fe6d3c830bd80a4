"""The foxglove-sdk adapter: the flight log's standard messages, and the live view server.

The only module that imports ``foxglove`` (the compiled foxglove-sdk package). The standard
channels of the flight log are the SDK's own typed messages (``PoseInFrame``,
``PosesInFrame``, ``LaserScan``, ``Grid``, ``SceneUpdate``, ``Log``), encoded by the SDK as
protobuf with the schema it ships (a ``FileDescriptorSet``, schema encoding ``protobuf``), so
Foxglove and any MCAP reader decode them without our help. A message is encoded once: the
recorder writes the bytes to the MCAP file and hands the same bytes to ``LiveServer``.

Why the ``mcap`` writer and not the SDK's own (``foxglove.open_mcap``): both cost the same
(15.2 and 16.9 us per logged pose, measured), but killed with SIGKILL the SDK's writer leaves
its open chunk as a record of length 2**64-1 at the end of the file and keeps its buffers in
Rust, while the ``mcap`` writer leaves whole records up to its last ``flush()`` on a file
object we own; and the log readers use the ``mcap`` package anyway.

Frames and units: every message is in the ``world`` frame (ENU, metres, radians); message
timestamps are vehicle time, s.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from typing import Any, Final

import foxglove
import numpy as np
import numpy.typing as npt
from foxglove.messages import (
    Color,
    Duration,
    Grid,
    LaserScan,
    LinePrimitive,
    LinePrimitiveLineType,
    Log,
    LogLevel,
    PackedElementField,
    PackedElementFieldNumericType,
    Point3,
    Pose,
    PoseInFrame,
    PosesInFrame,
    Quaternion,
    SceneEntity,
    SceneUpdate,
    SpherePrimitive,
    TextPrimitive,
    Timestamp,
    Vector2,
    Vector3,
)

from flightstack.core.errors import ConfigError
from flightstack.core.frames import quat_from_euler
from flightstack.core.types import Frontier, GridSpec, RangeScan
from flightstack.core.types import Pose as FlightPose

FRAME: Final = "world"


@dataclass(frozen=True)
class ChannelSchema:
    """How one channel is encoded.

    Attributes:
        name: Schema name (``foxglove.PoseInFrame``, ``flightstack.Decision``, ...).
        encoding: Schema encoding (``protobuf`` or ``jsonschema``).
        data: The schema itself.
        message_encoding: ``protobuf`` or ``json``.
    """

    name: str
    encoding: str
    data: bytes
    message_encoding: str


def _sdk_schema(
    message: type[PoseInFrame | PosesInFrame | LaserScan | Grid | SceneUpdate | Log],
) -> ChannelSchema:
    s = message.get_schema()
    return ChannelSchema(s.name, s.encoding, bytes(s.data), "protobuf")


STANDARD: Final[dict[str, ChannelSchema]] = {
    "foxglove.PoseInFrame": _sdk_schema(PoseInFrame),
    "foxglove.PosesInFrame": _sdk_schema(PosesInFrame),
    "foxglove.LaserScan": _sdk_schema(LaserScan),
    "foxglove.Grid": _sdk_schema(Grid),
    "foxglove.SceneUpdate": _sdk_schema(SceneUpdate),
    "foxglove.Log": _sdk_schema(Log),
}
"""The SDK's schemas, by name."""

_LEVELS: Final = {10: LogLevel.Debug, 20: LogLevel.Info, 30: LogLevel.Warning,
                  40: LogLevel.Error, 50: LogLevel.Fatal}  # fmt: skip


def stamp(t_s: float) -> Timestamp:
    """A timestamp from seconds (vehicle clock; negative clamps to 0)."""
    t = max(0.0, t_s)
    sec = math.floor(t)
    return Timestamp(int(sec), min(999_999_999, round((t - sec) * 1e9)))


def _pose(x: float, y: float, z: float, yaw: float) -> Pose:
    qx, qy, qz, qw = quat_from_euler(0.0, 0.0, yaw)
    return Pose(position=Vector3(x=x, y=y, z=z), orientation=Quaternion(x=qx, y=qy, z=qz, w=qw))


def pose_in_frame(t_s: float, pose: FlightPose) -> bytes:
    """``foxglove.PoseInFrame`` of a pose (m, rad)."""
    return PoseInFrame(timestamp=stamp(t_s), frame_id=FRAME,
                       pose=_pose(pose.x, pose.y, pose.z, pose.yaw)).encode()  # fmt: skip


def poses_in_frame(t_s: float, xyz: list[tuple[float, float, float]]) -> bytes:
    """``foxglove.PosesInFrame``: the flown trajectory (positions, m; no heading)."""
    poses = [_pose(x, y, z, 0.0) for x, y, z in xyz]
    return PosesInFrame(timestamp=stamp(t_s), frame_id=FRAME, poses=poses).encode()


def laser_scan(t_s: float, scan: RangeScan, pose: FlightPose) -> bytes | None:
    """``foxglove.LaserScan`` of evenly spaced beams (the 4-beam deck is), else None.

    A beam without a hit is +inf (Foxglove draws nothing for it).
    """
    order = np.argsort(np.mod(scan.angles_rad + math.pi, 2 * math.pi))
    angles = np.mod(scan.angles_rad[order] + math.pi, 2 * math.pi) - math.pi
    if angles.size < 2 or not np.allclose(np.diff(angles), angles[1] - angles[0], atol=1e-3):
        return None
    ranges = np.where(scan.valid[order] & scan.hit[order], scan.ranges_m[order], np.inf)
    return LaserScan(timestamp=stamp(t_s), frame_id=FRAME,
                     pose=_pose(pose.x, pose.y, pose.z, pose.yaw),
                     start_angle=float(angles[0]), end_angle=float(angles[-1]),
                     ranges=[float(r) for r in ranges]).encode()  # fmt: skip


_RGBA = np.array(
    [[160, 160, 160, 90], [255, 255, 255, 200], [20, 20, 20, 255]], dtype=np.uint8
)  # unknown, free, occupied
_FIELDS = tuple(("red", "green", "blue", "alpha"))


def grid(t_s: float, states: npt.NDArray[np.int8], spec: GridSpec) -> bytes:
    """``foxglove.Grid`` of the map, RGBA (grey unknown, white free, black occupied)."""
    rgba = _RGBA[np.clip(states.astype(np.int64) + 1, 0, 2)]
    fields = [PackedElementField(name=n, offset=i, type=PackedElementFieldNumericType.Uint8)
              for i, n in enumerate(_FIELDS)]  # fmt: skip
    return Grid(timestamp=stamp(t_s), frame_id=FRAME,
                pose=_pose(spec.origin_x, spec.origin_y, 0.0, 0.0), column_count=spec.cols,
                cell_size=Vector2(x=spec.resolution_m, y=spec.resolution_m),
                row_stride=spec.cols * 4, cell_stride=4, fields=fields,
                data=rgba.tobytes()).encode()  # fmt: skip


_WHITE = Color(r=1.0, g=1.0, b=1.0, a=1.0)


def _score_color(i: int, chosen: int, w: float) -> Color:
    if i == chosen:
        return Color(r=1.0, g=0.1, b=0.1, a=1.0)
    return Color(r=0.1, g=0.3 + 0.7 * w, b=1.0 - w, a=0.8)


def decision_scene(
    t_s: float,
    frontiers: list[Frontier],
    scores: tuple[float, ...] | None,
    chosen: int,
    path_xy: npt.NDArray[np.float64] | None,
    z: float,
) -> bytes:
    """``foxglove.SceneUpdate`` of a decision, drawn at height ``z`` (m).

    Frontier goals are spheres (the chosen one red, the others blue to green by score), each
    labelled with its index and score; the planned path is an orange line.
    """
    finite = [s for s in (scores or ()) if math.isfinite(s)]
    lo, hi = (min(finite), max(finite)) if finite else (0.0, 1.0)
    spheres: list[SpherePrimitive] = []
    texts: list[TextPrimitive] = []
    for i, f in enumerate(frontiers):
        s = scores[i] if scores is not None and math.isfinite(scores[i]) else None
        w = 0.0 if s is None or hi <= lo else (s - lo) / (hi - lo)
        size = 0.25 if i == chosen else 0.15
        spheres.append(SpherePrimitive(pose=_pose(*f.goal_xy, z, 0.0),
                                       size=Vector3(x=size, y=size, z=size),
                                       color=_score_color(i, chosen, w)))  # fmt: skip
        label = f"#{i} {s:.3g}" if s is not None else f"#{i}"
        texts.append(TextPrimitive(pose=_pose(f.goal_xy[0], f.goal_xy[1], z + 0.2, 0.0),
                                   billboard=True, font_size=12.0, scale_invariant=True,
                                   color=_WHITE, text=label))  # fmt: skip
    lines: list[LinePrimitive] = []
    if path_xy is not None and len(path_xy) > 1:
        points = [Point3(x=float(p[0]), y=float(p[1]), z=z) for p in path_xy]
        lines.append(LinePrimitive(type=LinePrimitiveLineType.LineStrip,
                                   pose=_pose(0.0, 0.0, 0.0, 0.0), thickness=0.04,
                                   points=points,
                                   color=Color(r=1.0, g=0.6, b=0.0, a=1.0)))  # fmt: skip
    entity = SceneEntity(timestamp=stamp(t_s), frame_id=FRAME, id="decision",
                         lifetime=Duration(0, 0), spheres=spheres, lines=lines,
                         texts=texts)  # fmt: skip
    return SceneUpdate(entities=[entity]).encode()


def log_message(t_s: float, level: int, text: str, name: str = "mission") -> bytes:
    """``foxglove.Log`` of a ``logging`` level and text."""
    return Log(timestamp=stamp(t_s), level=_LEVELS.get(level, LogLevel.Info), message=text,
               name=name).encode()  # fmt: skip


def parse_endpoint(text: str, default_port: int = 8765) -> tuple[str, int]:
    """``HOST:PORT`` (or ``HOST``, or ``:PORT``) of the live view.

    Raises:
        ConfigError: Not a host and a port in 0..65535.
    """
    host, sep, port_text = text.rpartition(":")
    if not sep:
        host, port_text = text, str(default_port)
    host = host or "127.0.0.1"
    try:
        port = int(port_text)
    except ValueError:
        raise ConfigError(f"--live wants HOST:PORT (e.g. 127.0.0.1:8765), got {text!r}") from None
    if not 0 <= port <= 65535:
        raise ConfigError(f"--live port must be 0..65535, got {port}")
    return host, port


class LiveServer:
    """The Foxglove WebSocket server (``foxglove.websocket.v1``) of a mission's live view.

    Serves the flight log's channels: each message the recorder writes is also published here,
    with the host's wall time (ns since the epoch) as its log time, so a viewer's clock and the
    message delay are real; the messages' own timestamps stay vehicle time, as in the log.

    Args:
        host: Address to listen on (``127.0.0.1``: this host only).
        port: TCP port; 0 picks a free one (``port`` says which).
        channels: Topic -> its schema, the log's channels.

    Raises:
        ConfigError: The server cannot listen there (port in use, bad address).
    """

    def __init__(self, host: str, port: int, channels: dict[str, ChannelSchema]) -> None:
        self._context = foxglove.Context()
        try:
            self._server = foxglove.start_server(name="flightstack", host=host, port=port,
                                                 context=self._context)  # fmt: skip
        except (RuntimeError, OSError, ValueError) as e:
            raise ConfigError(f"live view cannot listen on {host}:{port}: {e}") from e
        self.host = host
        self._channels = {
            topic: foxglove.Channel(
                topic,
                schema=foxglove.Schema(name=c.name, encoding=c.encoding, data=c.data),
                message_encoding=c.message_encoding,
                context=self._context,
            )
            for topic, c in channels.items()
        }

    @property
    def port(self) -> int:
        """The TCP port it listens on."""
        return int(self._server.port)

    @property
    def url(self) -> str:
        """``ws://HOST:PORT``, what Foxglove's "Open connection" wants."""
        return f"ws://{self.host}:{self.port}"

    def publish(self, topic: str, wall_ns: int, data: bytes) -> None:
        """Send one encoded message to every client subscribed to ``topic`` (cheap without)."""
        channel = self._channels.get(topic)
        if channel is not None and channel.has_sinks():
            channel.log(data, log_time=wall_ns)

    def close(self) -> None:
        """Stop the server (idempotent)."""
        self._server.stop()


def open_live(endpoint: str, channels: dict[str, ChannelSchema]) -> LiveServer:
    """The live view of ``--live HOST:PORT``; tells the operator where it listens (stderr).

    Raises:
        ConfigError: A malformed endpoint, or one it cannot listen on.
    """
    host, port = parse_endpoint(endpoint)
    server = LiveServer(host, port, channels)
    sys.stderr.write(f"live view: {server.url} (Foxglove: Open connection)\n")
    sys.stderr.flush()
    return server


def layout_json() -> str:
    """The Foxglove layout of the live view and the log (``docs/foxglove/flightstack.json``).

    A 3D view of the world frame (map grid, pose, trajectory, range beams, frontiers with
    their scores, the chosen goal and path), the battery and known fraction plotted, the
    mission state over time, the status message and the mission log.
    """
    import foxglove.layouts as fl

    topics: dict[str, Any] = {
        "/map": fl.BaseRendererGridTopicSettings(visible=True, color_mode="rgba-fields",
                                                 frame_locked=True),
        "/pose": fl.BaseRendererPoseTopicSettings(visible=True, type="arrow", color="#1f77b4"),
        "/vehicle_pose": fl.BaseRendererPoseTopicSettings(visible=False),
        "/trajectory": fl.BaseRendererPosesTopicSettings(visible=True, type="line",
                                                         line_width=0.04),
        "/scan": fl.BaseRendererLaserScanTopicSettings(visible=True, point_size=6.0,
                                                       decay_time=2.0),
        "/decision/scene": fl.BaseRendererSceneUpdateTopicSettings(visible=True),
    }  # fmt: skip
    three_d = fl.ThreeDeePanel(title="forest", config=fl.ThreeDeeConfig(
        follow_tf=FRAME, topics=topics))  # fmt: skip
    plot = fl.PlotPanel(title="battery and map", config=fl.PlotConfig(paths=[
        fl.PlotSeries(value="/status.battery_frac", label="battery (0..1)"),
        fl.PlotSeries(value="/status.known_fraction", label="map known (0..1)"),
    ], show_legend=True))  # fmt: skip
    states = fl.StateTransitionsPanel(title="mission state", config=fl.StateTransitionsConfig(
        paths=[fl.StateTransitionsSeries(value="/status.state", label="state")]))  # fmt: skip
    status = fl.RawMessagesPanel(title="status", config=fl.RawMessagesConfig(
        topic_path="/status", expansion="all"))  # fmt: skip
    log = fl.LogPanel(title="mission log", config=fl.LogConfig(topic_to_render="/log"))
    side = fl.SplitContainer(direction="column", items=[
        fl.SplitItem(content=plot), fl.SplitItem(content=states),
        fl.SplitItem(content=status), fl.SplitItem(content=log)])  # fmt: skip
    root = fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=2, content=three_d),
        fl.SplitItem(proportion=1, content=side)])  # fmt: skip
    return fl.Layout(content=root).to_json()
