"""BeamHealth: no-returns through confirmed obstacles are withheld; a beam that keeps
contradicting the map is dead until it returns again. Hand-made maps and readings."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flightstack.core.types import GridSpec, Pose, RangeScan
from flightstack.mapping import OccupancyGrid
from flightstack.mission.beam_health import (
    DEAD_AFTER,
    QUIET_READINGS,
    SILENT_READINGS,
    BeamHealth,
)

ANGLES = np.array([-math.pi / 2, 0.0, math.pi / 2, math.pi])  # right, front, left, back
SPEC = GridSpec.centered(10.0, 0.1)


def _scan(hits: list[bool], valid: list[bool] | None = None) -> RangeScan:
    hit = np.array(hits)
    ranges = np.where(hit, 1.0, 4.0)
    v = np.ones(4, dtype=bool) if valid is None else np.array(valid)
    return RangeScan(ANGLES.copy(), ranges, hit, 4.0, 0.02, 0.0, v)


def _map_with_pole(x: float, y: float, log_odds: float) -> np.ndarray:
    values = np.zeros(SPEC.shape, dtype=np.float32)
    r, c = SPEC.cell_of(x, y)
    values[r - 1 : r + 2, c - 1 : c + 2] = log_odds
    return values


POSE = Pose(0.0, 0.0, 1.0, 0.0)  # facing +x: the front beam looks at the pole at x = 1.5


def test_a_no_return_through_a_confirmed_pole_is_withheld() -> None:
    health = BeamHealth()
    out, events = health.screen(_scan([False] * 4), POSE, _map_with_pole(1.5, 0.0, 3.5), SPEC)
    assert out.valid.tolist() == [True, False, True, True]  # only the front crosses the pole
    assert events == []
    assert health.withheld == 1


def test_a_single_spike_is_not_confirmed_and_is_cleared_as_usual() -> None:
    health = BeamHealth()
    out, _ = health.screen(_scan([False] * 4), POSE, _map_with_pole(1.5, 0.0, 0.85), SPEC)
    assert out.valid.all()


def test_the_map_range_limits_the_check() -> None:
    # The mapper clips at 1 m: a no-return then says nothing about a pole 1.5 m away.
    health = BeamHealth()
    values = _map_with_pole(1.5, 0.0, 3.5)
    out, _ = health.screen(_scan([False] * 4), POSE, values, SPEC, map_range_m=1.0)
    assert out.valid.all()


def test_the_heading_turns_the_beams() -> None:
    # Yawed 90 deg left, it is the right beam (-90 deg, body) that looks along +x.
    health = BeamHealth()
    pose = Pose(0.0, 0.0, 1.0, math.pi / 2)
    out, _ = health.screen(_scan([False] * 4), pose, _map_with_pole(1.5, 0.0, 3.5), SPEC)
    assert out.valid.tolist() == [False, True, True, True]


def test_a_beam_that_keeps_contradicting_is_dead_then_a_return_revives_it() -> None:
    health = BeamHealth()
    pole = _map_with_pole(1.5, 0.0, 3.5)
    events = []
    for _ in range(QUIET_READINGS - 1):
        events += health.screen(_scan([False] * 4), POSE, pole, SPEC)[1]
    assert events == []  # DEAD_AFTER contradictions, but not yet quiet long enough
    events += health.screen(_scan([False] * 4), POSE, pole, SPEC)[1]
    assert [(e.angle_rad, e.dead) for e in events] == [(0.0, True)]
    # Dead: its no-returns are withheld even where the map has nothing.
    empty = np.zeros(SPEC.shape, dtype=np.float32)
    out, _ = health.screen(_scan([False] * 4), POSE, empty, SPEC)
    assert out.valid.tolist() == [True, False, True, True]
    # One return revives it.
    out, events = health.screen(_scan([False, True, False, False]), POSE, empty, SPEC)
    assert out.valid.all()
    assert [(e.angle_rad, e.dead) for e in events] == [(0.0, False)]
    assert health.dead == set()


def test_a_return_between_contradictions_keeps_a_beam_alive() -> None:
    health = BeamHealth()
    pole = _map_with_pole(1.5, 0.0, 3.5)
    for k in range(3 * DEAD_AFTER):
        hit = k % (DEAD_AFTER - 1) == 0
        health.screen(_scan([False, hit, False, False]), POSE, pole, SPEC)
    assert health.dead == set()


def test_invalid_readings_are_left_alone() -> None:
    health = BeamHealth()
    pole = _map_with_pole(1.5, 0.0, 3.5)
    for _ in range(2 * DEAD_AFTER):
        out, events = health.screen(_scan([False] * 4, [True, False, True, True]), POSE, pole, SPEC)
        assert events == []
    assert out.valid.tolist() == [True, False, True, True]


def test_a_withheld_no_return_keeps_a_mapped_pole_that_a_dead_beam_would_erase() -> None:
    # End to end with the real grid: map a pole with returns, then feed a dead front beam.
    grid = OccupancyGrid(SPEC)
    returns = RangeScan(np.array([0.0]), np.array([1.5]), np.array([True]), 4.0, 0.02)
    for _ in range(5):
        grid.integrate(returns, POSE)
    r, c = SPEC.cell_of(1.55, 0.0)
    assert grid.log_odds()[r, c] >= 1.5
    dead = RangeScan(np.array([0.0]), np.array([4.0]), np.array([False]), 4.0, 0.02)
    unscreened = grid.copy()
    for _ in range(20):
        unscreened.integrate(dead, POSE)
    assert unscreened.log_odds()[r, c] < 0.0  # the pole is gone from the map
    health = BeamHealth()
    for _ in range(QUIET_READINGS + 10):
        screened, _ = health.screen(dead, POSE, grid.log_odds(), SPEC)
        if screened.valid.any():
            grid.integrate(screened, POSE)
    assert grid.log_odds()[r, c] >= 1.5  # still a confirmed obstacle
    assert 0.0 in health.dead


def test_a_beam_silent_while_two_others_return_is_dead_without_a_map() -> None:
    # Nothing mapped yet in its way: the witnesses convict it (SILENT_READINGS readings).
    health = BeamHealth()
    empty = np.zeros(SPEC.shape, dtype=np.float32)
    events = []
    for k in range(SILENT_READINGS):
        on_pole = k % 2 == 0  # the other three return every other reading
        events += health.screen(_scan([on_pole, False, on_pole, on_pole]), POSE, empty, SPEC)[1]
    assert [(e.angle_rad, e.dead) for e in events] == [(0.0, True)]


def test_open_space_convicts_no_one() -> None:
    health = BeamHealth()
    empty = np.zeros(SPEC.shape, dtype=np.float32)
    for _ in range(3 * SILENT_READINGS):
        out, events = health.screen(_scan([False] * 4), POSE, empty, SPEC)
        assert events == []
        assert out.valid.all()


def test_one_witness_is_not_enough() -> None:
    health = BeamHealth()
    empty = np.zeros(SPEC.shape, dtype=np.float32)
    for _ in range(3 * SILENT_READINGS):
        health.screen(_scan([False, False, False, True]), POSE, empty, SPEC)
    assert health.dead == set()


def test_a_live_beam_faces_the_path_once_the_front_one_is_dead() -> None:
    health = BeamHealth()
    assert health.forward_offset_rad(ANGLES) is None
    health.dead = {0.0}
    assert abs(health.forward_offset_rad(ANGLES) or 0.0) == pytest.approx(math.pi / 2)
    health.dead = {round(math.pi, 2)}  # the back one dead: the front still looks ahead
    assert health.forward_offset_rad(ANGLES) is None


def test_a_beam_along_a_pole_edge_that_returns_soon_is_not_declared_dead() -> None:
    # Eight contradictions in a row, then a return: a healthy beam grazing a pole.
    health = BeamHealth()
    pole = _map_with_pole(1.5, 0.0, 3.5)
    for _ in range(5):
        for _ in range(DEAD_AFTER + 2):
            health.screen(_scan([False] * 4), POSE, pole, SPEC)
        health.screen(_scan([False, True, False, False]), POSE, pole, SPEC)
    assert health.dead == set()
