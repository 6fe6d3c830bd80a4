"""The MAVLink bridge makes one range scan per cycle of DISTANCE_SENSOR beams.

Each DISTANCE_SENSOR carries one beam. The mapper fuses every scan the store queues, so a
scan published after each message would fuse, once per cycle, a scan whose other beams are
from the cycle before (stamped with the new time). Here, fed by hand-made messages.
"""

from __future__ import annotations

import numpy as np

from firmware_bridge.mavlink.codec import M
from firmware_bridge.mavlink.state import MavlinkState
from flightstack.transport.store import EventQueue, TelemetryStore
from flightstack.transport.timing import LinkClock

# MAV_SENSOR_ROTATION: forward, right (yaw 90), back (yaw 180), left (yaw 270).
_ROTATIONS = (0, 2, 4, 6)


def _beam(t_ms: int, beam_id: int, cm: int) -> M.MAVLink_distance_sensor_message:
    return M.MAVLink_distance_sensor_message(
        t_ms, 2, 400, cm, M.MAV_DISTANCE_SENSOR_LASER, beam_id, _ROTATIONS[beam_id], 0
    )


def _state() -> tuple[MavlinkState, TelemetryStore]:
    store = TelemetryStore()
    return MavlinkState(store, EventQueue(), LinkClock(), beam_timeout_s=0.5), store


def _cycle(
    state: MavlinkState, t_ms: int, cms: list[int], ids: tuple[int, ...] = (0, 1, 2, 3)
) -> None:
    for i in ids:
        state.handle(_beam(t_ms, i, cms[i]))


def test_one_scan_per_cycle_with_every_beam_of_that_cycle() -> None:
    state, store = _state()
    _cycle(state, 1000, [100, 100, 100, 100])  # first cycle: the beam set is being learned
    assert store.new_ranges() == []
    _cycle(state, 1050, [100, 100, 100, 100])  # its first beam ends the first cycle
    assert len(store.new_ranges()) == 2
    _cycle(state, 1100, [110, 120, 130, 140])
    _cycle(state, 1200, [210, 220, 230, 240])
    scans = store.new_ranges()
    assert len(scans) == 2
    for scan, first in zip(scans, (1.1, 2.1), strict=True):
        assert np.all(scan.valid)
        # Every beam from the cycle itself, none from the cycle before.
        assert np.allclose(np.sort(scan.ranges_m), first + np.array([0.0, 0.1, 0.2, 0.3]))
    assert scans[1].timestamp_s > scans[0].timestamp_s


def test_beams_stamped_a_millisecond_apart_still_make_one_scan_per_cycle() -> None:
    state, store = _state()
    for t0 in (1000, 1100, 1200, 1300):
        for i in range(4):
            state.handle(_beam(t0 + i, i, 100 + t0 // 100))
    store.new_ranges()
    for t0 in (1400, 1500):
        for i in range(4):
            state.handle(_beam(t0 + i, i, 100 + t0 // 100))
    scans = store.new_ranges()
    assert len(scans) == 2
    assert [float(np.unique(s.ranges_m)[0]) for s in scans] == [1.14, 1.15]


def test_a_dropped_beam_publishes_the_cycle_when_the_next_one_starts() -> None:
    state, store = _state()
    _cycle(state, 1000, [100] * 4)
    _cycle(state, 1100, [110] * 4)
    store.new_ranges()
    _cycle(state, 1200, [120] * 4, ids=(0, 1, 3))  # beam 2 lost on the link
    assert store.new_ranges() == []  # still waiting for beam 2
    _cycle(state, 1300, [130] * 4)
    scans = store.new_ranges()
    assert len(scans) == 2
    # The short cycle keeps beam 2 from the cycle before (within the beam timeout).
    assert np.allclose(np.sort(scans[0].ranges_m), [1.1, 1.2, 1.2, 1.2])
    assert np.allclose(scans[1].ranges_m, 1.3)


def test_a_beam_that_goes_silent_stops_holding_the_cycle_back() -> None:
    state, store = _state()
    _cycle(state, 1000, [100] * 4)
    store.new_ranges()
    published = []
    for k in range(1, 12):  # beam 3 dead from here: 1.1 s, beyond the 0.5 s timeout
        _cycle(state, 1000 + 100 * k, [100 + k] * 4, ids=(0, 1, 2))
        published += store.new_ranges()
    last = published[-1]
    assert last.ranges_m.size == 3  # the dead beam left the scan
    # Once it timed out, each cycle is published when it completes, not a cycle late.
    assert np.allclose(last.ranges_m, 1.11)
