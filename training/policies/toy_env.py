"""A stand-in frontier-selection env with the real env's spaces, for policy tests and benches.

Same observation and action spaces as ``FrontierSelection-v0`` (``training/env.py``): a
(5, S, S) uint8 map, (K, 5) float32 frontier features (Eq. 1), a (K,) uint8 mask,
``Discrete(K)`` actions and ``action_masks()``. Each step draws a fresh random scene (a
contextual bandit): the agent and ``m`` frontiers are uniform in the unit square, the valid
frontiers sit in random slots (so slot order carries no information and padding is not
only at the end), and choosing frontier j costs its normalised straight-line distance,
``reward = -|f_j - a| / sqrt(2)`` (the paper's Eq. 2 with l the straight distance). The best
action is therefore the nearest frontier, which a working policy learns in a few thousand
steps; ``info["nearest"]`` gives it for accuracy checks.

Choosing a padded slot raises ``InvalidInput``: a masking bug fails loudly in training.
``obs_spec`` is an ``ObservationSpec`` with a ``toy-`` version prefix: a model trained here
has its own fingerprint and is refused by a runtime expecting the real encoder.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
import numpy.typing as npt

from flightstack.core.errors import ConfigError, InvalidInput
from flightstack.exploration.observation import ObservationSpec
from training.policies.policy import frontier_observation_space

Obs = dict[str, Any]

#: Map channels, as in the observation encoder.
FREE, OCCUPIED, UNKNOWN, FRONTIER, AGENT = range(5)


class NearestFrontierToyEnv(gym.Env[Obs, np.int64]):
    """Pick-the-nearest-frontier bandit with the frontier-selection spaces.

    Args:
        size: Map side S, cells (>= 36).
        max_frontiers: Frontier slots K.
        min_active: Fewest valid frontiers per scene (>= 1).
        max_active: Most valid frontiers per scene (<= K).
        episode_length: Decisions per episode.
    """

    metadata: dict[str, Any] = {"render_modes": []}  # noqa: RUF012 - gymnasium's convention

    def __init__(
        self,
        size: int = 200,
        max_frontiers: int = 64,
        min_active: int = 2,
        max_active: int = 8,
        episode_length: int = 8,
    ) -> None:
        if not 1 <= min_active <= max_active <= max_frontiers:
            raise ConfigError(
                f"need 1 <= min_active ({min_active}) <= max_active ({max_active}) "
                f"<= max_frontiers ({max_frontiers})"
            )
        if episode_length < 1 or size < 36:
            raise ConfigError(
                f"need episode_length >= 1 and size >= 36, got {episode_length}, {size}"
            )
        self.size = size
        self.max_frontiers = max_frontiers
        self.min_active = min_active
        self.max_active = max_active
        self.episode_length = episode_length
        self.obs_spec = ObservationSpec(
            version="toy-" + ObservationSpec().version, size=size, max_frontiers=max_frontiers
        )
        self.observation_space = frontier_observation_space(size, max_frontiers)
        self.action_space = gym.spaces.Discrete(max_frontiers)
        self._steps = 0
        self._obs: Obs = {}
        self._distances = np.zeros(max_frontiers, dtype=np.float64)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Obs, dict[str, Any]]:
        """Start an episode; ``seed`` re-seeds ``self.np_random`` (gymnasium convention)."""
        super().reset(seed=seed)
        self._steps = 0
        self._obs = self._draw_scene()
        return self._obs, self._info()

    def step(self, action: np.int64 | int) -> tuple[Obs, float, bool, bool, dict[str, Any]]:
        """Choose frontier slot ``action``; reward = minus its normalised distance."""
        index = int(action)
        if not 0 <= index < self.max_frontiers or not self._obs["mask"][index]:
            raise InvalidInput(f"action {index} is a padded or out-of-range frontier slot")
        reward = -float(self._distances[index])
        self._steps += 1
        terminated = self._steps >= self.episode_length
        self._obs = self._draw_scene()
        return self._obs, reward, terminated, False, self._info()

    def action_masks(self) -> npt.NDArray[np.bool_]:
        """(K,) bool, True for a selectable frontier (sb3-contrib convention)."""
        mask: npt.NDArray[np.bool_] = self._obs["mask"].astype(bool)
        return mask

    def _info(self) -> dict[str, Any]:
        masked = np.where(self._obs["mask"] > 0, self._distances, np.inf)
        return {"nearest": int(np.argmin(masked))}

    def _draw_scene(self) -> Obs:
        rng = self.np_random
        k, side = self.max_frontiers, self.size
        count = int(rng.integers(self.min_active, self.max_active + 1))
        slots = rng.choice(k, size=count, replace=False)
        agent = rng.uniform(0.0, 1.0, size=2)
        points = rng.uniform(0.0, 1.0, size=(count, 2))
        distances = np.hypot(*(points - agent).T) / math.sqrt(2.0)
        features = np.zeros((k, 5), dtype=np.float32)
        features[slots, 0:2] = points
        features[slots, 2] = distances
        features[slots, 3:5] = agent
        mask = np.zeros(k, dtype=np.uint8)
        mask[slots] = 1
        self._distances = np.zeros(k, dtype=np.float64)
        self._distances[slots] = distances
        grid = np.zeros((5, side, side), dtype=np.uint8)
        grid[UNKNOWN] = 255
        self._stamp(grid, FREE, agent, radius=side // 8)
        grid[UNKNOWN][grid[FREE] > 0] = 0
        for point in points:
            self._stamp(grid, FRONTIER, point, radius=2)
        self._stamp(grid, AGENT, agent, radius=2)
        return {"map": grid, "frontiers": features, "mask": mask}

    def _stamp(
        self, grid: npt.NDArray[np.uint8], channel: int, xy: npt.NDArray[np.float64], radius: int
    ) -> None:
        # x grows with columns, y with rows, as in the encoder (unit square -> cells).
        col, row = (np.clip(xy, 0.0, 1.0 - 1e-9) * self.size).astype(int)
        grid[
            channel,
            max(row - radius, 0) : row + radius + 1,
            max(col - radius, 0) : col + radius + 1,
        ] = 255
