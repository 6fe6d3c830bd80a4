"""Composition of vehicles and mocap sources from link URIs.

A link URI is ``SCHEME:TARGET``; the scheme picks a bridge and everything after the first
colon is handed verbatim to it (and from there to the protocol library's own URI parser):

* ``mavlink:udpin:0.0.0.0:14550``, ``mavlink:udpout:HOST:PORT``, ``mavlink:tcp:HOST:PORT``,
  ``mavlink:/dev/ttyUSB0:57600`` -> ``firmware_bridge.mavlink.vehicle.MavlinkVehicle``;
* ``crazyflie:radio://0/80/2M/E7E7E7E7E7``, ``crazyflie:udp://HOST:PORT``,
  ``crazyflie:usb://0`` -> ``firmware_bridge.crazyflie.vehicle.CrazyflieVehicle``;
* ``fake:`` -> the in-process ``FakeVehicle`` (tests, dry runs).

Bridges are named by ``"module:attribute"`` strings and imported only when used, so
``flightstack`` never imports ``firmware_bridge`` (an import-linter contract checks it).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from typing import Any, Protocol, cast

from flightstack.transport.errors import DependencyMissing, UnsupportedLink
from flightstack.transport.mocap import MocapSource
from flightstack.transport.ranges import RangeSource
from flightstack.transport.vehicle import Vehicle

VEHICLE_BRIDGES: Mapping[str, str] = {
    "mavlink": "firmware_bridge.mavlink.vehicle:MavlinkVehicle",
    "crazyflie": "firmware_bridge.crazyflie.vehicle:CrazyflieVehicle",
    "fake": "flightstack.transport.fake_uri:fake_from_uri",
}
"""Link scheme -> ``"module:callable"`` taking ``(target: str, **opts)`` and returning a Vehicle."""

MOCAP_SOURCES: Mapping[str, str] = {
    "motioncapture": "firmware_bridge.mocap.motioncapture_source:MotionCaptureSource",
    "simmocap": "firmware_bridge.mocap.sim_source:SimMocapSource",
}
"""Mocap scheme -> ``"module:callable"`` taking ``(target: str, **opts)``, giving a MocapSource."""

RANGE_SOURCES: Mapping[str, str] = {
    "can": "firmware_bridge.can.range_source:CanRangeSource",
}
"""Range scheme -> ``"module:callable"`` taking ``(target: str, **opts)``, giving a RangeSource."""

_HINTS = {
    "radio": "crazyflie:",
    "usb": "crazyflie:",
    "udp": "crazyflie: or mavlink:",
    "udpin": "mavlink:",
    "udpout": "mavlink:",
    "tcp": "mavlink:",
}


class Closeable(Protocol):
    """Anything with a bounded ``close()``."""

    def close(self) -> None:
        """Release resources."""
        ...


def split_uri(uri: str, known: Mapping[str, str]) -> tuple[str, str]:
    """Split ``SCHEME:TARGET`` and check the scheme is one of ``known``.

    Raises:
        UnsupportedLink: No scheme, or an unknown one (the message lists the known ones).
    """
    scheme, sep, target = uri.partition(":")
    names = ", ".join(f"{name}:" for name in known)
    if not sep or not scheme or not scheme.isidentifier():
        raise UnsupportedLink(f"link URI {uri!r} has no scheme; expected one of {names}")
    if scheme not in known:
        hint = _HINTS.get(scheme)
        extra = f" (did you mean {hint}{uri}?)" if hint else ""
        raise UnsupportedLink(f"unknown link scheme {scheme!r} in {uri!r}{extra}; known: {names}")
    return scheme, target


def load_entry_point(spec: str) -> Callable[..., Any]:
    """Import ``"package.module:attr[.attr]"`` and return the named object.

    Raises:
        DependencyMissing: The module (or one of its libraries) cannot be imported.
        UnsupportedLink: The attribute does not exist or is not callable.
    """
    module_name, _, attr_path = spec.partition(":")
    try:
        obj: Any = importlib.import_module(module_name)
    except ImportError as e:
        raise DependencyMissing(f"cannot import {module_name} for {spec!r}: {e}") from e
    for part in attr_path.split("."):
        obj = getattr(obj, part, None)
        if obj is None:
            raise UnsupportedLink(f"{spec!r}: {module_name} has no attribute {attr_path!r}")
    if not callable(obj):
        raise UnsupportedLink(f"{spec!r} is not callable")
    return cast(Callable[..., Any], obj)


def make_vehicle(uri: str, **opts: object) -> Vehicle:
    """Build (without connecting) the vehicle a link URI names.

    Raises:
        UnsupportedLink: Malformed URI, unknown scheme, or a bridge option it does not know.
        DependencyMissing: The bridge's library is not installed.
    """
    scheme, target = split_uri(uri, VEHICLE_BRIDGES)
    factory = load_entry_point(VEHICLE_BRIDGES[scheme])
    try:
        vehicle = factory(target, **opts)
    except TypeError as e:
        raise UnsupportedLink(f"{scheme}: bad bridge options {sorted(opts)}: {e}") from e
    if not isinstance(vehicle, Vehicle):
        raise UnsupportedLink(f"{VEHICLE_BRIDGES[scheme]!r} did not return a Vehicle")
    return vehicle


def open_vehicle(uri: str, *, timeout_s: float = 10.0, **opts: object) -> Vehicle:
    """Build the vehicle a link URI names and connect it.

    Args:
        uri: Link URI, e.g. ``mavlink:udpin:0.0.0.0:14550`` or ``crazyflie:udp://127.0.0.1:19850``.
        timeout_s: Connect timeout, s.
        **opts: Bridge options, passed to the bridge's constructor.

    Returns:
        The connected vehicle; the caller owns it and must ``close()`` it.

    Raises:
        UnsupportedLink: Malformed URI or unknown scheme.
        DependencyMissing: The bridge's library is not installed.
        ConnectFailed: The link cannot be opened.
        LinkTimeout: The vehicle did not answer within ``timeout_s``.
    """
    vehicle = make_vehicle(uri, **opts)
    try:
        vehicle.connect(timeout_s=timeout_s)
    except BaseException:
        vehicle.close()
        raise
    return vehicle


def open_mocap(uri: str, **opts: object) -> MocapSource:
    """Build and start the mocap source a URI names (``motioncapture:...``, ``simmocap:...``).

    Raises:
        UnsupportedLink: Malformed URI or unknown scheme.
        DependencyMissing: The source's library is not installed (the message says what to
            ``pip install``).
    """
    scheme, target = split_uri(uri, MOCAP_SOURCES)
    source = load_entry_point(MOCAP_SOURCES[scheme])(target, **opts)
    if not isinstance(source, MocapSource):
        raise UnsupportedLink(f"{MOCAP_SOURCES[scheme]!r} did not return a MocapSource")
    return source


def open_range_source(uri: str, **opts: object) -> RangeSource:
    """Build and start the range source a URI names (``can:virtual:ch0``, ``can:serial:...``).

    Raises:
        UnsupportedLink: Malformed URI or unknown scheme.
        ConnectFailed: The bus cannot be opened.
    """
    scheme, target = split_uri(uri, RANGE_SOURCES)
    source = load_entry_point(RANGE_SOURCES[scheme])(target, **opts)
    if not isinstance(source, RangeSource):
        raise UnsupportedLink(f"{RANGE_SOURCES[scheme]!r} did not return a RangeSource")
    return source


def start_mocap_relay(source: MocapSource, vehicle: Vehicle, rate_hz: float = 100.0) -> Closeable:
    """Forward fresh poses from ``source`` to ``vehicle.mocap`` on a bridge thread.

    Returns:
        The running relay; ``close()`` stops it.
    """
    relay_cls = load_entry_point("firmware_bridge.mocap.relay:MocapRelay")
    relay = relay_cls(source, vehicle.mocap, rate_hz=rate_hz)
    relay.start()
    return cast(Closeable, relay)
