"""The compiled step of a motor-driven airframe: ``sim_hil.dynamics`` without its controller.

When a real autopilot flies our physics (ArduPilot's JSON interface, ``sim_hil.json_physics``),
the autopilot's own mixer decides each motor's thrust; the emulator's attitude and rate loops
must stay out of the way. ``advance_motors`` integrates the same rigid body, ground contact and
pole collisions as ``sim_hil._kernel.advance_kernel`` (it calls the same compiled functions),
but tracks four commanded motor thrusts instead of an attitude command, and then writes what an
IMU and a navigation truth source see, in ArduPilot's frames, into ``sense``.

Array layouts: ``s``, ``p``, ``c`` and ``out`` as in ``sim_hil._kernel`` (only the wind
``c[7:10]`` and the thrust scale ``c[10]`` of ``c`` are read); ``motors`` (4) commanded thrusts
at the battery's reference voltage, N, in the kernel's motor order (0 front-right,
1 back-right, 2 back-left, 3 front-left); ``sense`` (``SENSE_SIZE``): 0-2 gyro (rad/s, body
FRD), 3-5 specific force (m/s^2, body FRD: about (0, 0, -9.81) at rest), 6-8 position (m,
NED), 9-11 velocity (m/s, NED), 12-14 roll, pitch, yaw (rad, NED/FRD Z-Y-X Euler).

The yaw torque sign of each motor comes from ``p[6]`` (``k_yaw``): ArduPilot's quad X spins
front-right and back-left counter-clockwise seen from above, the opposite of the emulated
firmware's layout, so ``sim_hil.json_physics`` packs ``-k_yaw`` there.
"""

from __future__ import annotations

import math
from typing import Final

from flightstack.core.types import FloatArray
from sim_hil._kernel import (
    EVENT_GROUND,
    EVENT_POLE,
    _compile,
    _ground_contact,
    _pole_hit,
    _record,
    _rigid_body_step,
)

SENSE_SIZE: Final[int] = 15
_HALF_PI: Final[float] = 0.5 * math.pi


@_compile
def _sense(s: FloatArray, p: FloatArray, v0: FloatArray, span_s: float, sense: FloatArray) -> None:
    """IMU and truth in ArduPilot's frames after a step of ``span_s`` from velocity ``v0``."""
    qx, qy, qz, qw = s[6], s[7], s[8], s[9]
    r00 = 1.0 - 2.0 * (qy * qy + qz * qz)
    r01 = 2.0 * (qx * qy - qz * qw)
    r02 = 2.0 * (qx * qz + qy * qw)
    r10 = 2.0 * (qx * qy + qz * qw)
    r11 = 1.0 - 2.0 * (qx * qx + qz * qz)
    r12 = 2.0 * (qy * qz - qx * qw)
    r20 = 2.0 * (qx * qz - qy * qw)
    r21 = 2.0 * (qy * qz + qx * qw)
    r22 = 1.0 - 2.0 * (qx * qx + qy * qy)
    # Specific force: the mean acceleration over the step minus gravity (ENU), in body FLU.
    inv = 1.0 / span_s if span_s > 0.0 else 0.0
    ax, ay = (s[3] - v0[0]) * inv, (s[4] - v0[1]) * inv
    az = (s[5] - v0[2]) * inv + p[1]
    fx = r00 * ax + r10 * ay + r20 * az
    fy = r01 * ax + r11 * ay + r21 * az
    fz = r02 * ax + r12 * ay + r22 * az
    # FLU -> FRD negates y and z; ENU -> NED swaps x and y and negates z.
    sense[0], sense[1], sense[2] = s[10], -s[11], -s[12]
    sense[3], sense[4], sense[5] = fx, -fy, -fz
    sense[6], sense[7], sense[8] = s[1], s[0], -s[2]
    sense[9], sense[10], sense[11] = s[4], s[3], -s[5]
    roll = math.atan2(2.0 * (qw * qx + qy * qz), 1.0 - 2.0 * (qx * qx + qy * qy))
    sinp = 2.0 * (qw * qy - qz * qx)
    sinp = -1.0 if sinp < -1.0 else (1.0 if sinp > 1.0 else sinp)
    yaw_ned = _HALF_PI - math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    yaw_ned = (yaw_ned + math.pi) % (2.0 * math.pi) - math.pi
    sense[12], sense[13], sense[14] = roll, -math.asin(sinp), yaw_ned


@_compile
def advance_motors(
    s: FloatArray,
    p: FloatArray,
    c: FloatArray,
    motors: FloatArray,
    poles: FloatArray,
    n_steps: int,
    out: FloatArray,
    v0: FloatArray,
    sense: FloatArray,
) -> int:
    """Advance ``n_steps`` physics steps towards the commanded thrusts; fill ``sense``.

    Returns:
        The first crash event code of the interval (0 = none); ``out`` describes it.
    """
    event = 0
    alpha = p[8]
    scale = c[10]
    f_max = p[7] * scale
    v0[0], v0[1], v0[2] = s[3], s[4], s[5]
    for step in range(n_steps):
        for i in range(4):
            target = 0.0 if s[18] > 0.5 else min(max(motors[i] * scale, 0.0), f_max)
            s[13 + i] += (target - s[13 + i]) * alpha
        _rigid_body_step(s, p, c)
        speed = math.sqrt(s[3] * s[3] + s[4] * s[4] + s[5] * s[5])
        impact = _ground_contact(s, p)
        if s[18] > 0.5:
            continue
        hit = _pole_hit(s, p, poles)
        if hit >= 0:
            _record(out, s, EVENT_POLE, hit, speed, step)
            s[18] = 1.0
            s[3] = 0.0  # stopped by the pole; it then falls
            s[4] = 0.0
            event = EVENT_POLE
        elif impact > p[13]:
            _record(out, s, EVENT_GROUND, -1, impact, step)
            s[18] = 1.0
            event = EVENT_GROUND
    _sense(s, p, v0, n_steps * p[24], sense)
    return event
