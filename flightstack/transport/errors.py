"""Transport errors: the typed faults a ``Vehicle`` raises, below ``core.errors.TransportError``.

``LinkTimeout`` and ``CommandRejected`` live in ``flightstack.core.errors``; the leaves here add
what a link can additionally do wrong. Every message says what was waited for and for how long.
"""

from __future__ import annotations

from flightstack.core.errors import ConfigError, LinkTimeout, TransportError


class UnsupportedLink(ConfigError):
    """A link URI is malformed or names a scheme no bridge handles."""


class ConnectFailed(TransportError):
    """The link could not be opened at all (port closed, device missing, library error)."""


class LinkLost(LinkTimeout):
    """An open link went silent (heartbeat or packets stopped) or was dropped by the peer."""


class NotReady(LinkTimeout):
    """The vehicle did not become ready to fly within the timeout; the message says why."""


class NotConnected(TransportError):
    """A capability was used before ``connect()`` or after ``close()``."""


class CapabilityUnavailable(TransportError):
    """The vehicle lacks the capability (e.g. no rangefinder deck, no external-pose input)."""


class DependencyMissing(TransportError):
    """An optional library a bridge needs is not installed; the message names the package."""


__all__ = [
    "CapabilityUnavailable",
    "ConnectFailed",
    "DependencyMissing",
    "LinkLost",
    "NotConnected",
    "NotReady",
    "UnsupportedLink",
]
