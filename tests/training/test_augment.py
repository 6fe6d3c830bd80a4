"""SymmetryAugmentWrapper: every training observation is one of the set's exact views."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

from flightstack.core.errors import ConfigError
from flightstack.core.types import Frontier, GridSpec, Pose
from flightstack.exploration.observation import VIEW_SETS, ObservationSpec, encode, transform
from flightstack.mapping import CellState
from training.augment import SymmetryAugmentWrapper
from training.config import TrainConfig

SPEC = ObservationSpec()


def _observation():
    grid = GridSpec.centered(20.0, 0.1)
    rng = np.random.default_rng(5)
    states = rng.choice([-1, 0, 1], size=grid.shape, p=[0.5, 0.4, 0.1]).astype(np.int8)
    states[:, :60] = CellState.FREE
    cells = [(12, 30), (150, 40), (90, 59)]
    fronts = [Frontier(c, grid.center_of(*c), grid.center_of(*c), 12) for c in cells]
    return encode(states, grid, fronts, Pose(*grid.center_of(100, 20)), SPEC)


class _Fixed(gym.Env[dict[str, Any], int]):
    """Returns the same observation forever; its action mask hides slot 1."""

    def __init__(self) -> None:
        self.obs = _observation()
        k = SPEC.max_frontiers
        self.observation_space = spaces.Dict(
            {
                "map": spaces.Box(0, 255, (5, 200, 200), np.uint8),
                "frontiers": spaces.Box(0.0, 1.0, (k, 5), np.float32),
                "mask": spaces.Box(0, 1, (k,), np.uint8),
            }
        )
        self.action_space = spaces.Discrete(k)
        self.mask = self.obs.mask.copy()
        self.mask[1] = False

    def _dict(self) -> dict[str, Any]:
        return {
            "map": self.obs.map_u8.copy(),
            "frontiers": self.obs.features.copy(),
            "mask": self.mask.astype(np.uint8),
        }

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return self._dict(), {}

    def step(self, action):
        return self._dict(), -1.0, False, False, {}

    def action_masks(self) -> np.ndarray:
        return self.mask


@pytest.mark.parametrize("views", [2, 8])
def test_each_observation_is_one_of_the_exact_views_and_all_are_drawn(views: int) -> None:
    env = SymmetryAugmentWrapper(_Fixed(), views, seed=(3, 0, 0))
    base = env.unwrapped.obs  # type: ignore[attr-defined]
    expected = {transform(base, e).map_u8.tobytes(): transform(base, e) for e in VIEW_SETS[views]}
    seen = set()
    obs, _ = env.reset(seed=0)
    for _ in range(60):
        key = obs["map"].tobytes()
        assert key in expected
        assert np.allclose(obs["frontiers"], expected[key].features)
        assert not obs["frontiers"][3:].any()  # padding stays zero
        assert np.array_equal(obs["mask"], env.unwrapped.mask)  # type: ignore[attr-defined]
        seen.add(key)
        obs, *_ = env.step(0)
    assert len(seen) == views
    assert np.array_equal(env.action_masks(), env.unwrapped.mask)  # type: ignore[attr-defined]


def test_the_draws_follow_the_seed() -> None:
    def draws(seed: tuple[int, ...]) -> list[bytes]:
        env = SymmetryAugmentWrapper(_Fixed(), 8, seed=seed)
        env.reset()
        return [env.step(0)[0]["map"][:, :3, :3].tobytes() for _ in range(20)]

    assert draws((1, 0, 0)) == draws((1, 0, 0))
    assert draws((1, 0, 0)) != draws((1, 1, 0))


def test_bad_view_counts_are_refused(tmp_path) -> None:
    with pytest.raises(ValueError, match="1 is no augmentation"):
        SymmetryAugmentWrapper(_Fixed(), 1, seed=0)
    with pytest.raises(ConfigError, match="augment views"):
        SymmetryAugmentWrapper(_Fixed(), 3, seed=0)
    with pytest.raises(ConfigError, match="augment_views"):
        TrainConfig(out_dir=tmp_path, augment_views=3)
