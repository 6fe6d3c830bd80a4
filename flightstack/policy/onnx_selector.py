"""``OnnxPolicySelector``: the learned frontier selector, run by onnxruntime on the CPU.

The only module of the project that imports ``onnxruntime`` (DESIGN.md). It loads a model
written by ``python -m training.export`` (graph contract in ``flightstack.policy.spec``),
refuses a model trained for another ``ObservationSpec`` (``PolicySpecMismatch``) and a
missing or damaged file (``PolicyError`` with the path and the cause), and picks the
frontier with the highest logit among the valid ones. One session, one intra-op thread,
sequential execution: a decision costs a few milliseconds and never competes with the
flight loop for cores.

Symmetric views: the selector scores ``views`` rotations of the observation in one batch
(``flightstack.exploration.observation.view_batch``) and averages the logits per frontier.
The argmax of that mean is the argmax of the product of the views' action distributions (a
view's log-normaliser is the same for every frontier). Two views, the default, cost one
extra forward pass (about 1.5 ms on one core at 200x200).
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import onnxruntime as ort
from onnxruntime.capi import onnxruntime_pybind11_state as ort_state

from flightstack.core.errors import InvalidInput, PolicyError
from flightstack.exploration.observation import (
    DEFAULT_VIEWS,
    Observation,
    ObservationSpec,
    check_views,
    encode,
    frontier_scores,
    view_batch,
)
from flightstack.exploration.selectors import (
    DetourRule,
    SelectionContext,
    best_scored,
    require_frontiers,
)
from flightstack.policy import spec as contract

logger = logging.getLogger(__name__)

DEFAULT_DETOUR = DetourRule()
"""The detour rule the policy selects with unless told otherwise (a path over 5x the straight
distance plus 10 m; on 300 validation worlds it changed one episode, 43.6 m shorter)."""

FloatArray = npt.NDArray[np.float32]

#: onnxruntime's own exception types for unreadable or invalid models.
_ORT_ERRORS: tuple[type[BaseException], ...] = (
    ort_state.Fail,
    ort_state.InvalidArgument,
    ort_state.InvalidGraph,
    ort_state.InvalidProtobuf,
    ort_state.NoSuchFile,
    ort_state.RuntimeException,
    OSError,
    # A damaged file can hold names or metadata that are not UTF-8: pybind11 raises this
    # when it hands them to Python (found by scripts/fuzz.py).
    UnicodeDecodeError,
)


@dataclass(frozen=True)
class PolicyMetadata:
    """Provenance read from the model's ``metadata_props``.

    Attributes:
        path: The model file.
        spec_fingerprint: Fingerprint of the observation spec it was trained for.
        spec_json: That spec as canonical JSON.
        variant: ``attention`` or ``concat``.
        git_revision: Revision of the training code.
        num_timesteps: Training steps of the exported weights.
        training_config: The run's configuration (JSON object).
        eval_summary: The validation summary of the exported weights (JSON object).
    """

    path: Path
    spec_fingerprint: str
    spec_json: str
    variant: str
    git_revision: str
    num_timesteps: int
    training_config: dict[str, Any]
    eval_summary: dict[str, Any]


def _json_object(text: str) -> dict[str, Any]:
    try:
        value = json.loads(text) if text else {}
    except json.JSONDecodeError:
        return {"raw": text}
    return value if isinstance(value, dict) else {"value": value}


def _read_metadata(path: Path, props: dict[str, str]) -> PolicyMetadata:
    fingerprint = props.get(contract.META_SPEC_FINGERPRINT)
    if not fingerprint:
        raise PolicyError(
            f"{path}: no {contract.META_SPEC_FINGERPRINT} in the model metadata "
            "(not written by training.export?)"
        )
    fmt = props.get(contract.META_FORMAT, "")
    if fmt != contract.FORMAT_VERSION:
        raise PolicyError(
            f"{path}: graph format {fmt!r}, this runtime reads {contract.FORMAT_VERSION!r}"
        )
    try:
        steps = int(props.get(contract.META_NUM_TIMESTEPS, "0"))
    except ValueError:
        steps = -1
    return PolicyMetadata(
        path=path,
        spec_fingerprint=fingerprint,
        spec_json=props.get(contract.META_SPEC_JSON, ""),
        variant=props.get(contract.META_VARIANT, ""),
        git_revision=props.get(contract.META_GIT_REVISION, ""),
        num_timesteps=steps,
        training_config=_json_object(props.get(contract.META_TRAINING_CONFIG, "")),
        eval_summary=_json_object(props.get(contract.META_EVAL_SUMMARY, "")),
    )


def _open_session(path: Path, threads: int) -> ort.InferenceSession:
    if not path.is_file():
        raise PolicyError(f"policy model {path}: file not found")
    options = ort.SessionOptions()
    options.intra_op_num_threads = threads
    options.inter_op_num_threads = 1
    options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    options.log_severity_level = 3
    try:
        return ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
    except _ORT_ERRORS as e:
        raise PolicyError(f"policy model {path}: cannot be loaded ({type(e).__name__}: {e})") from e


def _check_graph(path: Path, session: ort.InferenceSession, spec: ObservationSpec) -> None:
    inputs = {i.name: i for i in session.get_inputs()}
    outputs = [o.name for o in session.get_outputs()]
    if tuple(sorted(inputs)) != tuple(sorted(contract.INPUT_NAMES)) or outputs[:1] != ["logits"]:
        raise PolicyError(
            f"{path}: graph inputs {sorted(inputs)} / outputs {outputs} are not "
            f"{list(contract.INPUT_NAMES)} / {list(contract.OUTPUT_NAMES)}"
        )
    map_shape = list(inputs["map"].shape)[1:]
    expected = [spec.channels, spec.size, spec.size]
    if map_shape != expected or inputs["map"].type != "tensor(uint8)":
        raise PolicyError(
            f"{path}: map input {inputs['map'].type}{map_shape}, expected uint8{expected}"
        )


class OnnxPolicyModel:
    """An exported frontier-policy graph in an onnxruntime session (no spec check).

    Args:
        model_path: The ``.onnx`` file.
        threads: Intra-op threads.

    Raises:
        PolicyError: Missing or damaged file, foreign graph or metadata.
    """

    def __init__(self, model_path: str | Path, threads: int = 1) -> None:
        self.path = Path(model_path)
        self._session = _open_session(self.path, threads)
        try:
            props = dict(self._session.get_modelmeta().custom_metadata_map)
        except _ORT_ERRORS as e:
            raise PolicyError(f"{self.path}: unreadable model metadata ({e})") from e
        self.metadata = _read_metadata(self.path, props)
        try:
            self._inputs = {i.name: i for i in self._session.get_inputs()}
        except _ORT_ERRORS as e:
            raise PolicyError(f"{self.path}: unreadable graph inputs ({e})") from e

    def check_spec(self, obs_spec: ObservationSpec) -> None:
        """Refuse the model unless it was trained for ``obs_spec``.

        Raises:
            PolicySpecMismatch: The fingerprints differ (both are named).
            PolicyError: The graph's map input does not have the spec's shape.
        """
        runtime = contract.spec_fingerprint(obs_spec)
        contract.check_fingerprint(self.metadata.spec_fingerprint, runtime, str(self.path))
        try:
            _check_graph(self.path, self._session, obs_spec)
        except _ORT_ERRORS as e:  # a name or symbolic dimension that is not UTF-8
            raise PolicyError(f"{self.path}: unreadable graph inputs or outputs ({e})") from e

    def run(
        self, grid: npt.NDArray[np.uint8], features: FloatArray, mask: npt.NDArray[np.bool_]
    ) -> tuple[FloatArray, FloatArray]:
        """Run a batch.

        Args:
            grid: (B, C, S, S) uint8 maps.
            features: (B, M, F) float32 frontier features.
            mask: (B, M) bool validity.

        Returns:
            ((B, M) float32 logits with ``-inf`` on masked slots, (B,) float32 values).

        Raises:
            PolicyError: onnxruntime refused the inputs or failed.
        """
        feeds = {
            "map": np.ascontiguousarray(grid, dtype=np.uint8),
            "frontiers": np.ascontiguousarray(features, dtype=np.float32),
            "mask": np.ascontiguousarray(mask, dtype=bool),
        }
        try:
            logits, value = self._session.run(list(contract.OUTPUT_NAMES), feeds)
        except _ORT_ERRORS as e:
            raise PolicyError(f"{self.path}: inference failed ({type(e).__name__}: {e})") from e
        values = np.asarray(value, dtype=np.float32).reshape(-1)
        return np.asarray(logits, dtype=np.float32), values


class OnnxPolicySelector:
    """The ``policy`` frontier selector (``FrontierSelector`` protocol).

    Args:
        model_path: The exported ``.onnx`` file.
        obs_spec: The runtime's observation spec (the default spec when None); the model
            must have been trained for the same one.
        threads: onnxruntime intra-op threads (1 on the flight computer).
        views: Symmetric views whose logits are averaged (1, 2, 4 or 8; 1 scores the
            observation alone).
        detour: Frontiers whose planned path is a detour by this rule are passed over while
            another remains; None keeps the plain argmax of the logits.

    Raises:
        PolicyError: The file is missing, damaged, or not a frontier-policy model.
        PolicySpecMismatch: The model was trained for another observation spec.
        ConfigError: ``views`` is not 1, 2, 4 or 8.
    """

    name: str = "policy"

    def __init__(
        self,
        model_path: str | Path,
        obs_spec: ObservationSpec | None = None,
        threads: int = 1,
        views: int = DEFAULT_VIEWS,
        detour: DetourRule | None = DEFAULT_DETOUR,
    ) -> None:
        self.views = check_views(views)
        self.detour = detour
        self.obs_spec = obs_spec if obs_spec is not None else ObservationSpec()
        self.model = OnnxPolicyModel(model_path, threads)
        self.model.check_spec(self.obs_spec)
        self._trial_run()
        meta = self.model.metadata
        logger.info(
            "loaded policy %s (spec %s, %d steps, rev %s, %d views)",
            meta.path,
            meta.spec_fingerprint,
            meta.num_timesteps,
            meta.git_revision,
            self.views,
        )

    def _trial_run(self) -> None:
        """One inference on an empty map at load time.

        A model that loads but cannot run is refused before take-off, and the first decision
        in flight does not pay onnxruntime's lazy initialisation (81 ms measured in SITL,
        against about 2 ms for the decisions after it).

        Raises:
            PolicyError: The model does not run or returns non-finite logits.
        """
        spec = self.obs_spec
        size = spec.size
        grid = np.zeros((1, spec.channels, size, size), dtype=np.uint8)
        features = np.zeros((1, spec.max_frontiers, spec.feature_dim), dtype=np.float32)
        mask = np.zeros((1, spec.max_frontiers), dtype=bool)
        mask[0, 0] = True
        logits, _ = self.model.run(grid, features, mask)
        if not np.isfinite(logits[0, 0]):
            raise PolicyError(f"{self.model.path}: non-finite logit on a trial observation")

    @property
    def metadata(self) -> PolicyMetadata:
        """The model's provenance."""
        return self.model.metadata

    def evaluate(self, observation: Observation) -> tuple[FloatArray, float]:
        """Logits and state value of one encoded observation, averaged over the views.

        Args:
            observation: From ``flightstack.exploration.observation.encode``.

        Returns:
            ((K,) float32 mean logits, ``-inf`` on masked slots; mean V(s)).

        Raises:
            PolicyError: onnxruntime failed or returned non-finite logits for valid slots.
        """
        mask = np.asarray(observation.mask, dtype=bool)
        logits_b, values = self.model.run(*view_batch(observation, self.views))
        valid = logits_b[:, mask]
        if not np.all(np.isfinite(valid)):
            raise PolicyError(f"{self.model.path}: non-finite logits for valid frontiers")
        # Belt and braces: the graph already puts masked slots at -inf.
        logits = np.full(mask.shape, -np.inf, dtype=np.float32)
        logits[mask] = valid.mean(axis=0)
        return logits, float(values.mean())

    def scores(self, observation: Observation) -> FloatArray:
        """(K,) float32 logits of one observation, ``-inf`` on masked/padded slots."""
        return self.evaluate(observation)[0]

    def select(self, ctx: SelectionContext) -> int:
        """Index into ``ctx.frontiers`` of the highest-scoring valid frontier.

        With a ``detour`` rule, frontiers reached only by a long detour are passed over
        while another remains (``flightstack.exploration.selectors.best_scored``).

        Raises:
            InvalidInput: No frontier, or none left valid after encoding.
            PolicyError: Inference failed.
        """
        require_frontiers(ctx)
        observation = encode(ctx.states, ctx.spec, ctx.frontiers, ctx.pose, self.obs_spec)
        if self.detour is None:
            return self.select_encoded(observation)
        if not np.any(observation.mask):
            raise InvalidInput("no valid frontier slot in the observation")
        scores = frontier_scores(observation, self.scores(observation), len(ctx.frontiers))
        return best_scored(ctx, scores, self.detour)[0]

    def select_encoded(self, observation: Observation) -> int:
        """Like ``select`` for an already encoded observation: returns the frontier index."""
        if not np.any(observation.mask):
            raise InvalidInput("no valid frontier slot in the observation")
        slot = int(np.argmax(self.scores(observation)))
        index = int(observation.frontier_index[slot])
        if not observation.mask[slot] or index < 0:
            raise PolicyError(f"{self.model.path}: argmax fell on padded slot {slot}")
        return index
