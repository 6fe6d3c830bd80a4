"""An exception inside one message's handling never ends the loop (CRTP and CAN servers).

Each server catches it at the per-message boundary, counts it (``handler_error`` for inbound
messages, ``telemetry_error`` for outgoing ones), logs it and goes on serving. The MAVLink
server's cases are in ``test_sim_mavlink_requests``.
"""

from __future__ import annotations

import logging
import socket
import uuid
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from sim_hil.autopilot import Autopilot, AutopilotKind
from sim_hil.sensors import MultiRangerReading
from sim_hil.servers import crtp_log
from sim_hil.servers.can_node import MAX_SPIN_ERRORS_PER_POLL, CanRangeNode
from sim_hil.servers.crtp_server import LINK_OPENER, CrtpServer

pytestmark = pytest.mark.sil


def _broken(*_args: Any, **_kw: Any) -> Any:
    raise RuntimeError("a bug in the handler")


@pytest.fixture
def crtp() -> Iterator[tuple[Autopilot, CrtpServer, socket.socket]]:
    ap = Autopilot(AutopilotKind.CRAZYFLIE)
    server = CrtpServer(ap, "127.0.0.1", 0, np.random.default_rng(1))
    host, port = server.endpoint.removeprefix("udp://").rsplit(":", 1)
    client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    client.connect((host, int(port)))
    client.settimeout(1.0)
    client.send(LINK_OPENER)  # a link begins as cflib begins it
    server.poll(0.0)
    client.recv(64)  # the source reply
    yield ap, server, client
    client.close()
    server.close()


def _echo_works(server: CrtpServer, client: socket.socket, t: float) -> bool:
    client.send(bytes([0xFC]) + b"ping")  # link control echo (port 15, channel 0)
    server.poll(t)
    return client.recv(64) == bytes([0xFC]) + b"ping"


def test_crtp_handler_exception_is_counted_logged_and_serving_goes_on(
    crtp: Any, monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    ap, server, client = crtp
    monkeypatch.setattr(ap, "arm", _broken)
    with caplog.at_level(logging.ERROR, logger="sim_hil.servers.crtp_server"):
        for t in (0.01, 0.02):
            client.send(bytes([0xDC, 1, 1]))  # platform channel 0: legacy arming request
            server.poll(t)
    assert server.stats["handler_error"] == 2
    assert "RuntimeError" in caplog.text
    assert "P13C0:1" in caplog.text
    assert _echo_works(server, client, 0.03)


def test_crtp_log_data_exception_is_counted_and_serving_goes_on(
    crtp: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    _ap, server, client = crtp
    monkeypatch.setattr(crtp_log.CrtpLog, "any_due", lambda self, now_s: True)
    monkeypatch.setattr(crtp_log.CrtpLog, "due_data", _broken)
    for i in range(5):
        server.poll(0.01 * i)
    assert server.stats["telemetry_error"] == 5
    assert _echo_works(server, client, 0.1)


@pytest.fixture
def can_node() -> Iterator[tuple[Autopilot, CanRangeNode]]:
    ap = Autopilot(AutopilotKind.CRAZYFLIE)
    node = CanRangeNode(ap, f"virtual:err-{uuid.uuid4().hex[:8]}", np.random.default_rng(2))
    yield ap, node
    node.close()


def test_can_spin_errors_are_bounded_per_poll(
    can_node: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    _ap, node = can_node
    monkeypatch.setattr(node._node, "spin", _broken)  # a handler that always fails
    node.poll(0.0)  # returns: the failing spin is retried a bounded number of times
    assert node.stats["handler_error"] == MAX_SPIN_ERRORS_PER_POLL
    assert node.stats["tx_transfers"] >= 1  # NodeStatus still went out


def test_can_measurement_exception_is_counted_and_node_status_goes_on(
    can_node: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    ap, node = can_node
    monkeypatch.setattr(node, "measurements", _broken)
    for i in range(3):
        t = 1.1 * i
        ap.tick(t)
        ap.set_ranges(MultiRangerReading(1.0, 1.0, 1.0, 1.0, 1.0), t)
        node.poll(t)
    assert node.stats["telemetry_error"] == 3
    assert node.stats["tx_transfers"] == 3  # one NodeStatus a second
