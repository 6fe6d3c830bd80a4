"""The three disjoint world-seed ranges: training, validation, final evaluation.

A world (pole layout, start pose, sensor noise stream) is a pure function of the seed given
to ``env.reset(seed=...)``. Keeping the ranges disjoint guarantees that the model is never
selected (validation) or scored (evaluation) on a world it was trained on:

* ``TRAINING``   [1_000_000, 2**31 - 1): every training episode is reset with a seed drawn
  from this range by ``TrainingSeeds`` (a generator seeded by the run seed and env index),
  so a training world can be replayed from the seed logged in its info dict.
* ``VALIDATION`` [900_000, 901_000): fixed seeds the evaluation callback resets its env with
  at every validation run; the same worlds each time, so runs are comparable.
* ``EVALUATION`` [0, 100_000): reserved for the final evaluator, which derives its seeds
  (paired across methods) inside this range.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Final

import gymnasium as gym
import numpy as np

from flightstack.core.errors import ConfigError


@dataclass(frozen=True)
class SeedRange:
    """A half-open range of world seeds ``[start, stop)``.

    Attributes:
        name: What the range is for.
        start: First seed.
        stop: One past the last seed.
    """

    name: str
    start: int
    stop: int

    def __post_init__(self) -> None:
        """Validate the bounds."""
        if not 0 <= self.start < self.stop:
            raise ConfigError(f"seed range {self.name}: need 0 <= start < stop")

    def __contains__(self, seed: object) -> bool:
        return isinstance(seed, int | np.integer) and self.start <= int(seed) < self.stop

    def __len__(self) -> int:
        return self.stop - self.start

    def overlaps(self, other: SeedRange) -> bool:
        """True when the two ranges share a seed."""
        return self.start < other.stop and other.start < self.stop


TRAINING: Final = SeedRange("training", 1_000_000, 2**31 - 1)
VALIDATION: Final = SeedRange("validation", 900_000, 901_000)
EVALUATION: Final = SeedRange("evaluation", 0, 100_000)
ALL_RANGES: Final = (TRAINING, VALIDATION, EVALUATION)


def validation_seeds(count: int, skip: int = 0) -> tuple[int, ...]:
    """``count`` validation seeds after the first ``skip`` (the same every call).

    ``skip`` leaves out the worlds a training run validated on (its first
    ``eval_episodes``), so a snapshot picked there is compared on worlds it was not picked on.

    Raises:
        ConfigError: When ``count`` is not in [1, len(VALIDATION) - skip] or ``skip`` < 0.
    """
    if skip < 0:
        raise ConfigError(f"validation seeds to skip must be >= 0, got {skip}")
    if not 1 <= count <= len(VALIDATION) - skip:
        raise ConfigError(
            f"validation seed count must be in [1, {len(VALIDATION) - skip}] after skipping "
            f"{skip}, got {count}"
        )
    start = VALIDATION.start + skip
    return tuple(range(start, start + count))


class TrainingSeeds:
    """Deterministic stream of training-world seeds for one env of one run.

    Args:
        run_seed: The run's seed (``--seed``).
        env_index: Index of the env in the vector.
        epoch: Distinguishes the streams of successive ``--resume`` segments of one run
            (the step count at which the segment started).
    """

    def __init__(self, run_seed: int, env_index: int, epoch: int = 0) -> None:
        if min(run_seed, env_index, epoch) < 0:
            raise ConfigError(f"seed keys must be >= 0, got {run_seed}, {env_index}, {epoch}")
        self._rng = np.random.default_rng([run_seed, env_index, epoch, TRAINING.start])

    def next(self) -> int:
        """The seed of the next training episode, inside ``TRAINING``."""
        return int(self._rng.integers(TRAINING.start, TRAINING.stop))


class TrainingSeedWrapper(gym.Wrapper[Any, Any, Any, Any]):
    """Reset every training episode with the next seed of a ``TrainingSeeds`` stream.

    An explicit ``reset(seed=s)`` (SB3's ``VecEnv.seed`` passes ``run_seed + env_index`` at
    the first reset) restarts the stream from ``(s, env_index, epoch)``, so a run is
    reproducible from its seed. The episode's world seed is reported as
    ``info["episode_seed"]``. ``action_masks`` is forwarded for sb3-contrib.

    Args:
        env: The frontier-selection env.
        run_seed: The run's seed.
        env_index: Index of the env in the vector.
        epoch: See ``TrainingSeeds``.
    """

    def __init__(
        self, env: gym.Env[Any, Any], run_seed: int, env_index: int, epoch: int = 0
    ) -> None:
        super().__init__(env)
        self._env_index = env_index
        self._epoch = epoch
        self._seeds = TrainingSeeds(run_seed, env_index, epoch)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        """Reset the wrapped env with the next training seed."""
        if seed is not None:
            self._seeds = TrainingSeeds(seed, self._env_index, self._epoch)
        world_seed = self._seeds.next()
        obs, info = self.env.reset(seed=world_seed, options=options)
        return obs, {**info, "episode_seed": world_seed}

    def action_masks(self) -> Any:
        """The wrapped env's ``action_masks()``."""
        return self.env.get_wrapper_attr("action_masks")()
