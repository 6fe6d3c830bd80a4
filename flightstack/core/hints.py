"""One-line fixes for the mistakes a user of the command lines commonly makes.

Shared by every command line (``flightstack``, ``python -m sim_hil``): a link kind given as a
URI, a policy model path that does not exist, a port another program holds. Each check turns
the mistake into an error whose message says what to type instead, so the user sees one line
and no traceback.
"""

from __future__ import annotations

import argparse
import errno
from collections.abc import Iterator
from pathlib import Path
from typing import Final

from flightstack.core.errors import ConfigError

LINK_KINDS: Final[tuple[str, ...]] = ("mavlink", "crazyflie")
"""The link kinds ``flightstack sitl --link`` takes (the emulator picks the endpoint)."""

PORT_IN_USE: Final[str] = (
    "another program holds that port (an earlier run, MAVProxy, a ground station?): stop it or "
    "pick another port (0 = any free one, where the option allows)"
)


def link_kind(value: str) -> str:
    """``argparse`` type of ``sitl --link``: a kind, not a URI (``choices`` checks the rest).

    Raises:
        argparse.ArgumentTypeError: ``value`` looks like a URI (it has ``:`` or ``/``); the
            message names the kind to give instead.
    """
    if value in LINK_KINDS or (":" not in value and "/" not in value):
        return value
    kind = value.partition(":")[0]
    use = f"--link {kind}" if kind in LINK_KINDS else "--link mavlink or --link crazyflie"
    raise argparse.ArgumentTypeError(
        f"{value!r} is a URI: sitl takes the link kind ({use}) and serves its own loopback "
        "endpoint; to fly a vehicle at a URI use 'flightstack fly --link URI'"
    )


def require_model(path: Path, instead: str = "--selector nearest", what: str = "--model") -> Path:
    """Check a policy model file exists before anything starts.

    Args:
        path: The model path.
        instead: What to pass to run without a model, named in the message.
        what: Where the path came from (an option, a config key), named in the message.

    Raises:
        ConfigError: No file at ``path``; the message says how to make one or go without.
    """
    if not path.is_file():
        raise ConfigError(
            f"{what} {path}: no such file; export a policy there "
            f"(python -m training.export RUN_DIR --out {path}) or run without one ({instead})"
        )
    return path


def _chain(exc: BaseException) -> Iterator[BaseException]:
    """``exc`` and its causes (``raise ... from``) and contexts, each once."""
    seen: set[int] = set()
    current: BaseException | None = exc
    while current is not None and id(current) not in seen:
        seen.add(id(current))
        yield current
        current = current.__cause__ or current.__context__


def os_error_hint(exc: BaseException) -> str | None:
    """The fix for an OS error behind ``exc`` that users commonly cause, or None.

    Today: a port in use (``EADDRINUSE``), anywhere in the exception's cause chain (the
    bridges wrap the socket's ``OSError`` in their own errors).
    """
    for err in _chain(exc):
        if isinstance(err, OSError) and err.errno == errno.EADDRINUSE:
            return PORT_IN_USE
    return None


def with_hint(message: str, exc: BaseException) -> str:
    """``message``, followed by ``os_error_hint(exc)`` when there is one."""
    hint = os_error_hint(exc)
    return f"{message}: {hint}" if hint else message
