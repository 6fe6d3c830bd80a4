"""MAVLink 2 signature checks of the bridge, each rejection named and counted by kind.

The bridge's receive parser is pymavlink's with ``check_signature`` replaced: the signature is
checked before the timestamp and only a packet that passes both advances its stream's
timestamp (pymavlink stores a stream's timestamp before comparing signatures, so one forged
packet stamped in the future would make the genuine stream look replayed). A packet refused
for signing reasons comes out of the parser as ``BAD_DATA`` whose reason is one of
``UNSIGNED``, ``BAD_SIGNATURE`` or ``REPLAYED``; ``MavlinkLink`` counts them under
``KIND_BY_REASON`` in its link statistics.

A replay is a packet whose timestamp (10 us units since 2015-01-01 UTC) is not above the last
accepted one of its stream (link id, system id, component id), or, on a new stream, more than
a minute behind the newest timestamp we know.
"""

from __future__ import annotations

import hashlib
import time
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

UNSIGNED = "signing: unsigned packet"
BAD_SIGNATURE = "signing: signature does not match the key"
REPLAYED = "signing: replayed packet (timestamp not newer than its stream's)"
KIND_BY_REASON = {UNSIGNED: "unsigned", BAD_SIGNATURE: "bad_signature", REPLAYED: "replayed"}
_NEW_STREAM_SLACK = 60 * 100_000  # a minute of 10 us ticks
_BLOCK = 13  # link id (1), timestamp (6), signature (6)


def wall_timestamp() -> int:
    """Now in signing units: 10 us since 2015-01-01 00:00:00 UTC."""
    return int((time.time() - 1_420_070_400) * 100_000)


def _stamp(packet: bytes) -> int:
    return int.from_bytes(packet[-_BLOCK + 1 : -6], "little")


def check(signing: Any, packet: bytes, sender: tuple[int, int]) -> str | None:
    """The reason to refuse one signed packet, or None (and its stream moves on).

    Args:
        signing: pymavlink's ``MAVLinkSigning`` (secret_key, timestamp, stream_timestamps).
        packet: The packet, signature block included.
        sender: Its (system id, component id).
    """
    expected = hashlib.sha256(signing.secret_key + packet[:-6]).digest()[:6]
    if packet[-6:] != expected:
        return BAD_SIGNATURE
    stamp = _stamp(packet)
    stream = (packet[-_BLOCK], *sender)
    previous = signing.stream_timestamps.get(stream)
    if previous is not None:
        stale = stamp <= previous
    else:
        stale = stamp + _NEW_STREAM_SLACK < signing.timestamp
    if stale:
        return REPLAYED
    signing.stream_timestamps[stream] = stamp
    signing.timestamp = max(signing.timestamp, stamp)
    return None


class CheckedMAVLink(mavlink2.MAVLink):  # type: ignore[misc]
    """pymavlink's MAVLink 2 codec whose signing refusals say why."""

    def __init__(self, file: Any, srcSystem: int, srcComponent: int) -> None:
        super().__init__(file, srcSystem=srcSystem, srcComponent=srcComponent)
        self._refusal: str | None = None

    def check_signature(self, msgbuf: bytearray, srcSystem: int, srcComponent: int) -> bool:
        """Called by pymavlink for each signed packet while a key is set."""
        self._refusal = check(self.signing, bytes(msgbuf), (srcSystem, srcComponent))
        return self._refusal is None

    def decode(self, msgbuf: bytearray) -> Any:
        """Decode like pymavlink; a signing refusal raises MAVError with our reason."""
        self._refusal = None
        try:
            return super().decode(msgbuf)
        except mavlink2.MAVError as e:
            if self.signing.secret_key is None or "signature" not in str(e.message).lower():
                raise
            raise mavlink2.MAVError(self._refusal or UNSIGNED) from e
