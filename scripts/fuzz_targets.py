"""Fuzz targets: every decoder of both sides, called in-process on hypothesis-generated input.

Each ``Target`` builds its decoder once (``setup``), then ``run`` feeds it one generated input.
A run may raise only the decoder's documented error types (``allowed``); anything else is a
crash. Decoders that catch exceptions at their own per-message boundary (the emulator's
servers count them as ``handler_error``) get that boundary re-raising here, so a swallowed
bug is a crash too. Inputs are structured where a decoder checks a checksum (MAVLink packets
are packed with a correct CRC, DroneCAN transfers framed by dronecan) and then mutated, so the
fuzzing reaches the handlers and not only the checksum test.

This module is the table of targets (``TARGETS``, by name); each family of decoders lives in
the ``fuzzing`` package beside it (``scripts/fuzzing/``). Used by ``scripts/fuzz.py`` and by
``tests/unit/fuzz/test_fuzz_decoders.py`` (a short CI run).
"""

from __future__ import annotations

from fuzzing import can_targets, crtp_targets, file_targets, mavlink_targets, toml_targets
from fuzzing.harness import Reader, SwallowedError, Target, fuzz_bytes, mutate, reraise

from flightstack.core.errors import FlightstackError

TARGETS: dict[str, Target] = {
    t.name: t
    for t in (
        *mavlink_targets.TARGETS,
        *crtp_targets.TARGETS,
        *can_targets.TARGETS,
        *toml_targets.TARGETS,
        *file_targets.TARGETS,
    )
}
"""Every decoder under fuzz, by ``--decoder`` name: the emulator's and the bridge's MAVLink,
CRTP and DroneCAN decoders, the TOML files, the ONNX model and the flight log."""

__all__ = [
    "TARGETS",
    "FlightstackError",
    "Reader",
    "SwallowedError",
    "Target",
    "fuzz_bytes",
    "mutate",
    "reraise",
]
