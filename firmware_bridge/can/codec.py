"""Pure decoding of DroneCAN ``uavcan.equipment.range_sensor.Measurement`` into beams.

``beam_orientation_in_body_frame`` is a CoarseOrientation: fixed-axis roll, pitch, yaw as
signed 5-bit integers in units of pi/12, in the FRD body frame (x forward, y right, z down),
so a yaw of +6 (90 deg) points right. Our body frame is FLU, so a horizontal beam's FLU angle
is minus its FRD yaw. Beams pitched by more than 15 degrees (up / down sensors) are not part
of the horizontal scan. ``reading_type`` TOO_FAR means nothing within range (inf here);
TOO_CLOSE and UNDEFINED give an invalid reading (nan).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from flightstack.core.frames import wrap_angle

ANGLE_UNIT_RAD = math.pi / 12.0
HORIZONTAL_LIMIT_RAD = math.radians(15.0)
READING_UNDEFINED, READING_VALID, READING_TOO_CLOSE, READING_TOO_FAR = 0, 1, 2, 3


@dataclass(frozen=True, slots=True)
class Beam:
    """One decoded reading.

    Attributes:
        sensor_id: The Measurement's ``sensor_id``.
        angle_rad: FLU body angle of a horizontal beam, rad; None for up / down beams.
        reading_m: Distance, m; inf when nothing is in range, nan when invalid.
        received_s: When it was received (the source's clock), s.
    """

    sensor_id: int
    angle_rad: float | None
    reading_m: float
    received_s: float


def beam_angle_rad(rpy_units: Sequence[int]) -> float | None:
    """FLU angle of a beam from its FRD CoarseOrientation (None if not horizontal)."""
    if len(rpy_units) != 3:
        return None
    pitch = rpy_units[1] * ANGLE_UNIT_RAD
    if abs(pitch) > HORIZONTAL_LIMIT_RAD:
        return None
    return wrap_angle(-rpy_units[2] * ANGLE_UNIT_RAD)


def reading_m(reading_type: int, range_m: float) -> float:
    """Distance of a reading: the range if valid, inf if too far, nan otherwise."""
    if reading_type == READING_VALID and math.isfinite(range_m) and range_m >= 0.0:
        return float(range_m)
    if reading_type == READING_TOO_FAR:
        return math.inf
    return math.nan


def decode(
    sensor_id: int,
    rpy_units: Sequence[int],
    orientation_defined: bool,
    reading_type: int,
    range_m: float,
    received_s: float,
    fallback_angles: Mapping[int, float],
) -> Beam:
    """A ``Beam`` from Measurement fields; without an orientation, ``fallback_angles`` says."""
    angle = beam_angle_rad(rpy_units) if orientation_defined else fallback_angles.get(sensor_id)
    return Beam(sensor_id, angle, reading_m(reading_type, range_m), received_s)
