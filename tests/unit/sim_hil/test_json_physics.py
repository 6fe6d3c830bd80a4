"""The JSON physics backend (sim_hil.json_physics): frames, motor directions, sensors, truth."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from flightstack.core.types import Pose
from sim_hil.dynamics import GRAVITY_M_S2
from sim_hil.json_physics import JsonPhysics, PhysicsConfig
from sim_hil.json_protocol import ServoPacket
from sim_hil.simulator import GROUND_TRUTH_FORMAT
from sim_hil.vehicle_sensors import MocapSample
from sim_hil.world import World

RATE_HZ = 400


def _world(poles: list[tuple[float, float]] = (), yaw: float = 0.3) -> World:  # type: ignore[assignment]
    return World(
        arena_side_m=20.0,
        poles_xy=np.asarray(poles, dtype=float).reshape(-1, 2),
        pole_radius_m=0.25,
        start=Pose(1.0, 2.0, 0.0, yaw),
        profile="default",
        density="medium",
        seed=0,
    )


class Pilot:
    """Sends servo packets with consecutive frame counts, as ArduPilot does."""

    def __init__(self, physics: JsonPhysics) -> None:
        self.physics = physics
        self.count = 0
        self.reply: dict[str, object] = {}

    def fly(self, motors: tuple[int, int, int, int], seconds: float) -> dict[str, object]:
        """Hold servo outputs 1-4 (ArduCopter's motor numbers) for ``seconds``."""
        for _ in range(round(seconds * RATE_HZ)):
            self.count += 1
            raw = self.physics.frame(ServoPacket(RATE_HZ, self.count, (*motors, *[1000] * 12)))
            self.reply = json.loads(raw)
        return self.reply


def _hover_pwm(physics: JsonPhysics) -> float:
    """The PWM at which four motors carry the weight (the inverse of the thrust curve)."""
    e, f_max = physics.motors.thrust_expo, physics.motors.max_thrust_n
    share = physics.vehicle.weight_n / 4.0 / f_max
    u = (-(1.0 - e) + math.sqrt((1.0 - e) ** 2 + 4.0 * e * share)) / (2.0 * e)
    return 1000.0 + 1000.0 * u


@pytest.fixture
def physics() -> JsonPhysics:
    return JsonPhysics(_world(), PhysicsConfig(), np.random.default_rng(1))


def test_at_rest_it_reports_gravity_home_and_heading(physics: JsonPhysics) -> None:
    r = Pilot(physics).fly((1000, 1000, 1000, 1000), 0.5)
    assert r["timestamp"] == pytest.approx(0.5)
    imu = r["imu"]
    assert isinstance(imu, dict)
    assert imu["gyro"] == pytest.approx([0.0, 0.0, 0.0], abs=1e-9)
    assert imu["accel_body"] == pytest.approx([0.0, 0.0, -GRAVITY_M_S2], abs=1e-4)
    # World ENU (1, 2, 0) is NED (north 2, east 1, down 0); ENU yaw 0.3 is NED yaw pi/2 - 0.3.
    assert r["position"] == pytest.approx([2.0, 1.0, 0.0], abs=1e-9)
    assert r["velocity"] == pytest.approx([0.0, 0.0, 0.0], abs=1e-9)
    assert r["attitude"] == pytest.approx([0.0, 0.0, math.pi / 2 - 0.3], abs=1e-6)


def test_equal_motors_above_hover_climb_straight_up(physics: JsonPhysics) -> None:
    pwm = round(_hover_pwm(physics)) + 60
    r = Pilot(physics).fly((pwm, pwm, pwm, pwm), 1.5)
    pos, vel, imu = r["position"], r["velocity"], r["imu"]
    assert isinstance(pos, list)
    assert isinstance(vel, list)
    assert isinstance(imu, dict)
    assert pos[2] < -0.3
    assert vel[2] < -0.3
    assert pos[0] == pytest.approx(2.0, abs=1e-6)
    assert pos[1] == pytest.approx(1.0, abs=1e-6)
    assert imu["accel_body"][2] < -GRAVITY_M_S2 - 0.1  # more than 1 g of specific force
    assert imu["gyro"] == pytest.approx([0.0, 0.0, 0.0], abs=1e-6)


def _rates_after(physics: JsonPhysics, delta: tuple[int, int, int, int]) -> list[float]:
    """Body rates (FRD) after lifting off and then biasing the motors by ``delta``."""
    pilot = Pilot(physics)
    base = round(_hover_pwm(physics)) + 80
    pilot.fly((base, base, base, base), 0.6)
    m = tuple(base + d for d in delta)
    r = pilot.fly(m, 0.15)  # type: ignore[arg-type]
    imu = r["imu"]
    assert isinstance(imu, dict)
    return list(imu["gyro"])


def test_arducopter_roll_pitch_yaw_directions(physics: JsonPhysics) -> None:
    # Servo order: 1 front-right, 2 back-left, 3 front-left, 4 back-right.
    p, q, r = _rates_after(physics, (-40, 40, 40, -40))  # left motors up: roll right
    assert p > 0.5
    assert abs(q) < 0.1 * p
    assert abs(r) < 0.1 * p
    physics2 = JsonPhysics(_world(), PhysicsConfig(), np.random.default_rng(1))
    p, q, r = _rates_after(physics2, (40, -40, 40, -40))  # front motors up: pitch up
    assert q > 0.5
    assert abs(p) < 0.1 * q
    assert abs(r) < 0.1 * q
    physics3 = JsonPhysics(_world(), PhysicsConfig(), np.random.default_rng(1))
    # Counter-clockwise propellers (1, 2) faster: their reaction yaws the body right (FRD +z).
    p, q, r = _rates_after(physics3, (60, 60, -60, -60))
    assert r > 0.05
    assert abs(p) < 0.2 * r
    assert abs(q) < 0.2 * r


def test_a_resent_packet_gets_the_same_reply_without_stepping(physics: JsonPhysics) -> None:
    first = physics.frame(ServoPacket(RATE_HZ, 5, (1000,) * 16))
    again = physics.frame(ServoPacket(RATE_HZ, 5, (1900,) * 16))
    assert again == first
    assert physics.time_s == pytest.approx(1.0 / RATE_HZ)
    assert (physics.frames, physics.resends) == (1, 1)


def test_rangefinder_beams_and_no_return() -> None:
    # A pole 2 m east of the start, the vehicle facing east (ENU yaw 0): front beam 1.75 m.
    physics = JsonPhysics(_world([(3.0, 2.0)], yaw=0.0), PhysicsConfig(), np.random.default_rng(2))
    pwm = round(_hover_pwm(physics)) + 40
    r = Pilot(physics).fly((pwm, pwm, pwm, pwm), 1.2)
    assert r["rng_1"] == pytest.approx(1.75, abs=0.05)  # front
    far = physics.no_return_m
    assert far == pytest.approx(4.05)
    assert [r["rng_2"], r["rng_3"], r["rng_4"], r["rng_5"]] == [far] * 4  # left back right up
    pos = r["position"]
    assert isinstance(pos, list)
    assert r["rng_6"] == pytest.approx(-pos[2], abs=0.05)  # down beam: the height


def test_cutting_the_motors_high_up_is_a_ground_crash(physics: JsonPhysics, tmp_path: Path) -> None:
    pilot = Pilot(physics)
    pilot.fly((1900, 1900, 1900, 1900), 1.5)
    pilot.fly((1000, 1000, 1000, 1000), 3.0)
    assert physics.crashed
    assert physics.collisions[0].kind == "ground"
    path = tmp_path / "gt.json"
    physics.write_ground_truth(path, real_time_factor=3.0)
    gt = json.loads(path.read_text())
    assert gt["format"] == GROUND_TRUTH_FORMAT
    assert gt["autopilot"] == "arducopter-sitl"
    assert gt["crashed"] is True
    assert len(gt["collisions"]) == 1
    assert gt["summary"]["real_time_factor"] == 3.0
    assert gt["summary"]["physics_frames"] == round(4.5 * RATE_HZ)
    texts = [e["text"] for e in gt["events"]]
    assert texts[0] == "motors spinning"
    assert "motors stopped" in texts
    assert any(t.startswith("crash: hit the ground") for t in texts)
    traj = gt["trajectory"]
    assert max(traj["z"]) > 2.0
    assert traj["armed"][0] == 1.0
    assert traj["armed"][-1] == 0.0


def test_flying_into_a_pole_is_a_pole_crash() -> None:
    physics = JsonPhysics(_world([(1.6, 2.0)], yaw=0.0), PhysicsConfig(), np.random.default_rng(3))
    pilot = Pilot(physics)
    base = round(_hover_pwm(physics)) + 60
    pilot.fly((base, base, base, base), 0.8)
    pilot.fly((base - 30, base + 30, base - 30, base + 30), 0.3)  # pitch nose down: forward
    pilot.fly((base, base, base, base), 1.5)
    assert physics.collisions
    assert physics.collisions[0].kind == "pole"
    assert physics.collisions[0].pole_index == 0


def test_mocap_frames_reach_listeners_at_the_mocap_rate(physics: JsonPhysics) -> None:
    got: list[MocapSample] = []
    physics.add_mocap_listener(got.append)
    Pilot(physics).fly((1000, 1000, 1000, 1000), 1.0)
    assert 90 <= len(got) <= 101
    assert got[-1].pose.x == pytest.approx(1.0, abs=0.01)
    assert got[-1].pose.y == pytest.approx(2.0, abs=0.01)


def test_wind_pushes_the_airframe_downwind() -> None:
    from sim_hil.faults import FaultConfig

    faults = FaultConfig.from_toml("[wind]\nmean_m_s = [2.0, 0.0, 0.0]\n")
    physics = JsonPhysics(_world(), PhysicsConfig(faults=faults), np.random.default_rng(4))
    pilot = Pilot(physics)
    pwm = round(_hover_pwm(physics)) + 40
    r = pilot.fly((pwm, pwm, pwm, pwm), 2.0)
    vel = r["velocity"]
    assert isinstance(vel, list)
    assert vel[1] > 0.2  # NED east: the wind blows towards +x (east)
