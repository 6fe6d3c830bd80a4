"""The MAVLink parameter protocol over the autopilot's ``ParamStore``.

PARAM_REQUEST_LIST queues every parameter and sends them a few per poll (as ArduPilot paces
them); PARAM_REQUEST_READ answers by name or index; PARAM_SET writes through the store (which
range-checks and runs the autopilot's hooks) and is always answered with the value now held,
so a refused write shows the old value. Values travel as floats: C-cast for ArduPilot, the
integer's bytes reinterpreted (bytewise) for PX4, as each firmware does.
"""

from __future__ import annotations

import math
import struct
from collections import deque
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sim_hil.params import ParamStore, ParamType

MAX_NAME_LEN = 16

_MAV_TYPES: dict[ParamType, int] = {
    ParamType.U8: mavlink2.MAV_PARAM_TYPE_UINT8,
    ParamType.I8: mavlink2.MAV_PARAM_TYPE_INT8,
    ParamType.U16: mavlink2.MAV_PARAM_TYPE_UINT16,
    ParamType.I16: mavlink2.MAV_PARAM_TYPE_INT16,
    ParamType.U32: mavlink2.MAV_PARAM_TYPE_UINT32,
    ParamType.I32: mavlink2.MAV_PARAM_TYPE_INT32,
    ParamType.FLOAT: mavlink2.MAV_PARAM_TYPE_REAL32,
}
_PACK: dict[ParamType, str] = {
    ParamType.U8: "<B",
    ParamType.I8: "<b",
    ParamType.U16: "<H",
    ParamType.I16: "<h",
    ParamType.U32: "<I",
    ParamType.I32: "<i",
}


def encode_value(kind: ParamType, value: float, bytewise: bool) -> float:
    """The float that carries ``value`` in PARAM_VALUE / PARAM_SET."""
    if not bytewise or kind is ParamType.FLOAT:
        return float(value)
    raw = struct.pack(_PACK[kind], int(value)).ljust(4, b"\0")
    return float(struct.unpack("<f", raw)[0])


def decode_value(kind: ParamType, carried: float, bytewise: bool) -> float:
    """Inverse of ``encode_value``."""
    if not bytewise or kind is ParamType.FLOAT:
        return float(carried)
    raw = struct.pack("<f", carried)[: struct.calcsize(_PACK[kind])]
    return float(struct.unpack(_PACK[kind], raw)[0])


def _name_of(raw: Any) -> str:
    """PARAM_* ``param_id`` (bytes or str, NUL-padded to 16) as a str."""
    if isinstance(raw, bytes | bytearray):
        raw = bytes(raw).split(b"\0", 1)[0].decode("ascii", errors="replace")
    return str(raw).split("\0", 1)[0]


class MavlinkParams:
    """Answers the parameter protocol for one endpoint.

    Args:
        store: The autopilot's parameter table.
        bytewise: True for PX4's bytewise integer encoding, False for ArduPilot's C cast.
        stats: The server's counter dict (``param_unknown``, ``param_refused``, ...).
    """

    def __init__(self, store: ParamStore, bytewise: bool, stats: dict[str, int]) -> None:
        self._store = store
        self._bytewise = bytewise
        self._stats = stats
        self._names = [n for n in store.names() if len(n) <= MAX_NAME_LEN]
        self._pending: deque[str] = deque()

    def _count(self, key: str) -> None:
        self._stats[key] = self._stats.get(key, 0) + 1

    def value_message(self, mav: Any, name: str) -> Any:
        """PARAM_VALUE for ``name``."""
        kind = self._store.type_of(name)
        carried = encode_value(kind, self._store.get_float(name), self._bytewise)
        return mav.param_value_encode(
            name.encode("ascii"),
            carried,
            _MAV_TYPES[kind],
            len(self._names),
            self._names.index(name),
        )

    def handle_request_list(self) -> None:
        """Queue every parameter (a repeated request restarts the list)."""
        self._pending = deque(self._names)

    def handle_request_read(self, mav: Any, msg: Any) -> list[Any]:
        """PARAM_REQUEST_READ by index (>= 0) or by name (index -1)."""
        index = int(msg.param_index)
        if index >= 0:
            if index >= len(self._names):
                self._count("param_unknown")
                return []
            return [self.value_message(mav, self._names[index])]
        name = _name_of(msg.param_id)
        if name not in self._names:
            self._count("param_unknown")
            return []
        return [self.value_message(mav, name)]

    def handle_set(self, mav: Any, msg: Any) -> list[Any]:
        """PARAM_SET: write, then answer with the value now held (refused writes keep it)."""
        name = _name_of(msg.param_id)
        if name not in self._names:
            self._count("param_unknown")
            return []
        carried = float(msg.param_value)
        value = decode_value(self._store.type_of(name), carried, self._bytewise)
        if not math.isfinite(value):
            self._count("non_finite")
        elif not self._store.set(name, value).accepted:
            self._count("param_refused")
        return [self.value_message(mav, name)]

    def pending_batch(self, mav: Any, count: int) -> list[Any]:
        """Up to ``count`` queued PARAM_VALUE messages."""
        out: list[Any] = []
        while self._pending and len(out) < count:
            out.append(self.value_message(mav, self._pending.popleft()))
        return out
