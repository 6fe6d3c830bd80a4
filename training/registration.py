"""Registers ``FrontierSelection-v0`` with gymnasium (imported by ``training/__init__``).

``gymnasium.make("FrontierSelection-v0", profile="paper", density="high")`` then builds a
``training.env.FrontierSelectionEnv``; the entry point is a string, so importing this module
does not import the environment (nor torch).
"""

from __future__ import annotations

from typing import Final

import gymnasium as gym

ENV_ID: Final[str] = "FrontierSelection-v0"
ENTRY_POINT: Final[str] = "training.env:FrontierSelectionEnv"


def register() -> None:
    """Register the environment id once (idempotent)."""
    if ENV_ID not in gym.registry:
        gym.register(id=ENV_ID, entry_point=ENTRY_POINT)


register()
