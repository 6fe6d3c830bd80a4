"""FrontierSelection-v0: env checkers, determinism, masking, rewards, termination, vector envs."""

from __future__ import annotations

import dataclasses
import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from scipy import ndimage

import training  # noqa: F401  (registers the id)
from flightstack.core.errors import ConfigError
from flightstack.mapping import CellState
from flightstack.policy.registry import make_selector
from training.env import FrontierSelectionEnv
from training.eval_tasks import EvalTask, run_episode
from training.profiles import EnvConfig
from training.registration import ENV_ID

pytestmark = pytest.mark.training

# SB3 recommends 1-D or image observations; the (K, 5) frontier tokens are neither, by design
# (the policy's extractor reads them), so this one warning is expected.
EXPECTED_SB3_WARNING = "Your observation frontiers has an unconventional shape"


def _valid_action(env: FrontierSelectionEnv, rng: np.random.Generator) -> int:
    return int(rng.choice(np.flatnonzero(env.action_masks())))


def _rollout(env: FrontierSelectionEnv, seed: int, steps: int) -> list[tuple]:
    rng = np.random.default_rng(seed)
    obs, info = env.reset(seed=seed)
    out = [(obs, 0.0, info)]
    for _ in range(steps):
        obs, reward, term, trunc, info = env.step(_valid_action(env, rng))
        out.append((obs, reward, info))
        if term or trunc:
            break
    return out


def test_spaces_are_the_pinned_ones() -> None:
    env = FrontierSelectionEnv()
    assert env.action_space == gym.spaces.Discrete(64)
    space = env.observation_space
    assert space["map"].shape == (5, 200, 200)
    assert space["map"].dtype == np.uint8
    assert space["frontiers"].shape == (64, 5)
    assert space["frontiers"].dtype == np.float32
    assert space["mask"].shape == (64,)
    assert space["mask"].dtype == np.uint8
    obs, _ = env.reset(seed=1)
    assert space.contains(obs)
    assert env.action_masks().dtype == np.bool_
    np.testing.assert_array_equal(obs["mask"].astype(bool), env.action_masks())


@pytest.mark.parametrize("profile", ["default", "paper"])
def test_gymnasium_env_checker(profile: str) -> None:
    from gymnasium.utils.env_checker import check_env

    env = gym.make(ENV_ID, profile=profile, density="low").unwrapped
    check_env(env, skip_render_check=False)


def test_sb3_env_checker() -> None:
    from stable_baselines3.common.env_checker import check_env

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=EXPECTED_SB3_WARNING)
        check_env(FrontierSelectionEnv(profile="default", density="high"), warn=True)


@pytest.mark.parametrize("profile", ["default", "paper"])
def test_same_seed_same_episode(profile: str) -> None:
    a = _rollout(FrontierSelectionEnv(profile=profile, density="medium"), 7, 12)
    b = _rollout(FrontierSelectionEnv(profile=profile, density="medium"), 7, 12)
    assert len(a) == len(b)
    for (oa, ra, ia), (ob, rb, ib) in zip(a, b, strict=True):
        for key in oa:
            np.testing.assert_array_equal(oa[key], ob[key])
        assert ra == rb
        assert ia == ib
    c = _rollout(FrontierSelectionEnv(profile=profile, density="medium"), 8, 1)
    assert not np.array_equal(a[0][0]["map"], c[0][0]["map"])


def test_reward_is_eq2_and_info_is_complete() -> None:
    env = FrontierSelectionEnv(profile="default", density="low")
    env.reset(seed=3)
    _, reward, _, _, info = env.step(_valid_action(env, np.random.default_rng(0)))
    assert reward == pytest.approx(-info["path_length_m"] / (math.sqrt(2) * 20.0))
    assert info["path_length_m"] > 0
    assert info["total_path_m"] == pytest.approx(info["path_length_m"])
    assert info["steps"] == 1
    assert 0.0 < info["known_fraction"] <= 1.0
    traj = info["trajectory"]
    assert isinstance(traj, list)
    assert all(isinstance(p, tuple) and len(p) == 2 for p in traj)
    assert traj[0] == env.world.start.xy
    # The path starts at the centre of the start cell, at most half a diagonal cell away.
    legs = np.hypot(*np.diff(np.asarray(traj), axis=0).T).sum()
    assert legs == pytest.approx(info["path_length_m"], abs=0.071)


def test_default_profile_offers_only_reachable_frontiers() -> None:
    env = FrontierSelectionEnv(profile="default", density="high")
    rng = np.random.default_rng(5)
    env.reset(seed=5)
    for _ in range(25):
        mask = env.action_masks()
        assert mask.sum() == min(len(env.frontiers), 64)
        _, _, term, trunc, info = env.step(_valid_action(env, rng))
        assert not info["unreachable"]
        assert not info["invalid_action"]
        if term or trunc:
            break


def test_a_masked_or_padded_slot_costs_a_penalty_and_does_not_move() -> None:
    env = FrontierSelectionEnv(profile="default", density="low")
    env.reset(seed=2)
    masked = np.flatnonzero(~env.action_masks())
    assert masked.size > 0
    pose = env.pose
    _, reward, _, _, info = env.step(int(masked[0]))
    assert reward == -1.0
    assert info["invalid_action"]
    assert env.pose == pose
    assert info["steps"] == 1
    assert info["total_path_m"] == 0.0


def test_paper_profile_penalises_an_unreachable_goal_without_moving() -> None:
    env = FrontierSelectionEnv(profile="paper", density="low")
    env.reset(seed=4)
    pose = env.pose
    _, reward, _, _, info = env.step_to_cell((0, 0), np.zeros(env.grid_spec.shape, dtype=bool))
    assert reward == -1.0
    assert info["unreachable"]
    assert env.pose == pose


def test_masked_actions_are_never_chosen_by_maskable_ppo() -> None:
    from sb3_contrib import MaskablePPO

    env = FrontierSelectionEnv(profile="default", density="medium", max_steps=40)
    model = MaskablePPO("MultiInputPolicy", env, n_steps=16, batch_size=16, seed=0, device="cpu")
    obs, _ = env.reset(seed=11)
    for _ in range(15):
        mask = env.action_masks()
        action, _ = model.predict(obs, action_masks=mask, deterministic=False)
        assert mask[int(action)]
        obs, _, term, trunc, _ = env.step(int(action))
        if term or trunc:
            obs, _ = env.reset()


def test_episode_terminates_when_no_reachable_frontier_is_left() -> None:
    env = FrontierSelectionEnv(profile="paper", density="low")
    env.reset(seed=9)
    rng = np.random.default_rng(0)
    sel = make_selector("nearest")
    for _ in range(200):
        _, _, term, trunc, info = env.run_selector(sel, rng)
        if term or trunc:
            break
    assert term
    assert not trunc
    assert not env.has_reachable_frontier
    assert info["known_fraction"] > 0.95
    assert info["total_path_m"] > 50.0


def test_step_cap_truncates() -> None:
    env = FrontierSelectionEnv(profile="default", density="medium", max_steps=3)
    env.reset(seed=1)
    rng = np.random.default_rng(1)
    flags = [env.step(_valid_action(env, rng))[2:4] for _ in range(3)]
    assert flags[:2] == [(False, False), (False, False)]
    assert flags[2] == (False, True)


def test_mixed_density_varies_per_episode_and_seed_range_is_used() -> None:
    env = FrontierSelectionEnv(density="mixed", seed_range=(100, 200))
    env.reset(seed=0)
    seen = set()
    for _ in range(12):
        _, info = env.reset()
        assert 100 <= info["seed"] < 200
        seen.add(info["density"])
    assert seen == {"low", "medium", "high"}


def test_bad_arguments_raise_config_error() -> None:
    with pytest.raises(ConfigError):
        FrontierSelectionEnv(density="dense")
    with pytest.raises(ConfigError):
        FrontierSelectionEnv(seed_range=(5, 5))
    with pytest.raises(ConfigError):
        EnvConfig.for_profile("default", max_steps=0)


def test_gym_make_and_render() -> None:
    env = gym.make(ENV_ID, profile="paper", density="high", render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (200, 200, 3)
    assert frame.dtype == np.uint8
    env.close()


def test_true_occupancy_matches_the_poles() -> None:
    env = FrontierSelectionEnv(profile="default", density="medium")
    env.reset(seed=6)
    occ = env.true_occupied()
    world = env.world
    xs, ys = env.grid_spec.cell_to_world(*np.nonzero(occ))
    d = world.distances_to_nearest_pole(np.stack([xs, ys], axis=1))
    assert (d <= 1e-9).all()  # every marked cell centre is inside a pole
    assert occ.sum() > 0.8 * world.n_poles * math.pi * 0.25**2 / 0.01


def test_works_in_subproc_vec_env() -> None:
    from stable_baselines3.common.vec_env import SubprocVecEnv

    venv = SubprocVecEnv(
        [lambda: FrontierSelectionEnv(density="low") for _ in range(2)], "forkserver"
    )
    try:
        venv.seed(3)
        obs = venv.reset()
        assert obs["map"].shape == (2, 5, 200, 200)
        for _ in range(3):
            masks = np.stack(venv.env_method("action_masks"))
            actions = np.array([int(np.flatnonzero(m)[0]) for m in masks])
            obs, rewards, _, infos = venv.step(actions)
            assert rewards.shape == (2,)
            assert all("path_length_m" in i for i in infos)
    finally:
        venv.close()


@pytest.mark.parametrize(("escape", "explored"), [(True, True), (False, False)])
def test_a_robot_trapped_by_inflation_escapes_instead_of_ending_the_episode(
    escape: bool, explored: bool
) -> None:
    """High density, seed 60007, Nearest: after 15 steps two poles' inflation closes over the
    robot. Without a way out (the reference's behaviour, kept in ``paper``) the episode ended
    there as if complete, at 42.7 m and 51 % known: a short path that flatters the method;
    ``default`` opens a way out over known-free cells, as the flight does."""
    cfg = EnvConfig.for_profile("default", escape_pockets=escape)
    env = FrontierSelectionEnv(profile="default", density="high", config=cfg)
    env.reset(seed=60007, options={"density": "high"})
    rng = np.random.default_rng([60007, 2])
    selector = make_selector("nearest")
    terminated = truncated = False
    while not (terminated or truncated):
        _obs, _r, terminated, truncated, _info = env.run_selector(selector, rng)
    assert terminated
    known = env.episode.grid.known_fraction()
    assert (known > 0.95) is explored, known
    assert EnvConfig.for_profile("default").escape_pockets
    assert not EnvConfig.for_profile("paper").escape_pockets


def test_noise_draw_changes_only_the_lidar_noise() -> None:
    env = FrontierSelectionEnv(profile="default", density="medium")
    env.reset(seed=11)
    own = env.episode
    own_log_odds = own.grid.log_odds()
    env.reset(seed=11, options={"noise_draw": 0})
    np.testing.assert_array_equal(env.episode.grid.log_odds(), own_log_odds)  # 0 is the default
    env.reset(seed=11, options={"noise_draw": 3})
    other = env.episode
    # same world and start, other noise: the fused evidence differs, the scene does not
    np.testing.assert_array_equal(other.world.poles_xy, own.world.poles_xy)
    assert other.pose == own.pose
    assert not np.array_equal(other.grid.log_odds(), own_log_odds)
    for bad in (-1, 1.5, True, "2"):
        with pytest.raises(ConfigError, match="noise_draw"):
            env.reset(seed=11, options={"noise_draw": bad})


def test_the_arena_env_stops_at_the_flights_standoff_the_default_env_on_the_goal() -> None:
    # arena: the pose after a move is the stand-off (clear of unknown space by the robot
    # radius, up to 1 m short of the goal), as the flight's plan_path flies it (issue 19)
    arena = FrontierSelectionEnv(profile="arena", density="low")
    assert arena.config.standoff_max_m == pytest.approx(1.0)
    arena.reset(seed=3)
    short = []
    for _ in range(5):
        goal = arena.frontiers[0]
        before = arena.grid_states().copy()
        clearance = arena.config.planner.robot_radius_m
        arena.step(0)
        stop = (arena.pose.x, arena.pose.y)
        short.append(math.dist(stop, goal.goal_xy))
        spec = arena.grid_spec
        r, c = spec.cell_of(*stop)
        free_of_unknown = ndimage.distance_transform_edt(before != CellState.UNKNOWN)
        assert free_of_unknown[r, c] * spec.resolution_m >= clearance - 1e-9
        assert short[-1] <= 1.0 + 1e-9
    assert max(short) > 0.15  # it did stop short of a goal next to unknown space
    # default: teleported onto the goal cell itself, as before
    env = FrontierSelectionEnv(profile="default", density="low")
    assert env.config.standoff_max_m == 0.0
    env.reset(seed=3)
    goal = env.frontiers[0]
    env.step(0)
    assert (env.pose.x, env.pose.y) == pytest.approx(goal.goal_xy)


def test_standoff_settings_are_validated() -> None:
    with pytest.raises(ConfigError, match="standoff_max_m"):
        EnvConfig.for_profile("arena", standoff_max_m=-1.0)
    with pytest.raises(ConfigError, match="standoff_shadow_m"):
        EnvConfig.for_profile("arena", standoff_shadow_m=float("nan"))
    with pytest.raises(ConfigError, match="standoff_clearance_m"):
        EnvConfig.for_profile("arena", standoff_clearance_m=-0.1)
    with pytest.raises(ConfigError, match="fence_margin_m"):
        EnvConfig.for_profile("arena", fence_margin_m=-0.2)


def test_a_fenced_env_offers_and_flies_to_no_cell_outside_the_fence() -> None:
    # fence_margin_m: as the flight's geofence, no frontier goal and no point of a move lies
    # on a cell whose centre is outside the map's square shrunk by the margin.
    margin = 0.2
    env = FrontierSelectionEnv(
        profile="arena", density="low", config=EnvConfig.for_profile("arena", fence_margin_m=margin)
    )
    plain = FrontierSelectionEnv(profile="arena", density="low")
    half = env.config.world.arena_side_m / 2.0 - margin
    outside_offered = 0
    for seed in range(4):
        plain.reset(seed=seed)
        for _ in range(8):
            outside_offered += sum(
                max(abs(f.goal_xy[0]), abs(f.goal_xy[1])) > half + 1e-9 for f in plain.frontiers
            )
            if not plain.frontiers or any(plain.step(0)[2:4]):
                break
        env.reset(seed=seed)
        for _ in range(8):
            if not env.frontiers:
                break
            for f in env.frontiers:
                assert max(abs(f.goal_xy[0]), abs(f.goal_xy[1])) <= half + 1e-9
            *_, terminated, truncated, _info = env.step(0)
            xy = np.asarray(env.episode.trajectory)
            assert np.all(np.abs(xy) <= half + 1e-9)
            if terminated or truncated:
                break
    assert outside_offered > 0  # without the fence the env does offer such goals


def _nearest_known_fraction(config: EnvConfig, seed: int, density: str) -> float:
    env = FrontierSelectionEnv(profile=config.profile, config=config)
    task = EvalTask("nearest", density, 0, seed, config.profile)
    return run_episode(env, task).row.known_fraction


def test_arena_gaps_between_poles_keep_their_short_frontiers() -> None:
    # Arena high seed 33 (seed 6 until the arena's 1.07 m range of session 17 mapped past its
    # line of four poles): the gaps between poles offer only clusters of fewer than 8
    # frontier cells onto most of the arena. Under min_cells = 8 alone the episode ends there.
    arena = EnvConfig.for_profile("arena")
    without = dataclasses.replace(
        arena, frontier=dataclasses.replace(arena.frontier, open_unknown_cells=0)
    )
    assert _nearest_known_fraction(without, 33, "high") < 0.65
    assert _nearest_known_fraction(arena, 33, "high") > 0.94
