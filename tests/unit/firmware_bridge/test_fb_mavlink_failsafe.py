"""The bridge's GCS-failsafe set-up: what it writes, and its heartbeat pace in vehicle time."""

from __future__ import annotations

import math

import pytest

from firmware_bridge.mavlink.codec import M
from firmware_bridge.mavlink.failsafe import (
    FS_GCS_LAND,
    FS_GCS_TIMEOUT_S,
    gcs_failsafe_senders,
    heartbeat_period_host_s,
)


class _Recorder:
    def __init__(self) -> None:
        self.sent: list[tuple[int, int, bytes, float, int]] = []

    def param_set_send(self, sysid: int, compid: int, name: bytes, value: float, kind: int) -> None:
        self.sent.append((sysid, compid, name, value, kind))


def test_failsafe_lands_after_a_timeout_longer_than_the_mission_hold() -> None:
    mav = _Recorder()
    for encode in gcs_failsafe_senders(1, 1):
        encode(mav)
    by_name = {name: (value, kind) for _, _, name, value, kind in mav.sent}
    assert by_name[b"FS_GCS_ENABLE"] == (float(FS_GCS_LAND), M.MAV_PARAM_TYPE_INT8)
    assert FS_GCS_LAND == 5  # land, never RTL: the straight way home may cross poles
    assert by_name[b"FS_GCS_TIMEOUT"][0] == FS_GCS_TIMEOUT_S > 8.0  # the hold timeout
    assert [name for _, _, name, _, _ in mav.sent][-1] == b"FS_GCS_ENABLE"  # timeout first
    assert {(s, c) for s, c, *_ in mav.sent} == {(1, 1)}


@pytest.mark.parametrize(
    ("period", "rate", "expected"),
    [(1.0, 1.0, 0.25), (1.0, 10.0, 0.1), (0.2, 1.0, 0.2), (1.0, 0.5, 0.25), (1.0, math.nan, 0.25)],
)
def test_heartbeats_come_once_a_vehicle_second_or_faster(
    period: float, rate: float, expected: float
) -> None:
    assert heartbeat_period_host_s(period, rate) == pytest.approx(expected)
