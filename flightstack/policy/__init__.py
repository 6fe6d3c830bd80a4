"""The learned frontier policy at run time: ONNX model loading, spec check, selector.

``OnnxPolicySelector`` (method name ``policy``) is the only user of onnxruntime in the
project; ``spec`` holds the graph and metadata contract shared with ``training.export``.
"""

from flightstack.policy.onnx_selector import OnnxPolicyModel, OnnxPolicySelector, PolicyMetadata
from flightstack.policy.spec import spec_fingerprint, spec_json

__all__ = [
    "OnnxPolicyModel",
    "OnnxPolicySelector",
    "PolicyMetadata",
    "spec_fingerprint",
    "spec_json",
]
