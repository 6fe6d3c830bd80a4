"""Our world and dynamics as the physics of a real autopilot (ArduPilot's ``--model JSON``).

``JsonPhysics.frame(packet)`` is one lockstep frame: the servo outputs of ArduCopter's quad X
(``sim_hil.json_protocol``) set the four motor thrusts of the 6-DoF airframe
(``sim_hil.dynamics``, the same rigid body, drag, wind, ground and pole collisions the
emulated autopilot flies), the physics advances one frame (``1 / frame_rate`` of vehicle
time, in whole kernel steps of at most 1 ms), and the reply carries the IMU, the NED truth
and the six rangefinder beams (``rng_1..rng_6``: front, left, back, right, up, down; the
``RangeSampler`` of ``serve``, faults included, sampled on the vehicle clock).

Around it, as in ``sim_hil.simulator``: the battery (its thrust factor scales the motors),
the wind field, the mocap system (frames handed to ``add_mocap_listener`` listeners, e.g. the
UDP mocap stream the flight stack relays to ArduPilot's external-navigation input), and the
ground-truth record (``ground_truth()``, same format as ``Simulator.ground_truth``; "armed"
is read off the motor outputs, which ArduPilot spins above their minimum when armed).

The world frame is ArduPilot's local frame: position (x east, y north, z up) is sent as
(north, east, down) = (y, x, -z) from the world origin, so the flight stack's map, the mocap
frames and ArduPilot's LOCAL_POSITION_NED all share one origin.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import numpy as np

from flightstack.core.errors import ConfigError
from sim_hil._kernel import CMD_SIZE, OUT_SIZE
from sim_hil._motor_kernel import SENSE_SIZE, advance_motors
from sim_hil.battery import Battery
from sim_hil.dynamics import (
    CollisionEvent,
    Multirotor,
    RigidBodyState,
    collision_event,
)
from sim_hil.fault_models import WindField
from sim_hil.faults import FaultConfig
from sim_hil.json_protocol import MotorMap, ServoPacket, encode_sensors
from sim_hil.sensors import MultiRanger, MultiRangerConfig
from sim_hil.simulator import GROUND_TRUTH_FORMAT, GROUND_TRUTH_VERSION
from sim_hil.vehicle_params import VehicleParams
from sim_hil.vehicle_sensors import (
    MocapConfig,
    MocapSample,
    MocapSystem,
    RangeSampler,
    RangeSamplerConfig,
)
from sim_hil.world import World

AUTOPILOT_NAME: Final[str] = "arducopter-sitl"
_MIN_KERNEL_RATE_HZ: Final[float] = 1000.0
_NO_RETURN_MARGIN_M: Final[float] = 0.05


@dataclass(frozen=True)
class PhysicsConfig:
    """What the JSON physics simulates around the autopilot.

    Attributes:
        vehicle: Airframe (``generic``: the 1.5 kg quad; ``crazyflie``).
        profile: Sensor profile of the rangefinder model.
        thrust_expo: ``MOT_THST_EXPO`` of the autopilot's parameters (the motor model).
        mocap: The mocap system; the fault file's loss windows and dropouts add to it.
        ranges: Range sensors fitted and their rate (the lidar is not sent: six beams only).
        faults: Wind, sensor, mocap and battery faults (link faults do not apply: the link is
            the autopilot's own).
        trajectory_rate_hz: Ground-truth trajectory rate, Hz.
        housekeeping_period_s: Battery and wind update period, s.
    """

    vehicle: str = "generic"
    profile: str = "default"
    thrust_expo: float = 0.65
    mocap: MocapConfig = field(default_factory=MocapConfig)
    ranges: RangeSamplerConfig = field(default_factory=RangeSamplerConfig)
    faults: FaultConfig = field(default_factory=FaultConfig)
    trajectory_rate_hz: float = 20.0
    housekeeping_period_s: float = 0.005

    def __post_init__(self) -> None:
        """Validate."""
        VehicleParams.for_name(self.vehicle)
        if not 0.1 <= self.trajectory_rate_hz <= 1000.0:
            raise ConfigError("trajectory_rate_hz must be in [0.1, 1000]")
        if not 0.0 < self.housekeeping_period_s <= 0.05:
            raise ConfigError("housekeeping_period_s must be in (0, 0.05] s")


def with_mocap_faults(m: MocapConfig, faults: FaultConfig) -> MocapConfig:
    """The mocap system with the fault file's extra dropouts, latency and loss windows."""
    f = faults.mocap
    drop = 1.0 - (1.0 - m.dropout_fraction) * (1.0 - f.dropout_pct / 100.0)
    return dataclasses.replace(
        m,
        dropout_fraction=min(drop, 0.99),
        latency_s=m.latency_s + f.extra_latency_s,
        loss_windows=m.loss_windows + f.loss_windows,
    )


class MotorDrivenMultirotor(Multirotor):
    """``Multirotor`` whose motors follow commanded thrusts (no emulated attitude control).

    ``k_yaw`` is negated for the kernel: ArduPilot's quad X spins the front-right and
    back-left propellers counter-clockwise, so their reaction torque yaws the body clockwise
    seen from above (``sim_hil._motor_kernel``).
    """

    def __init__(self, params: VehicleParams, world: World, physics_rate_hz: float) -> None:
        super().__init__(params, world.poles_xy, world.pole_radius_m,
                         (world.pole_z_min_m, world.pole_z_max_m), physics_rate_hz,
                         world.start)  # fmt: skip
        self._p_ap = self._p.copy()
        self._p_ap[6] = -self._p[6]
        self._motor_cmd = np.zeros(4)
        self._v0 = np.zeros(3)
        self.sense = np.zeros(SENSE_SIZE)
        self._c_ap = np.zeros(CMD_SIZE)
        self._out_ap = np.zeros(OUT_SIZE)

    def advance_motors(
        self,
        thrusts_n: tuple[float, float, float, float],
        until_s: float,
        wind_m_s: tuple[float, float, float],
        thrust_scale: float,
    ) -> CollisionEvent | None:
        """Integrate to ``until_s`` towards ``thrusts_n`` (kernel motor order, N); fill ``sense``.

        Returns:
            The crash of the interval, or None.
        """
        n = math.floor(until_s / self.dt_s + 1e-6) - self._steps
        if n <= 0:
            return None
        m, c = self._motor_cmd, self._c_ap
        m[0], m[1], m[2], m[3] = thrusts_n
        c[7], c[8], c[9] = wind_m_s
        c[10] = thrust_scale
        start = self._steps
        code = advance_motors(self._s, self._p_ap, c, m, self._poles, n, self._out_ap,
                              self._v0, self.sense)  # fmt: skip
        self._steps += n
        return collision_event(code, self._out_ap, start, self.dt_s)


class JsonPhysics:
    """One airframe in one world, stepped by an autopilot's servo packets.

    Args:
        world: The forest.
        config: What to simulate.
        rng: The only source of randomness (mocap, ranges, wind get child generators).
    """

    def __init__(
        self,
        world: World,
        config: PhysicsConfig | None = None,
        rng: np.random.Generator | None = None,
    ) -> None:
        self.world = world
        self.config = cfg = config if config is not None else PhysicsConfig()
        r_mocap, r_ranges, r_wind = (rng if rng is not None else np.random.default_rng(0)).spawn(3)
        self.vehicle = VehicleParams.for_name(cfg.vehicle)
        soc = cfg.faults.battery.initial_soc
        b = self.vehicle.battery
        self.battery = Battery(b if soc is None else dataclasses.replace(b, initial_soc=soc))
        self.motors = MotorMap(self.vehicle.max_thrust_per_motor_n, thrust_expo=cfg.thrust_expo)
        self.mocap = MocapSystem(with_mocap_faults(cfg.mocap, cfg.faults), r_mocap)
        mr_config = MultiRangerConfig.for_profile(cfg.profile)
        self.max_range_m = mr_config.max_range_m
        ranges_cfg = dataclasses.replace(cfg.ranges, lidar=False)
        self.ranges = RangeSampler(world, ranges_cfg, r_ranges, MultiRanger(mr_config), None,
                                   cfg.faults.multiranger)  # fmt: skip
        self.wind = WindField(cfg.faults.wind, r_wind)
        self.dynamics: MotorDrivenMultirotor | None = None
        self.collisions: list[CollisionEvent] = []
        self.events: list[tuple[float, int, str]] = []
        self.frames = 0
        self.resends = 0
        self._t = 0.0
        self._frame_count: int | None = None
        self._reply = b""
        self._rng_m = [self.no_return_m] * 6
        self._wind_now = (0.0, 0.0, 0.0)
        self._next_house_s = 0.0
        self._last_house_s = 0.0
        self._next_traj_s = 0.0
        self._trajectory: list[tuple[float, ...]] = []
        self._armed = False
        self._listeners: list[Callable[[MocapSample], None]] = []
        self._power_k = self.vehicle.power_coefficient

    @property
    def no_return_m(self) -> float:
        """What a beam with no return reads: just beyond the rangefinders' ``RNGFNDn_MAX``."""
        return self.max_range_m + _NO_RETURN_MARGIN_M

    @property
    def time_s(self) -> float:
        """Physics time, s."""
        return self._t

    @property
    def crashed(self) -> bool:
        """True after a pole or ground collision."""
        return bool(self.collisions)

    def add_mocap_listener(self, listener: Callable[[MocapSample], None]) -> None:
        """Hand every delivered mocap frame to ``listener`` at its delivery time."""
        self._listeners.append(listener)

    def state(self) -> RigidBodyState:
        """The ground-truth state (before the first frame: at rest at the world's start)."""
        return self._airframe(1200).state()

    def _airframe(self, frame_rate_hz: int) -> MotorDrivenMultirotor:
        if self.dynamics is None:
            # Whole kernel steps per frame, none longer than 1 ms.
            k = max(1, math.ceil(_MIN_KERNEL_RATE_HZ / frame_rate_hz - 1e-9))
            self.dynamics = MotorDrivenMultirotor(self.vehicle, self.world, frame_rate_hz * k)
            self.dynamics.warm_up()
        return self.dynamics

    def frame(self, packet: ServoPacket) -> bytes:
        """Advance one frame on ``packet``'s servo outputs; the JSON reply to send back.

        A resent packet (same frame count) gets the last reply again without stepping.
        """
        if packet.frame_count == self._frame_count and self._reply:
            self.resends += 1
            return self._reply
        self._frame_count = packet.frame_count
        dyn = self._airframe(packet.frame_rate_hz)
        t1 = self._t + 1.0 / packet.frame_rate_hz
        if t1 >= self._next_house_s - 1e-9:
            self._housekeeping(t1)
        event = dyn.advance_motors(self.motors.thrusts(packet.pwm_us), t1, self._wind_now,
                                   self.battery.thrust_scale)  # fmt: skip
        self._t = t1
        self.frames += 1
        if event is not None:
            self._on_crash(event)
        self._note_armed(packet, t1)
        if t1 >= self.mocap.next_event_s - 1e-9:
            self._feed_mocap(t1, dyn.state())
        if t1 >= self.ranges.next_due_s - 1e-9:
            self._sense_ranges(t1, dyn)
        if t1 >= self._next_traj_s - 1e-9:
            self._next_traj_s += 1.0 / self.config.trajectory_rate_hz
            self._record(dyn.state())
        self._reply = encode_sensors(t1, dyn.sense.tolist(), self._rng_m)
        return self._reply

    def _housekeeping(self, t_s: float) -> None:
        """Battery discharge and wind, every ``housekeeping_period_s``."""
        dt = t_s - self._last_house_s
        self._last_house_s = t_s
        self._next_house_s = t_s + self.config.housekeeping_period_s
        f = self.config.faults.battery
        if f.sag or f.extra_resistance_ohm:
            self.battery.set_faults(f.sag_v(t_s), f.extra_resistance_ohm)
        if self.dynamics is not None:
            motors_w = self._power_k * self.dynamics.motor_thrust_sum_1_5
            self.battery.step(self.vehicle.avionics_power_w + motors_w, dt)
        self._wind_now = self.wind.update(t_s, dt)

    def _on_crash(self, event: CollisionEvent) -> None:
        self.collisions.append(event)
        what = f"pole {event.pole_index}" if event.kind == "pole" else "the ground"
        self.events.append((event.time_s, 2, f"crash: hit {what} at {event.speed_m_s:.2f} m/s"))

    def _note_armed(self, packet: ServoPacket, t_s: float) -> None:
        armed = self.motors.armed(packet.pwm_us)
        if armed != self._armed:
            self._armed = armed
            self.events.append((t_s, 6, "motors spinning" if armed else "motors stopped"))

    def _feed_mocap(self, t_s: float, truth: RigidBodyState) -> None:
        for sample in self.mocap.update(t_s, truth):
            for listener in self._listeners:
                listener(sample)

    def _sense_ranges(self, t_s: float, dyn: MotorDrivenMultirotor) -> None:
        upd = self.ranges.update(t_s, dyn.state().pose())
        if upd is None:
            return
        far = self.no_return_m
        if upd.ranges is not None:
            r = upd.ranges
            for i, v in enumerate((r.front_m, r.left_m, r.back_m, r.right_m, r.up_m)):
                self._rng_m[i] = far if v is None else v
        if upd.zrange_sampled:
            self._rng_m[5] = far if upd.zrange_m is None else upd.zrange_m

    def _record(self, s: RigidBodyState) -> None:
        self._trajectory.append(
            (round(s.time_s, 6), s.x, s.y, s.z, s.yaw, s.roll, s.pitch, s.vx, s.vy, s.vz,
             float(self._armed), self.battery.voltage_v)
        )  # fmt: skip

    def ground_truth(self, real_time_factor: float | None = None) -> dict[str, Any]:
        """The flight record, in ``sim_hil.simulator``'s ground-truth format."""
        cols = ("t", "x", "y", "z", "yaw", "roll", "pitch", "vx", "vy", "vz", "armed", "battery_v")
        columns = {c: [row[i] for row in self._trajectory] for i, c in enumerate(cols)}
        xyz = np.asarray([r[1:4] for r in self._trajectory]).reshape(-1, 3)
        dist = float(np.sum(np.linalg.norm(np.diff(xyz, axis=0), axis=1))) if len(xyz) > 1 else 0.0
        speeds = np.linalg.norm(np.asarray([columns["vx"], columns["vy"], columns["vz"]]), axis=0)
        w = self.world
        return {
            "format": GROUND_TRUTH_FORMAT,
            "version": GROUND_TRUTH_VERSION,
            "world": {"profile": w.profile, "density": w.density, "seed": w.seed,
                      "n_poles": w.n_poles, "arena_side_m": w.arena_side_m},
            "vehicle": self.vehicle.name,
            "autopilot": AUTOPILOT_NAME,
            "duration_s": self._t,
            "trajectory": columns,
            "collisions": [dataclasses.asdict(c) for c in self.collisions],
            "crashed": self.crashed,
            "events": [{"t": t, "severity": s, "text": x} for t, s, x in self.events],
            "summary": {
                "distance_m": dist,
                "max_speed_m_s": float(np.max(speeds)) if speeds.size else 0.0,
                "battery_consumed_mah": self.battery.consumed_mah,
                "battery_remaining_pct": self.battery.remaining_pct,
                "mocap_frames": self.mocap.frames,
                "mocap_dropped": self.mocap.dropped,
                "real_time_factor": real_time_factor,
                "physics_frames": self.frames,
                "physics_resends": self.resends,
            },
        }  # fmt: skip

    def write_ground_truth(self, path: str | Path, real_time_factor: float | None = None) -> None:
        """Write ``ground_truth()`` as JSON to ``path``."""
        text = json.dumps(self.ground_truth(real_time_factor)) + "\n"
        Path(path).write_text(text, encoding="utf-8")
