"""REQUEST_MESSAGE, handler robustness and STATUSTEXT fan-out of the emulator's MAVLink endpoint.

A pymavlink GCS talks to ``MavlinkServer`` on loopback; the test advances the vehicle clock
(lockstep, no physics) and polls every server itself.
"""

from __future__ import annotations

import logging
import math
import os
import time
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil

from sim_hil.autopilot import Autopilot, AutopilotKind
from sim_hil.servers import mavlink_telemetry as tm
from sim_hil.servers.mavlink_commands import (
    MAVLINK_VERSION,
    MSG_ID_PROTOCOL_VERSION,
    CommandIn,
    MavlinkCommands,
)
from sim_hil.servers.mavlink_config import MavlinkServerConfig
from sim_hil.servers.mavlink_server import MavlinkServer

mavutil.set_dialect("ardupilotmega")
M = mavutil.mavlink
pytestmark = pytest.mark.sil
REFUSAL = "PreArm: mocap/position not available"


class Lockstep:
    """Advances the vehicle clock and polls every server (optionally feeding mocap)."""

    def __init__(self, ap: Autopilot, servers: list[MavlinkServer], mocap: bool = True) -> None:
        self.ap, self.servers, self.t, self.mocap = ap, servers, 0.0, mocap

    def step(self, n: int = 1, dt: float = 0.01) -> None:
        for _ in range(n):
            self.t += dt
            self.ap.tick(self.t)
            if self.mocap:
                self.ap.external_pose(0.0, 0.0, 0.0, 0.0)
            for server in self.servers:
                server.poll(self.t)


class Gcs:
    """A pymavlink ground station (sysid 255) on one server's udpin port."""

    def __init__(self, server: MavlinkServer, loop: Lockstep) -> None:
        port = int(server.endpoint.rsplit(":", 1)[1])
        self.conn = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{port}", source_system=255, source_component=190
        )
        self.loop = loop
        self.history: list[Any] = []
        self._waited = 0
        self.conn.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def pump(self) -> list[Any]:
        new = []
        while (msg := self.conn.recv_msg()) is not None:
            new.append(msg)
        self.history.extend(new)
        return new

    def wait(self, mtype: str, cond: Callable[[Any], bool] = lambda m: True) -> Any:
        """The next message of ``mtype`` after the last one waited for."""
        for _ in range(300):
            for i in range(self._waited, len(self.history)):
                msg = self.history[i]
                if msg.get_type() == mtype and cond(msg):
                    self._waited = i + 1
                    return msg
            self.loop.step()
            time.sleep(0.0005)
            self.pump()
        raise AssertionError(f"no {mtype}; got {sorted({m.get_type() for m in self.history})}")

    def command(self, cmd: int, *params: float) -> Any:
        p = [*params, 0, 0, 0, 0, 0, 0, 0][:7]
        self.conn.mav.command_long_send(1, 1, cmd, 0, *p)
        return self.wait("COMMAND_ACK", lambda m: m.command == cmd)

    def texts(self) -> list[str]:
        return [m.text for m in self.history if m.get_type() == "STATUSTEXT"]


@pytest.fixture
def link() -> Iterator[tuple[Autopilot, MavlinkServer, Gcs]]:
    ap = Autopilot(AutopilotKind.ARDUCOPTER)
    server = MavlinkServer(ap, "udpin:127.0.0.1:0", np.random.default_rng(2))
    gcs = Gcs(server, Lockstep(ap, [server]))
    gcs.wait("HEARTBEAT")
    yield ap, server, gcs
    gcs.conn.close()
    server.close()


def _dialect_has_protocol_version() -> bool:
    return hasattr(M.MAVLink, "protocol_version_encode")


def test_request_message_answers_autopilot_version_and_home_position(link: Any) -> None:
    _ap, server, gcs = link
    ack = gcs.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    version = gcs.wait("AUTOPILOT_VERSION")
    assert version.capabilities & M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert version.flight_sw_version >> 24 == 4  # ArduCopter 4.x
    ack = gcs.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    home = gcs.wait("HOME_POSITION")
    assert home.latitude == round(47.397742e7)  # the default geodetic origin, home at (0,0,0)
    assert (ack.target_system, ack.target_component) == (255, 190)
    assert server.stats.get("handler_error", 0) == 0


def test_protocol_version_request_is_answered_or_unsupported_never_a_crash(link: Any) -> None:
    _ap, server, gcs = link
    for cmd, params in (
        (M.MAV_CMD_REQUEST_MESSAGE, (MSG_ID_PROTOCOL_VERSION,)),
        (M.MAV_CMD_REQUEST_PROTOCOL_VERSION, (1.0,)),
    ):
        ack = gcs.command(cmd, *params)
        if _dialect_has_protocol_version():
            assert ack.result == M.MAV_RESULT_ACCEPTED
            assert gcs.wait("PROTOCOL_VERSION").version == MAVLINK_VERSION
        else:  # pymavlink's ardupilotmega has no PROTOCOL_VERSION message
            assert ack.result == M.MAV_RESULT_UNSUPPORTED
    assert server.stats.get("handler_error", 0) == 0
    gcs.wait("HEARTBEAT")  # still serving


def test_unknown_or_invalid_message_ids_are_denied(link: Any) -> None:
    _ap, server, gcs = link
    for msg_id in (12345.0, -1.0, 1e12, math.nan, M.MAVLINK_MSG_ID_PARAM_SET):
        ack = gcs.command(M.MAV_CMD_REQUEST_MESSAGE, msg_id)
        assert ack.result == M.MAV_RESULT_DENIED, msg_id
    assert server.stats.get("handler_error", 0) == 0
    ack = gcs.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_ATTITUDE)
    assert ack.result == M.MAV_RESULT_ACCEPTED


class _Encoder:
    """A MAVLink encoder whose dialect has PROTOCOL_VERSION: records what it was asked."""

    def __init__(self) -> None:
        self.calls: list[tuple[Any, ...]] = []

    def protocol_version_encode(self, *args: Any) -> tuple[str, tuple[Any, ...]]:
        self.calls.append(args)
        return ("PROTOCOL_VERSION", args)


def test_protocol_version_is_mavlink_2_where_the_dialect_defines_it() -> None:
    ap = Autopilot(AutopilotKind.PX4)
    ctx = tm.TelemetryContext(MavlinkServerConfig(), ap.kind, MavlinkServerConfig().origin)
    mav = _Encoder()
    commands = MavlinkCommands(ap, ctx, tm.StreamScheduler({}), mav)
    request = CommandIn(M.MAV_CMD_REQUEST_MESSAGE, (300.0, 0, 0, 0, 0, 0, 0))
    outcome = commands.handle(request, ap.snapshot())
    assert outcome.result == M.MAV_RESULT_ACCEPTED
    (version, min_version, max_version, _spec, _lib) = mav.calls[0]
    assert (version, min_version, max_version) == (200, 100, 200)
    assert outcome.follow_up == [("PROTOCOL_VERSION", mav.calls[0])]


def test_an_exception_in_a_handler_is_counted_acked_and_logged(
    link: Any, monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    ap, server, gcs = link

    def broken(*_args: Any, **_kw: Any) -> Any:
        raise RuntimeError("bug in the autopilot")

    monkeypatch.setattr(ap, "arm", broken)
    monkeypatch.setattr(ap, "set_velocity_target", broken)
    with caplog.at_level(logging.ERROR, logger="sim_hil.servers.mavlink_server"):
        ack = gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        velocity_only = 0b0000_1111_1100_0111
        gcs.conn.mav.set_position_target_local_ned_send(
            0, 1, 1, M.MAV_FRAME_LOCAL_NED, velocity_only, 0, 0, 0, 1.0, 0, 0, 0, 0, 0, 0, 0
        )
        gcs.wait("HEARTBEAT")
    assert ack.result == M.MAV_RESULT_FAILED  # the sender is not left waiting
    assert server.stats["handler_error"] == 2
    assert "COMMAND_LONG:400" in caplog.text
    assert "RuntimeError" in caplog.text
    ack = gcs.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert ack.result == M.MAV_RESULT_ACCEPTED  # the endpoint still serves


def test_an_exception_building_telemetry_is_counted_and_other_streams_go_on(
    link: Any, monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    _ap, server, gcs = link

    def broken(*_args: Any) -> list[Any]:
        raise OverflowError("attitude out of range")

    monkeypatch.setitem(tm.BUILDERS, "ATTITUDE", broken)
    with caplog.at_level(logging.ERROR, logger="sim_hil.servers.mavlink_server"):
        gcs.pump()
        gcs.wait("HEARTBEAT")
        gcs.wait("LOCAL_POSITION_NED")
    assert server.stats["telemetry_error"] >= 1
    assert "ATTITUDE" in caplog.text


def test_every_endpoint_gets_every_statustext() -> None:
    ap = Autopilot(AutopilotKind.ARDUCOPTER)
    servers = [MavlinkServer(ap, "udpin:127.0.0.1:0", np.random.default_rng(i)) for i in (1, 2)]
    loop = Lockstep(ap, servers, mocap=False)  # no position: arming is refused
    a, b = Gcs(servers[0], loop), Gcs(servers[1], loop)
    try:
        a.wait("HEARTBEAT")
        b.wait("HEARTBEAT")
        ack = a.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert ack.result == M.MAV_RESULT_FAILED
        b.wait("STATUSTEXT", lambda m: m.text == REFUSAL)
        loop.step(20)
        a.pump()
        assert a.texts().count(REFUSAL) == 1  # once, before the ACK
        assert b.texts().count(REFUSAL) == 1
        first_ack = next(i for i, m in enumerate(a.history) if m.get_type() == "COMMAND_ACK")
        assert REFUSAL in [m.text for m in a.history[:first_ack] if m.get_type() == "STATUSTEXT"]
    finally:
        for gcs in (a, b):
            gcs.conn.close()
        for server in servers:
            server.close()
