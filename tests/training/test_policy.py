"""The frontier policy network: sizes, masking, attention, invariances, config and seeds."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from torch import nn

from flightstack.core.errors import ConfigError
from training.config import PpoConfig, TrainConfig
from training.policies.extractor import FrontierEncoding
from training.policies.layers import MaskedCrossAttention, conv_output_side, masked_mean
from training.policies.policy import FrontierPolicy, build_policy, parameter_table
from training.policies.toy_env import NearestFrontierToyEnv
from training.seeds import (
    ALL_RANGES,
    EVALUATION,
    TRAINING,
    VALIDATION,
    TrainingSeeds,
    TrainingSeedWrapper,
    validation_seeds,
)

pytestmark = pytest.mark.training

PAPER_TOTAL = 4.14e6


@pytest.fixture(scope="module")
def small_policy() -> FrontierPolicy:
    torch.manual_seed(0)
    return build_policy(size=64, max_frontiers=16)


def _batch(rng: np.random.Generator, batch: int, slots: int, size: int = 64):
    grid = torch.as_tensor((rng.random((batch, 5, size, size)) < 0.3).astype(np.uint8) * 255)
    feats = torch.as_tensor(rng.random((batch, slots, 5)).astype(np.float32))
    mask = torch.as_tensor(rng.random((batch, slots)) < 0.5)
    mask[:, 0] = True
    return grid, feats, mask


def test_parameter_count_matches_table_1_at_200():
    policy = build_policy(size=200, max_frontiers=64, ortho_init=False)
    total = parameter_table(policy)[-1][1]
    # Table 1 layer by layer (5 input channels, one shared frontier encoder).
    cnn = (5 * 64 * 32 + 32) + (32 * 16 * 64 + 64) + (64 * 9 * 128 + 128) + (15_488 * 256 + 256)
    expected = cnn + 16_448 + 384 + 16_640 + 4_160 + 65 + 16_640 + 4_160 + 65
    assert total == expected == 4_140_706
    assert abs(total - PAPER_TOTAL) / PAPER_TOTAL < 0.01


def test_ablation_parameter_count():
    policy = build_policy(size=200, max_frontiers=64, variant="concat", ortho_init=False)
    cnn = 4_082_144
    assert parameter_table(policy)[-1][1] == cnn + 2 * (261 * 64 + 64) + 4_160 + 4_225 + 65


@pytest.mark.parametrize(("size", "side"), [(200, 11), (64, 2), (36, 1), (100, 5)])
def test_flatten_size_follows_map_side(size, side):
    assert conv_output_side(size) == side


def test_too_small_map_is_refused():
    with pytest.raises(ConfigError):
        conv_output_side(35)


def test_attention_equals_torch_multihead_attention():
    torch.manual_seed(1)
    ours = MaskedCrossAttention(64, 4)
    ref = nn.MultiheadAttention(64, 4, batch_first=True)
    with torch.no_grad():
        ref.in_proj_weight.copy_(
            torch.cat([ours.q_proj.weight, ours.k_proj.weight, ours.v_proj.weight])
        )
        ref.in_proj_bias.copy_(torch.cat([ours.q_proj.bias, ours.k_proj.bias, ours.v_proj.bias]))
        ref.out_proj.weight.copy_(ours.out_proj.weight)
        ref.out_proj.bias.copy_(ours.out_proj.bias)
    query, tokens = torch.randn(3, 64), torch.randn(3, 9, 64)
    mask = torch.rand(3, 9) < 0.6
    mask[:, 0] = True
    expected, _ = ref(query[:, None], tokens, tokens, key_padding_mask=~mask, need_weights=False)
    assert torch.allclose(ours(query, tokens, mask), expected[:, 0], atol=1e-5)
    assert (
        sum(p.numel() for p in ours.parameters())
        == sum(p.numel() for p in ref.parameters())
        == 16_640
    )


def test_all_masked_row_gives_no_nan(small_policy):
    grid, feats, mask = _batch(np.random.default_rng(0), 3, 16)
    mask[1] = False
    with torch.no_grad():
        logits, value = small_policy.logits_and_value(grid, feats, mask)
        obs = {"map": grid.float(), "frontiers": feats, "mask": mask.float()}
        _, sb3_value, log_prob = small_policy(obs)
    assert torch.isneginf(logits[1]).all()
    assert torch.isfinite(value).all()
    assert torch.isfinite(sb3_value).all()
    assert torch.isfinite(log_prob).all()
    context = small_policy.heads.actor_attention(
        torch.randn(1, 64), torch.randn(1, 16, 64), mask[1:2]
    )
    assert torch.equal(context, torch.zeros_like(context))


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), valid=st.integers(1, 16))
def test_masked_slots_are_minus_inf_and_never_argmax(small_policy, seed, valid):
    rng = np.random.default_rng(seed)
    grid, feats, _ = _batch(rng, 2, 16)
    mask = torch.zeros(2, 16, dtype=torch.bool)
    for row in range(2):
        mask[row, torch.as_tensor(rng.choice(16, size=valid, replace=False))] = True
    with torch.no_grad():
        logits, _ = small_policy.logits_and_value(grid, feats, mask)
    assert torch.equal(torch.isneginf(logits), ~mask)
    assert mask[torch.arange(2), logits.argmax(dim=1)].all()


def test_sampled_actions_are_never_masked(small_policy):
    grid, feats, mask = _batch(np.random.default_rng(3), 64, 16)
    mask[:, 1:] = torch.rand(64, 15) < 0.2
    obs = {"map": grid.float(), "frontiers": feats, "mask": mask.float()}
    with torch.no_grad():
        for deterministic in (False, True):
            actions, _, _ = small_policy(
                obs, deterministic=deterministic, action_masks=mask.numpy()
            )
            assert mask[torch.arange(64), actions].all()
            # Without the env's masks, the policy's own -inf/-1e8 logits still exclude padding.
            actions, _, _ = small_policy(obs, deterministic=deterministic)
            assert mask[torch.arange(64), actions].all()


def test_slot_permutation_permutes_logits_and_keeps_value(small_policy):
    grid, feats, mask = _batch(np.random.default_rng(4), 2, 16)
    perm = torch.randperm(16)
    with torch.no_grad():
        logits, value = small_policy.logits_and_value(grid, feats, mask)
        p_logits, p_value = small_policy.logits_and_value(grid, feats[:, perm], mask[:, perm])
    valid = mask[:, perm]
    assert torch.equal(torch.isneginf(p_logits), ~valid)
    assert torch.allclose(p_logits[valid], logits[:, perm][valid], atol=1e-5)
    assert torch.allclose(p_value, value, atol=1e-5)


def test_padding_content_is_ignored(small_policy):
    grid, feats, mask = _batch(np.random.default_rng(5), 2, 16)
    noisy = feats.clone()
    noisy[~mask] = torch.rand(int((~mask).sum()), 5) * 100.0
    with torch.no_grad():
        logits, value = small_policy.logits_and_value(grid, feats, mask)
        n_logits, n_value = small_policy.logits_and_value(grid, noisy, mask)
    assert torch.allclose(n_logits[mask], logits[mask], atol=1e-5)
    assert torch.allclose(n_value, value, atol=1e-5)


def test_batched_equals_one_by_one_and_fewer_slots_work(small_policy):
    grid, feats, mask = _batch(np.random.default_rng(6), 4, 7)
    with torch.no_grad():
        logits, value = small_policy.logits_and_value(grid, feats, mask)
        for i in range(4):
            one_logits, one_value = small_policy.logits_and_value(
                grid[i : i + 1], feats[i : i + 1], mask[i : i + 1]
            )
            assert torch.allclose(one_logits[mask[i : i + 1]], logits[i][mask[i]], atol=1e-5)
            assert torch.allclose(one_value, value[i : i + 1], atol=1e-5)


def test_sb3_forward_matches_structured_forward(small_policy):
    grid, feats, mask = _batch(np.random.default_rng(7), 3, 16)
    obs = {"map": grid.float(), "frontiers": feats, "mask": mask.float()}
    with torch.no_grad():
        logits, value = small_policy.logits_and_value(grid, feats, mask)
        dist = small_policy.get_distribution(obs)
        sb3_value = small_policy.predict_values(obs)
    assert torch.allclose(dist.distribution.probs, torch.softmax(logits, dim=1), atol=1e-6)
    assert torch.allclose(sb3_value, value, atol=1e-6)


def test_uint8_and_float_maps_agree(small_policy):
    grid, feats, mask = _batch(np.random.default_rng(8), 2, 16)
    with torch.no_grad():
        a, _ = small_policy.logits_and_value(grid, feats, mask)
        b, _ = small_policy.logits_and_value(grid.float(), feats, mask)
    assert torch.allclose(a[mask], b[mask])


def test_orthogonal_init_gains():
    policy = build_policy(size=64, max_frontiers=8)
    out = policy.scorer_net.scorer.out.weight.detach()
    assert torch.linalg.matrix_norm(out, ord=2).item() == pytest.approx(0.01, rel=1e-3)
    assert torch.linalg.matrix_norm(
        policy.value_net.weight.detach(), ord=2
    ).item() == pytest.approx(1.0, rel=1e-3)
    q = policy.heads.actor_attention.q_proj.weight.detach()
    assert torch.allclose(q @ q.T, torch.eye(64), atol=1e-4)
    assert all(
        float(m.bias.detach().abs().max()) == 0.0
        for m in policy.modules()
        if isinstance(m, nn.Linear)
    )


def test_policy_save_load_round_trip(tmp_path, small_policy):
    grid, feats, mask = _batch(np.random.default_rng(9), 2, 16)
    small_policy.save(str(tmp_path / "policy.pt"))
    loaded = FrontierPolicy.load(str(tmp_path / "policy.pt"), device="cpu")
    assert loaded.variant == "attention"
    with torch.no_grad():
        a, va = small_policy.logits_and_value(grid, feats, mask)
        b, vb = loaded.logits_and_value(grid, feats, mask)
    assert torch.equal(a, b)
    assert torch.equal(va, vb)


def test_encoding_pack_unpack_round_trip():
    enc = FrontierEncoding(torch.randn(2, 3), torch.randn(2, 4, 5), torch.rand(2, 4) < 0.5)
    back = FrontierEncoding.unpack(enc.pack(), 3, 5, 4)
    assert torch.equal(back.context, enc.context)
    assert torch.equal(back.tokens, enc.tokens)
    assert torch.equal(back.mask, enc.mask)


def test_masked_mean_ignores_padding():
    tokens = torch.tensor([[[1.0], [3.0], [100.0]]])
    assert masked_mean(tokens, torch.tensor([[True, True, False]])).item() == 2.0
    assert masked_mean(tokens, torch.tensor([[False, False, False]])).item() == 0.0


def test_ppo_config_is_table_2_and_validates():
    paper = PpoConfig.for_profile("paper")
    assert paper.to_kwargs() == {
        "learning_rate": 3e-4,
        "n_steps": 512,
        "batch_size": 64,
        "n_epochs": 5,
        "gamma": 0.99,
        "gae_lambda": 0.95,
        "clip_range": 0.2,
        "clip_range_vf": None,
        "normalize_advantage": True,
        "ent_coef": 0.0,
        "vf_coef": 0.5,
        "max_grad_norm": 0.5,
        "target_kl": None,
    }
    assert PpoConfig.for_profile("default").ent_coef == 0.01
    with pytest.raises(ConfigError):
        PpoConfig(gamma=1.5)
    with pytest.raises(ConfigError):
        PpoConfig.for_profile("bogus")
    with pytest.raises(ConfigError):
        TrainConfig(out_dir=None, n_envs=1, ppo=PpoConfig(n_steps=16, batch_size=64))  # type: ignore[arg-type]


def test_seed_ranges_are_disjoint_and_used():
    for i, a in enumerate(ALL_RANGES):
        for b in ALL_RANGES[i + 1 :]:
            assert not a.overlaps(b)
    seeds = validation_seeds(10)
    assert seeds == tuple(range(900_000, 900_010))
    assert all(s in VALIDATION for s in seeds)
    stream = TrainingSeeds(3, 1)
    drawn = [stream.next() for _ in range(100)]
    assert all(s in TRAINING for s in drawn)
    fresh, other = TrainingSeeds(3, 1), TrainingSeeds(3, 2)
    assert drawn == [fresh.next() for _ in range(100)]
    assert drawn[:5] != [other.next() for _ in range(5)]
    assert 5 in EVALUATION
    assert 5 not in TRAINING


def test_training_wrapper_resets_with_training_seeds():
    env = TrainingSeedWrapper(NearestFrontierToyEnv(size=64), run_seed=0, env_index=0)
    _, info_a = env.reset(seed=0)
    _, info_b = env.reset()
    assert info_a["episode_seed"] in TRAINING
    assert info_b["episode_seed"] in TRAINING
    again = TrainingSeedWrapper(NearestFrontierToyEnv(size=64), run_seed=0, env_index=0)
    assert again.reset(seed=0)[1]["episode_seed"] == info_a["episode_seed"]
    assert env.action_masks().dtype == bool


def test_concat_ablation_masks_and_ignores_padding():
    policy = build_policy(size=48, max_frontiers=8, variant="concat")
    grid, feats, mask = _batch(np.random.default_rng(10), 3, 8, size=48)
    mask[2] = False
    noisy = feats.clone()
    noisy[~mask] = 7.0
    with torch.no_grad():
        logits, value = policy.logits_and_value(grid, feats, mask)
        n_logits, n_value = policy.logits_and_value(grid, noisy, mask)
    assert torch.equal(torch.isneginf(logits), ~mask)
    assert torch.allclose(n_logits[mask], logits[mask], atol=1e-5)
    assert torch.allclose(n_value, value, atol=1e-5)
    assert torch.isfinite(value).all()
