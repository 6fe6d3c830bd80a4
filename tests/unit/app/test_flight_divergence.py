"""scripts/flight_divergence.py: where two flights part, and the spreads (hand-made cases)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from flightstack.app.schemas import pack_states
from tests.script_loader import load_script

ROWS, COLS = 4, 5


def _script() -> Any:
    return load_script("flight_divergence")


def _decision(
    goal: tuple[float, float] | None,
    changed: int = 0,
    pose: tuple[float, float] = (0.0, 0.0),
    frontiers: int = 2,
) -> dict[str, Any]:
    states = np.zeros((ROWS, COLS), np.int8)
    states.flat[:changed] = 1
    return {
        "goal_xy": None if goal is None else list(goal),
        "spec": {"rows": ROWS, "cols": COLS},
        "states": pack_states(states),
        "pose": {"x": pose[0], "y": pose[1]},
        "frontiers": [{}] * frontiers,
    }


def test_the_first_decision_whose_goals_lie_apart_is_found_with_what_differed() -> None:
    fd = _script()
    a = [_decision((1.0, 1.0)), _decision((2.0, 0.0)), _decision((3.0, 0.0))]
    # Decision 0 within the tolerance (0.1 m apart); decision 1 a metre apart, from a map
    # with 3 cells changed and a pose 0.2 m away, having seen 3 frontiers.
    b = [
        _decision((1.1, 1.0)),
        _decision((2.0, 1.0), changed=3, pose=(0.0, 0.2), frontiers=3),
        _decision((3.0, 0.0)),
    ]
    d = fd.first_divergence(a, b, 0.3)
    assert d.index == 1
    assert d.cells == 3
    assert d.pose_m == pytest.approx(0.2)
    assert d.frontiers == (2, 3)


def test_flights_that_never_part_report_the_shorter_count() -> None:
    fd = _script()
    a = [_decision((1.0, 1.0)), _decision(None)]
    b = [_decision((1.0, 1.0)), _decision(None), _decision((5.0, 5.0))]
    d = fd.first_divergence(a, b, 0.3)
    assert d.index == 2
    assert d.cells == -1
    assert math.isnan(d.pose_m)
    # One flight chose and the other did not: that is parting too.
    assert fd.first_divergence([_decision(None)], [_decision((1.0, 1.0))], 0.3).index == 0


def test_agreement_and_spreads() -> None:
    fd = _script()
    assert fd.paths_agree(1.15, 1.0)
    assert fd.paths_agree(1.0, 1.15)
    assert not fd.paths_agree(1.16, 1.0)
    assert not fd.paths_agree(1.0, 1.16)
    # ln r = +-0.1 per pair: each flight spreads 0.1 / sqrt(2).
    assert fd.flight_sd([math.exp(0.1), math.exp(-0.1)]) == pytest.approx(0.1 / math.sqrt(2))
    assert math.isnan(fd.flight_sd([]))
    row = {"profile": "arena", "density": "low", "seed": 1, "selector": "policy"}
    rows = [
        {**row, "env_paths_m": [1.0, math.exp(0.2)]},
        {**row, "link": "mavlink", "env_paths_m": [1.0, math.exp(0.2)]},  # same world: once
        {**row, "seed": 2, "env_paths_m": [2.0]},  # one draw: no spread to count
    ]
    assert fd.env_sd(rows) == pytest.approx(math.sqrt(0.02))


def test_flights_pair_by_world_and_selector_and_a_folder_without_a_log_is_skipped(
    tmp_path: Path,
) -> None:
    fd = _script()

    def flight(seed: int, selector: str, link: str) -> Any:
        return fd.Flight(tmp_path, ("arena", "low", seed, selector), link, 20.0, [])

    flights = [
        flight(1, "policy", "crazyflie"),
        flight(1, "policy", "mavlink"),
        flight(1, "nearest", "crazyflie"),
        flight(2, "policy", "crazyflie"),
        flight(2, "policy", "mavlink"),
        flight(2, "policy", "crazyflie"),
    ]
    found = fd.pairs(flights)
    assert len(found) == 1 + 3
    assert all(a.key == b.key for a, b in found)
    (tmp_path / "summary.json").write_text("{}")
    assert fd.load_flight(tmp_path) is None


def test_the_flights_extra_cells_and_a_goal_outside_the_fence() -> None:
    fd = _script()
    spec = {"origin_x": 0.0, "origin_y": 0.0, "resolution_m": 0.1, "rows": ROWS, "cols": COLS}
    env_states = np.full((ROWS, COLS), -1, np.int8)
    env_states[0, :3] = 0
    flight_states = env_states.copy()
    flight_states[1, :2] = 0  # two cells only the flight knows
    flight_states[0, 2] = -1  # one only the env knows
    env = {"spec": spec, "states": pack_states(env_states), "goal_xy": [0.45, 0.2]}
    flight = {"spec": spec, "states": pack_states(flight_states), "goal_xy": [0.25, 0.2]}
    assert fd.extra_cells(env, flight) == (2, 1)
    # The map is 0.5 x 0.4 m: with a 0.1 m margin, x = 0.45 lies outside, x = 0.25 inside.
    assert fd.outside_fence(env, 0.1)
    assert not fd.outside_fence(flight, 0.1)
    assert not fd.outside_fence({**env, "goal_xy": None}, 0.1)


def test_an_env_episode_recorded_as_decisions_is_the_one_whose_path_it_reports() -> None:
    pytest.importorskip("gymnasium")
    from flightstack.app.schemas import unpack_states

    fd = _script()
    record: list[dict[str, Any]] = []
    key = ("arena", "low", 3, "nearest")
    path_m, steps = fd.env_episode(key, Path("unused.onnx"), {}, 0, record)
    again, _ = fd.env_episode(key, Path("unused.onnx"), {}, 0)
    assert path_m == pytest.approx(again)  # recording does not change the episode
    assert len(record) == steps > 3
    first = record[0]
    states = unpack_states(first["states"], first["spec"]["rows"], first["spec"]["cols"])
    assert states.shape == (50, 50)
    assert first["goal_xy"] in [f["goal_xy"] for f in first["frontiers"]]
    # Laid next to itself, an episode never parts.
    assert fd.first_divergence(record, record, 0.3).index == len(record)
