"""ONNX export: parity with torch, metadata, spec refusal, masking, dynamic frontier count."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import onnx
import pytest
import torch
from onnx import numpy_helper
from sb3_contrib import MaskablePPO

from flightstack.core.errors import ConfigError, PolicySpecMismatch
from flightstack.exploration.observation import ObservationSpec
from flightstack.policy import OnnxPolicyModel, OnnxPolicySelector
from flightstack.policy import spec as contract
from training.config import PpoConfig, TrainConfig
from training.export import compare, export_checkpoint, main, random_batches
from training.policies.toy_env import NearestFrontierToyEnv
from training.train import train

pytestmark = pytest.mark.training


@pytest.fixture(scope="module")
def exported(tmp_path_factory) -> tuple[Path, Path]:
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    root = tmp_path_factory.mktemp("export")
    cfg = TrainConfig(
        out_dir=root / "run",
        env_kind="toy",
        toy_size=48,
        total_steps=64,
        threads=1,
        precision="fp32",
        checkpoint_every=64,
        eval_every=64,
        eval_episodes=2,
        eval_snapshots=True,
        progress_bar=False,
        ppo=PpoConfig(n_steps=64, batch_size=32, n_epochs=1),
    )
    train(cfg)
    out = root / "policy.onnx"
    report = export_checkpoint(root / "run" / "best", out, random_obs=8, real_obs=8)
    torch.set_num_threads(before)
    assert report.passed
    return root / "run", out


def _toy_spec() -> ObservationSpec:
    return NearestFrontierToyEnv(size=48).obs_spec


def test_export_matches_torch_within_tolerance(exported):
    run, out = exported
    policy = MaskablePPO.load(run / "best.zip", device="cpu").policy
    report = compare(
        policy, OnnxPolicyModel(out), random_batches(policy, 6, np.random.default_rng(1))
    )
    assert report.passed
    assert report.masks_agree
    assert report.max_abs_logit_delta <= 1e-4
    assert report.max_abs_value_delta <= 1e-4
    assert report.argmax_agreement == 1.0
    assert report.observations == 12


def test_metadata_carries_provenance(exported):
    _run, out = exported
    props = {p.key: p.value for p in onnx.load(str(out)).metadata_props}
    spec = _toy_spec()
    assert props[contract.META_SPEC_FINGERPRINT] == spec.fingerprint()
    assert ObservationSpec.from_json(props[contract.META_SPEC_JSON]) == spec
    assert int(props[contract.META_NUM_TIMESTEPS]) == 64
    assert json.loads(props[contract.META_EVAL_SUMMARY])["seeds"] == [900_000, 900_001]
    assert json.loads(props[contract.META_TRAINING_CONFIG])["ppo"]["n_steps"] == 64
    assert props[contract.META_GIT_REVISION]
    assert props[contract.META_VARIANT] == "attention"
    assert onnx.load(str(out)).opset_import[0].version >= 17


def test_runtime_accepts_the_training_spec_and_refuses_another(exported):
    _, out = exported
    selector = OnnxPolicySelector(out, _toy_spec())
    assert selector.metadata.num_timesteps == 64
    with pytest.raises(PolicySpecMismatch) as err:
        OnnxPolicySelector(out, ObservationSpec())
    assert _toy_spec().fingerprint() in str(err.value)
    assert ObservationSpec().fingerprint() in str(err.value)


def test_onnx_never_scores_a_masked_frontier_highest(exported):
    _, out = exported
    model = OnnxPolicyModel(out)
    rng = np.random.default_rng(2)
    grid = (rng.random((32, 5, 48, 48)) < 0.3).astype(np.uint8) * 255
    feats = rng.random((32, 64, 5)).astype(np.float32)
    mask = rng.random((32, 64)) < 0.1
    mask[:, 0] |= ~mask.any(axis=1)
    mask[-1] = False
    logits, value = model.run(grid, feats, mask)
    assert np.array_equal(np.isneginf(logits), ~mask)
    assert mask[np.arange(31), logits[:31].argmax(axis=1)].all()
    assert np.isfinite(value).all()
    assert not np.isnan(logits).any()


def test_dynamic_frontier_count(exported):
    _, out = exported
    model = OnnxPolicyModel(out)
    logits, value = model.run(
        np.zeros((1, 5, 48, 48), np.uint8),
        np.full((1, 3, 5), 0.5, np.float32),
        np.array([[True, False, True]]),
    )
    assert logits.shape == (1, 3)
    assert value.shape == (1,)
    assert np.isneginf(logits[0, 1])
    assert np.isfinite(logits[0, [0, 2]]).all()


def test_parity_check_detects_a_broken_graph(exported, tmp_path):
    run, out = exported
    graph = onnx.load(str(out))
    biggest = max(graph.graph.initializer, key=lambda t: int(np.prod(t.dims)))
    broken = numpy_helper.to_array(biggest) * 1.5
    biggest.CopyFrom(numpy_helper.from_array(broken.astype(np.float32), biggest.name))
    onnx.save(graph, str(tmp_path / "broken.onnx"))
    policy = MaskablePPO.load(run / "best.zip", device="cpu").policy
    report = compare(
        policy,
        OnnxPolicyModel(tmp_path / "broken.onnx"),
        random_batches(policy, 4, np.random.default_rng(3)),
    )
    assert not report.passed
    assert max(report.max_abs_logit_delta, report.max_abs_value_delta) > 1e-4


def test_cli_exit_status(exported, tmp_path):
    run, _ = exported
    assert (
        main(
            [str(run), "--out", str(tmp_path / "cli.onnx"), "--random-obs", "2", "--real-obs", "2"]
        )
        == 0
    )
    assert (tmp_path / "cli.onnx").is_file()
    assert main([str(tmp_path / "nowhere"), "--out", str(tmp_path / "x.onnx")]) == 1
    assert not (tmp_path / "x.onnx").exists()


def test_a_validation_snapshot_exports_with_its_own_step_count_and_summary(exported, tmp_path):
    run, _ = exported
    snapshot = run / "snapshots" / "eval_00000064.pt"
    summary = json.loads(snapshot.with_suffix(".json").read_text())
    out = tmp_path / "snapshot.onnx"
    report = export_checkpoint(snapshot, out, random_obs=4, real_obs=4)
    assert report.passed
    assert report.argmax_agreement == 1.0
    meta = {p.key: p.value for p in onnx.load(str(out)).metadata_props}
    assert meta[contract.META_NUM_TIMESTEPS] == "64"
    assert json.loads(meta[contract.META_EVAL_SUMMARY]) == summary
    assert meta["checkpoint"] == "eval_00000064.pt"


def test_fp16_weights_without_a_step_count_or_that_do_not_fit_are_refused(exported, tmp_path):
    run, _ = exported
    lone = run / "snapshots" / "lone.pt"
    lone.write_bytes((run / "snapshots" / "eval_00000064.pt").read_bytes())
    try:
        with pytest.raises(ConfigError, match=r"lone\.json"):
            export_checkpoint(lone, tmp_path / "x.onnx")
        lone.with_suffix(".json").write_text(json.dumps({"num_timesteps": 1}))
        for junk in (b"not a torch file", b"junk"):
            lone.write_bytes(junk)
            with pytest.raises(ConfigError, match="not a readable weights file"):
                export_checkpoint(lone, tmp_path / "x.onnx")
        torch.save({"nope": torch.zeros(1)}, lone)
        with pytest.raises(ConfigError, match="does not fit"):
            export_checkpoint(lone, tmp_path / "x.onnx")
    finally:
        lone.unlink(missing_ok=True)
        lone.with_suffix(".json").unlink(missing_ok=True)
    assert not (tmp_path / "x.onnx").exists()
