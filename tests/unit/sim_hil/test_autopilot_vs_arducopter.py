"""Where the emulated ArduCopter was wrong against the real firmware (issue 20, point 5).

Each test pins one behaviour seen on ArduCopter 4.7.0-dev SITL flying sim_hil's physics over
the JSON interface (``flightstack sitl --autopilot arducopter``) that the emulation got
wrong before.
"""

from __future__ import annotations

import numpy as np

from flightstack.core.types import Pose
from sim_hil.autopilot import Autopilot, AutopilotKind, Mode
from sim_hil.simulator import SimConfig, Simulator
from sim_hil.world import World

ARDU = AutopilotKind.ARDUCOPTER


def _sim() -> Simulator:
    world = World(10.0, np.zeros((0, 2)), 0.1, Pose(0.0, 0.0, 0.0), "default", "low")
    sim = Simulator(world, SimConfig(autopilot=ARDU), np.random.default_rng(3))
    sim.step(0.3)
    return sim


def test_it_boots_in_stabilize_and_needs_guided_for_offboard() -> None:
    # Real: HEARTBEAT custom_mode 0 at boot; the bridge switches to GUIDED before arming.
    ap = Autopilot(ARDU)
    assert ap.mode is Mode.STABILIZE
    sim = _sim()
    assert sim.autopilot.mode is Mode.STABILIZE
    assert sim.autopilot.arm().accepted  # ArduCopter arms in STABILIZE...
    assert "needs GUIDED" in sim.autopilot.takeoff(1.0).reason  # ...but takes off in GUIDED


def test_it_says_which_source_its_ekf_uses() -> None:
    # Real: "EKF3 IMU0 is using external nav data" once the mocap poses arrive.
    sim = _sim()
    texts = [t for _, t in sim.autopilot.statustext_drain()]
    assert texts.count("EKF3 IMU0 is using external nav data") == 1


def test_disarming_after_a_land_touchdown_says_disarming_motors() -> None:
    # Real: "Disarming motors" after touchdown in LAND (not "Disarming: landed").
    sim = _sim()
    ap = sim.autopilot
    assert ap.set_mode(Mode.GUIDED).accepted
    assert ap.arm().accepted
    assert ap.takeoff(1.0).accepted
    sim.step(4.0)
    ap.statustext_drain()
    assert ap.land().accepted
    sim.step(6.0)
    texts = [t for _, t in ap.statustext_drain()]
    assert not ap.armed
    assert "Disarming motors" in texts
    assert "Disarming: landed" not in texts
