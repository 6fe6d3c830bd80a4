"""CRTP log port (5): TOC, log blocks and periodic log data, as the Crazyflie firmware does.

Settings channel (1) commands and their replies, always ``[cmd, block_id, errno]``:
create v1/v2 (0/6), append v1/v2 (1/7), delete (2), start (3, period in 10 ms), start v2
(8, period in ms), stop (4), reset (5). Errors as the firmware's ``log.c``: EEXIST for an
existing block, ENOENT for an unknown block or variable, E2BIG when a block's variables exceed
the 26-byte payload, ENOMEM past 16 blocks or 128 variables, EINVAL for malformed requests,
ENOEXEC for unknown commands. Data channel (2): ``[block_id, t_ms 24-bit LE, values...]``
with ``t_ms`` on the vehicle clock.
"""

from __future__ import annotations

import errno
import struct
from dataclasses import dataclass, field

from sim_hil.autopilot import VehicleSnapshot
from sim_hil.servers.common import check_telemetry_scale
from sim_hil.servers.crtp_toc import (
    LOG_FORMATS,
    LOG_SIZES,
    LOG_VARIABLES,
    LogContext,
    LogVar,
    pack_value,
    toc_crc,
    toc_item,
)

LOG_MAX_LEN = 26
MAX_BLOCKS = 16
MAX_OPS = 128
CMD_CREATE, CMD_APPEND, CMD_DELETE, CMD_START, CMD_STOP, CMD_RESET = range(6)
CMD_CREATE_V2, CMD_APPEND_V2, CMD_START_V2 = 6, 7, 8
TOC_ITEM_V1, TOC_INFO_V1, TOC_ITEM_V2, TOC_INFO_V2 = 0, 1, 2, 3


@dataclass
class LogBlock:
    """A created block: (variable index, fetch type) ops, period and schedule."""

    ops: list[tuple[int, int]] = field(default_factory=list)
    period_s: float = 0.0
    next_s: float = 0.0
    started: bool = False

    def size(self) -> int:
        """Payload bytes the block's values take."""
        return sum(LOG_SIZES[fetch] for _, fetch in self.ops)


class CrtpLog:
    """Log TOC and blocks of one emulated Crazyflie.

    Args:
        variables: The log TOC, in id order.
        telemetry_scale: Every block's period divided by this (after the firmware's 10 ms
            floor): a load test's flood of real extra log packets (1: as the firmware).
    """

    def __init__(
        self, variables: tuple[LogVar, ...] = LOG_VARIABLES, telemetry_scale: float = 1.0
    ) -> None:
        check_telemetry_scale(telemetry_scale)
        self._scale = telemetry_scale
        self._vars = variables
        self._items = [toc_item(v.type_id, v.group, v.name) for v in variables]
        self.crc = toc_crc(self._items)
        self._blocks: dict[int, LogBlock] = {}

    def toc(self, payload: bytes) -> bytes | None:
        """Answer a TOC channel request (info or item, v1 or v2); None if malformed."""
        if not payload:
            return None
        cmd, n = payload[0], len(self._vars)
        if cmd == TOC_INFO_V2:
            return struct.pack("<BHIBB", cmd, n, self.crc, MAX_BLOCKS, MAX_OPS)
        if cmd == TOC_INFO_V1:
            return struct.pack("<BBIBB", cmd, min(n, 255), self.crc, MAX_BLOCKS, MAX_OPS)
        if cmd == TOC_ITEM_V2 and len(payload) >= 3:
            ident = struct.unpack_from("<H", payload, 1)[0]
            head = struct.pack("<BH", cmd, ident)
            return head + (self._items[ident] if ident < n else b"")
        if cmd == TOC_ITEM_V1 and len(payload) >= 2:
            ident = payload[1]
            return bytes([cmd, ident]) + (self._items[ident] if ident < n else b"")
        return None

    def settings(self, payload: bytes) -> bytes:
        """Answer a settings request with ``[cmd, block_id, errno]``."""
        cmd = payload[0]
        block_id = payload[1] if len(payload) > 1 else 0
        if cmd == CMD_RESET:
            self._blocks.clear()
            return bytes([cmd, 0, 0])
        handlers = {
            CMD_CREATE: lambda: self._create(block_id, payload[2:], 2),
            CMD_CREATE_V2: lambda: self._create(block_id, payload[2:], 3),
            CMD_APPEND: lambda: self._append(block_id, payload[2:], 2),
            CMD_APPEND_V2: lambda: self._append(block_id, payload[2:], 3),
            CMD_DELETE: lambda: self._delete(block_id),
            CMD_START: lambda: self._start(block_id, payload[2:3], 10.0),
            CMD_START_V2: lambda: self._start(block_id, payload[2:4], 1.0),
            CMD_STOP: lambda: self._stop(block_id),
        }
        handler = handlers.get(cmd)
        if handler is None:
            return bytes([cmd, block_id, errno.ENOEXEC])
        if len(payload) < 2:
            return bytes([cmd, 0, errno.EINVAL])
        return bytes([cmd, block_id, handler()])

    def _parse_ops(self, raw: bytes, op_len: int) -> list[tuple[int, int]] | int:
        """(variable index, fetch type) ops from create/append bytes, or an errno."""
        if len(raw) % op_len:
            return errno.EINVAL
        ops = []
        for i in range(0, len(raw), op_len):
            type_byte = raw[i]
            ident = struct.unpack_from("<H", raw, i + 1)[0] if op_len == 3 else raw[i + 1]
            fetch = type_byte & 0x0F
            if ident >= len(self._vars):
                return errno.ENOENT  # also raw-memory logging, which we do not emulate
            if fetch not in LOG_FORMATS:
                return errno.EINVAL
            ops.append((ident, fetch))
        return ops

    def _total_ops(self) -> int:
        return sum(len(b.ops) for b in self._blocks.values())

    def _create(self, block_id: int, raw: bytes, op_len: int) -> int:
        if block_id in self._blocks:
            return errno.EEXIST
        if len(self._blocks) >= MAX_BLOCKS:
            return errno.ENOMEM
        ops = self._parse_ops(raw, op_len)
        if isinstance(ops, int):
            return ops
        block = LogBlock(ops)
        if block.size() > LOG_MAX_LEN:
            return errno.E2BIG
        if self._total_ops() + len(ops) > MAX_OPS:
            return errno.ENOMEM
        self._blocks[block_id] = block
        return 0

    def _append(self, block_id: int, raw: bytes, op_len: int) -> int:
        block = self._blocks.get(block_id)
        if block is None:
            return errno.ENOENT
        ops = self._parse_ops(raw, op_len)
        if isinstance(ops, int):
            return ops
        if block.size() + LogBlock(ops).size() > LOG_MAX_LEN:
            return errno.E2BIG
        if self._total_ops() + len(ops) > MAX_OPS:
            return errno.ENOMEM
        block.ops.extend(ops)
        return 0

    def _delete(self, block_id: int) -> int:
        return 0 if self._blocks.pop(block_id, None) is not None else errno.ENOENT

    def _start(self, block_id: int, raw: bytes, unit_ms: float) -> int:
        block = self._blocks.get(block_id)
        if block is None:
            return errno.ENOENT
        if len(raw) not in (1, 2) or (unit_ms == 1.0 and len(raw) != 2):
            return errno.EINVAL
        period = raw[0] if len(raw) == 1 else struct.unpack("<H", raw)[0]
        if period == 0:
            return errno.EINVAL
        block.period_s = max(period * unit_ms, 10.0) / 1000.0 / self._scale
        block.started = True
        block.next_s = 0.0
        return 0

    def _stop(self, block_id: int) -> int:
        block = self._blocks.get(block_id)
        if block is None:
            return errno.ENOENT
        block.started = False
        return 0

    def any_due(self, now_s: float) -> bool:
        """True when some started block's period has elapsed at vehicle time ``now_s``."""
        return any(b.started and now_s + 1e-9 >= b.next_s for b in self._blocks.values())

    def due_data(self, snap: VehicleSnapshot, ctx: LogContext) -> list[bytes]:
        """Data-channel payloads of the started blocks whose period has elapsed."""
        now = snap.time_s
        out = []
        t_ms = int(max(now, 0.0) * 1000.0) & 0xFFFFFF
        stamp = struct.pack("<I", t_ms)[:3]
        for block_id, block in self._blocks.items():
            if not block.started or now + 1e-9 < block.next_s:
                continue
            nxt = block.next_s + block.period_s
            block.next_s = nxt if nxt > now else now + block.period_s
            values = b"".join(
                pack_value(fetch, float(self._vars[ident].get(snap, ctx)))
                for ident, fetch in block.ops
            )
            out.append(bytes([block_id]) + stamp + values)
        return out
