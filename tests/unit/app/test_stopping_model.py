"""The flight stack's stopping model covers how far the emulated airframes really take to stop.

The proximity check of FLY (``PathTracker._map_too_close``) stops the vehicle when a mapped
obstacle on its line of motion is closer than ``safety + v * stop_reaction_s + v^2 / (2 *
brake_decel_m_s2)``. If the model is short of the vehicle's real stopping distance, the
safety margin is all that is left (the generic quad grazed a pole at 0.85 m/s in the SITL
acceptance with a 0.2 s / 2 m/s^2 model). Here each airframe flies at a steady speed in the
emulator, is told to hold where it is, and its overshoot past that point plus the flight
stack's own latency must fit in the model SITL gives it.
"""

from __future__ import annotations

import numpy as np
import pytest

from flightstack.app.sitl import AIRFRAME_STOPPING
from flightstack.core.types import Pose
from flightstack.mission import MissionConfig
from sim_hil.autopilot import AutopilotKind, Mode
from sim_hil.simulator import SimConfig, Simulator
from sim_hil.world import World

STACK_LATENCY_S = 0.15
"""A map update to the hold setpoint: up to one 20 Hz tick, the link and a loaded host, s."""
DT_S = 0.05


def _overshoot(kind: AutopilotKind, airframe: str, speed: float) -> tuple[float, float]:
    """(speed reached, distance flown past the point where the hold was commanded), m/s, m."""
    world = World(40.0, np.zeros((0, 2)), 0.25, Pose(-15.0, 0.0, 1.0, 0.0), "default", "low")
    sim = Simulator(world, SimConfig(autopilot=kind, vehicle=airframe), np.random.default_rng(5))
    sim.step(0.3)
    ap = sim.autopilot
    if kind is AutopilotKind.ARDUCOPTER:  # it boots in STABILIZE, as the real firmware does
        assert ap.set_mode(Mode.GUIDED).accepted
    if kind is not AutopilotKind.CRAZYFLIE:
        assert ap.arm().accepted
    assert ap.takeoff(1.0, 2.0 if kind is AutopilotKind.CRAZYFLIE else None).accepted
    sim.step(4.0)
    ref = sim.state.x
    for _ in range(int(5.0 / DT_S)):  # cruise: a moving position setpoint with feed-forward
        ref += speed * DT_S
        ap.set_position_target(ref + 0.3, 0.0, 1.0, 0.0, speed, 0.0)
        sim.step(DT_S)
    x0, v0 = sim.state.x, sim.state.vx
    furthest = x0
    for _ in range(int(3.0 / DT_S)):  # hold where it was when told to
        ap.set_position_target(x0, 0.0, 1.0, 0.0)
        sim.step(DT_S)
        furthest = max(furthest, sim.state.x)
    return v0, furthest - x0


@pytest.mark.parametrize("airframe", sorted(AIRFRAME_STOPPING))
@pytest.mark.parametrize("kind", [AutopilotKind.CRAZYFLIE, AutopilotKind.ARDUCOPTER])
def test_the_stopping_model_covers_the_airframe(kind: AutopilotKind, airframe: str) -> None:
    reaction, decel = AIRFRAME_STOPPING[airframe]
    for speed in (0.3, 0.6, 1.0):
        v, over = _overshoot(kind, airframe, speed)
        assert v > 0.8 * speed  # it did fly at about that speed
        needed = over + v * STACK_LATENCY_S
        model = v * reaction + v * v / (2.0 * decel)
        assert needed <= model, f"{airframe} on {kind.value} at {v:.2f} m/s: {needed:.3f} m"


def test_the_old_model_fell_short_for_the_generic_quad() -> None:
    """The 0.2 s / 2 m/s^2 model of before: 0.45 m at 1 m/s, where the quad needs 0.76 m."""
    v, over = _overshoot(AutopilotKind.ARDUCOPTER, "generic", 1.0)
    assert over + v * STACK_LATENCY_S > v * 0.2 + v * v / 4.0 + 0.12  # more than the margin


def test_the_mission_default_is_the_crazyflie_model() -> None:
    fs = MissionConfig.for_profile("default").failsafe
    assert (fs.stop_reaction_s, fs.brake_decel_m_s2) == AIRFRAME_STOPPING["crazyflie"]
