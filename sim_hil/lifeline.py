"""The emulator's lifeline to the process that started it (``serve --parent-pid PID``).

A flight stack that runs the emulator as its child may die without a chance to stop it
(``kill -9``, an out-of-memory kill): the emulator must not fly on, orphaned. Two
mechanisms, either enough on its own:

* Linux: ``prctl(PR_SET_PDEATHSIG, SIGTERM)``, so the kernel sends SIGTERM (a clean stop:
  the ground truth is still written) the moment the parent dies;
* everywhere: a daemon thread that polls ``os.getppid()`` and sets the stop event once the
  parent is gone (the emulator was re-parented), within ``poll_s``.

Both are set up after the start, so a parent that died in between is caught by the first
check (``parent_alive``). Once the parent is gone the clean stop gets ``grace_s``; a stop that
has not ended the process by then (a server's close stuck on a dead peer, a loaded machine)
is cut short by ``os._exit`` after the log streams are flushed, so an orphan never flies on.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import logging
import os
import signal
import sys
import threading
import time
from collections.abc import Callable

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


EXIT_STATUS_ORPHANED = 3


def _hard_exit(status: int) -> None:
    """End the process now, the standard streams flushed first (no cleanup handlers run)."""
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(OSError, ValueError):  # closed or broken: nothing to save
            stream.flush()
    os._exit(status)


def watch_parent(
    pid: int,
    stop: threading.Event,
    poll_s: float = 0.25,
    grace_s: float = 1.5,
    exit_now: Callable[[int], None] = _hard_exit,
    death_signal: bool = True,
) -> threading.Thread:
    """Set ``stop`` once ``pid`` is no longer the parent; end the process ``grace_s`` later.

    The parent is checked now, then every ``poll_s``, whether or not ``stop`` was already
    set (a SIGTERM from the death signal sets it too, and its clean stop still needs the
    deadline). A process that ends within the grace takes this daemon thread with it.

    Args:
        pid: The parent's process id (the one that passed ``--parent-pid``).
        stop: The emulator's stop event.
        poll_s: Poll period, s (host time).
        grace_s: Host time the clean stop gets once the parent is gone, s. The poll plus the
            grace (1.75 s) leave margin under the 5 s an orphan may live: with 0.5 + 3.0 s a
            CI run on a busy 2-core machine saw the emulator alive 5 s after a ``kill -9``.
        exit_now: Called with ``EXIT_STATUS_ORPHANED`` when the grace is over (tests pass
            their own; the default flushes stdout and stderr and calls ``os._exit``).
        death_signal: Also ask the kernel for SIGTERM at the parent's death (Linux).

    Returns:
        The started daemon thread.
    """
    if death_signal:
        request_death_signal()

    def _watch() -> None:
        while parent_alive(pid):
            time.sleep(poll_s)
        logger.warning("parent process %d is gone: stopping (hard exit in %.1f s)", pid, grace_s)
        stop.set()
        time.sleep(grace_s)
        logger.error("clean stop took longer than %.1f s after the parent died: exiting", grace_s)
        exit_now(EXIT_STATUS_ORPHANED)

    thread = threading.Thread(target=_watch, name="parent-watch", daemon=True)
    thread.start()
    return thread
