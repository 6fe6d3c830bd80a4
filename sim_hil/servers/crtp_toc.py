"""The Crazyflie log and param tables of contents (TOCs) the emulated firmware offers.

Log variables are computed from a ``VehicleSnapshot`` with the firmware's names, types and
units: ``stateEstimate.*`` and ``stabilizer.*`` (m, m/s, degrees; pitch positive *nose-up*,
the sign the firmware's estimators externalize: ``kalman_core.c`` negates the right-handed
pitch, so it is minus our ENU/FLU pitch, which is positive nose-down; roll and yaw are not
negated; ``gyro.*`` is the raw body rate, not negated),
``range.*`` (uint16 mm, 32767 when nothing is in range, as the Multi-ranger deck reports it),
``pm.*``, ``supervisor.info`` (the supervisor bitfield). The param TOC is the autopilot's
``ParamStore`` (``group.name`` entries). Each TOC carries a CRC32 of its contents, so cflib's TOC
cache (keyed by that CRC) is invalidated exactly when the TOC changes.
"""

from __future__ import annotations

import math
import struct
import zlib
from collections.abc import Callable
from dataclasses import dataclass

from sim_hil.autopilot import LandedState, VehicleSnapshot
from sim_hil.params import ParamStore, ParamType

# Log type ids (firmware log.h): 1 u8, 2 u16, 3 u32, 4 i8, 5 i16, 6 i32, 7 float, 8 fp16.
LOG_UINT8, LOG_UINT16, LOG_UINT32, LOG_INT8, LOG_INT16, LOG_INT32, LOG_FLOAT, LOG_FP16 = range(1, 9)
LOG_FORMATS: dict[int, str] = {
    1: "<B",
    2: "<H",
    3: "<I",
    4: "<b",
    5: "<h",
    6: "<i",
    7: "<f",
    8: "<e",
}
LOG_SIZES: dict[int, int] = {k: struct.calcsize(v) for k, v in LOG_FORMATS.items()}
_INT_BOUNDS: dict[int, tuple[int, int]] = {
    1: (0, 255),
    2: (0, 65535),
    3: (0, 2**32 - 1),
    4: (-128, 127),
    5: (-32768, 32767),
    6: (-(2**31), 2**31 - 1),
}
RANGE_NONE_MM = 32767
MAX_NAME_BYTES = 24  # group + name, so a TOC item fits a 30-byte CRTP payload

# Param type bytes (firmware param.h): low nibble type, 0x40 read-only.
PARAM_TYPE_BYTES: dict[ParamType, int] = {
    ParamType.U8: 0x08,
    ParamType.U16: 0x09,
    ParamType.U32: 0x0A,
    ParamType.I8: 0x00,
    ParamType.I16: 0x01,
    ParamType.I32: 0x02,
    ParamType.FLOAT: 0x06,
}
PARAM_FORMATS: dict[ParamType, str] = {
    ParamType.U8: "<B",
    ParamType.U16: "<H",
    ParamType.U32: "<I",
    ParamType.I8: "<b",
    ParamType.I16: "<h",
    ParamType.I32: "<i",
    ParamType.FLOAT: "<f",
}
PARAM_READ_ONLY = 0x40

SUPERVISOR_BITS = {
    "can_be_armed": 0,
    "is_armed": 1,
    "can_fly": 3,
    "is_flying": 4,
    "is_crashed": 7,
    "hl_active": 8,
    "hl_disabled": 10,
}


@dataclass(frozen=True)
class LogContext:
    """Server-side state some log variables need besides the snapshot."""

    hl_active: bool = False
    hl_disabled: bool = False


Getter = Callable[[VehicleSnapshot, LogContext], float]


@dataclass(frozen=True)
class LogVar:
    """One log TOC entry: ``group.name``, its stored type and how to compute it."""

    group: str
    name: str
    type_id: int
    get: Getter


def pack_value(type_id: int, value: float) -> bytes:
    """Pack ``value`` as log type ``type_id``, saturating integers and NaN to 0."""
    fmt = LOG_FORMATS[type_id]
    if type_id in _INT_BOUNDS:
        lo, hi = _INT_BOUNDS[type_id]
        number = 0 if not math.isfinite(value) else max(lo, min(hi, round(value)))
        return struct.pack(fmt, number)
    if type_id == LOG_FP16 and math.isfinite(value):
        value = max(-65504.0, min(65504.0, value))
    return struct.pack(fmt, value)


def _range_mm(value_m: float | None) -> float:
    if value_m is None or not math.isfinite(value_m) or value_m < 0.0:
        return RANGE_NONE_MM
    return min(value_m * 1000.0, RANGE_NONE_MM)


def _beam(attr: str) -> Getter:
    def get(s: VehicleSnapshot, c: LogContext) -> float:
        return _range_mm(None if s.ranges is None else getattr(s.ranges, attr))

    return get


def supervisor_info(s: VehicleSnapshot, c: LogContext) -> int:
    """The supervisor bitfield (cflib ``Supervisor`` bit numbers)."""
    flying = s.armed and s.landed_state is not LandedState.ON_GROUND
    bits = {
        "can_be_armed": s.can_arm and not s.armed,
        "is_armed": s.armed,
        "can_fly": s.armed and not s.crashed,
        "is_flying": flying,
        "is_crashed": s.crashed,
        "hl_active": c.hl_active and flying,
        "hl_disabled": c.hl_disabled,
    }
    return sum(1 << SUPERVISOR_BITS[k] for k, on in bits.items() if on)


def _pm_state(s: VehicleSnapshot, c: LogContext) -> float:
    return 3.0 if s.battery_level in ("low", "critical") else 0.0


def _deg(value: float) -> float:
    return math.degrees(value)


def _firmware_pitch_deg(s: VehicleSnapshot, c: LogContext) -> float:
    """Pitch as the Crazyflie firmware logs it: degrees, positive nose-up (minus FLU pitch)."""
    return -math.degrees(s.pose.pitch)


POSITION_VAR_TRACKED_M2 = 1e-4
"""``kalman.varPX/varPY`` while the estimator takes external positions, m^2."""
POSITION_VAR_LOST_M2 = 1.0
"""... once it has had none for its timeout (the real filter's variance grows steadily with
dead reckoning; the emulated estimator knows only valid or not, so the variance steps)."""


def _position_variance(s: VehicleSnapshot) -> float:
    return POSITION_VAR_TRACKED_M2 if s.position_valid else POSITION_VAR_LOST_M2


F = LOG_FLOAT
LOG_VARIABLES: tuple[LogVar, ...] = (
    LogVar("stateEstimate", "x", F, lambda s, c: s.pose.x),
    LogVar("stateEstimate", "y", F, lambda s, c: s.pose.y),
    LogVar("stateEstimate", "z", F, lambda s, c: s.pose.z),
    LogVar("stateEstimate", "vx", F, lambda s, c: s.twist.vx),
    LogVar("stateEstimate", "vy", F, lambda s, c: s.twist.vy),
    LogVar("stateEstimate", "vz", F, lambda s, c: s.twist.vz),
    LogVar("stateEstimate", "roll", F, lambda s, c: _deg(s.pose.roll)),
    LogVar("stateEstimate", "pitch", F, _firmware_pitch_deg),
    LogVar("stateEstimate", "yaw", F, lambda s, c: _deg(s.pose.yaw)),
    LogVar("stabilizer", "roll", F, lambda s, c: _deg(s.pose.roll)),
    LogVar("stabilizer", "pitch", F, _firmware_pitch_deg),
    LogVar("stabilizer", "yaw", F, lambda s, c: _deg(s.pose.yaw)),
    LogVar("gyro", "x", F, lambda s, c: _deg(s.angular_rate_rad_s[0])),
    LogVar("gyro", "y", F, lambda s, c: _deg(s.angular_rate_rad_s[1])),
    LogVar("gyro", "z", F, lambda s, c: _deg(s.angular_rate_rad_s[2])),
    LogVar("range", "front", LOG_UINT16, _beam("front_m")),
    LogVar("range", "back", LOG_UINT16, _beam("back_m")),
    LogVar("range", "left", LOG_UINT16, _beam("left_m")),
    LogVar("range", "right", LOG_UINT16, _beam("right_m")),
    LogVar("range", "up", LOG_UINT16, _beam("up_m")),
    LogVar("range", "zrange", LOG_UINT16, lambda s, c: _range_mm(s.zrange_m)),
    LogVar("pm", "vbat", F, lambda s, c: s.battery_voltage_v),
    LogVar("pm", "batteryLevel", LOG_UINT8, lambda s, c: s.battery_remaining_pct),
    LogVar("pm", "state", LOG_INT8, _pm_state),
    LogVar("supervisor", "info", LOG_UINT16, lambda s, c: float(supervisor_info(s, c))),
    LogVar("kalman", "varPX", F, lambda s, c: _position_variance(s)),
    LogVar("kalman", "varPY", F, lambda s, c: _position_variance(s)),
)


def toc_item(type_byte: int, group: str, name: str) -> bytes:
    """The ``type, group NUL, name NUL`` tail of a TOC item reply."""
    return bytes([type_byte]) + group.encode("ascii") + b"\0" + name.encode("ascii") + b"\0"


def toc_crc(items: list[bytes]) -> int:
    """CRC32 over every item, so any change to names, types or order changes it."""
    crc = 0
    for item in items:
        crc = zlib.crc32(item, crc)
    return crc & 0xFFFFFFFF


@dataclass(frozen=True)
class ParamEntry:
    """One param TOC entry backed by a ``ParamStore`` name."""

    full_name: str
    group: str
    name: str
    type: ParamType
    read_only: bool
    fixed_value: int | None = None  # a synthetic read-only entry not in the store

    @property
    def type_byte(self) -> int:
        """The TOC type byte (0x40 set for read-only)."""
        return PARAM_TYPE_BYTES[self.type] | (PARAM_READ_ONLY if self.read_only else 0)

    @property
    def fmt(self) -> str:
        """The ``struct`` format of the value."""
        return PARAM_FORMATS[self.type]


# Deck-presence flags every Crazyflie TOC has; added (read-only, 1) when the store lacks them,
# so the TOC is never empty (cflib's ``fully_connected`` never fires for an empty param TOC).
SYNTHETIC_PARAMS: tuple[ParamEntry, ...] = (
    ParamEntry("deck.bcMultiranger", "deck", "bcMultiranger", ParamType.U8, True, 1),
    ParamEntry("deck.bcFlow2", "deck", "bcFlow2", ParamType.U8, True, 1),
)


def param_entries(store: ParamStore) -> list[ParamEntry]:
    """TOC entries for every ``group.name`` parameter whose names fit a TOC item."""
    out = [p for p in SYNTHETIC_PARAMS if p.full_name not in store]
    for full in store.names():
        group, dot, name = full.partition(".")
        if not dot or "." in name or not group or not name:
            continue
        if len(group) + len(name) > MAX_NAME_BYTES or not full.isascii():
            continue
        out.append(ParamEntry(full, group, name, store.type_of(full), store.is_read_only(full)))
    return out
