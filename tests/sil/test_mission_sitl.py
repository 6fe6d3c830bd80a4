"""A whole mission per link against ``python -m sim_hil`` over the real protocol on loopback.

``flightstack sitl`` end to end: the emulator process on free ports, the MAVLink or CRTP
bridge, the executive, the flight log, the summary and the PNG. One short mission per link
(the 5 x 5 m arena, low density, a Crazyflie airframe, 10x real time), so CI stays within
about a minute each. The full 10-seed acceptance is ``scripts/sitl_acceptance.py``.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from mcap.reader import make_reader

from flightstack.app.cli import main

pytestmark = [pytest.mark.sil, pytest.mark.timeout(150)]


@pytest.mark.parametrize("link", ["mavlink", "crazyflie"])
def test_arena_mission_lands_complete_without_collision(link: str, tmp_path: Path) -> None:
    # Arrange
    out = tmp_path / link
    argv = ["sitl", "--link", link, "--profile", "arena", "--density", "low", "--seed", "3",
            "--vehicle", "crazyflie", "--selector", "nearest", "--speedup", "10",
            "--out", str(out), "--timeout", "100"]  # fmt: skip
    # Act
    status = main(argv)
    # Assert
    summary = json.loads((out / "summary.json").read_text())
    assert status == 0, summary
    assert summary["landed"] is True
    assert summary["termination_reason"] == "complete"
    assert summary["collisions"] == 0
    # Seed 3's arena has two poles in map corners whose shadows (about 2 m² of the 25) count
    # as reachable free area (cell centres connect past the poles) but have no frontier a
    # flight can reach; how much of them the beams happen to see moves coverage between
    # 0.89 and 0.99 (12 local runs 0.939-0.990, one CI run 0.889). A mission that stopped
    # early would be far below this; the 95 % acceptance is the forest's (issue 7, point 9).
    assert summary["coverage"] >= 0.85
    assert summary["decisions"] >= 2
    assert summary["states"][:4] == ["arm", "takeoff", "spin_scan", "select"]
    assert summary["states"][-3:] == ["return_home", "land", "done"]
    assert (out / "map.png").stat().st_size > 10_000
    with (out / "flight.mcap").open("rb") as f:
        topics = {ch.topic for _s, ch, _m in make_reader(f).iter_messages()}
    assert {"/pose", "/scan", "/map", "/decision", "/decision/scene", "/state", "/config"} <= topics
