"""``MocapRelay``: forwards fresh mocap poses to a vehicle's external-pose input on a thread.

The relay polls its ``MocapSource`` at ``rate_hz`` and forwards a pose only when it is newer
than the last one forwarded: a frozen mocap stream is not papered over by resending, so the
vehicle's estimator sees the loss. Link errors while forwarding are counted, not raised (the
vehicle's own link supervision reports them to the executive).
"""

from __future__ import annotations

import logging
import threading

from flightstack.core.errors import ConfigError, TransportError
from flightstack.transport.mocap import MocapSource
from flightstack.transport.vehicle import ExternalPoseInput

logger = logging.getLogger(__name__)


class MocapRelay:
    """Source -> vehicle external pose, at most ``rate_hz`` (default 100 Hz).

    Args:
        source: Where poses come from.
        target: The vehicle's ``mocap`` capability.
        rate_hz: Polling rate, Hz (the Crazyflie wants >= 50 Hz of extpos).
    """

    def __init__(
        self, source: MocapSource, target: ExternalPoseInput, rate_hz: float = 100.0
    ) -> None:
        if not 1.0 <= rate_hz <= 1000.0:
            raise ConfigError(f"MocapRelay rate_hz must be in [1, 1000], got {rate_hz}")
        self._source = source
        self._target = target
        self._period_s = 1.0 / rate_hz
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="mocap-relay", daemon=True)
        self.forwarded = 0
        self.errors = 0
        self._last_t: float | None = None

    def start(self) -> None:
        """Start the relay thread."""
        self._thread.start()

    def step(self) -> bool:
        """Forward the latest pose if it is new; True when one was forwarded."""
        pose = self._source.latest()
        if pose is None or (self._last_t is not None and pose.timestamp_s <= self._last_t):
            return False
        try:
            self._target.send_external_pose(pose)
        except TransportError as e:
            self.errors += 1
            if self.errors == 1:
                logger.warning("mocap relay: cannot forward poses: %s", e)
            return False
        self._last_t = pose.timestamp_s
        self.forwarded += 1
        return True

    def _run(self) -> None:
        while not self._stop.wait(self._period_s):
            self.step()

    def close(self) -> None:
        """Stop the thread (bounded wait)."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=1.0)
