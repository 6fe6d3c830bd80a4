"""The contract between an exported policy model and the runtime: names, metadata, spec check.

``training.export`` writes, and ``OnnxPolicySelector`` reads, an ONNX model whose graph has

* inputs ``map`` (B, C, S, S) uint8 (the encoder's ``map_u8``, raw 0..255: the graph
  divides by 255 itself), ``frontiers`` (B, M, F) float32 (Eq. 1 features) and ``mask``
  (B, M) bool (True = a real frontier); B and M are dynamic;
* outputs ``logits`` (B, M) float32, exactly ``-inf`` on masked slots, and ``value`` (B, 1).

and whose ``metadata_props`` carry the keys below. The observation spec is identified by
``ObservationSpec.fingerprint()`` (SHA-256 of its canonical JSON), so any change of a field
(size, channels, K, Gaussian widths, encoder version) changes it.
"""

from __future__ import annotations

from typing import Final

from flightstack.core.errors import PolicySpecMismatch
from flightstack.exploration.observation import ObservationSpec

INPUT_NAMES: Final = ("map", "frontiers", "mask")
OUTPUT_NAMES: Final = ("logits", "value")

META_SPEC_JSON: Final = "obs_spec_json"
META_SPEC_FINGERPRINT: Final = "obs_spec_fingerprint"
META_TRAINING_CONFIG: Final = "training_config"
META_GIT_REVISION: Final = "git_revision"
META_NUM_TIMESTEPS: Final = "num_timesteps"
META_EVAL_SUMMARY: Final = "eval_summary"
META_VARIANT: Final = "policy_variant"
META_FORMAT: Final = "frontier_policy_format"
#: Version of the graph contract above; bump on any change of names, dtypes or meaning.
FORMAT_VERSION: Final = "1"


def spec_json(spec: ObservationSpec) -> str:
    """Canonical JSON of an observation spec (``ObservationSpec.to_json``)."""
    return spec.to_json()


def spec_fingerprint(spec: ObservationSpec) -> str:
    """Fingerprint of an observation spec (``ObservationSpec.fingerprint``, SHA-256 hex)."""
    return spec.fingerprint()


def check_fingerprint(model_fingerprint: str, runtime_fingerprint: str, where: str) -> None:
    """Refuse a model trained for another observation spec.

    Args:
        model_fingerprint: The fingerprint stored in the model.
        runtime_fingerprint: The fingerprint of the runtime's spec.
        where: The model's path, for the message.

    Raises:
        PolicySpecMismatch: The fingerprints differ.
    """
    if model_fingerprint != runtime_fingerprint:
        raise PolicySpecMismatch(
            f"{where}: model observation spec {model_fingerprint} does not match the runtime's "
            f"{runtime_fingerprint}; re-export the model for this spec or fix the profile"
        )
