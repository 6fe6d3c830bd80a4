r"""CRTP param port (2) over the autopilot's ``ParamStore``, as the firmware's ``param.c``.

Channels: 0 TOC (info v1/v2 ``[cmd, count, crc]``, items ``[cmd, id, type, group\0name\0]``),
1 read (``[id u16]`` -> ``[id u16, status, value]``), 2 write (``[id u16, value]`` -> the value
now held: a refused or read-only write answers with the old value, so cflib's param updater
is never left waiting), 3 misc (set by name, extended type, default value; persistent storage
answers ENOENT). Unknown ids answer ``[id u16, ENOENT]``.
"""

from __future__ import annotations

import errno
import math
import struct

from sim_hil.params import ParamStore
from sim_hil.servers.common import count
from sim_hil.servers.crtp_toc import ParamEntry, param_entries, toc_crc, toc_item

MISC_SET_BY_NAME, MISC_EXTENDED_TYPE, MISC_DEFAULT = 0, 2, 6
MISC_EXTENDED_TYPE_V2, MISC_DEFAULT_V2 = 7, 8
MISC_PERSISTENT = (3, 4, 5)


class CrtpParams:
    """Param TOC and values of one emulated Crazyflie.

    Args:
        store: The autopilot's parameters (``group.name`` entries form the TOC).
        stats: Server counters.
    """

    def __init__(self, store: ParamStore, stats: dict[str, int]) -> None:
        self._store = store
        self._stats = stats
        self._entries = param_entries(store)
        self._by_name = {e.full_name: i for i, e in enumerate(self._entries)}
        self._items = [toc_item(e.type_byte, e.group, e.name) for e in self._entries]
        self.crc = toc_crc(self._items)

    def _value(self, entry: ParamEntry) -> bytes:
        if entry.fixed_value is not None:
            return struct.pack(entry.fmt, entry.fixed_value)
        value = self._store.get(entry.full_name)
        return struct.pack(entry.fmt, float(value) if entry.fmt == "<f" else int(value))

    def toc(self, payload: bytes) -> bytes | None:
        """Answer a TOC request; None if malformed."""
        if not payload:
            return None
        cmd, n = payload[0], len(self._entries)
        if cmd == 3:
            return struct.pack("<BHI", cmd, n, self.crc)
        if cmd == 1:
            return struct.pack("<BBI", cmd, min(n, 255), self.crc)
        if cmd == 2 and len(payload) >= 3:
            ident = struct.unpack_from("<H", payload, 1)[0]
            return struct.pack("<BH", cmd, ident) + (self._items[ident] if ident < n else b"")
        if cmd == 0 and len(payload) >= 2:
            ident = payload[1]
            return bytes([cmd, ident]) + (self._items[ident] if ident < n else b"")
        return None

    def read(self, payload: bytes) -> bytes | None:
        """Channel 1: ``[id u16]`` -> ``[id u16, 0, value]``."""
        if len(payload) != 2:
            return None
        ident = struct.unpack("<H", payload)[0]
        if ident >= len(self._entries):
            count(self._stats, "param_unknown")
            return payload + bytes([errno.ENOENT])
        return payload + b"\0" + self._value(self._entries[ident])

    def write(self, payload: bytes) -> bytes | None:
        """Channel 2: ``[id u16, value]`` -> ``[id u16, value now held]``."""
        if len(payload) < 3:
            return None
        ident = struct.unpack_from("<H", payload)[0]
        if ident >= len(self._entries):
            count(self._stats, "param_unknown")
            return payload[:2] + bytes([errno.ENOENT])
        entry = self._entries[ident]
        raw = payload[2:]
        if len(raw) != struct.calcsize(entry.fmt):
            count(self._stats, "bad_length")
        else:
            self._set(entry, struct.unpack(entry.fmt, raw)[0])
        return payload[:2] + self._value(entry)

    def _set(self, entry: ParamEntry, value: float) -> bool:
        if not math.isfinite(value):
            count(self._stats, "non_finite")
            return False
        if entry.read_only or not self._store.set(entry.full_name, value).accepted:
            count(self._stats, "param_refused")
            return False
        return True

    def misc(self, payload: bytes) -> bytes | None:
        """Channel 3: set by name, extended type, default value, persistent (ENOENT)."""
        if not payload:
            return None
        cmd = payload[0]
        if cmd == MISC_SET_BY_NAME:
            return self._set_by_name(payload)
        if len(payload) < 3:
            return None
        head = payload[:3]
        ident = struct.unpack_from("<H", payload, 1)[0]
        if ident >= len(self._entries):
            return head + bytes([errno.ENOENT])
        entry = self._entries[ident]
        if cmd == MISC_EXTENDED_TYPE_V2:
            return head + b"\0\0"
        if cmd == MISC_EXTENDED_TYPE:
            return head + b"\0"
        if cmd in (MISC_DEFAULT, MISC_DEFAULT_V2):
            fixed = entry.fixed_value
            default = fixed if fixed is not None else self._store.spec(entry.full_name).default
            value = struct.pack(entry.fmt, float(default) if entry.fmt == "<f" else int(default))
            return head + (b"\0" if cmd == MISC_DEFAULT_V2 else b"") + value
        if cmd in MISC_PERSISTENT:
            return head + bytes([errno.ENOENT])
        count(self._stats, "unsupported")
        return head + bytes([errno.ENOEXEC])

    def _set_by_name(self, payload: bytes) -> bytes | None:
        parts = payload[1:].split(b"\0", 2)
        if len(parts) != 3 or not parts[2]:
            return None
        group, name, rest = parts
        names = payload[1 : 1 + len(group) + len(name) + 2]
        full = f"{group.decode('ascii', 'replace')}.{name.decode('ascii', 'replace')}"
        index = self._by_name.get(full)
        if index is None:
            return bytes([MISC_SET_BY_NAME]) + names + bytes([errno.ENOENT])
        entry = self._entries[index]
        raw = rest[1:]
        if len(raw) != struct.calcsize(entry.fmt):
            return bytes([MISC_SET_BY_NAME]) + names + bytes([errno.EINVAL])
        ok = self._set(entry, struct.unpack(entry.fmt, raw)[0])
        return bytes([MISC_SET_BY_NAME]) + names + bytes([0 if ok else errno.EACCES])
