"""Rollout distillation: the teacher's candidates, costs and targets, and a tiny fit."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from flightstack.core.errors import ConfigError, PolicyError
from training import distill
from training.train import make_env

pytestmark = pytest.mark.training

MODEL = Path("models/frontier_policy.onnx")
WEIGHTS = Path("checkpoints/shipped/weights_fp16.pt")
ARENA_SEED = 1_234_567  # a training-range world of the small arena profile (fast episodes)


@pytest.fixture(scope="module")
def scorer() -> distill.OnnxScorer:
    return distill.OnnxScorer(MODEL)


def _greedy_path(seed: int, scorer: distill.OnnxScorer) -> float:
    env = make_env("real", "arena", "mixed")
    obs, _ = env.reset(seed=seed)
    return distill.finish_greedy(env, obs, scorer)


def test_candidates_are_the_best_valid_slots_in_order():
    logits = np.array([0.5, -np.inf, 2.0, 1.0, -np.inf])
    assert distill.candidates(logits, 2) == [2, 3]
    assert distill.candidates(logits, 10) == [2, 3, 0]


def test_soft_targets_weigh_candidates_by_their_path_and_ignore_padding():
    cand = np.array([[2, 0, -1], [1, -1, -1]])
    cost = np.array([[10.0, 11.0, math.nan], [7.0, math.nan, math.nan]])
    t = distill.soft_targets(cand, cost, slots=4, tau_m=1.0)
    e = math.exp(-1.0)
    np.testing.assert_allclose(t[0], [e / (1 + e), 0.0, 1 / (1 + e), 0.0], rtol=1e-6)
    np.testing.assert_allclose(t[1], [0.0, 1.0, 0.0, 0.0])
    with pytest.raises(ConfigError, match="tau"):
        distill.soft_targets(cand, cost, slots=4, tau_m=0.0)
    with pytest.raises(ConfigError, match="no candidate"):
        distill.soft_targets(np.array([[-1]]), np.array([[math.nan]]), slots=2, tau_m=1.0)


def test_soft_cross_entropy_is_finite_with_masked_slots_and_matches_by_hand():
    logits = torch.tensor([[1.0, -math.inf, 0.0]])
    target = torch.tensor([[0.25, 0.0, 0.75]])
    logp = torch.log_softmax(torch.tensor([1.0, 0.0]), dim=0)
    expected = -(0.25 * logp[0] + 0.75 * logp[1])
    got = distill.soft_cross_entropy(logits, target)
    assert torch.isfinite(got)
    assert float(got) == pytest.approx(float(expected), rel=1e-6)


def test_a_candidate_cost_is_exactly_the_episode_it_leads_to(scorer):
    # The branch copies the sensor-noise generator with the env, so going to the greedy
    # choice and finishing greedily is the greedy episode itself.
    env = make_env("real", "arena", "mixed")
    obs, _ = env.reset(seed=ARENA_SEED)
    first = distill.candidates(scorer.logits(obs, env.action_masks()), 1)
    costs = distill.candidate_costs(env, first, scorer)
    assert costs[0] == pytest.approx(_greedy_path(ARENA_SEED, scorer), abs=1e-9)


def test_the_teacher_is_never_worse_than_the_greedy_policy(scorer):
    env = make_env("real", "arena", "mixed")
    one = distill.teacher_episode(env, ARENA_SEED, scorer, k=1)
    # the greedy figure, taken from the first candidate's rollout, is the greedy episode
    assert one.greedy_path_m == pytest.approx(_greedy_path(ARENA_SEED, scorer), abs=1e-9)
    assert one.teacher_path_m == pytest.approx(one.greedy_path_m)
    three = distill.teacher_episode(env, ARENA_SEED, scorer, k=3)
    assert three.greedy_path_m == pytest.approx(one.greedy_path_m)
    assert three.teacher_path_m <= three.greedy_path_m + 1e-9
    # every recorded action is the cheapest of its candidates
    rows = np.arange(three.actions.shape[0])
    cheapest = three.candidates[rows, np.nanargmin(three.costs, axis=1)]
    np.testing.assert_array_equal(three.actions, cheapest)
    assert three.maps.dtype == np.uint8
    assert three.maps.shape[0] == three.actions.shape[0]


def test_collect_refuses_seeds_outside_the_training_range(tmp_path):
    with pytest.raises(ConfigError, match="training"):
        distill.collect(MODEL, first_seed=900_000, episodes=2, out=tmp_path)


def test_fit_writes_an_exportable_run_that_keeps_the_best_validation(tmp_path, scorer):
    data = tmp_path / "data"
    data.mkdir()
    env = make_env("real", "arena", "mixed")
    distill.teacher_episode(env, ARENA_SEED, scorer, k=2).save(data)
    cfg = distill.FitConfig(data=data, out_dir=tmp_path / "run", init_from=WEIGHTS,
                            epochs=1, batch_size=8, eval_episodes=1, threads=1,
                            profile="arena")  # fmt: skip
    before = torch.get_num_threads()
    try:
        summary = distill.fit(cfg)
    finally:
        torch.set_num_threads(before)
    run = tmp_path / "run"
    assert (run / "best.zip").is_file()
    assert (run / "last.zip").is_file()
    assert [h["epoch"] for h in summary["history"]] == [0, 1]
    paths = [h["mean_path_m"] for h in summary["history"]]
    assert summary["best_mean_path_m"] == pytest.approx(min(paths))
    record = json.loads((run / "run_config.json").read_text())
    assert record["train"]["distill"]["decisions"] == summary["decisions"] > 0
    assert record["obs_spec_fingerprint"]
    # Collected in the arena, validated and recorded in the arena (the export's profile).
    assert record["env"]["profile"] == record["train"]["profile"] == "arena"
    shipped = json.loads(Path("checkpoints/shipped/meta.json").read_text())
    assert summary["base_num_timesteps"] == shipped["num_timesteps"] > 0


def test_the_policy_agrees_with_its_teacher_exactly_where_it_was_not_overruled(tmp_path, scorer):
    data = tmp_path / "data"
    data.mkdir()
    env = make_env("real", "arena", "mixed")
    rec = distill.teacher_episode(env, ARENA_SEED, scorer, k=3)
    rec.save(data)
    dataclasses.replace(rec, seed=ARENA_SEED + 1).save(data)  # a second "episode"
    full = distill.load_dataset(data, tau_m=1.0)
    train, held = distill.split_holdout(full, 1)
    assert held is not None
    assert train.episodes == 1
    assert len(train) + len(held) == len(full)
    assert set(held.episode.tolist()) == {1}
    cfg = distill.FitConfig(data=data, out_dir=tmp_path / "run", init_from=WEIGHTS, threads=1)
    before = torch.get_num_threads()
    try:
        model = distill._model_for(cfg)
    finally:
        torch.set_num_threads(before)
    got = distill.agreement(model.policy, full)
    # The teacher's first candidate is this very policy's argmax (ONNX = torch argmax).
    assert got["agree"] == pytest.approx(1.0 - full.overruled.mean())
    if full.overruled.any():
        assert got["agree_overruled"] == 0.0
    with pytest.raises(ConfigError, match="no training episode"):
        distill.split_holdout(full, 2)


def test_the_spread_weighting_spends_the_fit_where_the_choice_mattered():
    cost = np.array([[10.0, 14.0, math.nan], [7.0, 7.0, 7.0], [5.0, math.nan, math.nan]])
    spread = distill.cost_spread(cost)
    np.testing.assert_allclose(spread, [4.0, 0.0, 0.0])
    np.testing.assert_allclose(distill.sample_weights(spread, "none"), [1.0, 1.0, 1.0])
    np.testing.assert_allclose(distill.sample_weights(spread, "spread"), [3.0, 0.0, 0.0])
    np.testing.assert_allclose(distill.sample_weights(spread, "spread", cap=2.0), [2.0, 0.0, 0.0])
    np.testing.assert_allclose(distill.sample_weights(np.zeros(2), "spread"), [1.0, 1.0])
    with pytest.raises(ConfigError, match="weighting"):
        distill.sample_weights(spread, "bogus")
    logits = torch.tensor([[0.0, 0.0], [0.0, 0.0]])
    target = torch.tensor([[1.0, 0.0], [1.0, 0.0]])
    weighted = distill.soft_cross_entropy(logits, target, torch.tensor([2.0, 0.0]))
    assert float(weighted) == pytest.approx(math.log(2.0))


def test_a_sampled_world_keeps_the_seen_poles_and_hides_the_others_in_unknown_space():
    from flightstack.mapping import CellState

    env = make_env("real", "default", "mixed")
    env.reset(seed=ARENA_SEED)
    inner = env.unwrapped
    ep = inner.episode
    states, spec = ep.grid.states(), ep.grid.spec
    rng = np.random.default_rng(0)
    world = distill.sample_consistent_world(ep.world, states, spec, inner.config.world, rng)
    assert world.n_poles == ep.world.n_poles
    true = {tuple(p) for p in ep.world.poles_xy.tolist()}
    new = [p for p in world.poles_xy.tolist() if tuple(p) not in true]
    kept = world.n_poles - len(new)
    assert 0 < kept < ep.world.n_poles  # the first scan sees some poles, not all
    free = states == CellState.FREE
    rows, cols = np.nonzero(free)
    fx, fy = spec.cell_to_world(rows, cols)
    for x, y in new:
        r, c = spec.world_to_cell(x, y)
        assert states[r, c] == CellState.UNKNOWN
        # no known free cell inside the new pole's disc
        assert np.min(np.hypot(fx - x, fy - y)) > world.pole_radius_m - spec.resolution_m
    spacing = inner.config.world.min_pole_spacing_m
    xy = world.poles_xy
    d = np.hypot(*(xy[:, None, :] - xy[None, :, :]).transpose(2, 0, 1))
    np.fill_diagonal(d, np.inf)
    moved = [i for i, p in enumerate(xy.tolist()) if tuple(p) not in true]
    assert all(d[i].min() >= spacing - 1e-9 for i in moved)


def test_a_damaged_teacher_model_is_refused_once_with_its_name(tmp_path, capsys):
    bad = tmp_path / "broken.onnx"
    bad.write_bytes(MODEL.read_bytes()[:5000])
    with pytest.raises(PolicyError, match=r"broken\.onnx"):
        distill.OnnxScorer(bad)
    out = tmp_path / "data"
    argv = ["collect", "--model", str(bad), "--episodes", "2", "--workers", "1", "--out", str(out)]
    assert distill.main(argv) == 1
    assert "broken.onnx" in capsys.readouterr().out
    assert not out.exists()  # nothing started
