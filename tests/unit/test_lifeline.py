"""The emulator's parent lifeline: a gone parent stops it, and a stuck stop is cut short."""

from __future__ import annotations

import os
import threading
import time

from sim_hil.lifeline import EXIT_STATUS_ORPHANED, parent_alive, watch_parent


def test_a_live_parent_is_left_alone() -> None:
    stop = threading.Event()
    exits: list[int] = []
    watch_parent(os.getppid(), stop, poll_s=0.01, grace_s=0.01, exit_now=exits.append,
                 death_signal=False)  # fmt: skip
    time.sleep(0.2)
    assert parent_alive(os.getppid())
    assert not stop.is_set()
    assert exits == []


def test_a_gone_parent_sets_stop_then_exits_after_the_grace() -> None:
    # Arrange: a pid that is not this process's parent stands for a parent that died
    stop = threading.Event()
    exits: list[tuple[int, float]] = []
    t0 = time.monotonic()
    # Act
    thread = watch_parent(os.getppid() + 100_000, stop, poll_s=0.01, grace_s=0.3,
                          exit_now=lambda s: exits.append((s, time.monotonic() - t0)),
                          death_signal=False)  # fmt: skip
    # Assert: stop at once, the hard exit only after the grace
    assert stop.wait(1.0)
    assert exits == []
    thread.join(timeout=5.0)
    assert len(exits) == 1
    status, after_s = exits[0]
    assert status == EXIT_STATUS_ORPHANED
    assert 0.3 <= after_s < 2.0


def test_an_operator_stop_does_not_end_the_watch() -> None:
    # A stop set by SIGTERM (the death signal's own path) must still get the deadline.
    stop = threading.Event()
    stop.set()
    exits: list[int] = []
    thread = watch_parent(os.getppid() + 100_000, stop, poll_s=0.01, grace_s=0.05,
                          exit_now=exits.append, death_signal=False)  # fmt: skip
    thread.join(timeout=5.0)
    assert exits == [EXIT_STATUS_ORPHANED]
