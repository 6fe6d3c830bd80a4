"""Physical and low-level-control parameters of the emulated quadrotors (``VehicleParams``).

Units are SI (kg, m, s, N, W); inertia is about the FLU body axes. ``sim_hil.dynamics`` packs
these into the compiled kernel's parameter array; ``sim_hil.flight_control`` reads the limits
and gains; the battery model reads ``battery``.

Parameter sets: ``VehicleParams.crazyflie()`` (Crazyflie 2.1 with a deck, about 32 g, 46 mm
arms, about 60 g of total thrust; inertia as identified by Förster, ETH 2015, scaled to the
deck mass) and ``VehicleParams.generic_quad()`` (a 1.5 kg, 450 mm quadrotor on 4S).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Final

from flightstack.core.errors import ConfigError
from sim_hil.battery import BatteryConfig

GRAVITY_M_S2: Final[float] = 9.80665
_MAY_BE_ZERO: Final[frozenset[str]] = frozenset(
    {"rot_drag_n_m_s", "rate_ki", "drag_xy_n_s_m", "drag_z_n_s_m"}
)


@dataclass(frozen=True)
class VehicleParams:
    """Physical and low-level-control parameters of a quadrotor.

    Attributes:
        name: Parameter-set name.
        mass_kg: Take-off mass, kg.
        arm_length_m: Centre-to-motor distance, m.
        inertia_kg_m2: Principal moments (Ixx, Iyy, Izz), kg m^2.
        max_thrust_per_motor_n: Rated maximum thrust of one motor at the battery's reference
            voltage, N.
        motor_time_constant_s: First-order lag of a motor's thrust, s.
        yaw_torque_per_thrust_m: Reaction torque per newton of thrust, N m / N.
        drag_xy_n_s_m: Linear drag along body x and y, N per m/s of air-relative speed.
        drag_z_n_s_m: Linear drag along body z, N per m/s.
        rot_drag_n_m_s: Rotational drag, N m per rad/s.
        radius_m: Radius of the collision sphere, m.
        crash_speed_m_s: Ground impacts faster than this are crashes, m/s.
        max_tilt_rad: Tilt limit the position controller respects, rad.
        max_rate_rp_rad_s: Roll/pitch rate limit, rad/s.
        max_rate_yaw_rad_s: Yaw rate limit, rad/s.
        att_kp_rp: Roll/pitch angle gain, (rad/s)/rad.
        att_kp_yaw: Yaw angle gain, (rad/s)/rad.
        rate_kp_rp: Roll/pitch rate gain, 1/s (angular acceleration per rate error).
        rate_kp_yaw: Yaw rate gain, 1/s.
        rate_ki: Rate integral gain, 1/s^2.
        hover_power_w: Electrical power drawn at hover, W (motors and avionics).
        avionics_power_w: Power drawn with the motors stopped, W.
        battery: The battery pack.
    """

    name: str
    mass_kg: float
    arm_length_m: float
    inertia_kg_m2: tuple[float, float, float]
    max_thrust_per_motor_n: float
    motor_time_constant_s: float
    yaw_torque_per_thrust_m: float
    drag_xy_n_s_m: float
    drag_z_n_s_m: float
    rot_drag_n_m_s: float
    radius_m: float
    crash_speed_m_s: float
    max_tilt_rad: float
    max_rate_rp_rad_s: float
    max_rate_yaw_rad_s: float
    att_kp_rp: float
    att_kp_yaw: float
    rate_kp_rp: float
    rate_kp_yaw: float
    rate_ki: float
    hover_power_w: float
    avionics_power_w: float
    battery: BatteryConfig = field(default_factory=BatteryConfig)

    def __post_init__(self) -> None:
        """Validate: every physical quantity finite and positive, thrust above weight."""
        for key, value in self.__dict__.items():
            if not isinstance(value, float) or (math.isfinite(value) and value > 0.0):
                continue
            if key in _MAY_BE_ZERO and math.isfinite(value) and value == 0.0:
                continue
            raise ConfigError(f"vehicle {self.name}: {key} must be finite and > 0")
        if len(self.inertia_kg_m2) != 3 or min(self.inertia_kg_m2) <= 0.0:
            raise ConfigError(f"vehicle {self.name}: inertia_kg_m2 needs 3 positive moments")
        if 4.0 * self.max_thrust_per_motor_n <= self.mass_kg * GRAVITY_M_S2:
            raise ConfigError(f"vehicle {self.name}: maximum thrust does not exceed the weight")
        if not self.max_tilt_rad < math.pi / 2.0:
            raise ConfigError(f"vehicle {self.name}: max_tilt_rad must be below pi/2")
        if self.avionics_power_w >= self.hover_power_w:
            raise ConfigError(f"vehicle {self.name}: avionics_power_w must be < hover_power_w")

    @property
    def weight_n(self) -> float:
        """Weight, N."""
        return self.mass_kg * GRAVITY_M_S2

    @property
    def max_total_thrust_n(self) -> float:
        """Rated total thrust of the four motors, N."""
        return 4.0 * self.max_thrust_per_motor_n

    @property
    def power_coefficient(self) -> float:
        """K in P_motors = k * sum(f_i^1.5), calibrated so hover draws ``hover_power_w``."""
        f_hover = self.weight_n / 4.0
        return (self.hover_power_w - self.avionics_power_w) / (4.0 * math.pow(f_hover, 1.5))

    @classmethod
    def crazyflie(cls) -> VehicleParams:
        """Crazyflie 2.1 with a Multi-ranger and flow deck (about 32 g, 60 g of thrust)."""
        return cls(
            name="crazyflie",
            mass_kg=0.032,
            arm_length_m=0.046,
            inertia_kg_m2=(1.657e-5, 1.666e-5, 2.926e-5),
            max_thrust_per_motor_n=0.060 * GRAVITY_M_S2 / 4.0,
            motor_time_constant_s=0.025,
            yaw_torque_per_thrust_m=0.005964552,
            drag_xy_n_s_m=0.008,
            drag_z_n_s_m=0.012,
            rot_drag_n_m_s=2.0e-6,
            radius_m=0.05,
            crash_speed_m_s=3.0,
            max_tilt_rad=math.radians(30.0),
            max_rate_rp_rad_s=math.radians(720.0),
            max_rate_yaw_rad_s=math.radians(200.0),
            att_kp_rp=9.0,
            att_kp_yaw=4.0,
            rate_kp_rp=22.0,
            rate_kp_yaw=10.0,
            rate_ki=20.0,
            hover_power_w=7.5,
            avionics_power_w=0.35,
            battery=BatteryConfig.crazyflie(),
        )

    @classmethod
    def generic_quad(cls) -> VehicleParams:
        """A generic 1.5 kg quadrotor (450 mm frame, 4S 5000 mAh, thrust-to-weight 2)."""
        return cls(
            name="generic",
            mass_kg=1.5,
            arm_length_m=0.225,
            inertia_kg_m2=(0.029, 0.029, 0.055),
            max_thrust_per_motor_n=7.5,
            motor_time_constant_s=0.04,
            yaw_torque_per_thrust_m=0.016,
            drag_xy_n_s_m=0.25,
            drag_z_n_s_m=0.35,
            rot_drag_n_m_s=1.0e-3,
            radius_m=0.30,
            crash_speed_m_s=3.0,
            max_tilt_rad=math.radians(30.0),
            max_rate_rp_rad_s=math.radians(360.0),
            max_rate_yaw_rad_s=math.radians(120.0),
            att_kp_rp=6.0,
            att_kp_yaw=2.5,
            rate_kp_rp=14.0,
            rate_kp_yaw=10.0,
            rate_ki=10.0,
            hover_power_w=190.0,
            avionics_power_w=4.0,
            battery=BatteryConfig.generic_4s(),
        )

    @classmethod
    def for_name(cls, name: str) -> VehicleParams:
        """``crazyflie`` or ``generic``; raise ``ConfigError`` otherwise."""
        if name == "crazyflie":
            return cls.crazyflie()
        if name in ("generic", "generic_quad"):
            return cls.generic_quad()
        raise ConfigError(f"unknown vehicle {name!r}; expected crazyflie or generic")


__all__ = ["GRAVITY_M_S2", "VehicleParams"]
