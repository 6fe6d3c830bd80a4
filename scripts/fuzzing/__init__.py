"""The fuzz targets of ``scripts/fuzz.py``, one module per family of decoders.

``harness`` holds the ``Target`` record, the ``Reader`` that draws structure from one
hypothesis byte string, and the byte-edit helper; ``mavlink_targets``, ``crtp_targets``,
``can_targets``, ``toml_targets`` and ``file_targets`` (ONNX model, MCAP flight log) hold the
setup and run functions of each decoder and the generators of their inputs.
``scripts/fuzz_targets.py`` puts them in its ``TARGETS`` table.
"""

from __future__ import annotations

import os

# pymavlink picks its wire version when first imported: MAVLink 2, as both sides speak.
os.environ.setdefault("MAVLINK20", "1")
