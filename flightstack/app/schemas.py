"""JSON schemas and helpers of the flight log's own channels (``flightstack.*``).

The standard channels (pose, trajectory, scan, map, decision scene, log) are foxglove-sdk's
typed messages (``foxglove_io``); our own channels carry what a replay and the summary need,
as JSON. Logs written before the foxglove-sdk messages carried the standard channels as JSON
too; ``flightlog`` reads both.
"""

from __future__ import annotations

import base64
import json
import zlib
from typing import Any, Final

import numpy as np
import numpy.typing as npt

from flightstack.app import foxglove_io as fx
from flightstack.core.types import Frontier, GridSpec

JsonObject = dict[str, Any]


def _schema(title: str, properties: dict[str, Any]) -> bytes:
    return json.dumps({"title": title, "type": "object", "properties": properties}).encode()


SCHEMAS: Final[dict[str, bytes]] = {
    "flightstack.MissionState": _schema("flightstack.MissionState", {"t": {"type": "number"}}),
    "flightstack.Decision": _schema("flightstack.Decision", {"t": {"type": "number"}}),
    "flightstack.Setpoint": _schema("flightstack.Setpoint", {"t": {"type": "number"}}),
    "flightstack.Status": _schema(
        "flightstack.Status",
        {
            "t": {"type": "number"},
            "state": {"type": "string"},
            "known_fraction": {"type": "number"},
            "path_length_m": {"type": "number"},
            "battery_frac": {"type": ["number", "null"]},
            "battery_v": {"type": ["number", "null"]},
            "decisions": {"type": "integer"},
            "selector": {"type": "string"},
        },
    ),
    "flightstack.Summary": _schema("flightstack.Summary", {"coverage": {"type": "number"}}),
    "flightstack.Config": _schema("flightstack.Config", {"profile": {"type": "string"}}),
}


TOPICS = {
    "/pose": "foxglove.PoseInFrame",
    "/vehicle_pose": "foxglove.PoseInFrame",
    "/trajectory": "foxglove.PosesInFrame",
    "/scan": "foxglove.LaserScan",
    "/map": "foxglove.Grid",
    "/decision/scene": "foxglove.SceneUpdate",
    "/decision": "flightstack.Decision",
    "/state": "flightstack.MissionState",
    "/status": "flightstack.Status",
    "/setpoint": "flightstack.Setpoint",
    "/log": "foxglove.Log",
    "/summary": "flightstack.Summary",
    "/config": "flightstack.Config",
}
"""Topic -> schema name of every channel of the log (and of the live view)."""


def channel_schemas() -> dict[str, fx.ChannelSchema]:
    """Topic -> how it is encoded (foxglove-sdk protobuf, or our JSON schemas)."""
    out: dict[str, fx.ChannelSchema] = {}
    for topic, name in TOPICS.items():
        if name in fx.STANDARD:
            out[topic] = fx.STANDARD[name]
        else:
            out[topic] = fx.ChannelSchema(name, "jsonschema", SCHEMAS[name], "json")
    return out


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
