"""Symmetry augmentation of the training observations.

The forest worlds are symmetric in distribution under the square's eight symmetries, and a
symmetry applied to an encoded observation is the observation of the transformed world
(``flightstack.exploration.observation.transform``, exact for square grids) with the same
frontier in every slot. So an action (a slot index) means the same move in every view, and
the env's dynamics and rewards do not change: showing the policy a randomly transformed view
at each step is a valid observation of an equally likely world. Training on such views pushes
the network towards the equivariance that the runtime's view averaging
(``OnnxPolicySelector(views=N)``) assumes.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np

from flightstack.exploration.observation import VIEW_SETS, check_views, transform_arrays


class SymmetryAugmentWrapper(gym.ObservationWrapper[dict[str, Any], int, dict[str, Any]]):
    """Show each observation in a random view drawn from ``VIEW_SETS[views]``.

    Transforms the ``map`` and ``frontiers`` entries; ``mask`` (the action mask) and
    ``action_masks()`` are slot-wise and unchanged. Feature rows that are all zero (padding)
    stay zero.

    Args:
        env: A ``FrontierSelection-v0``-like env with ``map``/``frontiers``/``mask`` entries.
        views: The view set to draw from (2, 4 or 8; 1 would be a no-op and is refused).
        seed: Seed (or seed sequence of non-negative ints) of the wrapper's own generator;
            the env's world seeds are untouched.
    """

    def __init__(
        self, env: gym.Env[dict[str, Any], int], views: int, seed: int | Sequence[int]
    ) -> None:
        super().__init__(env)
        if check_views(views, "augment views") == 1:
            raise ValueError("augment views must be 2, 4 or 8 (1 is no augmentation)")
        self.elements = VIEW_SETS[views]
        self._rng = np.random.default_rng(list(seed) if isinstance(seed, Sequence) else seed)

    def observation(self, observation: dict[str, Any]) -> dict[str, Any]:
        """The observation in a freshly drawn view (a new dict; the input is not changed)."""
        element = self.elements[int(self._rng.integers(len(self.elements)))]
        features = np.asarray(observation["frontiers"], dtype=np.float32)
        valid = np.asarray(features.any(axis=1), dtype=bool)
        map_u8, feats = transform_arrays(observation["map"], features, valid, element)
        return {**observation, "map": map_u8, "frontiers": feats}

    def action_masks(self) -> Any:
        """The wrapped env's action mask (slots are the same in every view)."""
        return self.env.get_wrapper_attr("action_masks")()
