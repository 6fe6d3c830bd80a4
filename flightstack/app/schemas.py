"""JSON schemas and message builders of the flight log's channels.

Foxglove recognises a channel by its schema *name* (``foxglove.PoseInFrame``,
``foxglove.LaserScan``, ``foxglove.Grid``, ``foxglove.SceneUpdate``, ``foxglove.Log``), so those
channels use Foxglove's names and field layout (https://docs.foxglove.dev/docs/sdk/schemas)
with JSON message encoding; bytes fields are base64 strings, as Foxglove's JSON encoding wants.
Our own channels (``flightstack.*``) carry what a replay needs.
"""

from __future__ import annotations

import base64
import json
import math
import zlib
from typing import Any, Final

import numpy as np
import numpy.typing as npt

from flightstack.core.frames import quat_from_euler
from flightstack.core.types import Frontier, GridSpec, Pose, RangeScan

JsonObject = dict[str, Any]

# PackedElementField.type (foxglove NumericType): UINT8 = 1.
_UINT8: Final = 1
# SceneUpdate LinePrimitive.type: LINE_STRIP = 0.
_LINE_STRIP: Final = 0
# foxglove.Log levels.
LOG_LEVELS: Final = {10: 1, 20: 2, 30: 3, 40: 4, 50: 5}

_TIME = {
    "type": "object",
    "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}},
}


def _schema(title: str, properties: dict[str, Any]) -> bytes:
    return json.dumps({"title": title, "type": "object", "properties": properties}).encode()


SCHEMAS: Final[dict[str, bytes]] = {
    "foxglove.PoseInFrame": _schema(
        "foxglove.PoseInFrame",
        {"timestamp": _TIME, "frame_id": {"type": "string"}, "pose": {"type": "object"}},
    ),
    "foxglove.LaserScan": _schema(
        "foxglove.LaserScan",
        {
            "timestamp": _TIME,
            "frame_id": {"type": "string"},
            "pose": {"type": "object"},
            "start_angle": {"type": "number"},
            "end_angle": {"type": "number"},
            "ranges": {"type": "array", "items": {"type": "number"}},
            "intensities": {"type": "array", "items": {"type": "number"}},
        },
    ),
    "foxglove.Grid": _schema(
        "foxglove.Grid",
        {
            "timestamp": _TIME,
            "frame_id": {"type": "string"},
            "pose": {"type": "object"},
            "column_count": {"type": "integer"},
            "cell_size": {"type": "object"},
            "row_stride": {"type": "integer"},
            "cell_stride": {"type": "integer"},
            "fields": {"type": "array"},
            "data": {"type": "string", "contentEncoding": "base64"},
        },
    ),
    "foxglove.SceneUpdate": _schema(
        "foxglove.SceneUpdate", {"deletions": {"type": "array"}, "entities": {"type": "array"}}
    ),
    "foxglove.Log": _schema(
        "foxglove.Log",
        {
            "timestamp": _TIME,
            "level": {"type": "integer"},
            "message": {"type": "string"},
            "name": {"type": "string"},
            "file": {"type": "string"},
            "line": {"type": "integer"},
        },
    ),
    "flightstack.MissionState": _schema("flightstack.MissionState", {"t": {"type": "number"}}),
    "flightstack.Decision": _schema("flightstack.Decision", {"t": {"type": "number"}}),
    "flightstack.Setpoint": _schema("flightstack.Setpoint", {"t": {"type": "number"}}),
    "flightstack.Summary": _schema("flightstack.Summary", {"coverage": {"type": "number"}}),
    "flightstack.Config": _schema("flightstack.Config", {"profile": {"type": "string"}}),
}


def stamp(t_s: float) -> JsonObject:
    """A foxglove time from seconds (vehicle clock)."""
    t = max(0.0, t_s)
    sec = math.floor(t)
    return {"sec": int(sec), "nsec": min(999_999_999, round((t - sec) * 1e9))}


def pose_json(x: float, y: float, z: float, yaw: float) -> JsonObject:
    """A foxglove Pose."""
    qx, qy, qz, qw = quat_from_euler(0.0, 0.0, yaw)
    return {
        "position": {"x": x, "y": y, "z": z},
        "orientation": {"x": qx, "y": qy, "z": qz, "w": qw},
    }


def pose_in_frame(t_s: float, pose: Pose) -> JsonObject:
    """``foxglove.PoseInFrame`` in the ``world`` frame."""
    return {"timestamp": stamp(t_s), "frame_id": "world",
            "pose": pose_json(pose.x, pose.y, pose.z, pose.yaw)}  # fmt: skip


def laser_scan(t_s: float, scan: RangeScan, pose: Pose) -> JsonObject | None:
    """``foxglove.LaserScan`` of evenly spaced beams (the 4-beam deck is), else None."""
    order = np.argsort(np.mod(scan.angles_rad + math.pi, 2 * math.pi))
    angles = np.mod(scan.angles_rad[order] + math.pi, 2 * math.pi) - math.pi
    if angles.size < 2 or not np.allclose(np.diff(angles), angles[1] - angles[0], atol=1e-3):
        return None
    ranges = np.where(scan.valid[order] & scan.hit[order], scan.ranges_m[order], np.inf)
    return {
        "timestamp": stamp(t_s),
        "frame_id": "world",
        "pose": pose_json(pose.x, pose.y, pose.z, pose.yaw),
        "start_angle": float(angles[0]),
        "end_angle": float(angles[-1]),
        "ranges": [float(r) if math.isfinite(r) else None for r in ranges],
        "intensities": [],
    }


_RGBA = np.array(
    [[160, 160, 160, 90], [255, 255, 255, 200], [20, 20, 20, 255]], dtype=np.uint8
)  # unknown, free, occupied


def grid(t_s: float, states: npt.NDArray[np.int8], spec: GridSpec) -> JsonObject:
    """``foxglove.Grid`` of the map, RGBA (grey unknown, white free, black occupied)."""
    rgba = _RGBA[np.clip(states.astype(np.int64) + 1, 0, 2)]
    return {
        "timestamp": stamp(t_s),
        "frame_id": "world",
        "pose": pose_json(spec.origin_x, spec.origin_y, 0.0, 0.0),
        "column_count": spec.cols,
        "cell_size": {"x": spec.resolution_m, "y": spec.resolution_m},
        "row_stride": spec.cols * 4,
        "cell_stride": 4,
        "fields": [
            {"name": n, "offset": i, "type": _UINT8}
            for i, n in enumerate(("red", "green", "blue", "alpha"))
        ],
        "data": base64.b64encode(rgba.tobytes()).decode("ascii"),
    }


def _color(r: float, g: float, b: float, a: float = 1.0) -> JsonObject:
    return {"r": r, "g": g, "b": b, "a": a}


def _entity(t_s: float, ident: str) -> JsonObject:
    keys = ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts", "models")
    entity: JsonObject = {"timestamp": stamp(t_s), "frame_id": "world", "id": ident,
                          "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": False,
                          "metadata": []}  # fmt: skip
    entity.update({k: [] for k in keys})
    return entity


def decision_scene(
    t_s: float,
    frontiers: list[Frontier],
    scores: tuple[float, ...] | None,
    chosen: int,
    path_xy: npt.NDArray[np.float64] | None,
    z: float,
) -> JsonObject:
    """``foxglove.SceneUpdate``: frontier goals (chosen one red, others by score) and the path."""
    entity = _entity(t_s, "decision")
    finite = [s for s in (scores or ()) if math.isfinite(s)]
    lo, hi = (min(finite), max(finite)) if finite else (0.0, 1.0)
    for i, f in enumerate(frontiers):
        s = scores[i] if scores is not None and math.isfinite(scores[i]) else lo
        w = 0.0 if hi <= lo else (s - lo) / (hi - lo)
        color = _color(1.0, 0.1, 0.1) if i == chosen else _color(0.1, 0.3 + 0.7 * w, 1.0 - w, 0.8)
        size = 0.25 if i == chosen else 0.15
        sphere = {"pose": pose_json(*f.goal_xy, z, 0.0), "color": color,
                  "size": {"x": size, "y": size, "z": size}}  # fmt: skip
        entity["spheres"].append(sphere)
    if path_xy is not None and len(path_xy) > 1:
        entity["lines"].append({
            "type": _LINE_STRIP, "pose": pose_json(0.0, 0.0, 0.0, 0.0), "thickness": 0.04,
            "scale_invariant": False, "points": [{"x": float(p[0]), "y": float(p[1]), "z": z}
                                                 for p in path_xy],
            "color": _color(1.0, 0.6, 0.0), "colors": [], "indices": [],
        })  # fmt: skip
    return {"deletions": [], "entities": [entity]}


def pack_states(states: npt.NDArray[np.int8]) -> str:
    """Map states as base64 of zlib-compressed int8 bytes (row-major)."""
    return base64.b64encode(
        zlib.compress(np.ascontiguousarray(states, np.int8).tobytes(), 6)
    ).decode()


def unpack_states(text: str, rows: int, cols: int) -> npt.NDArray[np.int8]:
    """Inverse of ``pack_states``."""
    raw = zlib.decompress(base64.b64decode(text))
    return np.frombuffer(raw, dtype=np.int8).reshape(rows, cols).copy()


def spec_json(spec: GridSpec) -> JsonObject:
    """A ``GridSpec`` as JSON."""
    return {"origin_x": spec.origin_x, "origin_y": spec.origin_y,
            "resolution_m": spec.resolution_m, "rows": spec.rows, "cols": spec.cols}  # fmt: skip


def frontier_json(f: Frontier) -> JsonObject:
    """A ``Frontier`` as JSON."""
    return {"goal_cell": list(f.goal_cell), "goal_xy": list(f.goal_xy),
            "centroid_xy": list(f.centroid_xy), "size_cells": f.size_cells,
            "cluster_id": f.cluster_id}  # fmt: skip


def frontier_from_json(d: JsonObject) -> Frontier:
    """Inverse of ``frontier_json``."""
    return Frontier(
        (int(d["goal_cell"][0]), int(d["goal_cell"][1])),
        (float(d["goal_xy"][0]), float(d["goal_xy"][1])),
        (float(d["centroid_xy"][0]), float(d["centroid_xy"][1])),
        int(d["size_cells"]),
        int(d.get("cluster_id", 0)),
    )
