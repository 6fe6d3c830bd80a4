"""Export a trained frontier policy to ONNX, with provenance metadata and a parity check.

Usage::

    python -m training.export runs/NAME/best --out models/frontier_policy.onnx

The argument is a checkpoint (``best``, ``best.zip``, ``last.zip``), a run directory (its
``best.zip``, else ``last.zip``), or a run's fp16 weights: ``last_weights_fp16.pt`` or a
validation snapshot ``snapshots/eval_<steps>.pt`` (``--eval-snapshots``), loaded into the
network of the run's ``last.zip``. The run directory's ``run_config.json`` supplies the
observation spec, the training configuration and the git revision.

The graph (contract in ``flightstack.policy.spec``) takes the raw uint8 map, so the flight
side feeds the encoder's ``map_u8`` without a float copy; batch and frontier count are
dynamic. It is written with ``torch.onnx.export(dynamo=True)``, opset 18, weights embedded.
The ``metadata_props`` carry the ObservationSpec (JSON + fingerprint), the training
configuration, the git revision, the step count and the evaluation summary.

Parity: the file is loaded back through ``flightstack.policy.OnnxPolicyModel`` (the flight
runtime, the only onnxruntime user) and compared with torch on random observations (with a
reduced frontier count too) and on real ones from the run's env on validation seeds: masked
slots must be ``-inf`` in both, max |delta logit| <= 1e-4 on valid slots, |delta value| <=
1e-4 and argmax agreement 100 %. On failure the file is deleted and the command exits 1.
"""

from __future__ import annotations

import argparse
import json
import time
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import onnx
import torch
from sb3_contrib import MaskablePPO
from torch import nn

from flightstack.core.errors import ConfigError, PolicyError
from flightstack.exploration.observation import ObservationSpec
from flightstack.policy import OnnxPolicyModel
from flightstack.policy import spec as contract
from training import callbacks as cb
from training.policies.policy import FrontierPolicy
from training.seeds import validation_seeds
from training.train import git_revision, make_env

OPSET = 18
TOLERANCE = 1e-4

#: (maps (B, C, S, S) uint8, features (B, M, F) float32, mask (B, M) bool)
ObsBatch = tuple[npt.NDArray[np.uint8], npt.NDArray[np.float32], npt.NDArray[np.bool_]]


class ExportParityError(PolicyError):
    """The exported graph does not reproduce the torch policy."""


def say(message: str) -> None:
    """CLI output (this module's ``main`` is a command-line entry point)."""
    print(message, flush=True)  # noqa: T201


class OnnxablePolicy(nn.Module):
    """(map uint8, frontiers, mask) -> (logits with -inf on masked slots, value).

    Args:
        policy: The trained policy.
    """

    def __init__(self, policy: FrontierPolicy) -> None:
        super().__init__()
        self.policy = policy

    def forward(
        self, grid: torch.Tensor, frontiers: torch.Tensor, mask: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """See ``FrontierPolicy.logits_and_value``."""
        return self.policy.logits_and_value(grid, frontiers, mask)


def export_onnx(policy: FrontierPolicy, path: Path, metadata: Mapping[str, str]) -> None:
    """Write ``policy`` as an ONNX graph with ``metadata`` in its ``metadata_props``.

    Args:
        policy: The policy (moved to the CPU, put in eval mode).
        path: Output ``.onnx`` file.
        metadata: String key/values for ``metadata_props``.
    """
    policy = policy.to("cpu")
    policy.set_training_mode(False)
    extractor = policy.frontier_extractor
    channels, side = extractor.cnn.in_channels, extractor.cnn.size
    slots, feature_dim = extractor.slots, extractor.feature_dim
    example = (
        torch.zeros((2, channels, side, side), dtype=torch.uint8),
        torch.zeros((2, slots, feature_dim), dtype=torch.float32),
        torch.ones((2, slots), dtype=torch.bool),
    )
    batch = torch.export.Dim("batch", min=1, max=4096)
    count = torch.export.Dim("frontiers", min=1, max=4096)
    path.parent.mkdir(parents=True, exist_ok=True)
    with warnings.catch_warnings():
        # The exporter's own deprecation and shape-naming notices are not actionable here.
        warnings.simplefilter("ignore")
        torch.onnx.export(
            OnnxablePolicy(policy).eval(),
            example,
            str(path),
            input_names=list(contract.INPUT_NAMES),
            output_names=list(contract.OUTPUT_NAMES),
            opset_version=OPSET,
            dynamo=True,
            external_data=False,
            verbose=False,
            dynamic_shapes=({0: batch}, {0: batch, 1: count}, {0: batch, 1: count}),
        )
    model = onnx.load(str(path))
    onnx.helper.set_model_props(model, dict(metadata))
    onnx.checker.check_model(model)
    onnx.save(model, str(path))


def random_batches(policy: FrontierPolicy, count: int, rng: np.random.Generator) -> list[ObsBatch]:
    """Random observations: binary map channels, uniform features, random masks.

    Two batches: ``count`` observations with the policy's K slots (one of them with every
    slot valid), and ``count`` with a reduced slot count (exercises the dynamic axis).
    """
    cnn = policy.frontier_extractor.cnn
    channels, side = cnn.in_channels, cnn.size
    batches: list[ObsBatch] = []
    for slots in (policy.frontier_extractor.slots, 7):
        grid = (rng.random((count, channels, side, side)) < 0.3).astype(np.uint8) * np.uint8(255)
        features = rng.random((count, slots, policy.frontier_extractor.feature_dim)).astype(
            np.float32
        )
        mask = rng.random((count, slots)) < rng.uniform(0.05, 1.0, size=(count, 1))
        mask[:, 0] |= ~mask.any(axis=1)
        mask[0] = True
        batches.append((grid, features, mask))
    return batches


def env_batch(run_config: Mapping[str, Any], count: int, rng: np.random.Generator) -> ObsBatch:
    """``count`` observations of the run's env on validation seeds, random valid actions."""
    train = run_config["train"]
    env = make_env(train["env_kind"], train["profile"], train["density"], int(train["toy_size"]))
    seeds = iter(validation_seeds(count))
    observations: list[dict[str, Any]] = []
    try:
        obs, _ = env.reset(seed=next(seeds))
        while len(observations) < count:
            observations.append({k: np.array(v) for k, v in obs.items()})
            valid = np.flatnonzero(env.get_wrapper_attr("action_masks")())
            obs, _, terminated, truncated, _ = env.step(int(rng.choice(valid)))
            if terminated or truncated:
                obs, _ = env.reset(seed=next(seeds))
    finally:
        env.close()
    return (
        np.stack([o["map"] for o in observations]).astype(np.uint8),
        np.stack([o["frontiers"] for o in observations]).astype(np.float32),
        np.stack([o["mask"] for o in observations]).astype(bool),
    )


@dataclass(frozen=True)
class ParityReport:
    """ONNX-vs-torch agreement over all checked observations.

    Attributes:
        observations: Observations compared.
        max_abs_logit_delta: Largest |ORT - torch| over valid slots.
        max_abs_value_delta: Largest |ORT - torch| over the values.
        argmax_agreement: Fraction of observations with the same argmax.
        masks_agree: Every masked slot is ``-inf`` in both and no valid slot is.
    """

    observations: int
    max_abs_logit_delta: float
    max_abs_value_delta: float
    argmax_agreement: float
    masks_agree: bool

    @property
    def passed(self) -> bool:
        """Within the tolerance and in full agreement."""
        return (
            self.masks_agree
            and self.argmax_agreement == 1.0
            and self.max_abs_logit_delta <= TOLERANCE
            and self.max_abs_value_delta <= TOLERANCE
        )


def compare(
    policy: FrontierPolicy, runtime: OnnxPolicyModel, batches: Sequence[ObsBatch]
) -> ParityReport:
    """Run torch and onnxruntime on every batch and compare (see ``ParityReport``)."""
    n, logit_delta, value_delta, agree, masks_ok = 0, 0.0, 0.0, 0, True
    policy.set_training_mode(False)
    for grid, features, mask in batches:
        with torch.no_grad():
            t_logits, t_value = policy.logits_and_value(
                torch.as_tensor(grid), torch.as_tensor(features), torch.as_tensor(mask)
            )
        ref, ref_value = t_logits.numpy(), t_value.numpy().reshape(-1)
        got, got_value = runtime.run(grid, features, mask)
        masks_ok &= bool(
            np.array_equal(np.isneginf(got), ~mask) and np.array_equal(np.isneginf(ref), ~mask)
        )
        logit_delta = max(logit_delta, float(np.max(np.abs(got[mask] - ref[mask]), initial=0.0)))
        value_delta = max(value_delta, float(np.max(np.abs(got_value - ref_value))))
        agree += int(np.sum(np.argmax(got, axis=1) == np.argmax(ref, axis=1)))
        n += grid.shape[0]
    return ParityReport(n, logit_delta, value_delta, agree / max(n, 1), masks_ok)


def resolve_checkpoint(path: Path) -> Path:
    """The checkpoint named by ``path``.

    ``path`` is a zip, a zip without its suffix, a run directory or fp16 weights (``.pt``).

    Raises:
        ConfigError: Nothing loadable there.
    """
    if path.suffix == ".pt":
        candidates = [path]
    elif path.is_dir():
        candidates = [path / cb.BEST_ZIP, path / cb.LAST_ZIP]
    else:
        candidates = [path, path.with_suffix(".zip")]
    for candidate in candidates:
        if candidate.is_file():
            return candidate
    raise ConfigError(f"no checkpoint at {path} (tried {', '.join(map(str, candidates))})")


def run_dir_of(checkpoint: Path) -> Path:
    """The run directory a checkpoint belongs to (a snapshot's is two levels up)."""
    parent = checkpoint.parent
    return parent.parent if parent.name == cb.SNAPSHOT_DIR else parent


def _read_json(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise ConfigError(f"{path}: unreadable ({e})") from e
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a JSON object")
    return data


def load_checkpoint(checkpoint: Path) -> MaskablePPO:
    """Load a checkpoint zip, or fp16 weights into the network of the run's ``last.zip``.

    Raises:
        ConfigError: The fp16 weights have no step-count sidecar, the run has no zip to take
            the network from, or the weights do not fit it.
    """
    if checkpoint.suffix != ".pt":
        return MaskablePPO.load(checkpoint, device="cpu")
    run_dir = run_dir_of(checkpoint)
    steps = cb.weights_steps(checkpoint)
    base = next((z for z in (run_dir / cb.LAST_ZIP, run_dir / cb.BEST_ZIP) if z.is_file()), None)
    if base is None:
        raise ConfigError(f"{run_dir}: no {cb.LAST_ZIP} or {cb.BEST_ZIP} to build the network")
    model = MaskablePPO.load(base, device="cpu")
    try:
        cb.load_fp16_weights(model, checkpoint)
    except ConfigError as e:
        raise ConfigError(f"{e} (the network of {base})") from e
    model.num_timesteps = steps
    return model


def _eval_summary(checkpoint: Path) -> dict[str, Any]:
    run_dir = run_dir_of(checkpoint)
    if checkpoint.suffix == ".pt" and checkpoint.parent.name == cb.SNAPSHOT_DIR:
        return _read_json(checkpoint.with_suffix(".json"))
    if checkpoint.name == cb.BEST_ZIP and (run_dir / cb.BEST_EVAL).is_file():
        data: dict[str, Any] = json.loads((run_dir / cb.BEST_EVAL).read_text())
        return data
    summary = run_dir / "summary.json"
    if summary.is_file():
        last = json.loads(summary.read_text()).get("last_validation")
        return dict(last) if isinstance(last, dict) else {}
    return {}


def build_metadata(
    run_config: Mapping[str, Any], checkpoint: Path, num_timesteps: int
) -> dict[str, str]:
    """The ``metadata_props`` of the exported model.

    Raises:
        ConfigError: The run's stored spec does not reproduce its stored fingerprint.
    """
    spec = ObservationSpec.from_json(json.dumps(run_config["obs_spec"]))
    if spec.fingerprint() != run_config.get("obs_spec_fingerprint"):
        raise ConfigError(
            f"{run_dir_of(checkpoint)}/run_config.json: spec and fingerprint disagree"
        )
    training = {k: run_config[k] for k in ("train", "ppo", "env", "policy") if k in run_config}
    return {
        contract.META_FORMAT: contract.FORMAT_VERSION,
        contract.META_SPEC_JSON: spec.to_json(),
        contract.META_SPEC_FINGERPRINT: spec.fingerprint(),
        contract.META_TRAINING_CONFIG: json.dumps(training, sort_keys=True),
        contract.META_GIT_REVISION: str(run_config.get("git_revision", "unknown")),
        contract.META_NUM_TIMESTEPS: str(int(num_timesteps)),
        contract.META_EVAL_SUMMARY: json.dumps(_eval_summary(checkpoint), sort_keys=True),
        contract.META_VARIANT: str(run_config.get("policy", {}).get("variant", "")),
        "export_git_revision": git_revision(),
        "checkpoint": checkpoint.name,
        "torch_version": torch.__version__,
        "opset": str(OPSET),
    }


def export_checkpoint(
    checkpoint: Path, out: Path, random_obs: int = 16, real_obs: int = 16, seed: int = 0
) -> ParityReport:
    """Load a checkpoint, export it, and run the parity check (deleting ``out`` on failure).

    Raises:
        ConfigError: Missing checkpoint or run configuration.
        ExportParityError: ONNX and torch disagree.
    """
    checkpoint = resolve_checkpoint(checkpoint)
    run_config_path = run_dir_of(checkpoint) / "run_config.json"
    if not run_config_path.is_file():
        raise ConfigError(f"{run_config_path} is missing: the export needs the run's provenance")
    run_config = json.loads(run_config_path.read_text())
    model = load_checkpoint(checkpoint)
    policy = model.policy
    if not isinstance(policy, FrontierPolicy):
        raise ConfigError(f"{checkpoint}: policy is {type(policy).__name__}, not FrontierPolicy")
    export_onnx(policy, out, build_metadata(run_config, checkpoint, model.num_timesteps))
    rng = np.random.default_rng(seed)
    batches = random_batches(policy, random_obs, rng)
    if real_obs > 0:
        batches.append(env_batch(run_config, real_obs, rng))
    report = compare(policy, OnnxPolicyModel(out), batches)
    if not report.passed:
        out.unlink(missing_ok=True)
        raise ExportParityError(f"ONNX parity failed, {out} deleted: {asdict(report)}")
    return report


def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry point; returns the exit status."""
    parser = argparse.ArgumentParser(
        prog="python -m training.export", description=__doc__.split("\n")[0]
    )
    parser.add_argument(
        "checkpoint",
        type=Path,
        help="runs/NAME/best, a .zip, a run directory, or fp16 weights (.pt)",
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=Path("models/frontier_policy.onnx"),
        help="ONNX file to write (metadata sidecar beside it) (default: %(default)s)",
    )
    parser.add_argument(
        "--random-obs",
        type=int,
        default=16,
        help="random observations per batch (default: %(default)s)",
    )
    parser.add_argument(
        "--real-obs", type=int, default=16, help="env observations, 0 = none (default: %(default)s)"
    )
    parser.add_argument(
        "--seed", type=int, default=0, help="seed of the check observations (default: %(default)s)"
    )
    args = parser.parse_args(argv)
    start = time.perf_counter()
    try:
        report = export_checkpoint(
            args.checkpoint, args.out, args.random_obs, args.real_obs, args.seed
        )
    except (ConfigError, PolicyError) as e:
        say(f"export failed: {e}")
        return 1
    size_mb, wall_s = args.out.stat().st_size / 1e6, time.perf_counter() - start
    say(f"wrote {args.out} ({size_mb:.1f} MB) in {wall_s:.1f} s")
    say(
        f"parity over {report.observations} observations: "
        f"max |dlogit| {report.max_abs_logit_delta:.2e}, "
        f"max |dvalue| {report.max_abs_value_delta:.2e}, "
        f"argmax agreement {100 * report.argmax_agreement:.1f} %"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
