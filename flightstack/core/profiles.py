"""Profile names. A profile is data, not a fork of code.

* ``paper``: the reference set-up (numbers in ``shared/reference_spec.md``).
* ``default``: our corrected set-up.
* ``arena``: the 5x5 m real-flight arena.

Each component's config class has a ``for_profile(name)`` constructor; this module only
holds the names and their validation so that a typo fails in one place.
"""

from __future__ import annotations

from typing import Final, Literal

from flightstack.core.errors import ConfigError

ProfileName = Literal["paper", "default", "arena"]
PROFILES: Final[tuple[str, ...]] = ("paper", "default", "arena")
DENSITIES: Final[tuple[str, ...]] = ("low", "medium", "high")


def check_profile(name: str) -> ProfileName:
    """Return ``name`` if it is a known profile, else raise ``ConfigError``."""
    if name not in PROFILES:
        raise ConfigError(f"unknown profile {name!r}; expected one of {', '.join(PROFILES)}")
    return name  # type: ignore[return-value]


def check_density(name: str) -> str:
    """Return ``name`` if it is a known density, else raise ``ConfigError``."""
    if name not in DENSITIES:
        raise ConfigError(f"unknown density {name!r}; expected one of {', '.join(DENSITIES)}")
    return name
