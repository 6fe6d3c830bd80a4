"""The emulator's telemetry flood (``--telemetry-scale``) and its CRTP link pairing."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from flightstack.core.errors import ConfigError
from sim_hil.autopilot import Autopilot, AutopilotKind
from sim_hil.servers.crtp_log import CMD_CREATE, CMD_START, CrtpLog
from sim_hil.servers.crtp_server import LINK_OPENER, CrtpServer, header
from sim_hil.servers.crtp_toc import LogContext
from sim_hil.servers.mavlink_config import MavlinkServerConfig
from sim_hil.servers.mavlink_telemetry import StreamScheduler


def _sends(sched: StreamScheduler, name: str, seconds: float, start_s: float = 0.0) -> int:
    n, t = 0, start_s
    while t < start_s + seconds:
        n += name in sched.due(t)
        t += 0.002  # the emulator's poll period
    return n


def test_scheduler_scale_multiplies_default_and_requested_rates() -> None:
    normal = StreamScheduler({"ATTITUDE": 10.0})
    flood = StreamScheduler({"ATTITUDE": 10.0}, scale=10.0)
    assert _sends(normal, "ATTITUDE", 2.0) == pytest.approx(20, abs=1)
    assert _sends(flood, "ATTITUDE", 2.0) == pytest.approx(200, abs=2)
    flood.set_interval_us("ATTITUDE", 1e6 / 30.0)  # what the bridge asks for: 30 Hz
    assert _sends(flood, "ATTITUDE", 1.0, start_s=3.0) == pytest.approx(300, abs=3)


def _block_packets(log: CrtpLog, seconds: float) -> int:
    snap = Autopilot(AutopilotKind.CRAZYFLIE).snapshot()
    n, t = 0, 0.0
    while t < seconds:
        if log.any_due(t):
            n += len(log.due_data(dataclasses.replace(snap, time_s=t), LogContext(False, False)))
        t += 0.002  # the emulator's poll period
    return n


def test_log_block_scale_divides_the_period_below_the_firmware_floor() -> None:
    counts = []
    for scale in (1.0, 10.0):
        log = CrtpLog(telemetry_scale=scale)
        assert log.settings(bytes([CMD_CREATE, 1, 0x07, 0]))[2] == 0  # one float variable
        assert log.settings(bytes([CMD_START, 1, 2]))[2] == 0  # 20 ms
        counts.append(_block_packets(log, 1.0))
    assert counts[0] == pytest.approx(50, abs=1)
    assert counts[1] == pytest.approx(500, abs=5)  # 2 ms: every poll


@pytest.mark.parametrize("scale", [0.5, 0.0, 51.0, float("nan")])
def test_bad_scales_are_refused(scale: float) -> None:
    with pytest.raises(ConfigError, match="telemetry scale"):
        MavlinkServerConfig(telemetry_scale=scale)
    with pytest.raises(ConfigError, match="telemetry scale"):
        CrtpLog(telemetry_scale=scale)


def _server() -> tuple[Autopilot, CrtpServer]:
    ap = Autopilot(AutopilotKind.CRAZYFLIE)
    return ap, CrtpServer(ap, "127.0.0.1", 0, np.random.default_rng(0))


def test_a_foreign_sender_neither_commands_nor_takes_the_link() -> None:
    _ap, server = _server()
    try:
        me, stranger = ("127.0.0.1", 40001), ("127.0.0.1", 40002)
        server.feed(LINK_OPENER, me, 0.0)
        assert server._client == me
        stop = bytes([header(7, 0), 0])  # generic commander: stop setpoint
        server.feed(stop, stranger, 0.5)
        assert server.stats["foreign_sender"] == 1
        assert server.received["P7C0:0"] == 0  # dropped before any handler saw it
        assert server._client == me
        server.feed(stop, me, 1.0)
        assert server.received["P7C0:0"] == 1
    finally:
        server.close()


def test_only_an_opener_takes_the_link_over() -> None:
    _ap, server = _server()
    try:
        a, b, c = ("127.0.0.1", 1), ("127.0.0.1", 2), ("127.0.0.1", 3)
        echo = bytes([header(15, 0)]) + b"ping"
        server.feed(echo, a, 0.0)  # no opener: not a link
        assert server._client is None
        server.feed(LINK_OPENER, a, 0.0)
        server.feed(echo, a, 0.05)
        server.feed(LINK_OPENER, b, 0.2)  # an opener while a is still talking: refused
        assert server._client == a
        server.feed(LINK_OPENER, b, 0.6)  # a reconnecting cflib opens with it, a silent
        assert server._client == b
        for t in (1.0, 10.0, 100.0):  # however long b is silent, c's traffic is not b's
            server.feed(echo, c, t)
        assert server._client == b
        # a's echo before its opener, b's early opener, c's three
        assert server.stats["foreign_sender"] == 5
        server.feed(LINK_OPENER + b"x", c, 101.0)  # only the exact opener
        assert server._client == b
    finally:
        server.close()
