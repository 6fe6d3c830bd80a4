"""MAVLink 2 signing on the emulator: each kind of refused packet is dropped and counted.

Packets are fed to ``MavlinkServer.feed`` as one UDP datagram each (no socket traffic). The
server is keyed and accepts only (255, 190); the client packs with pymavlink's own signing.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from flightstack.core.errors import ConfigError
from sim_hil.__main__ import parse_accept_from
from sim_hil.autopilot import Autopilot, AutopilotKind
from sim_hil.servers.mavlink_config import MavlinkServerConfig
from sim_hil.servers.mavlink_server import MavlinkServer
from sim_hil.servers.mavlink_signing import wall_timestamp

KEY = bytes(range(32))
OTHER_KEY = bytes(32)
PEER = ("127.0.0.1", 14550)
GCS = (255, 190)
MINUTE = 60 * 100_000


class _Capture:
    def __init__(self) -> None:
        self.data = b""

    def write(self, data: bytes) -> None:
        self.data = bytes(data)


def _packer(key: bytes | None, stamp: int | None = None, src: tuple[int, int] = GCS) -> Any:
    out = _Capture()
    mav = mavlink2.MAVLink(out, *src)
    mav.out = out
    if key is not None:
        mav.signing.secret_key, mav.signing.sign_outgoing = key, True
        mav.signing.timestamp = wall_timestamp() if stamp is None else stamp
    return mav


def _heartbeat(mav: Any) -> bytes:
    mav.heartbeat_send(6, 8, 0, 0, 0)
    return bytes(mav.out.data)


def _arm(mav: Any) -> bytes:
    mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
    return bytes(mav.out.data)


@pytest.fixture
def server() -> Any:
    ap = Autopilot(AutopilotKind.ARDUCOPTER)
    ap.tick(0.1)
    srv = MavlinkServer(
        ap,
        "udpin:127.0.0.1:0",
        np.random.default_rng(0),
        signing_key=KEY,
        config=MavlinkServerConfig(accept_from=GCS),
    )
    yield srv
    srv.close()


def _rejections(srv: MavlinkServer) -> dict[str, int]:
    kinds = ("unsigned", "bad_signature", "replayed", "foreign_sender")
    return {k: srv.stats.get(k, 0) for k in kinds}


def test_a_signed_packet_from_the_configured_sender_is_handled(server: Any) -> None:
    server.feed(_heartbeat(_packer(KEY)), PEER, False)
    server.feed(_arm(_packer(KEY)), PEER, False)
    assert server.received["HEARTBEAT"] == 1
    assert server.received["COMMAND_LONG:400"] == 1
    assert _rejections(server) == dict.fromkeys(_rejections(server), 0)


def test_unsigned_packets_are_dropped_and_counted(server: Any) -> None:
    server.feed(_arm(_packer(None)), PEER, False)
    server.feed(_heartbeat(_packer(None)), PEER, False)
    assert server.stats["unsigned"] == 2
    assert "COMMAND_LONG" not in server.received
    assert "HEARTBEAT" not in server.received


def test_a_packet_signed_with_another_key_is_dropped_and_counted(server: Any) -> None:
    server.feed(_arm(_packer(OTHER_KEY)), PEER, False)
    assert server.stats["bad_signature"] == 1
    assert "COMMAND_LONG" not in server.received


def test_a_replayed_packet_is_dropped_and_counted(server: Any) -> None:
    packet = _arm(_packer(KEY))
    server.feed(packet, PEER, False)
    server.feed(packet, PEER, False)  # the same bytes again: the same timestamp
    assert server.received["COMMAND_LONG:400"] == 1
    assert server.stats["replayed"] == 1


def test_an_old_timestamp_on_a_new_stream_is_a_replay(server: Any) -> None:
    old = _packer(KEY, stamp=wall_timestamp() - 2 * MINUTE)
    server.feed(_arm(old), PEER, False)
    assert server.stats["replayed"] == 1
    assert "COMMAND_LONG" not in server.received


def test_a_forged_future_timestamp_does_not_block_the_genuine_stream(server: Any) -> None:
    # pymavlink alone would store the forged packet's timestamp before finding the signature
    # wrong, and take every genuine packet after it for a replay.
    forged = _packer(OTHER_KEY, stamp=wall_timestamp() + 1000 * MINUTE)
    server.feed(_heartbeat(forged), PEER, False)
    server.feed(_heartbeat(_packer(KEY)), PEER, False)
    assert server.stats["bad_signature"] == 1
    assert server.received["HEARTBEAT"] == 1


def test_only_the_configured_sender_is_obeyed(server: Any) -> None:
    server.feed(_arm(_packer(KEY, src=(255, 191))), PEER, False)
    server.feed(_arm(_packer(KEY, src=(1, 2))), PEER, False)
    assert server.stats["foreign_sender"] == 2
    assert "COMMAND_LONG" not in server.received
    assert not server._ap.snapshot().armed


def test_every_kind_is_counted_apart_in_one_run(server: Any) -> None:
    genuine = _packer(KEY)
    first = _heartbeat(genuine)
    for packet in (first, _heartbeat(genuine), first, _heartbeat(_packer(None))):
        server.feed(packet, PEER, False)
    server.feed(_heartbeat(_packer(OTHER_KEY)), PEER, False)
    server.feed(_heartbeat(_packer(KEY, src=(9, 9))), PEER, False)
    assert server.received["HEARTBEAT"] == 2
    assert _rejections(server) == {
        "unsigned": 1,
        "bad_signature": 1,
        "replayed": 1,
        "foreign_sender": 1,
    }


def test_our_signing_timestamp_follows_the_wall_clock(server: Any) -> None:
    server._mav.signing.timestamp = 0  # as after a long run: pymavlink adds 1 per packet
    server.poll(0.2)
    assert server._mav.signing.timestamp >= wall_timestamp() - 100_000


def test_without_accept_from_any_signed_sender_is_handled() -> None:
    ap = Autopilot(AutopilotKind.ARDUCOPTER)
    srv = MavlinkServer(ap, "udpin:127.0.0.1:0", np.random.default_rng(0), signing_key=KEY)
    try:
        srv.feed(_heartbeat(_packer(KEY, src=(9, 9))), PEER, False)
        assert srv.received["HEARTBEAT"] == 1
    finally:
        srv.close()


def test_accept_from_parses_and_refuses() -> None:
    assert parse_accept_from("255:191") == (255, 191)
    for bad in ("255", "255:", "a:1", "256:1", "1:-1", ""):
        with pytest.raises(ConfigError, match="--accept-from"):
            parse_accept_from(bad)
    with pytest.raises(ConfigError, match="accept_from"):
        MavlinkServerConfig(accept_from=(1, 300))
