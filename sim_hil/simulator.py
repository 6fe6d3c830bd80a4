"""The emulator's main loop: physics, autopilot, sensors, battery, wind and protocol servers.

One loop iteration (a *tick*, ``poll_period_s`` of vehicle time, 2 ms by default):

1. when due (``AutopilotConfig.control_rate_hz``), the autopilot's outer loop runs on the
   latest state and odometry and returns an ``AttitudeCommand``;
2. the physics integrates the tick at ``physics_rate_hz`` holding that command (attitude and
   rate loops inside, see ``sim_hil.dynamics``), in wind, with the battery's thrust factor;
3. the battery is discharged by the electrical power of motors and avionics;
4. the mocap, odometry and range sensors are sampled on the vehicle clock; in *internal
   mocap* mode (the default) the mocap frames are fed to the autopilot as external poses;
   every delivered frame also goes to the mocap listeners (``add_mocap_listener``: the UDP
   mocap stream of ``sim_hil.servers.mocap_stream``);
5. every server is polled with the vehicle time.

``run(speedup)`` paces the ticks against the wall clock (``None`` = as fast as possible,
i.e. lockstep with whoever calls it), keeps polling the servers at least every 5 ms of wall
time while it waits, and stops at ``until_s`` or when ``stop_event`` is set. ``step(dt_s)``
advances a given amount of vehicle time for tests. ``ground_truth()`` is the record of the
flight: the true trajectory, collisions and autopilot events.
"""

from __future__ import annotations

import dataclasses
import json
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from flightstack.core.errors import ConfigError
from sim_hil.autopilot import Autopilot, AutopilotConfig, AutopilotKind
from sim_hil.battery import Battery, BatteryConfig
from sim_hil.dynamics import (
    MOTORS_OFF,
    AttitudeCommand,
    CollisionEvent,
    Multirotor,
    RigidBodyState,
)
from sim_hil.fault_models import LinkFaults, WindField
from sim_hil.faults import FaultConfig
from sim_hil.sensors import Lidar, LidarConfig, MultiRanger, MultiRangerConfig
from sim_hil.vehicle_params import VehicleParams
from sim_hil.vehicle_sensors import (
    MocapConfig,
    MocapSample,
    MocapSystem,
    Odometry,
    OdometryConfig,
    RangeSampler,
    RangeSamplerConfig,
)
from sim_hil.world import World

GROUND_TRUTH_FORMAT = "sim_hil.ground_truth"
GROUND_TRUTH_VERSION = 1
_MAX_WALL_POLL_S = 0.005
_MIN_SLEEP_S = 0.001


class Server(Protocol):
    """What the simulator needs from a protocol server."""

    def poll(self, now_s: float) -> None:
        """Handle input and send due telemetry at vehicle time ``now_s`` (non-blocking)."""
        ...

    def close(self) -> None:
        """Release sockets and buses."""
        ...


@dataclass(frozen=True)
class SimConfig:
    """Emulator configuration.

    Attributes:
        autopilot: Which firmware to emulate.
        vehicle: ``crazyflie`` or ``generic``; None = crazyflie for the Crazyflie kind, else
            generic.
        profile: Sensor profile (``paper``, ``default``, ``arena``) for the lidar/deck models.
        physics_rate_hz: Physics and attitude-loop rate, Hz (>= 500).
        poll_period_s: Vehicle time per loop tick (server poll period), s.
        autopilot_config: Autopilot options.
        mocap: Mocap system; its loss windows and dropouts add to the fault file's.
        odometry: Onboard odometry drift.
        ranges: Range sensors fitted and their rates.
        internal_mocap: Feed the emulator's own mocap frames to the autopilot.
        faults: Injected faults.
        trajectory_rate_hz: Ground-truth trajectory sampling rate, Hz.
        start_in_air: Start hovering at the world's start height instead of on the ground.
        max_wall_lag_s: When the loop falls this far behind the wall clock it stops trying to
            catch up (the vehicle clock then runs slower than requested), s.
    """

    autopilot: AutopilotKind = AutopilotKind.ARDUCOPTER
    vehicle: str | None = None
    profile: str = "default"
    physics_rate_hz: float = 1000.0
    poll_period_s: float = 0.002
    autopilot_config: AutopilotConfig = field(default_factory=AutopilotConfig)
    mocap: MocapConfig = field(default_factory=MocapConfig)
    odometry: OdometryConfig = field(default_factory=OdometryConfig)
    ranges: RangeSamplerConfig = field(default_factory=RangeSamplerConfig)
    internal_mocap: bool = True
    faults: FaultConfig = field(default_factory=FaultConfig)
    trajectory_rate_hz: float = 20.0
    start_in_air: bool = False
    max_wall_lag_s: float = 0.25

    def __post_init__(self) -> None:
        """Validate."""
        if not 500.0 <= self.physics_rate_hz <= 20000.0:
            raise ConfigError(
                f"physics_rate_hz must be in [500, 20000], got {self.physics_rate_hz}"
            )
        if not 1.0 / self.physics_rate_hz <= self.poll_period_s <= 0.005:
            raise ConfigError("poll_period_s must be in [1 / physics_rate_hz, 0.005] s")
        if not 0.1 <= self.trajectory_rate_hz <= 1000.0:
            raise ConfigError("trajectory_rate_hz must be in [0.1, 1000]")
        if not self.max_wall_lag_s > 0.0:
            raise ConfigError("max_wall_lag_s must be > 0")

    def vehicle_params(self) -> VehicleParams:
        """The airframe parameters this configuration flies."""
        if self.vehicle is not None:
            return VehicleParams.for_name(self.vehicle)
        crazyflie = self.autopilot is AutopilotKind.CRAZYFLIE
        return VehicleParams.crazyflie() if crazyflie else VehicleParams.generic_quad()


@dataclass(frozen=True)
class RunStats:
    """What a ``run`` achieved.

    Attributes:
        sim_time_s: Vehicle time advanced, s.
        wall_time_s: Wall time spent, s.
        ticks: Loop iterations.
        overruns: Times the loop fell behind by more than ``max_wall_lag_s``.
    """

    sim_time_s: float
    wall_time_s: float
    ticks: int
    overruns: int

    @property
    def real_time_factor(self) -> float:
        """Vehicle seconds per wall second."""
        return self.sim_time_s / self.wall_time_s if self.wall_time_s > 0.0 else math.inf


class Simulator:
    """One emulated vehicle in one world.

    Args:
        world: The forest.
        config: Emulator configuration.
        rng: The only source of randomness; each component gets its own child generator.
    """

    def __init__(
        self, world: World, config: SimConfig | None = None, rng: np.random.Generator | None = None
    ) -> None:
        self.world = world
        self.config = cfg = config if config is not None else SimConfig()
        rng = rng if rng is not None else np.random.default_rng(0)
        (r_mocap, r_odom, r_ranges, r_wind, r_link, self._r_server) = rng.spawn(6)
        self._r_link = r_link
        self.vehicle = cfg.vehicle_params()
        self.battery = Battery(self._battery_config())
        start = world.start
        self.dynamics = Multirotor(self.vehicle, world.poles_xy, world.pole_radius_m,
                                   (world.pole_z_min_m, world.pole_z_max_m), cfg.physics_rate_hz,
                                   start, cfg.start_in_air)  # fmt: skip
        home = (start.x, start.y, 0.0)
        self.autopilot = Autopilot(cfg.autopilot, self.vehicle, self.battery,
                                   self._autopilot_config(), home)  # fmt: skip
        self.mocap = MocapSystem(self._mocap_config(), r_mocap)
        self.odometry = Odometry(cfg.odometry, r_odom, start)
        self.ranges = RangeSampler(
            world, cfg.ranges, r_ranges,
            MultiRanger(MultiRangerConfig.for_profile(cfg.profile)),
            Lidar(LidarConfig.for_profile(cfg.profile)) if cfg.ranges.lidar else None,
            cfg.faults.multiranger, cfg.faults.lidar,
        )  # fmt: skip
        self.wind = WindField(cfg.faults.wind, r_wind)
        self.servers: list[Server] = []
        self._mocap_listeners: list[Callable[[MocapSample], None]] = []
        self.collisions: list[CollisionEvent] = []
        self._t = 0.0
        self._ticks = 0
        self._cmd: AttitudeCommand = MOTORS_OFF
        self._control_period_s = 1.0 / cfg.autopilot_config.control_rate_hz
        self._next_control_s = 0.0
        self._last_control_s = 0.0
        self._traj_period_s = 1.0 / cfg.trajectory_rate_hz
        self._next_traj_s = 0.0
        self._trajectory: list[tuple[float, ...]] = []
        self._wind_now = (0.0, 0.0, 0.0)
        self._state = self.dynamics.state()
        self._state_dirty = False
        self._power_k = self.vehicle.power_coefficient
        self._last_run: RunStats | None = None
        self.autopilot.tick(0.0)
        self.dynamics.warm_up()

    def _battery_config(self) -> BatteryConfig:
        b = self.vehicle.battery
        soc = self.config.faults.battery.initial_soc
        return b if soc is None else dataclasses.replace(b, initial_soc=soc)

    def _autopilot_config(self) -> AutopilotConfig:
        c = self.config.autopilot_config
        r = self.config.ranges
        return dataclasses.replace(c, has_multiranger=r.multiranger, has_zranger=r.zranger)

    def _mocap_config(self) -> MocapConfig:
        m, f = self.config.mocap, self.config.faults.mocap
        extra = f.dropout_pct / 100.0
        drop = 1.0 - (1.0 - m.dropout_fraction) * (1.0 - extra)
        return dataclasses.replace(
            m,
            dropout_fraction=min(drop, 0.99),
            latency_s=m.latency_s + f.extra_latency_s,
            loss_windows=m.loss_windows + f.loss_windows,
        )

    @property
    def time_s(self) -> float:
        """The vehicle clock, s."""
        return self._t

    @property
    def state(self) -> RigidBodyState:
        """The latest ground-truth state."""
        return self._truth()

    def add_server(self, server: Server) -> None:
        """Poll ``server`` every tick from now on (the simulator closes it in ``close``)."""
        self.servers.append(server)

    def add_mocap_listener(self, listener: Callable[[MocapSample], None]) -> None:
        """Hand every delivered mocap frame to ``listener``, at its delivery time, oldest first.

        The frames are the ``MocapSystem``'s (noise, latency, dropouts as configured), whether
        or not they are also fed to the autopilot (``internal_mocap``).
        """
        self._mocap_listeners.append(listener)

    def link_faults(self, name: str) -> LinkFaults:
        """A fault model for link ``name`` (``mavlink``, ``crtp``, ``can``) on the vehicle clock."""
        child = self._r_link.spawn(1)[0]
        return LinkFaults(self.config.faults.link(name), child, lambda: self._t)

    def server_rng(self) -> np.random.Generator:
        """A fresh child generator for a server's own decisions."""
        return self._r_server.spawn(1)[0]

    def step(self, dt_s: float) -> None:
        """Advance ``dt_s`` of vehicle time (whole ticks, at least one), polling servers."""
        if not (math.isfinite(dt_s) and dt_s >= 0.0):
            raise ConfigError(f"step dt_s must be finite and >= 0, got {dt_s}")
        n = max(1, round(dt_s / self.config.poll_period_s))
        for _ in range(n):
            self._tick()

    def run(
        self,
        speedup: float | None = 1.0,
        until_s: float | None = None,
        stop_event: threading.Event | None = None,
    ) -> RunStats:
        """Run the loop against the wall clock.

        Args:
            speedup: Vehicle seconds per wall second; None runs as fast as possible.
            until_s: Stop when the vehicle clock reaches this time, s (None = no limit).
            stop_event: Stop when set (signal handlers set it).

        Returns:
            What was achieved (vehicle time, wall time, real-time factor).
        """
        if speedup is not None and not (math.isfinite(speedup) and speedup > 0.0):
            raise ConfigError(f"speedup must be > 0 or None, got {speedup}")
        if until_s is None and stop_event is None:
            raise ConfigError("run needs until_s or a stop_event, or it would never return")
        wall0 = wall_ref = time.monotonic()
        sim0 = sim_ref = self._t
        ticks0, overruns = self._ticks, 0
        while not (stop_event is not None and stop_event.is_set()):
            if until_s is not None and self._t >= until_s - 1e-9:
                break
            self._tick()
            if speedup is None:
                continue
            target = wall_ref + (self._t - sim_ref) / speedup
            lag = time.monotonic() - target
            if lag < -_MIN_SLEEP_S:  # sleep only when well ahead: short sleeps overshoot
                self._wait_until(target, stop_event)
            elif lag > self.config.max_wall_lag_s:
                wall_ref, sim_ref, overruns = time.monotonic(), self._t, overruns + 1
        stats = RunStats(self._t - sim0, time.monotonic() - wall0, self._ticks - ticks0, overruns)
        self._last_run = stats
        return stats

    def _wait_until(self, wall_target: float, stop_event: threading.Event | None) -> None:
        """Sleep until ``wall_target``, polling the servers at least every 5 ms of wall time."""
        while True:
            remaining = wall_target - time.monotonic()
            if remaining <= 0.0 or (stop_event is not None and stop_event.is_set()):
                return
            time.sleep(min(remaining, _MAX_WALL_POLL_S))
            if wall_target - time.monotonic() > 0.0:
                self._poll_servers()

    def _poll_servers(self) -> None:
        for server in self.servers:
            server.poll(self._t)

    def _truth(self) -> RigidBodyState:
        """The ground-truth state after the last physics advance (built at most once a tick)."""
        if self._state_dirty:
            self._state = self.dynamics.state()
            self._state_dirty = False
        return self._state

    def _tick(self) -> None:
        cfg, ap = self.config, self.autopilot
        t0 = self._t
        if t0 >= self._next_control_s - 1e-9:
            self._control(t0)
        t1 = (self._ticks + 1) * cfg.poll_period_s
        self._wind_now = self.wind.update(t1, t1 - t0)
        event = self.dynamics.advance(self._cmd, t1, self._wind_now, self.battery.thrust_scale)
        self._state_dirty = True
        self._t = t1
        self._ticks += 1
        ap.tick(t1)
        if event is not None:
            self.collisions.append(event)
            ap.notify_crash(event)
        if t1 >= self.mocap.next_event_s - 1e-9:
            self._feed_mocap(t1)
        if t1 >= self.ranges.next_due_s - 1e-9:
            self._sense_ranges(t1)
        if t1 >= self._next_traj_s - 1e-9:
            self._next_traj_s += self._traj_period_s
            self._record(self._truth())
        self._poll_servers()

    def _control(self, t_s: float) -> None:
        """Control-rate work: odometry, battery, and the autopilot's outer loop."""
        dt = t_s - self._last_control_s if self._ticks else self._control_period_s
        self._last_control_s = t_s
        self._next_control_s += self._control_period_s
        state = self._truth()
        self._battery_step(t_s, dt, state)
        odom = self.odometry.update(dt, state)
        self._cmd = self.autopilot.control(state, odom.velocity, dt)

    def _battery_step(self, t_s: float, dt_s: float, state: RigidBodyState) -> None:
        f = self.config.faults.battery
        if f.sag or f.extra_resistance_ohm:
            self.battery.set_faults(f.sag_v(t_s), f.extra_resistance_ohm)
        f_sum = sum(math.sqrt(m) * m for m in state.motor_thrusts_n if m > 0.0)
        self.battery.step(self.vehicle.avionics_power_w + self._power_k * f_sum, dt_s)

    def _feed_mocap(self, t_s: float) -> None:
        frames = self.mocap.update(t_s, self._truth())
        for f in frames:
            if self.config.internal_mocap:
                p = f.pose
                self.autopilot.external_pose(p.x, p.y, p.z, p.yaw, p.timestamp_s)
            for listener in self._mocap_listeners:
                listener(f)

    def _sense_ranges(self, t_s: float) -> None:
        ap = self.autopilot
        upd = self.ranges.update(t_s, self._truth().pose())
        if upd is None:
            return
        if upd.ranges is not None:
            ap.set_ranges(upd.ranges, upd.time_s)
        if upd.zrange_sampled:
            ap.set_zrange(upd.zrange_m)
        if upd.scan is not None:
            ap.set_lidar(upd.scan)

    def _record(self, s: RigidBodyState) -> None:
        self._trajectory.append(
            (round(s.time_s, 6), s.x, s.y, s.z, s.yaw, s.roll, s.pitch, s.vx, s.vy, s.vz,
             float(self.autopilot.armed), self.battery.voltage_v)
        )  # fmt: skip

    def ground_truth(self) -> dict[str, Any]:
        """The flight record: true trajectory, collisions, autopilot events, summary."""
        cols = ("t", "x", "y", "z", "yaw", "roll", "pitch", "vx", "vy", "vz", "armed", "battery_v")
        columns = {c: [row[i] for row in self._trajectory] for i, c in enumerate(cols)}
        xyz = np.asarray([r[1:4] for r in self._trajectory]).reshape(-1, 3)
        dist = float(np.sum(np.linalg.norm(np.diff(xyz, axis=0), axis=1))) if len(xyz) > 1 else 0.0
        w = self.world
        run = self._last_run
        return {
            "format": GROUND_TRUTH_FORMAT,
            "version": GROUND_TRUTH_VERSION,
            "world": {"profile": w.profile, "density": w.density, "seed": w.seed,
                      "n_poles": w.n_poles, "arena_side_m": w.arena_side_m},
            "vehicle": self.vehicle.name,
            "autopilot": self.config.autopilot.value,
            "duration_s": self._t,
            "trajectory": columns,
            "collisions": [dataclasses.asdict(c) for c in self.collisions],
            "crashed": self.autopilot.crashed,
            "events": [{"t": t, "severity": s, "text": x} for t, s, x in self.autopilot.event_log],
            "summary": {
                "distance_m": dist,
                "max_speed_m_s": _max_speed(columns),
                "battery_consumed_mah": self.battery.consumed_mah,
                "battery_remaining_pct": self.battery.remaining_pct,
                "mocap_frames": self.mocap.frames,
                "mocap_dropped": self.mocap.dropped,
                "real_time_factor": None if run is None else run.real_time_factor,
            },
        }  # fmt: skip

    def write_ground_truth(self, path: str | Path) -> None:
        """Write ``ground_truth()`` as JSON to ``path``."""
        Path(path).write_text(json.dumps(self.ground_truth()) + "\n", encoding="utf-8")

    def close(self) -> None:
        """Close every server."""
        for server in self.servers:
            server.close()
        self.servers.clear()


def _max_speed(columns: dict[str, list[float]]) -> float:
    v = np.asarray([columns["vx"], columns["vy"], columns["vz"]])
    return float(np.max(np.linalg.norm(v, axis=0))) if v.size else 0.0
