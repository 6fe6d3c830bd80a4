"""The fault matrix's judging: behaviour from a summary, per-link expectations, the rows' files."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import pytest

from flightstack.app.fault_inputs import _ring_centres, _sealed_ring
from flightstack.app.faults_matrix import (
    CARRY_ON,
    HOLD,
    LAND,
    RETURN,
    ROWS,
    FaultRow,
    RowResult,
    measured_behaviour,
)

NOMINAL = ["arm", "takeoff", "spin_scan", "select", "plan", "fly", "spin_scan"]


@pytest.mark.parametrize(
    ("states", "reason", "expected"),
    [
        ([*NOMINAL, "select", "return_home", "land", "done"], "complete", CARRY_ON),
        ([*NOMINAL, "hold", "fly", "select", "return_home", "land", "done"], "time budget", HOLD),
        ([*NOMINAL, "return_home", "land", "done"], "battery reserve", RETURN),
        ([*NOMINAL, "hold", "land", "done"], "tracking", LAND),
        ([*NOMINAL, "land", "emergency_land", "done"], "link", LAND),
        (["arm", "done"], "arm: refused", "error"),
    ],
)
def test_measured_behaviour(states: list[str], reason: str, expected: str) -> None:
    assert measured_behaviour({"states": states, "termination_reason": reason}) == expected


def test_a_row_passes_only_as_expected_landed_unhit_and_with_a_whole_log() -> None:
    row = FaultRow("x", "x", HOLD, "x", per_link=(("mavlink", LAND, "firmware"),))
    ok = RowResult(row, "crazyflie", 0, HOLD, True, 0, "complete", "whole", 1.0, Path("r"))
    assert ok.ok
    assert not RowResult(row, "mavlink", 0, HOLD, True, 0, "", "whole", 1.0, Path("r")).ok
    assert RowResult(row, "mavlink", 0, LAND, True, 0, "", "whole", 1.0, Path("r")).ok
    for bad in ({"landed": False}, {"collisions": 1}, {"collisions": None}, {"log": "x"}):
        fields = {**ok.__dict__, **bad}
        assert not RowResult(**fields).ok


def test_every_row_names_an_existing_fault_file_for_both_links() -> None:
    for row in ROWS:
        for link in ("mavlink", "crazyflie"):
            path = row.faults_path(link)
            assert path is None or path.is_file(), (row.name, link)
    assert {r.expect for r in ROWS} == {CARRY_ON, HOLD, RETURN, LAND}


def test_pocket_rings_are_sealed_and_clear_of_the_start() -> None:
    ring = _sealed_ring(1.0, 1.0)
    gaps = [math.dist(a, b) for a, b in itertools.pairwise(ring)]
    assert max(gaps) < 2 * 0.25  # neighbouring 0.25 m poles overlap: nothing passes
    world = {"arena_side_m": 5.0, "pole_radius_m": 0.25, "start": {"x": 2.0, "y": 2.0}}
    centres = _ring_centres(world, 2)
    assert len(centres) == 2
    assert all(((cx - 2.0) ** 2 + (cy - 2.0) ** 2) ** 0.5 > 1.9 for cx, cy in centres)


def test_a_take_off_after_the_faults_began_is_flagged(tmp_path: Path) -> None:
    from flightstack.app.faults_matrix import late_takeoff_s

    gt = tmp_path / "ground_truth.json"
    gt.write_text('{"events": [{"t": 53.2, "text": "Arming motors"}]}')
    assert late_takeoff_s(gt) == 53.2
    gt.write_text('{"events": [{"t": 4.5, "text": "Arming motors"}, {"t": 60, "text": "x"}]}')
    assert late_takeoff_s(gt) is None
    assert late_takeoff_s(tmp_path / "missing.json") is None
