"""A tiny MaskablePPO run learns the stand-in task; checkpoints, resume and the CLI work."""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Iterator

import numpy as np
import pytest
import torch
from sb3_contrib import MaskablePPO
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

from flightstack.core.errors import ConfigError
from training import callbacks as cb
from training.config import PpoConfig, TrainConfig
from training.policies.policy import FrontierPolicy
from training.policies.toy_env import NearestFrontierToyEnv
from training.train import (
    build_vec_env,
    load_initial_weights,
    new_model,
    parse_args,
    resolve_device,
    soften_logits,
    train,
)

pytestmark = pytest.mark.training


def _toy() -> NearestFrontierToyEnv:
    return NearestFrontierToyEnv(
        size=48, max_frontiers=16, min_active=2, max_active=6, episode_length=8
    )


@pytest.fixture(scope="module")
def one_thread() -> Iterator[None]:
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="module")
def trained(one_thread: None) -> MaskablePPO:
    model = MaskablePPO(
        FrontierPolicy,
        DummyVecEnv([_toy]),
        n_steps=256,
        batch_size=64,
        n_epochs=4,
        learning_rate=2e-3,
        gamma=0.9,
        seed=0,
        device="cpu",
        policy_kwargs={"bf16_training": False},
    )
    model.learn(1536)
    return model


def _accuracy(model: MaskablePPO, decisions: int = 300) -> tuple[float, float]:
    env = _toy()
    obs, info = env.reset(seed=123)
    hits, chance = 0, 0.0
    for _ in range(decisions):
        masks = env.action_masks()
        action, _ = model.predict(obs, deterministic=True, action_masks=masks)
        assert masks[int(action)]
        hits += int(action) == info["nearest"]
        chance += 1.0 / masks.sum()
        obs, _, terminated, _, info = env.step(action)
        if terminated:
            obs, info = env.reset()
    return hits / decisions, chance / decisions


def test_tiny_ppo_learns_to_pick_the_nearest_frontier(trained):
    accuracy, chance = _accuracy(trained)
    assert chance < 0.35
    assert accuracy > max(0.6, 2 * chance)


def test_untrained_policy_is_near_chance(one_thread):
    model = MaskablePPO(
        FrontierPolicy, DummyVecEnv([_toy]), n_steps=64, batch_size=64, seed=1, device="cpu"
    )
    accuracy, chance = _accuracy(model, 200)
    assert accuracy < chance + 0.25


def test_model_save_load_round_trip(trained, tmp_path):
    trained.save(tmp_path / "model.zip")
    loaded = MaskablePPO.load(tmp_path / "model.zip", device="cpu")
    env = _toy()
    obs, _ = env.reset(seed=5)
    for _ in range(20):
        masks = env.action_masks()
        a, _ = trained.predict(obs, deterministic=True, action_masks=masks)
        b, _ = loaded.predict(obs, deterministic=True, action_masks=masks)
        assert int(a) == int(b)
        obs, *_ = env.step(a)
    state_a, state_b = trained.policy.state_dict(), loaded.policy.state_dict()
    assert all(torch.equal(state_a[k], state_b[k]) for k in state_a)


def test_fp16_weights_round_trip(trained, tmp_path):
    cb.save_fp16_weights(trained, tmp_path / "w.pt")
    fresh = MaskablePPO(
        FrontierPolicy, DummyVecEnv([_toy]), n_steps=64, batch_size=64, seed=2, device="cpu"
    )
    cb.load_fp16_weights(fresh, tmp_path / "w.pt")
    for key, value in trained.policy.state_dict().items():
        assert torch.allclose(fresh.policy.state_dict()[key], value, rtol=2e-3, atol=1e-4)


def test_fp16_file_stores_the_shared_extractor_once(trained, tmp_path):
    # SB3 names the shared features extractor three times; the file must hold it once.
    cb.save_fp16_weights(trained, tmp_path / "w.pt")
    unique = {v.data_ptr(): v for v in trained.policy.state_dict().values()}
    unique_bytes = sum(v.numel() * 2 for v in unique.values() if v.is_floating_point())
    assert (tmp_path / "w.pt").stat().st_size < 1.2 * unique_bytes + 100_000


def _cfg(tmp_path, steps: int, resume: bool = False) -> TrainConfig:
    return TrainConfig(
        out_dir=tmp_path / "run",
        env_kind="toy",
        toy_size=48,
        total_steps=steps,
        n_envs=1,
        threads=1,
        precision="fp32",
        checkpoint_every=64,
        eval_every=64,
        eval_episodes=2,
        resume=resume,
        progress_bar=False,
        ppo=PpoConfig(n_steps=64, batch_size=32, n_epochs=1),
    )


def test_train_writes_a_run_and_resumes(tmp_path, one_thread):
    run = tmp_path / "run"
    seen: list[tuple[int, int]] = []  # (reported steps, steps of the checkpoint on disk)

    def on_checkpoint(steps: int) -> None:
        seen.append((steps, json.loads((run / "last_meta.json").read_text())["num_timesteps"]))

    summary = train(_cfg(tmp_path, 128), on_checkpoint=on_checkpoint)
    # Each checkpoint once, reported when complete on disk (training.sweep reports them).
    assert seen == [(64, 64), (128, 128)]
    for name in (
        "last.zip",
        "last_weights_fp16.pt",
        "best.zip",
        "best_eval.json",
        "run_config.json",
        "summary.json",
    ):
        assert (run / name).is_file(), name
    assert summary["steps"] == 128
    assert summary["steps_per_s"] > 0
    assert json.loads((run / "best_eval.json").read_text())["seeds"] == [900_000, 900_001]
    config = json.loads((run / "run_config.json").read_text())
    assert config["obs_spec"]["size"] == 48
    assert config["ppo"]["n_steps"] == 64
    assert any((run / "logs").glob("events.out.tfevents*"))
    train(_cfg(tmp_path, 192, resume=True), on_checkpoint=on_checkpoint)
    assert json.loads((run / "last_meta.json").read_text())["num_timesteps"] == 192
    assert seen[2:] == [(192, 192)]
    (run / "last.zip").unlink()
    train(_cfg(tmp_path, 256, resume=True))
    assert MaskablePPO.load(run / "last.zip", device="cpu").num_timesteps == 256


def test_resume_with_lr_final_decays_from_the_runs_place(tmp_path, one_thread):
    last = tmp_path / "run" / "last.zip"
    lr0 = PpoConfig().learning_rate
    train(_cfg(tmp_path, 64))
    assert MaskablePPO.load(last, device="cpu").lr_schedule(0.0) == pytest.approx(lr0)
    train(dataclasses.replace(_cfg(tmp_path, 128, resume=True), lr_final=0.0))
    model = MaskablePPO.load(last, device="cpu")
    # Linear from Table 2's 3e-4 to 0 over the whole run; SB3 places it by the step count.
    assert model.lr_schedule(1.0) == pytest.approx(lr0)
    assert model.lr_schedule(0.5) == pytest.approx(lr0 / 2)
    assert model.lr_schedule(0.0) == pytest.approx(0.0)
    assert model.learning_rate(0.5) == pytest.approx(lr0 / 2)
    # A plain resume keeps whatever schedule the checkpoint holds (now the decay).
    train(_cfg(tmp_path, 192, resume=True))
    assert MaskablePPO.load(last, device="cpu").lr_schedule(0.5) == pytest.approx(lr0 / 2)


def test_resume_without_checkpoint_is_refused(tmp_path, one_thread):
    with pytest.raises(ConfigError, match="resume"):
        train(_cfg(tmp_path, 64, resume=True))


@pytest.mark.skipif(torch.cuda.is_available(), reason="checks the guard on CPU-only hosts")
def test_cuda_is_refused_without_a_gpu():
    with pytest.raises(ConfigError, match="cuda"):
        resolve_device("cuda")


def test_cli_arguments_map_onto_the_config(tmp_path):
    cfg = parse_args(
        [
            "--profile",
            "paper",
            "--steps",
            "5000",
            "--envs",
            "2",
            "--seed",
            "3",
            "--out",
            str(tmp_path),
            "--policy",
            "concat",
            "--density",
            "high",
            "--threads",
            "1",
            "--env",
            "toy",
        ]
    )
    assert (cfg.total_steps, cfg.n_envs, cfg.seed, cfg.variant, cfg.density) == (
        5000,
        2,
        3,
        "concat",
        "high",
    )
    assert cfg.ppo == PpoConfig.for_profile("paper")
    assert cfg.ppo.ent_coef == 0.0
    assert np.isclose(cfg.ppo.learning_rate, 3e-4)


def test_two_subprocess_envs_step_with_masks(tmp_path):
    cfg = TrainConfig(
        out_dir=tmp_path, env_kind="toy", toy_size=48, n_envs=2, seed=4, progress_bar=False
    )
    venv = build_vec_env(cfg, epoch=0)
    try:
        assert isinstance(venv.unwrapped, SubprocVecEnv)
        venv.seed(cfg.seed)
        obs = venv.reset()
        assert obs["map"].shape == (2, 5, 48, 48)
        for _ in range(5):
            masks = np.stack(venv.env_method("action_masks"))
            actions = np.array([np.flatnonzero(m)[0] for m in masks])
            obs, rewards, _, _ = venv.step(actions)
            assert (rewards <= 0).all()
        # Different env indices draw different training worlds.
        assert not np.array_equal(obs["frontiers"][0], obs["frontiers"][1])
    finally:
        venv.close()


def test_fine_tune_starts_from_the_source_weights_with_a_decaying_rate(tmp_path, one_thread):
    train(_cfg(tmp_path, 128))
    source = MaskablePPO.load(tmp_path / "run" / "last.zip", device="cpu")
    tuned_dir = tmp_path / "tuned"
    cfg = dataclasses.replace(
        _cfg(tmp_path, 128),
        out_dir=tuned_dir,
        init_from=tmp_path / "run" / "last.zip",
        lr_final=0.0,
        eval_every=0,
        ppo=PpoConfig(n_steps=64, batch_size=32, n_epochs=1, learning_rate=1e-4),
    )
    venv = build_vec_env(cfg, 0)
    try:
        model = new_model(cfg, venv, torch.device("cpu"))
        load_initial_weights(model, tmp_path / "run" / "last.zip")
        for name, tensor in source.policy.state_dict().items():
            assert torch.equal(model.policy.state_dict()[name], tensor), name
        assert model.lr_schedule(1.0) == pytest.approx(1e-4)
        assert model.lr_schedule(0.5) == pytest.approx(5e-5)
        assert model.lr_schedule(0.0) == pytest.approx(0.0)
    finally:
        venv.close()
    summary = train(cfg)
    assert summary["steps"] == 128  # a fine-tune counts its own steps from 0
    recorded = json.loads((tuned_dir / "run_config.json").read_text())["train"]
    assert recorded["init_from"] == str(tmp_path / "run" / "last.zip")
    assert recorded["lr_final"] == 0.0
    logged = (tuned_dir / "logs" / "progress.csv").read_text().splitlines()
    column = logged[0].split(",").index("train/learning_rate")
    assert float(logged[-1].split(",")[column]) < 1e-4


def test_fine_tune_refuses_a_missing_or_foreign_model(tmp_path, one_thread):
    cfg = _cfg(tmp_path, 64)
    junk = tmp_path / "junk.zip"
    junk.write_bytes(b"not a zip")
    venv = build_vec_env(cfg, 0)
    try:
        model = new_model(cfg, venv, torch.device("cpu"))
        with pytest.raises(ConfigError, match="does not exist"):
            load_initial_weights(model, tmp_path / "nope.zip")
        with pytest.raises(ConfigError, match=r"junk\.zip"):
            load_initial_weights(model, junk)
    finally:
        venv.close()
    with pytest.raises(ConfigError, match="resume"):
        dataclasses.replace(cfg, resume=True, init_from=junk)
    with pytest.raises(ConfigError, match="lr_final"):
        dataclasses.replace(cfg, lr_final=1.0)


def test_a_softened_start_keeps_every_argmax_and_divides_the_logits(trained, tmp_path):
    trained.save(tmp_path / "src.zip")
    model = MaskablePPO.load(tmp_path / "src.zip", device="cpu")
    env = _toy()
    obs, _ = env.reset(seed=7)
    batch = {k: torch.as_tensor(np.asarray(v)[None]) for k, v in obs.items()}
    mask = torch.as_tensor(env.action_masks()[None])

    def logits() -> torch.Tensor:
        with torch.no_grad():
            dist = model.policy.get_distribution(batch, action_masks=mask.numpy())
        return dist.distribution.logits[mask]

    def entropy() -> float:
        p = torch.softmax(logits(), dim=-1)
        return float(-(p * torch.log(p)).sum())

    before, h_before = logits(), entropy()
    soften_logits(model, 4.0)
    after = logits()
    assert int(after.argmax()) == int(before.argmax())
    # log-softmax logits: the centred raw logits are divided by exactly 4.
    assert torch.allclose(after - after.mean(), (before - before.mean()) / 4.0, atol=1e-4)
    assert entropy() > h_before
    cfg = _cfg(tmp_path, 64)
    with pytest.raises(ConfigError, match="init_temperature must be >= 1"):
        dataclasses.replace(cfg, init_from=tmp_path / "src.zip", init_temperature=0.5)
    with pytest.raises(ConfigError, match="needs --init-from"):
        dataclasses.replace(cfg, init_temperature=5.0)
    parsed = parse_args(
        ["--out", str(tmp_path / "x"), "--init-from", "w.pt", "--init-temperature", "5"]
    )
    assert parsed.init_temperature == 5.0


def test_fine_tune_starts_from_committed_fp16_weights(tmp_path, one_thread):
    train(_cfg(tmp_path, 64))
    weights = tmp_path / "run" / "last_weights_fp16.pt"
    cfg = _cfg(tmp_path, 64)
    venv = build_vec_env(cfg, 0)
    try:
        model = new_model(cfg, venv, torch.device("cpu"))
        load_initial_weights(model, weights)
        source = MaskablePPO.load(tmp_path / "run" / "last.zip", device="cpu")
        for name, tensor in source.policy.state_dict().items():
            got = model.policy.state_dict()[name]
            assert torch.allclose(got, tensor.to(got.dtype), atol=1e-2, rtol=1e-2), name
        bad = tmp_path / "bad.pt"
        torch.save({"nope": torch.zeros(1)}, bad)
        with pytest.raises(ConfigError, match="does not fit"):
            load_initial_weights(model, bad)
    finally:
        venv.close()


def test_the_cli_overrides_lr_and_gamma_and_records_them(tmp_path):
    from training.train import parse_args

    cfg = parse_args(["--out", str(tmp_path / "r"), "--lr", "1e-4", "--lr-final", "1e-5",
                      "--gamma", "0.999"])  # fmt: skip
    assert cfg.ppo.learning_rate == 1e-4
    assert cfg.lr_final == 1e-5
    assert cfg.ppo.gamma == 0.999
    default = parse_args(["--out", str(tmp_path / "r")])
    assert default.ppo.gamma == 0.99  # Table 2
    with pytest.raises(ConfigError, match="gamma"):
        parse_args(["--out", str(tmp_path / "r"), "--gamma", "1.5"])


def test_ctrl_c_saves_a_checkpoint_and_says_how_to_resume(tmp_path):
    """SIGINT to the whole process group (what a terminal's Ctrl-C does, workers included)."""
    import os
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "training.train", "--env", "toy", "--toy-size", "48",
           "--envs", "2", "--threads", "1", "--steps", "1000000", "--checkpoint-every",
           "1000000", "--eval-every", "0", "--no-progress", "--out", str(out)]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)  # fmt: skip
    try:
        deadline = time.monotonic() + 120.0
        progress = out / "logs" / "progress.csv"

        def _rows() -> int:
            # SB3's CSV logger creates the file when it is configured and writes the header
            # and the first row after the first rollout: wait for that row, not the file.
            try:
                return len(progress.read_text().splitlines())
            except OSError:
                return 0

        while _rows() < 2 and time.monotonic() < deadline:
            time.sleep(0.2)  # a first rollout and update are done
        assert proc.poll() is None, proc.communicate()[0]
        os.killpg(proc.pid, signal.SIGINT)
        text, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, text
    assert "checkpoint saved" in text
    assert "--resume" in text
    assert "Traceback" not in text
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"] is True
    assert summary["steps"] > 0
    assert (out / cb.LAST_ZIP).exists()  # checkpoint_every was never reached: saved on SIGINT
    meta = json.loads((out / cb.LAST_META).read_text())
    assert meta["num_timesteps"] >= summary["steps"]
