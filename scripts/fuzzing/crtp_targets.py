"""CRTP fuzz targets: the emulator's ``CrtpServer`` and the bridge's Crazyflie decoders.

The emulator gets packets mostly with a header on a port and channel it serves; the bridge's
log blocks are unpacked through cflib's ``LogConfig`` into ``CrazyflieVehicle._on_log``, and
its supervisor and console handlers get raw payloads.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from fuzzing.harness import Reader, Target, fuzz_bytes, reraise


def _crtp_emulator_setup(_tmp: Path) -> Any:
    from sim_hil.autopilot import Autopilot, AutopilotKind
    from sim_hil.servers.crtp_server import CrtpServer

    ap = Autopilot(AutopilotKind.CRAZYFLIE)
    ap.tick(0.1)
    server = CrtpServer(ap, "127.0.0.1", 0, np.random.default_rng(0))
    server._errors.report = reraise  # type: ignore[method-assign]
    return server


_CRTP_PORTS = [0, 2, 3, 4, 5, 6, 7, 8, 13, 15]


def _crtp_emulator_run(server: Any, data: bytes) -> None:
    r = Reader(data)
    if r.u8() < 200:  # a header on a used port and channel, a command byte, a payload
        head = (r.pick(_CRTP_PORTS) & 0x0F) << 4 | 0x0C | r.u8() & 0x03
        data = bytes([head, r.u8() % 13]) + r.rest()
    else:
        data = r.rest()
    server.feed(data, ("127.0.0.1", 40000), now_s=1.0)


def _crtp_bridge_setup(_tmp: Path) -> Any:
    from cflib.crazyflie.log import LogConfig

    from firmware_bridge.crazyflie import codec
    from firmware_bridge.crazyflie.vehicle import CrazyflieVehicle

    vehicle = CrazyflieVehicle("udp://127.0.0.1:9")  # never connected
    confs = []
    for i, block in enumerate(
        codec.pack_blocks([*codec.POSE_VARS, *codec.RANGE_VARS, *codec.STATUS_VARS])
    ):
        conf = LogConfig(name=f"fuzz{i}", period_in_ms=10)
        for name, fetch in block:
            conf.add_variable(name, fetch)
        conf.data_received_cb.add_callback(vehicle._on_log)
        confs.append((conf, codec.block_bytes(block)))
    return vehicle, confs


def _crtp_bridge_run(state: Any, raw: bytes) -> None:
    from cflib.crtp.crtpstack import CRTPPacket

    vehicle, confs = state
    r = Reader(raw)
    kind, selector, data = r.u8() % 3, r.uint(4), r.rest()[:30]
    if kind == 0:
        conf, size = confs[selector % len(confs)]
        payload = (data * (size // max(1, len(data)) + 1))[:size] if data else bytes(size)
        conf.unpack_log_data(payload, selector & 0xFFFFFFFF)  # cflib -> our _on_log
    elif kind == 1:
        vehicle._on_supervisor(CRTPPacket(0x90, data))
    else:
        vehicle._on_console(data.decode("latin-1"))


TARGETS: tuple[Target, ...] = (
    Target(
        "crtp-emulator",
        "sim_hil.servers.crtp_server.CrtpServer.feed",
        _crtp_emulator_setup,
        fuzz_bytes(40),
        _crtp_emulator_run,
        teardown=lambda s: s.close(),
    ),
    Target(
        "crtp-bridge",
        "firmware_bridge.crazyflie.vehicle log blocks (cflib LogConfig), supervisor, console",
        _crtp_bridge_setup,
        fuzz_bytes(40),
        _crtp_bridge_run,
    ),
)
"""This family's targets, in ``--decoder all`` order: crtp-emulator, crtp-bridge."""
