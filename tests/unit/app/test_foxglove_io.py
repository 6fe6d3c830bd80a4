"""The foxglove-sdk adapter: typed messages decode to what was logged, the shipped layout."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

from flightstack.app import foxglove_io as fx
from flightstack.app.schemas import TOPICS
from flightstack.core.errors import ConfigError
from flightstack.core.types import Frontier, GridSpec, Pose, RangeScan

ROOT = Path(__file__).resolve().parents[3]


def _decode(schema_name: str, data: bytes) -> object:
    c = fx.STANDARD[schema_name]
    files = descriptor_pb2.FileDescriptorSet.FromString(c.data)
    pool = descriptor_pool.DescriptorPool()
    for f in files.file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(c.name)).FromString(data)


def test_pose_and_grid_decode_with_the_advertised_schema() -> None:
    pose = _decode(
        "foxglove.PoseInFrame", fx.pose_in_frame(12.25, Pose(1.0, -2.0, 0.8, math.pi / 2))
    )
    assert pose.timestamp.seconds == 12
    assert pose.timestamp.nanos == 250_000_000
    assert (pose.pose.position.x, pose.pose.position.y) == (1.0, -2.0)
    assert pose.pose.orientation.z == pytest.approx(math.sqrt(0.5))
    spec = GridSpec(-2.0, -1.0, 0.1, 3, 4)
    states = np.array([[-1, 0, 1, 0], [0, 0, 0, 0], [1, 1, -1, -1]], np.int8)
    grid = _decode("foxglove.Grid", fx.grid(3.0, states, spec))
    assert (grid.column_count, grid.row_stride, grid.cell_stride) == (4, 16, 4)
    rgba = np.frombuffer(grid.data, np.uint8).reshape(3, 4, 4)
    assert rgba[0, 2, 0] == 20  # occupied: black
    assert rgba[0, 1, 0] == 255  # free: white
    assert (grid.pose.position.x, grid.pose.position.y) == (-2.0, -1.0)


def test_scan_marks_misses_infinite_and_uneven_beams_are_not_logged() -> None:
    angles = np.array([0.0, math.pi / 2, math.pi, -math.pi / 2])
    scan = RangeScan(angles, np.array([1.0, 4.0, 2.0, 3.0]), np.array([True, False, True, True]),
                     max_range_m=4.0, valid=np.array([True, True, True, False]))  # fmt: skip
    msg = _decode("foxglove.LaserScan", fx.laser_scan(1.0, scan, Pose(0, 0, 1, 0)) or b"")
    assert msg.start_angle == pytest.approx(-math.pi)
    assert list(msg.ranges) == [2.0, math.inf, 1.0, math.inf]
    uneven = RangeScan(np.array([0.0, 0.3, 2.0]), np.ones(3), np.ones(3, bool), max_range_m=4.0)
    assert fx.laser_scan(1.0, uneven, Pose(0, 0, 1, 0)) is None


def test_scene_labels_every_frontier_with_its_score_and_draws_the_path() -> None:
    fr = [Frontier((0, 0), (1.0, 1.0), (1.0, 1.0), 5), Frontier((0, 0), (2.0, 0.0), (2.0, 0.0), 3)]
    path = np.array([[0.0, 0.0], [1.0, 0.5], [2.0, 0.0]])
    scene = _decode(
        "foxglove.SceneUpdate", fx.decision_scene(4.0, fr, (0.25, -math.inf), 1, path, 1.0)
    )
    e = scene.entities[0]
    assert [t.text for t in e.texts] == ["#0 0.25", "#1"]
    assert e.spheres[1].color.r == 1.0  # the chosen one is red
    assert [(p.x, p.y) for p in e.lines[0].points] == [(0.0, 0.0), (1.0, 0.5), (2.0, 0.0)]


@pytest.mark.parametrize("text", ["127.0.0.1:x", "host:70000", "::-1"])
def test_a_bad_live_endpoint_is_a_config_error(text: str) -> None:
    with pytest.raises(ConfigError):
        fx.parse_endpoint(text)


def test_live_endpoint_defaults() -> None:
    assert fx.parse_endpoint("127.0.0.1:0") == ("127.0.0.1", 0)
    assert fx.parse_endpoint(":9000") == ("127.0.0.1", 9000)
    assert fx.parse_endpoint("localhost") == ("localhost", 8765)


def test_a_port_in_use_is_a_config_error() -> None:
    first = fx.LiveServer("127.0.0.1", 0, {})
    try:
        with pytest.raises(ConfigError, match="cannot listen"):
            fx.LiveServer("127.0.0.1", first.port, {})
    finally:
        first.close()


def test_the_shipped_layout_is_the_generated_one_and_shows_only_logged_topics() -> None:
    shipped = json.loads((ROOT / "docs" / "foxglove" / "flightstack.json").read_text())
    assert shipped == json.loads(fx.layout_json())
    text = json.dumps(shipped)
    named = {
        t
        for t in json.loads(fx.layout_json())["content"]["items"][0]["content"]["config"]["topics"]
    }
    assert named <= set(TOPICS)
    for path in ("/status.battery_frac", "/status.state", "/log"):
        assert path in text
