"""DroneCAN fuzz targets: the emulator's ``CanRangeNode`` and the bridge's ``CanRangeSource``.

Inputs are dronecan-framed transfers (range measurements, GetNodeInfo requests, NodeStatus),
sometimes edited or with a frame dropped, or raw extended frames, sent on a python-can
virtual bus private to the target.
"""

from __future__ import annotations

import struct
import uuid
from pathlib import Path
from typing import Any

import numpy as np

from fuzzing.harness import Reader, Target, fuzz_bytes, mutate, reraise


def _can_transfer_frames(kind: int, node_id: int, src: int, tid: int, values: Any) -> list[Any]:
    import dronecan
    from dronecan import transport

    if kind == 0:
        msg = dronecan.uavcan.equipment.range_sensor.Measurement()
        msg.sensor_id, msg.reading_type, msg.range = values[0] % 256, values[1] % 8, values[2]
        msg.beam_orientation_in_body_frame.orientation_defined = values[0] % 2
        msg.beam_orientation_in_body_frame.fixed_axis_roll_pitch_yaw = [
            v % 32 - 16 for v in values[3]
        ]
        service = False
    elif kind == 1:
        msg = dronecan.uavcan.protocol.GetNodeInfo.Request()
        service = True
    else:
        msg = dronecan.uavcan.protocol.NodeStatus()
        msg.uptime_sec, msg.health = values[1], values[0] % 4
        service = False
    xfer = transport.Transfer(
        payload=msg,
        source_node_id=src,
        dest_node_id=node_id if service else None,
        transfer_id=tid,
        transfer_priority=values[0] % 32,
        service_not_message=service,
        request_not_response=True,
    )
    return [(f.message_id, bytes(f.bytes)) for f in xfer.to_frames()]


def can_frames(r: Reader, node_id: int) -> list[tuple[int, bytes]]:
    """A few CAN frames: a dronecan-framed transfer (maybe edited) or raw extended frames."""
    if r.u8() < 60:
        return [(r.uint(4) & ((1 << 29) - 1), r.chunk(8)) for _ in range(r.u8() % 5)]
    rpy = [r.u8() for _ in range(3)]
    values = (r.u8(), r.uint(4), struct.unpack("<e", r.take(2))[0], rpy)
    try:
        frames = _can_transfer_frames(r.u8() % 3, node_id, 1 + r.u8() % 127, r.u8() % 32, values)
    except (ValueError, OverflowError, struct.error):
        return []
    if r.u8() & 1:
        drop = r.u8() % 6 - 1
        frames = [(i, mutate(d, r.edits(2))[:8]) for k, (i, d) in enumerate(frames) if k != drop]
    return frames


def _virtual_bus(channel: str) -> Any:
    import can

    return can.Bus(interface="virtual", channel=channel, receive_own_messages=False)


def _send_frames(bus: Any, frames: list[tuple[int, bytes]]) -> None:
    import can

    for ident, data in frames:
        bus.send(can.Message(arbitration_id=ident, data=data, is_extended_id=True))


def _can_emulator_setup(_tmp: Path) -> Any:
    from sim_hil.autopilot import Autopilot, AutopilotKind
    from sim_hil.servers.can_node import CanRangeNode

    channel = f"fuzz-{uuid.uuid4().hex[:8]}"
    ap = Autopilot(AutopilotKind.CRAZYFLIE)
    ap.tick(0.1)
    node = CanRangeNode(ap, f"virtual:{channel}", np.random.default_rng(0))
    node._errors.report = reraise  # type: ignore[method-assign]
    return node, _virtual_bus(channel), [0.2]


def _can_emulator_run(state: Any, data: bytes) -> None:
    node, bus, clock = state
    frames = can_frames(Reader(data), 42)
    _send_frames(bus, frames)
    clock[0] += 0.01
    node.poll(clock[0])
    while bus.recv(timeout=0) is not None:  # what the node sent back: drain it
        pass


def _can_bridge_setup(_tmp: Path) -> Any:
    from firmware_bridge.can.range_source import CanRangeSource

    channel = f"fuzz-{uuid.uuid4().hex[:8]}"
    source = CanRangeSource(f"virtual:{channel}", start=False)
    return source, _virtual_bus(channel)


def _can_bridge_run(state: Any, data: bytes) -> None:
    source, bus = state
    frames = can_frames(Reader(data), 42)
    _send_frames(bus, frames)
    for _ in range(len(frames) + 1):
        source.spin_once(0.0)
    source.latest()


def close_pair(state: Any) -> None:
    """Teardown of a CAN target: close the decoder, shut its virtual bus down."""
    state[0].close()
    state[1].shutdown()


TARGETS: tuple[Target, ...] = (
    Target(
        "can-emulator",
        "sim_hil.servers.can_node.CanRangeNode.poll on a virtual bus",
        _can_emulator_setup,
        fuzz_bytes(64),
        _can_emulator_run,
        teardown=close_pair,
    ),
    Target(
        "can-bridge",
        "firmware_bridge.can.range_source.CanRangeSource.spin_once on a virtual bus",
        _can_bridge_setup,
        fuzz_bytes(64),
        _can_bridge_run,
        teardown=close_pair,
    ),
)
"""This family's targets, in ``--decoder all`` order: can-emulator, can-bridge."""
