"""``fake:`` link URIs: the wiring's entry point for the in-process ``FakeVehicle``."""

from __future__ import annotations

from typing import cast

from flightstack.core.clock import ManualClock
from flightstack.transport.errors import UnsupportedLink
from flightstack.transport.fake import FakeVehicle, RangeModel
from flightstack.transport.fake_model import FakeConfig
from flightstack.transport.fake_world import RoomWorld


def fake_from_uri(target: str, **opts: object) -> FakeVehicle:
    """Build a ``FakeVehicle`` from a ``fake:`` URI target (the wiring's entry point).

    ``fake:`` has no rangefinders; ``fake:room`` sees the default 5 x 5 m ``RoomWorld``.

    Args:
        target: ``""`` or ``"room"``.
        **opts: ``clock`` (ManualClock), ``config`` (FakeConfig), ``range_model``.

    Raises:
        UnsupportedLink: Unknown target or option.
    """
    unknown = set(opts) - {"clock", "config", "range_model"}
    if unknown:
        raise UnsupportedLink(f"fake: unknown options {sorted(unknown)}")
    if target not in ("", "room"):
        raise UnsupportedLink(f"fake:{target}: the fake knows only 'fake:' and 'fake:room'")
    clock = opts.get("clock")
    config = opts.get("config")
    model = opts.get("range_model")
    if clock is not None and not isinstance(clock, ManualClock):
        raise UnsupportedLink("fake: option clock must be a ManualClock")
    if config is not None and not isinstance(config, FakeConfig):
        raise UnsupportedLink("fake: option config must be a FakeConfig")
    if model is None and target == "room":
        model = RoomWorld()
    if model is not None and not callable(model):
        raise UnsupportedLink("fake: option range_model must be callable")
    return FakeVehicle(clock, config, cast(RangeModel | None, model), uri=f"fake:{target}")
