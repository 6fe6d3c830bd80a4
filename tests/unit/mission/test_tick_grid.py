"""The tick loop keeps a fixed grid: late wake-ups do not slow the setpoint stream."""

from __future__ import annotations

import pytest

from flightstack.mission.runner import next_due

PERIOD = 0.04


def test_late_wake_ups_do_not_accumulate() -> None:
    due = None
    starts: list[float] = []
    t = 0.0
    for _ in range(250):  # every tick starts 3 ms after it was due
        due = next_due(due, t, PERIOD)
        starts.append(t)
        t = due + 0.003
    rate = (len(starts) - 1) / (starts[-1] - starts[0])
    assert rate == pytest.approx(1.0 / PERIOD, rel=1e-3)  # 25 Hz, not 1 / 0.043 = 23.3 Hz


def test_the_grid_restarts_after_a_stall_instead_of_bursting() -> None:
    due = next_due(None, 0.0, PERIOD)
    assert due == pytest.approx(0.04)
    # a 0.5 s stall: the next tick is one period after it, not a burst of 12 late ticks
    assert next_due(due, 0.54, PERIOD) == pytest.approx(0.58)
    # a clock held behind the grid by a whole period restarts it too
    assert next_due(0.58, 0.50, PERIOD) == pytest.approx(0.54)
    # less than a period late keeps the grid
    assert next_due(0.58, 0.61, PERIOD) == pytest.approx(0.62)


def test_shipped_executive_rate_has_margin_over_20_hz() -> None:
    from flightstack.mission.config import MissionConfig

    assert MissionConfig().tick_rate_hz >= 25.0
