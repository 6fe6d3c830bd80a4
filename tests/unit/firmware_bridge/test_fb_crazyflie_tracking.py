"""The Crazyflie bridge withholds a dead-reckoned pose (Kalman variance above the limit)."""

from __future__ import annotations

import math

import pytest

from firmware_bridge.crazyflie import codec
from sim_hil.servers.crtp_toc import POSITION_VAR_LOST_M2, POSITION_VAR_TRACKED_M2


@pytest.mark.parametrize(
    ("data", "expected"),
    [
        ({"kalman.varPX": 1e-4, "kalman.varPY": 2e-4}, True),
        ({"kalman.varPX": 1e-4, "kalman.varPY": 0.2}, False),  # one axis is enough
        ({"kalman.varPX": math.nan, "kalman.varPY": 1e-4}, False),
        ({"kalman.varPX": 1e-4}, None),  # incomplete: no verdict
        ({"stateEstimate.x": 1.0}, None),  # another block
    ],
)
def test_position_tracked(data: dict[str, float], expected: bool | None) -> None:
    assert codec.position_tracked(data, 0.05) is expected


def test_the_emulators_variances_sit_either_side_of_the_default_limit() -> None:
    from firmware_bridge.crazyflie.config import CrazyflieConfig

    limit = CrazyflieConfig().max_position_var_m2
    assert POSITION_VAR_TRACKED_M2 < limit < POSITION_VAR_LOST_M2
    assert ("kalman.varPX", "FP16") in codec.TRACKING_VARS
