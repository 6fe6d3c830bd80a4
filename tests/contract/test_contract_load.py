"""The link-test sequence under load: telemetry at 10x and 1,000 garbage datagrams/s a port.

A reduced ``scripts/load_test.py``: the emulator streams every message (MAVLink) or log block
(CRTP) at ten times its rate while ``load_flood.Flooder`` sends garbage to every UDP port of
this process and the emulator (both sides of the link); the sequence (arm, take off, hold,
move, land) must still pass with the setpoint stream at 20 Hz or more, and the emulator must
have counted the garbage it dropped.
"""

from __future__ import annotations

import json
import os
import sys
from collections.abc import Callable
from pathlib import Path

import pytest

from flightstack.app.linktest_checks import CheckStatus, LinktestConfig
from flightstack.app.linktest_sequence import run_sequence
from flightstack.app.wiring import make_vehicle
from sim_hil.world import World
from tests.contract.conftest import Emulator, free_port, world_model

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "scripts"))
from load_flood import Flooder

sys.path.pop(0)

LINKS = {
    "mavlink": (("--mavlink", "udpout:127.0.0.1:{port}"), "mavlink:udpin:127.0.0.1:{port}"),
    "crazyflie": (
        ("--crtp", "udp://127.0.0.1:{port}", "--autopilot", "crazyflie", "--vehicle", "crazyflie"),
        "crazyflie:udp://127.0.0.1:{port}",
    ),
}
DROPPED = {"mavlink": ("bad_crc", "bad_length", "malformed", "truncated", "unknown_id",
                       "bad_prefix"), "crazyflie": ("foreign_sender",)}  # fmt: skip


def _stats(emu: Emulator) -> dict[str, int]:
    for line in emu.lines:
        if line.startswith("stats "):
            return {str(k): int(v) for k, v in json.loads(line.split(" ", 3)[3]).items()}
    return {}


@pytest.mark.skipif(not Path("/proc/net/udp").exists(), reason="port discovery needs /proc")
@pytest.mark.parametrize("link", sorted(LINKS))
def test_sequence_passes_flooded(
    link: str, emulator_factory: Callable[..., Emulator], world: tuple[World, object]
) -> None:
    port = free_port()
    args, uri = LINKS[link]
    emu = emulator_factory(*(a.format(port=port) for a in args), "--telemetry-scale", "10")
    vehicle = make_vehicle(uri.format(port=port))
    flooder = Flooder(os.getpid(), rate_hz=1000.0, max_s=60.0, seed=5).start()
    try:
        outcome = run_sequence(vehicle, LinktestConfig(), world=world_model(world[0]),
                               connect_timeout_s=15.0)  # fmt: skip
    finally:
        flooder.stop()
        vehicle.close()
        emu.stop()
    failed = [c for c in outcome.checks if c.status not in (CheckStatus.PASS, CheckStatus.SKIP)]
    assert not failed, failed
    assert outcome.setpoint_rate_hz is not None
    assert outcome.setpoint_rate_hz >= 20.0
    assert len(flooder.sent) >= 2  # both sides of the link were flooded
    assert min(flooder.sent.values()) > 1000  # more than a second's worth to each port
    stats = _stats(emu)
    assert sum(stats.get(k, 0) for k in DROPPED[link]) > 500, stats
