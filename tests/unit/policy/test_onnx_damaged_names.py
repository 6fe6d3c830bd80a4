"""Damaged models whose names or metadata are not UTF-8 are a PolicyError (found by fuzzing).

The seed is ``scripts/fuzz_seeds/tiny_policy.onnx``: the shipped model's inputs, outputs and
metadata over a two-node graph, which loads cleanly as it is.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from flightstack.core.errors import PolicyError
from flightstack.policy.onnx_selector import OnnxPolicySelector

SEED = Path(__file__).resolve().parents[3] / "scripts" / "fuzz_seeds" / "tiny_policy.onnx"


def _with_byte(tmp_path: Path, after: bytes, offset: int) -> Path:
    data = bytearray(SEED.read_bytes())
    at = data.index(after) + offset
    data[at] = 0xE0  # a UTF-8 lead byte followed by ASCII: invalid
    path = tmp_path / "damaged.onnx"
    path.write_bytes(bytes(data))
    return path


def test_the_seed_model_loads() -> None:
    assert OnnxPolicySelector(SEED).metadata.spec_fingerprint


def test_non_utf8_metadata_value_is_a_policy_error(tmp_path: Path) -> None:
    # The byte lands inside the fingerprint's value: onnxruntime reads the file, pybind11
    # fails to decode the metadata map.
    path = _with_byte(tmp_path, b"obs_spec_fingerprint", len(b"obs_spec_fingerprint") + 10)
    with pytest.raises(PolicyError, match="metadata"):
        OnnxPolicySelector(path)


def test_non_utf8_output_name_is_a_policy_error(tmp_path: Path) -> None:
    # An output name that is not UTF-8: the session constructor raises UnicodeDecodeError.
    path = _with_byte(tmp_path, b"\x06logits\x12", 3)
    with pytest.raises(PolicyError, match="cannot be loaded"):
        OnnxPolicySelector(path)


def test_non_utf8_symbolic_dimension_is_a_policy_error(tmp_path: Path) -> None:
    # The map input's "batch" dimension name: read when the graph's shapes are checked.
    path = _with_byte(tmp_path, b"batch", 1)
    with pytest.raises(PolicyError, match="unreadable graph"):
        OnnxPolicySelector(path)


def test_non_utf8_input_name_is_a_policy_error(tmp_path: Path) -> None:
    # The "mask" input's name: the session loads, reading its inputs fails.
    path = _with_byte(tmp_path, b"mask", 1)
    with pytest.raises(PolicyError, match="unreadable graph inputs"):
        OnnxPolicySelector(path)
