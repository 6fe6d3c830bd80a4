"""DroneCAN range source on a virtual bus; mocap sources and the relay."""

from __future__ import annotations

import math
import socket
import sys
import time
import types
from typing import Any, ClassVar

import dronecan
import pytest

from firmware_bridge.can import codec as can_codec
from firmware_bridge.can.range_source import CanRangeSource, _BusDriver, open_bus
from firmware_bridge.mocap.motioncapture_source import MotionCaptureSource
from firmware_bridge.mocap.relay import MocapRelay
from firmware_bridge.mocap.sim_source import (
    CallbackMocapSource,
    SimMocapSource,
    decode_datagram,
    encode_datagram,
)
from flightstack.core.errors import LinkTimeout
from flightstack.core.types import Pose
from flightstack.transport import ConnectFailed, UnsupportedLink


def test_coarse_orientation_to_flu_angles() -> None:
    assert can_codec.beam_angle_rad([0, 0, 0]) == 0.0
    assert can_codec.beam_angle_rad([0, 0, 6]) == pytest.approx(-math.pi / 2)  # FRD right
    assert can_codec.beam_angle_rad([0, 0, -6]) == pytest.approx(math.pi / 2)
    assert can_codec.beam_angle_rad([0, 6, 0]) is None  # up
    assert math.isinf(can_codec.reading_m(can_codec.READING_TOO_FAR, 4.0))
    assert math.isnan(can_codec.reading_m(can_codec.READING_TOO_CLOSE, 0.02))
    beam = can_codec.decode(7, [0, 0, 0], False, 1, 1.5, 0.0, {7: 1.0})
    assert beam.angle_rad == 1.0
    assert beam.reading_m == 1.5


def _measurement(sensor_id: int, yaw_units: int, reading_type: int, range_m: float) -> Any:
    msg = dronecan.uavcan.equipment.range_sensor.Measurement()
    msg.sensor_id = sensor_id
    msg.beam_orientation_in_body_frame.orientation_defined = True
    msg.beam_orientation_in_body_frame.fixed_axis_roll_pitch_yaw = [0, 0, yaw_units]
    msg.sensor_type = msg.SENSOR_TYPE_LIDAR
    msg.reading_type = reading_type
    msg.range = range_m
    return msg


def test_can_range_source_builds_a_scan_from_measurements() -> None:
    channel = f"virtual:fbtest{time.monotonic_ns()}"
    source = CanRangeSource(channel, start=False, stamp_clock=lambda: 42.0)
    node = dronecan.node.Node(_BusDriver(open_bus(channel)), node_id=42)
    try:
        for msg in (
            _measurement(0, 0, 1, 1.25),
            _measurement(1, -6, 1, 2.5),
            _measurement(2, 12, 3, 4.0),
            _measurement(3, 6, 1, 0.75),
        ):
            node.broadcast(msg)
        deadline = time.monotonic() + 2.0
        while source.received < 4 and time.monotonic() < deadline:
            source.spin_once(0.01)
        scan = source.latest()
    finally:
        node.close()
        source.close()
    assert scan is not None
    assert scan.angles_rad.tolist() == pytest.approx([-math.pi, -math.pi / 2, 0.0, math.pi / 2])
    assert scan.ranges_m.tolist() == pytest.approx([4.0, 0.75, 1.25, 2.5], abs=2e-3)
    assert scan.hit.tolist() == [False, True, True, True]
    assert scan.timestamp_s == 42.0


def test_bad_can_targets() -> None:
    with pytest.raises(UnsupportedLink):
        open_bus("kvaser:0")
    with pytest.raises(ConnectFailed):
        open_bus("serial:/dev/does-not-exist")


class _Target:
    def __init__(self, fail: bool = False) -> None:
        self.poses: list[Pose] = []
        self.fail = fail

    def send_external_pose(self, pose: Pose) -> None:
        if self.fail:
            raise LinkTimeout("down")
        self.poses.append(pose)


def test_relay_forwards_only_new_poses_and_counts_errors() -> None:
    current: list[Pose | None] = [None]
    target = _Target()
    relay = MocapRelay(CallbackMocapSource(lambda: current[0]), target, rate_hz=100.0)
    assert not relay.step()
    current[0] = Pose(1.0, 2.0, 1.0, timestamp_s=1.0)
    assert relay.step()
    assert not relay.step()  # the same pose again: not resent
    current[0] = Pose(1.1, 2.0, 1.0, timestamp_s=1.01)
    assert relay.step()
    assert [p.x for p in target.poses] == [1.0, 1.1]
    failing = MocapRelay(CallbackMocapSource(lambda: current[0]), _Target(fail=True))
    assert not failing.step()
    assert failing.errors == 1


def test_relay_thread_runs_at_its_rate() -> None:
    t0 = time.monotonic()
    target = _Target()
    relay = MocapRelay(CallbackMocapSource(lambda: Pose(0, 0, 0, timestamp_s=time.monotonic())),
                       target, rate_hz=100.0)  # fmt: skip
    relay.start()
    time.sleep(0.3)
    relay.close()
    rate = relay.forwarded / (time.monotonic() - t0)
    assert 50.0 <= rate <= 110.0


def test_sim_mocap_udp_stream() -> None:
    source = SimMocapSource("udp://127.0.0.1:0")
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        pose = Pose(1.0, -1.0, 0.5, yaw=0.3, timestamp_s=7.0)
        sender.sendto(encode_datagram(5, pose), source.address)
        sender.sendto(encode_datagram(4, Pose(9.0, 9.0, 9.0)), source.address)  # stale seq
        deadline = time.monotonic() + 2.0
        while source.dropped < 1 and time.monotonic() < deadline:
            time.sleep(0.01)
        got = source.latest()
    finally:
        sender.close()
        source.close()
    assert got is not None
    assert (got.x, got.y, got.z, got.yaw) == pytest.approx((1.0, -1.0, 0.5, 0.3))
    assert decode_datagram(b"junk", 0.0) is None


def test_motioncapture_source_with_a_stand_in_module(monkeypatch: pytest.MonkeyPatch) -> None:
    quat = types.SimpleNamespace(x=0.0, y=0.0, z=math.sin(0.25), w=math.cos(0.25))
    body = types.SimpleNamespace(position=[1.0, 2.0, 0.5], rotation=quat)

    class _Mc:
        rigidBodies: ClassVar[dict[str, Any]] = {"cf1": body}  # noqa: N815 - the binding's name

        def waitForNextFrame(self) -> None:
            return None

    calls: list[tuple[str, dict[str, str]]] = []

    def connect(system: str, cfg: dict[str, str]) -> _Mc:
        calls.append((system, cfg))
        return _Mc()

    monkeypatch.setitem(sys.modules, "motioncapture", types.SimpleNamespace(connect=connect))
    source = MotionCaptureSource("optitrack:10.0.0.5/cf1", start=False)
    source.poll_frame()
    pose = source.latest()
    assert calls == [("optitrack", {"hostname": "10.0.0.5"})]
    assert pose is not None
    assert (pose.x, pose.y, pose.z) == (1.0, 2.0, 0.5)
    assert pose.yaw == pytest.approx(0.5)
    with pytest.raises(UnsupportedLink):
        MotionCaptureSource("optitrack:10.0.0.5")
