"""``MotionCaptureSource``: a rigid body from a libmotioncapture system (pip ``motioncapture``).

URI (after ``motioncapture:``): ``SYSTEM:HOST/BODY``, e.g. ``optitrack:192.168.0.135/cf1``,
``vicon:10.0.0.2/cf1``, ``qualisys:10.0.0.3/cf1``, ``vrpn:10.0.0.4/cf1``. The system names are
libmotioncapture's (``vicon``, ``optitrack``, ``optitrack_closed_source``, ``qualisys``,
``nokov``, ``vrpn``, ``motionanalysis``, ``mock``).

The mocap system must stream a z-up frame (OptiTrack Motive: Up Axis = Z), which we fly in as
ENU; the rigid body's quaternion (x, y, z, w) gives roll, pitch, yaw (FLU body). The package is
imported only when a source is created, so the flight stack runs without it.

``waitForNextFrame`` has no timeout in libmotioncapture; the receive thread is therefore a
daemon that ``close()`` stops at the next frame (or the process exit).
"""

from __future__ import annotations

import importlib
import logging
import math
import threading
import time
from typing import Any

from flightstack.core.errors import InvalidInput
from flightstack.core.frames import euler_from_quat
from flightstack.core.types import Pose
from flightstack.transport.errors import ConnectFailed, DependencyMissing, UnsupportedLink

logger = logging.getLogger(__name__)

SYSTEMS = ("vicon", "optitrack", "optitrack_closed_source", "qualisys", "nokov", "vrpn",
           "motionanalysis", "mock")  # fmt: skip


def parse_target(target: str) -> tuple[str, str, str]:
    """(system, host, body) of ``SYSTEM:HOST/BODY``.

    Raises:
        UnsupportedLink: Malformed or unknown system.
    """
    system, _, rest = target.partition(":")
    host, _, body = rest.partition("/")
    if system not in SYSTEMS or not host or not body:
        raise UnsupportedLink(
            f"motioncapture:{target}: expected SYSTEM:HOST/BODY with SYSTEM one of {SYSTEMS}"
        )
    return system, host, body


def import_motioncapture() -> Any:
    """The ``motioncapture`` module.

    Raises:
        DependencyMissing: Not installed (says what to install).
    """
    try:
        return importlib.import_module("motioncapture")
    except ImportError as e:
        raise DependencyMissing(
            "mocap source needs libmotioncapture's Python binding: pip install motioncapture"
        ) from e


def pose_of(obj: Any, t_s: float) -> Pose | None:
    """Our pose of a libmotioncapture rigid body (None when it is not tracked: NaN values)."""
    x, y, z = (float(v) for v in obj.position)
    q = obj.rotation
    if not all(math.isfinite(v) for v in (x, y, z, q.x, q.y, q.z, q.w)):
        return None
    roll, pitch, yaw = euler_from_quat(float(q.x), float(q.y), float(q.z), float(q.w))
    try:
        return Pose(x, y, z, yaw, roll, pitch, t_s)
    except InvalidInput:
        return None


class MotionCaptureSource:
    """Latest pose of one rigid body (see the module docstring)."""

    def __init__(self, target: str, *, start: bool = True) -> None:
        self.system, self.host, self.body = parse_target(target)
        module = import_motioncapture()
        try:
            self._mc = module.connect(self.system, {"hostname": self.host})
        except (RuntimeError, OSError, ValueError) as e:
            raise ConnectFailed(f"motioncapture:{target}: cannot connect: {e}") from e
        self._lock = threading.Lock()
        self._latest: Pose | None = None
        self._stop = threading.Event()
        self.frames = 0
        self._thread = threading.Thread(target=self._run, name="motioncapture", daemon=True)
        if start:
            self._thread.start()

    def poll_frame(self) -> None:
        """Wait for one frame and take the body's pose from it (the thread calls this)."""
        self._mc.waitForNextFrame()
        obj = self._mc.rigidBodies.get(self.body)
        self.frames += 1
        pose = None if obj is None else pose_of(obj, time.monotonic())
        if pose is not None:
            with self._lock:
                self._latest = pose

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                self.poll_frame()
            except (RuntimeError, OSError) as e:
                logger.warning("motioncapture: frame error: %s", e)
                self._stop.wait(0.1)

    def latest(self) -> Pose | None:
        """The newest tracked pose (ENU; timestamp on the host monotonic clock)."""
        with self._lock:
            return self._latest

    def close(self) -> None:
        """Stop after the current frame (the thread is a daemon; see the module docstring)."""
        self._stop.set()
