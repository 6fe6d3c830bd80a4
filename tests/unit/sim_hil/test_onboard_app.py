"""The emulated onboard link-watchdog app (``linkwd``): hover on a lost stream, then land."""

from __future__ import annotations

import numpy as np
import pytest

from flightstack.core.errors import ConfigError
from flightstack.core.types import Pose
from sim_hil.autopilot import AutopilotConfig, AutopilotKind, LandedState
from sim_hil.onboard_app import LinkWatchdogState
from sim_hil.simulator import SimConfig, Simulator
from sim_hil.world import World

CF = AutopilotKind.CRAZYFLIE
START = (1.0, -2.0, 1.0)


def _sim(apps: tuple[str, ...] = ("linkwd",), enable: bool = True) -> Simulator:
    world = World(20.0, np.zeros((0, 2)), 0.25, Pose(1.0, -2.0, 1.0, 0.3), "default", "low")
    cfg = SimConfig(autopilot=CF, autopilot_config=AutopilotConfig(onboard_apps=apps))
    sim = Simulator(world, cfg, np.random.default_rng(5))
    sim.step(0.3)
    if enable:
        sim.autopilot.params.set("linkwd.enable", 1)
    return sim


def _texts(sim: Simulator) -> list[str]:
    return [t for _, t in sim.autopilot.statustext_drain()]


def _stream(sim: Simulator, target: tuple[float, float, float], steps: int) -> None:
    """Stream position setpoints to ``target`` at 50 Hz, the link alive, for ``steps``."""
    ap = sim.autopilot
    for _ in range(steps):
        ap.set_position_target(*target, 0.3)
        ap.link_watchdog.packet_received(ap.now_s)
        sim.step(0.02)


def _climb_on_stream(sim: Simulator) -> None:
    _stream(sim, START, 150)  # auto-arms and climbs on streamed setpoints
    assert sim.autopilot.armed
    assert sim.state.z > 0.8


def _run(sim: Simulator, seconds: float, link: bool) -> None:
    """Step ``seconds`` with (``link``) or without packets from the ground (10 Hz pings)."""
    ap = sim.autopilot
    for _ in range(round(seconds / 0.1)):
        if link:
            ap.link_watchdog.packet_received(ap.now_s)
        sim.step(0.1)


def test_stock_firmware_has_no_linkwd_params_and_still_falls() -> None:
    sim = _sim(apps=(), enable=False)
    assert "linkwd.enable" not in sim.autopilot.params.names()
    _climb_on_stream(sim)
    _run(sim, 2.3, link=False)
    assert sim.state.thrust_n < 0.1 * sim.vehicle.weight_n  # the 2 s watchdog: motors off


def test_disabled_app_leaves_the_stock_watchdog_alone() -> None:
    sim = _sim(enable=False)
    assert int(sim.autopilot.params.get("linkwd.enable")) == 0
    _climb_on_stream(sim)
    _run(sim, 2.3, link=True)
    assert "Watchdog: no setpoint for 2 s, motors stopped" in _texts(sim)


def test_a_lost_stream_hovers_before_the_level_out_and_the_stream_takes_back_over() -> None:
    sim = _sim()
    ap = sim.autopilot
    _climb_on_stream(sim)
    _texts(sim)
    _run(sim, 0.2, link=True)
    assert ap.link_watchdog.state is LinkWatchdogState.IDLE
    _run(sim, 0.2, link=True)  # 0.4 s: past holdMs = 300 ms, before the 500 ms level-out
    texts = _texts(sim)
    assert any(t.startswith("LINKWD: no setpoint for") for t in texts), texts
    assert ap.link_watchdog.state is LinkWatchdogState.HOVERING
    _run(sim, 5.0, link=True)  # 5 s later: still hovering where it was, no watchdog
    assert not any("Watchdog" in t for t in _texts(sim))
    assert (sim.state.x, sim.state.y, sim.state.z) == pytest.approx(START, abs=0.1)
    assert ap.armed
    assert ap.landed_state is LandedState.IN_AIR
    _stream(sim, (1.5, -2.0, 1.0), 50)  # the stream is back: it pre-empts the HL commander
    assert ap.link_watchdog.state is LinkWatchdogState.IDLE
    assert sim.state.x > 1.3


@pytest.mark.parametrize("link", [False, True], ids=["link down", "link up, stream gone"])
def test_it_lands_after_land_ms_of_a_lost_link_or_a_silent_ground(link: bool) -> None:
    sim = _sim()
    ap = sim.autopilot
    _climb_on_stream(sim)
    _texts(sim)
    # link down: radiolink calls it down 1 s after the last packet, the app lands 9 s later;
    # link up but no setpoints (a hung stack, cflib's pings alive): 9 s of hovering
    _run(sim, 9.2, link=link)
    assert ap.link_watchdog.state is LinkWatchdogState.HOVERING
    _run(sim, 1.2, link=link)
    assert ap.link_watchdog.state is LinkWatchdogState.LANDING
    assert any(t.startswith("LINKWD:") and t.endswith("landing") for t in _texts(sim))
    _run(sim, 8.0, link=link)
    assert ap.landed_state is LandedState.ON_GROUND
    assert not sim.collisions  # a landing, not a fall
    assert abs(sim.state.x - START[0]) < 0.2
    assert abs(sim.state.y - START[1]) < 0.2


def test_an_unknown_app_is_a_config_error() -> None:
    with pytest.raises(ConfigError, match="unknown app"):
        AutopilotConfig(onboard_apps=("nosuchapp",))
