"""The emulated vehicle's parameter table: ordered, typed, with per-autopilot defaults.

Every autopilot the emulator plays exposes parameters over its protocol: ArduPilot and PX4
through MAVLink PARAM_* messages (names up to 16 characters, values sent as floats), the
Crazyflie through the CRTP param TOC (``group.name``, typed u8..i32/float, some read-only).
``ParamStore`` keeps them in a fixed order (the index the protocols use), typed, range-checked,
and runs change hooks so the autopilot reacts to a write (e.g. ``kalman.resetEstimation``).

The defaults follow the real firmware where the emulator uses the value (ArduCopter 4.x,
PX4 1.14+, Crazyflie firmware 2024+); speeds and limits are scaled for small indoor arenas.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from typing import Final

from flightstack.core.errors import ConfigError

ParamValue = float | int
ParamHook = Callable[[str, ParamValue], None]


@dataclass(frozen=True)
class CommandResult:
    """What the vehicle answered to a command.

    Attributes:
        accepted: True when the command was carried out (or started).
        reason: Human-readable refusal reason, e.g. ``"PreArm: mocap/position not available"``;
            empty when accepted.
    """

    accepted: bool
    reason: str = ""

    @classmethod
    def ok(cls) -> CommandResult:
        """An accepted result."""
        return cls(True, "")

    @classmethod
    def refused(cls, reason: str) -> CommandResult:
        """A refusal carrying ``reason``."""
        return cls(False, reason)


class ParamType(enum.Enum):
    """Storage type of a parameter (the protocols encode values by it)."""

    U8 = "u8"
    U16 = "u16"
    U32 = "u32"
    I8 = "i8"
    I16 = "i16"
    I32 = "i32"
    FLOAT = "float"

    @property
    def is_integer(self) -> bool:
        """True for the integer types."""
        return self is not ParamType.FLOAT

    @property
    def bounds(self) -> tuple[float, float]:
        """Inclusive (min, max) value the type can hold."""
        return _TYPE_BOUNDS[self]


_TYPE_BOUNDS: Final[dict[ParamType, tuple[float, float]]] = {
    ParamType.U8: (0, 2**8 - 1),
    ParamType.U16: (0, 2**16 - 1),
    ParamType.U32: (0, 2**32 - 1),
    ParamType.I8: (-(2**7), 2**7 - 1),
    ParamType.I16: (-(2**15), 2**15 - 1),
    ParamType.I32: (-(2**31), 2**31 - 1),
    ParamType.FLOAT: (-3.4028234663852886e38, 3.4028234663852886e38),
}


@dataclass(frozen=True)
class ParamSpec:
    """One parameter's definition.

    Attributes:
        name: Protocol name (``WPNAV_SPEED``, ``posCtlPid.xKp``).
        type: Storage type.
        default: Value at boot.
        read_only: True when writes are refused (Crazyflie deck flags, firmware info).
        min_value: Smallest accepted value (None = the type's bound).
        max_value: Largest accepted value (None = the type's bound).
        doc: One-line description with units.
    """

    name: str
    type: ParamType
    default: ParamValue
    read_only: bool = False
    min_value: float | None = None
    max_value: float | None = None
    doc: str = ""

    def __post_init__(self) -> None:
        """Check the name and that the default fits the type and range."""
        if not self.name or len(self.name) > 64 or not self.name.isascii():
            raise ConfigError(f"bad parameter name {self.name!r}")
        problem = _value_problem(self, float(self.default))
        if problem:
            raise ConfigError(f"parameter {self.name}: default {problem}")


def _value_problem(spec: ParamSpec, value: float) -> str:
    """Why ``value`` cannot be stored in ``spec`` ('' when it can)."""
    if not math.isfinite(value):
        return f"{value!r} is not finite"
    lo, hi = spec.type.bounds
    lo = lo if spec.min_value is None else max(lo, spec.min_value)
    hi = hi if spec.max_value is None else min(hi, spec.max_value)
    if spec.type.is_integer and abs(value - round(value)) > 1e-6:
        return f"{value!r} is not an integer ({spec.type.value})"
    if not lo <= value <= hi:
        return f"{value!r} outside [{lo:g}, {hi:g}]"
    return ""


class ParamStore:
    """Ordered, typed parameter table (name -> value) with change hooks.

    The order is the order of the specs given (plus ``add``); ``index_of`` is the index the
    protocols use (MAVLink ``param_index``, CRTP TOC id).
    """

    def __init__(self, specs: Iterable[ParamSpec] = ()) -> None:
        self._specs: dict[str, ParamSpec] = {}
        self._values: dict[str, ParamValue] = {}
        self._index: dict[str, int] = {}
        self._order: list[str] = []
        self._hooks: dict[str, list[ParamHook]] = {}
        self.version = 0  # bumps on every change (lets readers cache what depends on values)
        for spec in specs:
            self.add(spec)

    def add(self, spec: ParamSpec) -> None:
        """Append a parameter (servers may add protocol-specific ones, e.g. stream rates).

        Raises:
            ConfigError: A parameter of that name already exists.
        """
        if spec.name in self._specs:
            raise ConfigError(f"duplicate parameter {spec.name}")
        self._specs[spec.name] = spec
        self._values[spec.name] = _coerce(spec.type, float(spec.default))
        self._index[spec.name] = len(self._order)
        self._order.append(spec.name)
        self.version += 1

    def names(self) -> tuple[str, ...]:
        """All names, in index order."""
        return tuple(self._order)

    def index_of(self, name: str) -> int:
        """Index of ``name`` (0-based); raises ``KeyError`` for an unknown name."""
        return self._index[name]

    def name_at(self, index: int) -> str:
        """Name at ``index``; raises ``IndexError`` when out of range."""
        if not 0 <= index < len(self._order):
            raise IndexError(f"parameter index {index} out of range 0..{len(self._order) - 1}")
        return self._order[index]

    def spec(self, name: str) -> ParamSpec:
        """The definition of ``name``; raises ``KeyError`` for an unknown name."""
        return self._specs[name]

    def type_of(self, name: str) -> ParamType:
        """Storage type of ``name``; raises ``KeyError`` for an unknown name."""
        return self._specs[name].type

    def is_read_only(self, name: str) -> bool:
        """True when ``name`` refuses writes; raises ``KeyError`` for an unknown name."""
        return self._specs[name].read_only

    def get(self, name: str) -> ParamValue:
        """Current value (int for integer types, float otherwise); ``KeyError`` if unknown."""
        return self._values[name]

    def get_float(self, name: str) -> float:
        """Current value as a float; ``KeyError`` if unknown."""
        return float(self._values[name])

    def set(self, name: str, value: float) -> CommandResult:
        """Write a value (rounded to the nearest integer for integer types) and run hooks.

        Args:
            name: Parameter name.
            value: New value; protocols deliver floats, integer types accept integral values.

        Returns:
            Accepted, or refused with the reason (unknown, read-only, out of range).
        """
        spec = self._specs.get(name)
        if spec is None:
            return CommandResult.refused(f"unknown parameter {name}")
        if spec.read_only:
            return CommandResult.refused(f"parameter {name} is read-only")
        problem = _value_problem(spec, float(value))
        if problem:
            return CommandResult.refused(f"parameter {name}: {problem}")
        stored = _coerce(spec.type, float(value))
        self._values[name] = stored
        self.version += 1
        for hook in self._hooks.get(name, ()):
            hook(name, stored)
        return CommandResult.ok()

    def force(self, name: str, value: float) -> None:
        """Write a value bypassing the read-only flag (the vehicle's own updates), no hooks."""
        self._values[name] = _coerce(self._specs[name].type, float(value))
        self.version += 1

    def on_change(self, name: str, hook: ParamHook) -> None:
        """Call ``hook(name, value)`` after every accepted ``set`` of ``name``."""
        if name not in self._specs:
            raise ConfigError(f"cannot hook unknown parameter {name}")
        self._hooks.setdefault(name, []).append(hook)

    def items(self) -> Iterator[tuple[str, ParamValue]]:
        """(name, value) pairs in index order."""
        return ((n, self._values[n]) for n in self._order)

    def __contains__(self, name: object) -> bool:
        return name in self._specs

    def __len__(self) -> int:
        return len(self._order)


def _coerce(kind: ParamType, value: float) -> ParamValue:
    return round(value) if kind.is_integer else float(value)


def _f(
    name: str, default: float, doc: str, lo: float | None = None, hi: float | None = None
) -> ParamSpec:
    return ParamSpec(name, ParamType.FLOAT, default, False, lo, hi, doc)


def _i(name: str, kind: ParamType, default: int, doc: str, read_only: bool = False) -> ParamSpec:
    return ParamSpec(name, kind, default, read_only, None, None, doc)


def arducopter_params() -> list[ParamSpec]:
    """The ArduCopter parameters the emulator uses (names and units as ArduPilot's)."""
    u8, i16, i32 = ParamType.U8, ParamType.I16, ParamType.I32
    return [
        _i("SYSID_THISMAV", u8, 1, "MAVLink system id"),
        _i("ARMING_CHECK", i32, 1, "pre-arm checks bitmask, 0 disables"),
        _f("WPNAV_SPEED", 100.0, "horizontal speed for position targets, cm/s", 10.0, 2000.0),
        _f("WPNAV_SPEED_UP", 100.0, "climb speed, cm/s", 10.0, 1000.0),
        _f("WPNAV_SPEED_DN", 75.0, "descent speed, cm/s", 10.0, 500.0),
        _f("WPNAV_ACCEL", 200.0, "horizontal acceleration, cm/s/s", 50.0, 980.0),
        _f("LAND_SPEED", 50.0, "final descent speed, cm/s", 30.0, 200.0),
        _f("ANGLE_MAX", 3000.0, "maximum lean angle, centi-degrees", 1000.0, 8000.0),
        _f("GUID_TIMEOUT", 3.0, "velocity target timeout in GUIDED, s", 0.1, 5.0),
        _f("DISARM_DELAY", 10.0, "auto-disarm delay on the ground, s (0 disables)", 0.0, 127.0),
        _f("RTL_ALT", 100.0, "minimum return altitude, cm", 30.0, 8000.0),
        _i("FS_GCS_ENABLE", u8, 0, "GCS heartbeat failsafe: 0 off, 1 RTL, 5 land"),
        _f("FS_GCS_TIMEOUT", 5.0, "GCS heartbeat failsafe timeout, s", 2.0, 120.0),
        _f("BATT_LOW_VOLT", 3.3, "low battery voltage (per pack), V", 0.0, 100.0),
        _f("BATT_CRT_VOLT", 3.1, "critical battery voltage (per pack), V", 0.0, 100.0),
        _f("BATT_ARM_VOLT", 3.4, "minimum voltage to arm, V", 0.0, 100.0),
        _i("BATT_FS_LOW_ACT", i16, 0, "low-battery action: 0 none, 1 land, 2 RTL"),
        _i("BATT_FS_CRT_ACT", i16, 1, "critical-battery action: 0 none, 1 land, 2 RTL"),
        _f("BATT_CAPACITY", 250.0, "pack capacity, mAh", 0.0, 1.0e6),
    ]


def px4_params() -> list[ParamSpec]:
    """The PX4 parameters the emulator uses (names and units as PX4's)."""
    i32 = ParamType.I32
    return [
        _i("MAV_SYS_ID", i32, 1, "MAVLink system id"),
        _f("MPC_XY_VEL_MAX", 1.0, "maximum horizontal speed, m/s", 0.1, 20.0),
        _f("MPC_Z_VEL_MAX_UP", 1.0, "maximum climb speed, m/s", 0.1, 8.0),
        _f("MPC_Z_VEL_MAX_DN", 0.75, "maximum descent speed, m/s", 0.1, 4.0),
        _f("MPC_ACC_HOR", 2.0, "horizontal acceleration, m/s^2", 0.5, 15.0),
        _f("MPC_TKO_SPEED", 1.0, "takeoff climb speed, m/s", 0.1, 5.0),
        _f("MPC_LAND_SPEED", 0.5, "landing descent speed, m/s", 0.1, 2.0),
        _f("MPC_TILTMAX_AIR", 30.0, "maximum tilt, deg", 20.0, 89.0),
        _f("MIS_TAKEOFF_ALT", 1.0, "default takeoff altitude, m", 0.2, 100.0),
        _f("COM_OF_LOSS_T", 0.5, "offboard signal loss timeout, s", 0.0, 60.0),
        _f("COM_FAIL_ACT_T", 5.0, "hold time before the failsafe action, s", 0.0, 25.0),
        _i("COM_OBL_RC_ACT", i32, 3, "offboard-loss action after the hold: 3 land, 4 hold, 2 RTL"),
        _f("COM_DISARM_LAND", 2.0, "disarm after landing, s (<0 disables)", -1.0, 20.0),
        _f("COM_DISARM_PRFLT", 10.0, "disarm without takeoff, s (<0 disables)", -1.0, 60.0),
        _f("BAT_LOW_THR", 0.15, "low battery remaining fraction", 0.12, 0.5),
        _f("BAT_CRIT_THR", 0.07, "critical battery remaining fraction", 0.05, 0.25),
        _f("BAT_V_EMPTY", 3.3, "empty cell voltage under load, V", 2.5, 4.0),
        _f("BAT_V_CHARGED", 4.05, "full cell voltage under load, V", 3.0, 4.5),
        _i("COM_LOW_BAT_ACT", i32, 3, "battery failsafe: 0 warn, 2 land, 3 RTL-then-land"),
    ]


def crazyflie_params() -> list[ParamSpec]:
    """The Crazyflie parameters the emulator uses and cflib's helpers touch."""
    u8, u16 = ParamType.U8, ParamType.U16
    return [
        _i("deck.bcMultiranger", u8, 1, "Multi-ranger deck attached", read_only=True),
        _i("deck.bcFlow2", u8, 1, "Flow deck v2 attached", read_only=True),
        _i("kalman.resetEstimation", u8, 0, "write 1 to reset the estimator"),
        _i("stabilizer.estimator", u8, 2, "1 complementary, 2 Kalman"),
        _i("stabilizer.controller", u8, 1, "1 PID, 2 Mellinger, 3 INDI, 4 Brescianini"),
        _i("stabilizer.stop", u8, 0, "non-zero stops the motors (emergency stop)"),
        _i("commander.enHighLevel", u8, 1, "high-level commander enabled"),
        _i("supervisor.infdmp", u8, 0, "print supervisor info"),
        _f("posCtlPid.xKp", 2.0, "x position gain, 1/s"),
        _f("posCtlPid.yKp", 2.0, "y position gain, 1/s"),
        _f("posCtlPid.zKp", 2.0, "z position gain, 1/s"),
        _f("posCtlPid.xyVelMax", 1.0, "horizontal speed limit, m/s", 0.05, 5.0),
        _f("posCtlPid.zVelMax", 1.0, "vertical speed limit, m/s", 0.05, 5.0),
        _f("locSrv.extPosStdDev", 0.01, "external position std dev, m", 1e-4, 10.0),
        _f("locSrv.extQuatStdDev", 0.045, "external attitude std dev, rad", 1e-4, 10.0),
        _f("pm.lowVoltage", 3.2, "low battery voltage, V", 2.5, 4.2),
        _f("pm.criticalLowVoltage", 3.0, "critical battery voltage, V", 2.5, 4.2),
        _i("firmware.revision0", ParamType.U32, 0x2A18FC29, "firmware git revision", True),
        _i("firmware.modified", u8, 0, "firmware built from a modified tree", read_only=True),
        _i("cpu.flash", u16, 1024, "flash size, kB", read_only=True),
    ]
