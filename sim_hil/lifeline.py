"""The emulator's lifeline to the process that started it (``serve --parent-pid PID``).

A flight stack that runs the emulator as its child may die without a chance to stop it
(``kill -9``, an out-of-memory kill): the emulator must not fly on, orphaned. Two
mechanisms, either enough on its own:

* Linux: ``prctl(PR_SET_PDEATHSIG, SIGTERM)``, so the kernel sends SIGTERM (a clean stop:
  the ground truth is still written) the moment the parent dies;
* everywhere: a daemon thread that polls ``os.getppid()`` and sets the stop event once the
  parent is gone (the emulator was re-parented), within ``poll_s``.

Both are set up after the start, so a parent that died in between is caught by the first
check (``parent_alive``).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import logging
import os
import signal
import sys
import threading

logger = logging.getLogger(__name__)

_PR_SET_PDEATHSIG = 1


def parent_alive(pid: int) -> bool:
    """True while ``pid`` is still this process's parent."""
    return os.getppid() == pid


def request_death_signal(signum: int = signal.SIGTERM) -> bool:
    """Ask the kernel for ``signum`` when the parent dies (Linux); True when it took."""
    if not sys.platform.startswith("linux"):
        return False
    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name, use_errno=True)
        ok = int(libc.prctl(_PR_SET_PDEATHSIG, int(signum), 0, 0, 0)) == 0
    except (OSError, AttributeError):
        return False
    if not ok:
        logger.warning("prctl(PR_SET_PDEATHSIG) failed: errno %d", ctypes.get_errno())
    return ok


def watch_parent(pid: int, stop: threading.Event, poll_s: float = 0.5) -> threading.Thread:
    """Set ``stop`` once ``pid`` is no longer the parent (checked now, then every ``poll_s``).

    Args:
        pid: The parent's process id (the one that passed ``--parent-pid``).
        stop: The emulator's stop event.
        poll_s: Poll period, s (host time).

    Returns:
        The started daemon thread (it ends when ``stop`` is set).
    """
    request_death_signal()

    def _watch() -> None:
        while not stop.is_set():
            if not parent_alive(pid):
                logger.warning("parent process %d is gone: stopping", pid)
                stop.set()
                return
            stop.wait(poll_s)

    thread = threading.Thread(target=_watch, name="parent-watch", daemon=True)
    thread.start()
    return thread
