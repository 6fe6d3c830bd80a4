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
ARENA_RANGE_M: Final[float] = 1.07
"""The arena's mapping range, m: a beam frees the cells whose centre lies this close.

The reference clips its ranges at 1.0 m and frees every cell a clipped beam touches
(``shared/reference_spec.md`` 2.2); whether a beam touches a cell whose centre is 1.05 m away
depends on its exact angle, and such cells were most of what two flights' first maps of one
world differed in (``docs/arena.md``, session 16). Freeing by cell centre
(``MapperConfig.free_within_range``) makes the disc a function of the pose alone; at 1.07 m it
holds about as many cells as the touched disc at 1.0 m (330 against 321 known at the first
decision of 120 logged arena flights), so the policy sees maps of the size it was trained on.
The env's lidar and the flight's mapper both use it.
"""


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
