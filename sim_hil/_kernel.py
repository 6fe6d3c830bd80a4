"""The compiled inner loop of ``sim_hil.dynamics``: rate/attitude control, mixer, rigid body.

Everything here works on flat float64 arrays with scalar arithmetic so that numba compiles it
to a tight loop (``cache=True`` keeps the machine code between runs). Without numba the same
function runs as plain Python, much slower but identical in result.

Array layouts (indices are part of the contract with ``dynamics.py``):

* state ``s`` (``STATE_SIZE``): 0-2 position (m, ENU), 3-5 velocity (m/s, ENU), 6-9 attitude
  quaternion (x, y, z, w; body FLU -> world), 10-12 body rates p, q, r (rad/s), 13-16 motor
  thrusts (N), 17 on-ground flag, 18 crashed flag.
* ``ctl`` (3): integrals of the body-rate errors (rad).
* params ``p`` (``PARAM_SIZE``): mass, g, Ixx, Iyy, Izz, arm lever (arm / sqrt 2), k_yaw,
  f_max, motor lag factor alpha, drag xy, drag z, rotational drag, radius, crash speed,
  att kp rp, att kp yaw, rate kp rp, rate kp yaw, rate ki, max rate rp, max rate yaw,
  pole radius, pole z min, pole z max, dt.
* command ``c`` (``CMD_SIZE``): roll, pitch, yaw, yaw-rate, thrust (N), yaw-rate-only flag,
  motors-on flag, wind x, y, z (m/s), thrust scale.
* out (``OUT_SIZE``): event code, pole index, speed (m/s), step index, x, y, z.

Motor layout (X, viewed from above, x forward, y left): 0 front-right, 1 back-right,
2 back-left, 3 front-left; motors 0 and 2 spin so that their reaction torque is +z.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, Final, TypeVar, cast

from flightstack.core.types import FloatArray

F = TypeVar("F", bound=Callable[..., Any])

try:  # numba is a core dependency; fall back to plain Python if it is missing or broken.
    from numba import njit as _njit

    def _compile(func: F) -> F:
        return cast(F, _njit(cache=True, nogil=True)(func))

except ImportError:  # pragma: no cover - exercised only without numba

    def _compile(func: F) -> F:
        return func


STATE_SIZE: Final[int] = 19
PARAM_SIZE: Final[int] = 25
CMD_SIZE: Final[int] = 11
OUT_SIZE: Final[int] = 7
EVENT_NONE: Final[int] = 0
EVENT_POLE: Final[int] = 1
EVENT_GROUND: Final[int] = 2
_COS_60: Final[float] = 0.5
_I_ZONE: Final[float] = 1.0  # rad/s: rate errors beyond this are not integrated
_I_LIMIT: Final[float] = 0.2  # rad: clamp of each rate-error integral
_GROUND_FRICTION_RATE: Final[float] = 25.0  # 1/s, horizontal speed decay while on the ground


def _clamp(v: float, lo: float, hi: float) -> float:
    return lo if v < lo else (hi if v > hi else v)


_clamp_c = _compile(_clamp)


@_compile
def _mix(
    thrust: float, tx: float, ty: float, tz: float, lever: float, k_yaw: float, f_max: float
) -> tuple[float, float, float, float]:
    """Motor thrusts for a collective thrust and body torques, attitude first when saturated."""
    base = 0.25 * thrust
    ax = 0.25 * tx / lever
    ay = 0.25 * ty / lever
    az = 0.25 * tz / k_yaw
    # Differential parts per motor: tau_x = lever*(-f0-f1+f2+f3), tau_y = lever*(-f0+f1+f2-f3).
    d0 = -ax - ay + az
    d1 = -ax + ay - az
    d2 = ax + ay + az
    d3 = ax - ay - az
    lo = min(min(d0, d1), min(d2, d3))
    hi = max(max(d0, d1), max(d2, d3))
    spread = hi - lo
    if spread > f_max:
        k = f_max / spread
        d0, d1, d2, d3, lo, hi = d0 * k, d1 * k, d2 * k, d3 * k, lo * k, hi * k
    base = _clamp_c(base, -lo, f_max - hi)  # non-empty: the spread now fits in [0, f_max]
    f0 = _clamp_c(base + d0, 0.0, f_max)
    f1 = _clamp_c(base + d1, 0.0, f_max)
    f2 = _clamp_c(base + d2, 0.0, f_max)
    f3 = _clamp_c(base + d3, 0.0, f_max)
    return f0, f1, f2, f3


@_compile
def _attitude_rates(s: FloatArray, p: FloatArray, c: FloatArray) -> tuple[float, float, float]:
    """Desired body rates from the attitude error (P on Z-Y-X Euler angles)."""
    qx, qy, qz, qw = s[6], s[7], s[8], s[9]
    roll = math.atan2(2.0 * (qw * qx + qy * qz), 1.0 - 2.0 * (qx * qx + qy * qy))
    sinp = _clamp_c(2.0 * (qw * qy - qz * qx), -1.0, 1.0)
    pitch = math.asin(sinp)
    yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    max_rp, max_y = p[19], p[20]
    p_des = _clamp_c(p[14] * (c[0] - roll), -max_rp, max_rp)
    q_des = _clamp_c(p[14] * (c[1] - pitch), -max_rp, max_rp)
    r_des = c[3]
    if c[5] < 0.5:
        e_yaw = (c[2] - yaw + math.pi) % (2.0 * math.pi) - math.pi
        r_des += p[15] * e_yaw
    r_des = _clamp_c(r_des, -max_y, max_y)
    return p_des, q_des, r_des


@_compile
def _motor_commands(
    s: FloatArray, ctl: FloatArray, p: FloatArray, c: FloatArray, f_max: float
) -> tuple[float, float, float, float]:
    """Rate loop + mixer: commanded motor thrusts for this physics step."""
    dt = p[24]
    p_des, q_des, r_des = _attitude_rates(s, p, c)
    ep, eq, er = p_des - s[10], q_des - s[11], r_des - s[12]
    ki = p[18]
    if s[17] > 0.5:  # on the ground: no integration (the airframe cannot rotate)
        ctl[0] = 0.0
        ctl[1] = 0.0
        ctl[2] = 0.0
    else:
        # Conditional integration (anti-windup): only near the setpoint, clamped.
        if abs(ep) < _I_ZONE:
            ctl[0] = _clamp_c(ctl[0] + ep * dt, -_I_LIMIT, _I_LIMIT)
        if abs(eq) < _I_ZONE:
            ctl[1] = _clamp_c(ctl[1] + eq * dt, -_I_LIMIT, _I_LIMIT)
        if abs(er) < _I_ZONE:
            ctl[2] = _clamp_c(ctl[2] + er * dt, -_I_LIMIT, _I_LIMIT)
    ixx, iyy, izz = p[2], p[3], p[4]
    wp, wq, wr = s[10], s[11], s[12]
    # Torques: inertia * (P + I on rate error) plus the gyroscopic term w x Iw.
    tx = ixx * (p[16] * ep + ki * ctl[0]) + (izz - iyy) * wq * wr
    ty = iyy * (p[16] * eq + ki * ctl[1]) + (ixx - izz) * wr * wp
    tz = izz * (p[17] * er + ki * ctl[2]) + (iyy - ixx) * wp * wq
    return _mix(max(c[4], 0.0), tx, ty, tz, p[5], p[6], f_max)


@_compile
def _rigid_body_step(s: FloatArray, p: FloatArray, c: FloatArray) -> None:
    """Integrate velocity, position, rates and attitude over one step (semi-implicit Euler)."""
    dt, m, g = p[24], p[0], p[1]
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
    f0, f1, f2, f3 = s[13], s[14], s[15], s[16]
    thrust = f0 + f1 + f2 + f3
    # Air-relative velocity in body axes, linear drag there, back to world.
    ux, uy, uz = s[3] - c[7], s[4] - c[8], s[5] - c[9]
    bx = r00 * ux + r10 * uy + r20 * uz
    by = r01 * ux + r11 * uy + r21 * uz
    bz = r02 * ux + r12 * uy + r22 * uz
    dbx, dby, dbz = -p[9] * bx, -p[9] * by, thrust - p[10] * bz
    s[3] += (r00 * dbx + r01 * dby + r02 * dbz) / m * dt
    s[4] += (r10 * dbx + r11 * dby + r12 * dbz) / m * dt
    s[5] += ((r20 * dbx + r21 * dby + r22 * dbz) / m - g) * dt
    s[0] += s[3] * dt
    s[1] += s[4] * dt
    s[2] += s[5] * dt
    lever, k_yaw, kr = p[5], p[6], p[11]
    ixx, iyy, izz = p[2], p[3], p[4]
    wp, wq, wr = s[10], s[11], s[12]
    tx = lever * (-f0 - f1 + f2 + f3) - kr * wp
    ty = lever * (-f0 + f1 + f2 - f3) - kr * wq
    tz = k_yaw * (f0 - f1 + f2 - f3) - kr * wr
    s[10] += (tx - (izz - iyy) * wq * wr) / ixx * dt
    s[11] += (ty - (ixx - izz) * wr * wp) / iyy * dt
    s[12] += (tz - (iyy - ixx) * wp * wq) / izz * dt
    wp, wq, wr = s[10], s[11], s[12]
    nx = qx + 0.5 * dt * (qw * wp + qy * wr - qz * wq)
    ny = qy + 0.5 * dt * (qw * wq + qz * wp - qx * wr)
    nz = qz + 0.5 * dt * (qw * wr + qx * wq - qy * wp)
    nw = qw - 0.5 * dt * (qx * wp + qy * wq + qz * wr)
    norm = math.sqrt(nx * nx + ny * ny + nz * nz + nw * nw)
    s[6], s[7], s[8], s[9] = nx / norm, ny / norm, nz / norm, nw / norm


@_compile
def _ground_contact(s: FloatArray, p: FloatArray) -> float:
    """Resolve contact with the ground at z = 0; return the impact speed (0 if none)."""
    if s[2] > 0.0:
        s[17] = 0.0
        return 0.0
    impact = -s[5] if s[5] < 0.0 else 0.0
    speed = math.sqrt(s[3] * s[3] + s[4] * s[4] + s[5] * s[5])
    s[2] = 0.0
    if s[5] < 0.0:
        s[5] = 0.0
    decay = math.exp(-_GROUND_FRICTION_RATE * p[24])
    s[3] *= decay
    s[4] *= decay
    # Resting on its feet: level the attitude, keep the heading.
    qx, qy, qz, qw = s[6], s[7], s[8], s[9]
    yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    tilt_cos = 1.0 - 2.0 * (qx * qx + qy * qy)
    s[6], s[7], s[8], s[9] = 0.0, 0.0, math.sin(0.5 * yaw), math.cos(0.5 * yaw)
    s[10] = 0.0
    s[11] = 0.0
    s[12] *= decay
    was_on_ground = s[17] > 0.5
    s[17] = 1.0
    if was_on_ground:
        return 0.0
    if tilt_cos < _COS_60 and speed > 0.5:
        return max(speed, float(p[13]) + 1e-6)  # landing on its side counts as a crash
    return impact


@_compile
def _pole_hit(s: FloatArray, p: FloatArray, poles: FloatArray) -> int:
    """Index of a pole the collision sphere touches, or -1."""
    r = p[12]
    if s[2] < p[22] - r or s[2] > p[23] + r:
        return -1
    reach = p[21] + r
    reach_sq = reach * reach
    x, y = s[0], s[1]
    for i in range(poles.shape[0]):
        dx = x - poles[i, 0]
        dy = y - poles[i, 1]
        if dx * dx + dy * dy < reach_sq:
            return i
    return -1


@_compile
def _record(out: FloatArray, s: FloatArray, code: int, index: int, speed: float, step: int) -> None:
    out[0], out[1], out[2], out[3] = float(code), float(index), speed, float(step + 1)
    out[4], out[5], out[6] = s[0], s[1], s[2]


@_compile
def advance_kernel(
    s: FloatArray,
    ctl: FloatArray,
    p: FloatArray,
    c: FloatArray,
    poles: FloatArray,
    n_steps: int,
    out: FloatArray,
) -> int:
    """Advance ``n_steps`` physics steps; return the first crash event code (0 = none)."""
    event = 0
    alpha = p[8]
    f_max = p[7] * c[10]
    for step in range(n_steps):
        if s[18] > 0.5 or c[6] < 0.5:
            m0 = m1 = m2 = m3 = 0.0
            ctl[0] = 0.0
            ctl[1] = 0.0
            ctl[2] = 0.0
        else:
            m0, m1, m2, m3 = _motor_commands(s, ctl, p, c, f_max)
        s[13] += (m0 - s[13]) * alpha
        s[14] += (m1 - s[14]) * alpha
        s[15] += (m2 - s[15]) * alpha
        s[16] += (m3 - s[16]) * alpha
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
    return event
