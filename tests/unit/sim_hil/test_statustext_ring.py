"""The autopilot's STATUSTEXT ring: every consumer, with its own cursor, gets every text."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from sim_hil.autopilot import Autopilot, AutopilotKind
from sim_hil.autopilot_core import STATUSTEXT_RING_SIZE

REFUSAL = "PreArm: mocap/position not available"


def _say(ap: Autopilot, text: str, severity: int = 6) -> None:
    ap._say(severity, text)  # the autopilot's one producer of texts


def test_two_cursors_each_get_every_text_once() -> None:
    ap = Autopilot(AutopilotKind.ARDUCOPTER)
    a = b = 0
    _say(ap, "one")
    a, got_a = ap.statustext_since(a)
    _say(ap, "two", 4)
    b, got_b = ap.statustext_since(b)
    a, more_a = ap.statustext_since(a)
    assert got_a == [(6, "one")]
    assert more_a == [(4, "two")]
    assert got_b == [(6, "one"), (4, "two")]
    assert ap.statustext_since(a) == (a, [])
    assert ap.statustext_since(b) == (b, [])
    assert a == b == ap.statustext_cursor == 2


def test_drain_keeps_its_own_cursor_beside_the_others() -> None:
    ap = Autopilot(AutopilotKind.PX4)
    _say(ap, "boot")
    assert ap.statustext_drain() == [(6, "boot")]
    assert ap.statustext_drain() == []
    assert ap.statustext_since(0)[1] == [(6, "boot")]  # draining took nothing from others


def test_a_consumer_far_behind_gets_the_newest_ring_full() -> None:
    ap = Autopilot(AutopilotKind.ARDUCOPTER)
    n = STATUSTEXT_RING_SIZE + 50
    for i in range(n):
        _say(ap, f"t{i}")
    cursor, got = ap.statustext_since(0)
    assert cursor == n
    assert len(got) == STATUSTEXT_RING_SIZE
    assert got[0] == (6, "t50")
    assert got[-1] == (6, f"t{n - 1}")
    assert ap.statustext_since(n - 3)[1] == [(6, f"t{n - 3}"), (6, f"t{n - 2}"), (6, f"t{n - 1}")]
    assert ap.statustext_since(n + 10) == (n, [])  # a cursor from the future: nothing


def test_refusals_reach_the_ring_once_per_reason_per_two_seconds() -> None:
    ap = Autopilot(AutopilotKind.ARDUCOPTER)  # no mocap: arming is refused
    cursor = ap.statustext_cursor
    for i in range(10):  # a client retrying at 10 Hz
        ap.tick(0.1 * (i + 1))
        assert not ap.arm().accepted
    cursor, texts = ap.statustext_since(cursor)
    assert [t for _, t in texts] == [REFUSAL]
    ap.tick(3.0)
    ap.arm()
    assert [t for _, t in ap.statustext_since(cursor)[1]] == [REFUSAL]


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.booleans(), st.integers(0, 2)), min_size=1, max_size=120))
def test_interleaved_consumers_see_exactly_the_texts_said(ops: list[tuple[bool, int]]) -> None:
    ap = Autopilot(AutopilotKind.CRAZYFLIE)
    start = ap.statustext_cursor
    cursors = [start, start, start]
    seen: list[list[tuple[int, str]]] = [[], [], []]
    said: list[tuple[int, str]] = []
    for i, (speak, who) in enumerate(ops):
        if speak:
            _say(ap, f"text {i}", i % 8)
            said.append((i % 8, f"text {i}"))
        else:
            cursors[who], got = ap.statustext_since(cursors[who])
            seen[who].extend(got)
    for who in range(3):
        cursors[who], got = ap.statustext_since(cursors[who])
        seen[who].extend(got)
        assert seen[who] == said
