"""MAVLink 2 signing checks of the emulator's MAVLink endpoint, with the reason for each rejection.

pymavlink checks signatures in ``MAVLink.check_signature`` but reports every failure as the same
``Invalid signature``, and it records a stream's timestamp before it compares the signature,
so one forged packet with a far-future timestamp makes every genuine packet of that stream
look replayed. ``SigningParser`` checks in the order the MAVLink spec implies (signature
first, then the timestamp; only a good packet moves the stream's timestamp on) and names the
reason in the ``BAD_DATA`` it yields: ``unsigned``, ``bad signature`` or ``replayed``, which
the server counts as ``unsigned``, ``bad_signature`` and ``replayed``.

Timestamps count 10 us units since 2015-01-01 00:00:00 UTC. A packet is a replay when its
timestamp is not newer than the last good one of its stream (link id, system, component), or,
for a stream not seen before, more than ``NEW_STREAM_WINDOW`` older than our own timestamp.
"""

from __future__ import annotations

import hashlib
import struct
import time
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

SIGNING_EPOCH_S = 1_420_070_400
NEW_STREAM_WINDOW = 6_000_000  # one minute, in 10 us units (the MAVLink spec's limit)
REJECT_UNSIGNED = "unsigned packet on a signed link"
REJECT_BAD_SIGNATURE = "bad signature"
REJECT_REPLAYED = "replayed packet (old signing timestamp)"
REJECT_KEYS = {
    REJECT_UNSIGNED: "unsigned",
    REJECT_BAD_SIGNATURE: "bad_signature",
    REJECT_REPLAYED: "replayed",
}
"""BAD_DATA reason -> the counter it is kept in."""


def wall_timestamp() -> int:
    """Now as a MAVLink signing timestamp (10 us units since 2015-01-01)."""
    return int((time.time() - SIGNING_EPOCH_S) * 100_000)


def signature_verdict(signing: Any, msgbuf: bytes | bytearray, src: tuple[int, int]) -> str | None:
    """Check one signed packet; None when it is good (the stream's timestamp then moves on).

    Args:
        signing: pymavlink's ``MAVLinkSigning`` state (key, our timestamp, stream timestamps).
        msgbuf: The whole packet, its 13-byte signature block at the end.
        src: (system id, component id) of the sender.

    Returns:
        None, ``REJECT_BAD_SIGNATURE`` or ``REJECT_REPLAYED``.
    """
    link_id = msgbuf[-13]
    low, high = struct.unpack("<IH", bytes(msgbuf[-12:-6]))
    stamp = low | (high << 32)
    digest = hashlib.sha256(signing.secret_key + bytes(msgbuf[:-6])).digest()[:6]
    if digest != bytes(msgbuf[-6:]):
        return REJECT_BAD_SIGNATURE
    stream = (link_id, src[0], src[1])
    last = signing.stream_timestamps.get(stream)
    if last is not None and stamp <= last:
        return REJECT_REPLAYED
    if last is None and stamp + NEW_STREAM_WINDOW < signing.timestamp:
        return REJECT_REPLAYED
    signing.stream_timestamps[stream] = stamp
    signing.timestamp = max(signing.timestamp, stamp)
    return None


class SigningParser(mavlink2.MAVLink):  # type: ignore[misc]
    """pymavlink's parser with the signature check above and a reason in every rejection."""

    def __init__(self, file: Any, src_system: int, src_component: int) -> None:
        super().__init__(file, src_system, src_component)
        self._verdict: str | None = None

    def check_signature(self, msgbuf: bytearray, srcSystem: int, srcComponent: int) -> bool:
        """The pymavlink hook, called for every signed packet when a key is set."""
        self._verdict = signature_verdict(self.signing, msgbuf, (srcSystem, srcComponent))
        return self._verdict is None

    def decode(self, msgbuf: bytearray) -> Any:
        """Decode one packet; a signing rejection's MAVError names its reason."""
        self._verdict = None
        try:
            return super().decode(msgbuf)
        except mavlink2.MAVError as e:
            if self.signing.secret_key is None or "signature" not in str(e.message).lower():
                raise
            raise mavlink2.MAVError(self._verdict or REJECT_UNSIGNED) from e
