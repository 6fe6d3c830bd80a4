"""Pure conversions of the Crazyflie bridge: log-block packing and log values -> our types.

Log blocks: a CRTP log-data packet carries at most 26 bytes of values (``LogConfig.MAX_LEN``),
so the variables are packed into blocks first-fit, FP16 where the precision allows it
(attitude in degrees, velocities, battery voltage) and float for positions.

Frames: the Crazyflie world frame is the mocap frame we fly in (x, y, z up; we treat it as
ENU), body axes are FLU, ``stateEstimate.yaw`` and ``roll`` are degrees counter-clockwise as
usual, but ``stateEstimate.pitch`` has the firmware's legacy inverted sign (nose-up positive;
``kalman_core.c``: ``.pitch = -pitch``), so it is negated here. Multi-ranger ``range.*`` values
are uint16 mm; >= 8000 mm means nothing in range (cflib's ``Multiranger`` does the same).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from flightstack.core.types import Pose, RangeScan, Twist
from flightstack.transport.vehicle import BatteryLevel, BatteryState, FlightPhase, VehicleState

MAX_LOG_BYTES = 26
LOG_SIZES: dict[str, int] = {
    "uint8_t": 1,
    "uint16_t": 2,
    "uint32_t": 4,
    "int8_t": 1,
    "int16_t": 2,
    "int32_t": 4,
    "float": 4,
    "FP16": 2,
}
RANGE_NONE_MM = 8000

POSE_VARS: tuple[tuple[str, str], ...] = (
    ("stateEstimate.x", "float"),
    ("stateEstimate.y", "float"),
    ("stateEstimate.z", "float"),
    ("stateEstimate.yaw", "FP16"),
    ("stateEstimate.roll", "FP16"),
    ("stateEstimate.pitch", "FP16"),
    ("stateEstimate.vx", "FP16"),
    ("stateEstimate.vy", "FP16"),
    ("stateEstimate.vz", "FP16"),
)
STATUS_VARS: tuple[tuple[str, str], ...] = (
    ("supervisor.info", "uint16_t"),
    ("pm.vbat", "FP16"),
    ("pm.batteryLevel", "uint8_t"),
    ("pm.state", "int8_t"),
)
# The Kalman filter's position variance: it grows while no position measurement comes in
# (mocap lost) and the estimate is dead reckoning, which the pose alone cannot show. Logged
# at the pose's period, so a pose is withheld (or published again) within one period.
TRACKING_VARS: tuple[tuple[str, str], ...] = (
    ("kalman.varPX", "FP16"),
    ("kalman.varPY", "FP16"),
)
# (log variable, body-frame beam angle in rad), Multi-ranger deck (range.c).
RANGE_BEAMS: tuple[tuple[str, float], ...] = (
    ("range.front", 0.0),
    ("range.left", math.pi / 2.0),
    ("range.back", math.pi),
    ("range.right", -math.pi / 2.0),
)
RANGE_VARS: tuple[tuple[str, str], ...] = (
    *((name, "uint16_t") for name, _ in RANGE_BEAMS),
    ("range.zrange", "uint16_t"),
)

SUPERVISOR_BITS = {
    0: "can be armed",
    1: "armed",
    2: "auto-armed",
    3: "can fly",
    4: "flying",
    5: "tumbled",
    6: "locked",
    7: "crashed",
    8: "HL control active",
    9: "HL trajectory finished",
    10: "HL control disabled",
}
BIT_CAN_ARM, BIT_ARMED, BIT_CAN_FLY, BIT_FLYING = 0, 1, 3, 4
BIT_TUMBLED, BIT_LOCKED, BIT_CRASHED, BIT_HL_ACTIVE = 5, 6, 7, 8


MAX_LOG_VARS = 9
"""Variables per block: the create-block request (2 bytes + 3 per variable) fits one
30-byte CRTP payload only up to 9 (a tenth made the emulator answer EINVAL)."""


def pack_blocks(
    variables: Sequence[tuple[str, str]],
    max_bytes: int = MAX_LOG_BYTES,
    max_vars: int = MAX_LOG_VARS,
) -> list[list[tuple[str, str]]]:
    """Split ``(name, fetch type)`` variables, in order, into blocks (first fit).

    A block holds at most ``max_bytes`` of values and ``max_vars`` variables.

    Raises:
        ValueError: A fetch type is unknown or larger than a block.
    """
    blocks: list[list[tuple[str, str]]] = []
    used: list[int] = []
    for name, fetch in variables:
        size = LOG_SIZES.get(fetch)
        if size is None or size > max_bytes:
            raise ValueError(f"log variable {name}: bad fetch type {fetch!r}")
        for i, block in enumerate(blocks):
            if used[i] + size <= max_bytes and len(block) < max_vars:
                block.append((name, fetch))
                used[i] += size
                break
        else:
            blocks.append([(name, fetch)])
            used.append(size)
    return blocks


def block_bytes(block: Sequence[tuple[str, str]]) -> int:
    """Payload bytes of one block."""
    return sum(LOG_SIZES[fetch] for _, fetch in block)


class TickUnwrapper:
    """Unwraps the 24-bit millisecond tick of CRTP log data into seconds."""

    _WRAP = 1 << 24

    def __init__(self) -> None:
        self._last_raw: int | None = None
        self._base = 0

    def seconds(self, raw_ms: int) -> float:
        """Vehicle time of a raw tick, s."""
        if self._last_raw is not None and raw_ms < self._last_raw - self._WRAP // 2:
            self._base += self._WRAP
        self._last_raw = raw_ms
        return (self._base + raw_ms) / 1000.0


def position_tracked(v: dict[str, float], max_var_m2: float) -> bool | None:
    """Whether the estimate's horizontal position variance is within ``max_var_m2``.

    Returns:
        None when ``v`` carries no variance (another block, or a firmware without them).
    """
    if "kalman.varPX" not in v or "kalman.varPY" not in v:
        return None
    var = max(float(v["kalman.varPX"]), float(v["kalman.varPY"]))
    return math.isfinite(var) and var <= max_var_m2


def pose_from_log(v: Mapping[str, float], t_s: float) -> Pose:
    """Pose (ENU, rad) from ``stateEstimate`` values (m, degrees, legacy pitch sign)."""
    return Pose(
        float(v["stateEstimate.x"]),
        float(v["stateEstimate.y"]),
        float(v["stateEstimate.z"]),
        math.radians(v["stateEstimate.yaw"]),
        math.radians(v["stateEstimate.roll"]),
        -math.radians(v["stateEstimate.pitch"]),
        t_s,
    )


def twist_from_log(v: Mapping[str, float], t_s: float) -> Twist:
    """Velocity (ENU) from ``stateEstimate.v*`` (m/s)."""
    return Twist(
        float(v["stateEstimate.vx"]), float(v["stateEstimate.vy"]), float(v["stateEstimate.vz"]),
        timestamp_s=t_s,
    )  # fmt: skip


def beam_m(raw_mm: float) -> float:
    """One Multi-ranger reading in metres; inf when nothing is in range."""
    return math.inf if raw_mm >= RANGE_NONE_MM else raw_mm / 1000.0


def scan_from_log(v: Mapping[str, float], t_s: float, max_range_m: float) -> RangeScan | None:
    """The horizontal beams present in ``v`` as a body-frame scan (None if none present)."""
    beams = [(angle, beam_m(v[name])) for name, angle in RANGE_BEAMS if name in v]
    if not beams:
        return None
    angles, readings = zip(*beams, strict=True)
    return RangeScan.from_readings(angles, readings, max_range_m, timestamp_s=t_s)


def battery_from_log(
    v: Mapping[str, float], t_s: float, low_v: float, critical_v: float
) -> BatteryState | None:
    """Battery from ``pm.*`` (pm.state 3 = low power, 4 = shutdown)."""
    if "pm.vbat" not in v:
        return None
    volts = float(v["pm.vbat"])
    pm_state = int(v.get("pm.state", 0))
    level = BatteryLevel.OK
    if volts < critical_v or pm_state == 4:
        level = BatteryLevel.CRITICAL
    elif volts < low_v or pm_state == 3:
        level = BatteryLevel.LOW
    pct = v.get("pm.batteryLevel")
    frac = None if pct is None else max(0.0, min(1.0, float(pct) / 100.0))
    return BatteryState(volts, frac, level, t_s)


def has_bit(bits: int, bit: int) -> bool:
    """True when ``bit`` is set in the supervisor bitfield."""
    return bool((bits >> bit) & 1)


def describe_bits(bits: int) -> str:
    """Comma-separated names of the set supervisor bits ("none" if none)."""
    names = [name for bit, name in SUPERVISOR_BITS.items() if has_bit(bits, bit)]
    return ", ".join(names) if names else "none"


@dataclass(frozen=True, slots=True)
class Supervisor:
    """A decoded supervisor bitfield."""

    bits: int

    def state(self, streaming: bool, t_s: float) -> VehicleState:
        """Our VehicleState of this bitfield (mode: HL, OFFBOARD, LOCKED, CRASHED or IDLE)."""
        bits = self.bits
        mode = "IDLE"
        if has_bit(bits, BIT_CRASHED):
            mode = "CRASHED"
        elif has_bit(bits, BIT_LOCKED) or has_bit(bits, BIT_TUMBLED):
            mode = "LOCKED"
        elif has_bit(bits, BIT_HL_ACTIVE):
            mode = "HL"
        elif streaming:
            mode = "OFFBOARD"
        phase = FlightPhase.IN_AIR if has_bit(bits, BIT_FLYING) else FlightPhase.ON_GROUND
        return VehicleState(
            has_bit(bits, BIT_ARMED), phase, mode, t_s, can_arm=has_bit(bits, BIT_CAN_ARM)
        )
