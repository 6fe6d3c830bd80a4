"""Configuration of the occupancy mapper: log-odds increments, clamps, thresholds, range clip.

The mapper stores one log-odds value per cell plus whether the cell was ever observed
(see ``grid.py``). A cell that was never observed is UNKNOWN; an observed cell is OCCUPIED
when its log-odds exceed ``occupied_threshold`` and FREE otherwise. Free evidence therefore
can never turn a cell back to UNKNOWN, unlike the reference map server (reference_spec.md
2.5, the ``39 -> ... -> -1`` quirk).

Profiles (``for_profile``):

* ``paper`` reproduces the reference's integer map server (reference_spec.md 2.4-2.7): hit
  +40, free -10, values clamped to [0, 100], occupied above 30 (the ``gridToImg`` threshold),
  a cell above 80 becomes permanent at 100, prior -1, range clipped at 3.0 m, and each scan
  is fused three times because the reference fuses about three scans per stop (2.7), which
  makes every seen obstacle permanent as there.
* ``default`` is a probabilistic log-odds map: p(hit) = 0.7 (+0.85), p(free) = 0.4 (-0.40),
  clamped to [-2.0, 3.5] so that a confirmed obstacle can be cleared by about nine free
  observations but not by one grazing beam; range clipped at 3.0 m.
* ``arena`` is ``default`` with the real Crazyflie's short range (reference_spec.md 2.2 clips at
  1.0 m): cells are freed by their centre up to ``ARENA_RANGE_M`` (1.07 m), so that a map does
  not depend on the exact angles of the 4 Multi-ranger beams (``free_within_range``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from flightstack.core.errors import ConfigError
from flightstack.core.profiles import ARENA_RANGE_M, check_profile


@dataclass(frozen=True, slots=True)
class MapperConfig:
    """How a range scan changes the occupancy grid.

    Attributes:
        log_odds_hit: Added to a cell that ends a beam with a return; > 0.
        log_odds_free: Added to a cell a beam passed through (or ended in without a return); < 0.
        log_odds_min: Lower clamp of the stored value.
        log_odds_max: Upper clamp of the stored value.
        log_odds_prior: Value of a never-observed cell (clamping applies from its first update).
        occupied_threshold: An observed cell is OCCUPIED iff its value is above this, else FREE.
        permanent_above: A cell whose value is above this before an update is set to
            ``log_odds_max`` and stays there (reference map server); ``None`` disables it.
        max_range_m: Range clip, m: a return beyond it counts as "no hit" at this distance;
            ``None`` uses each scan's own ``max_range_m``.
        fusions_per_scan: How many times ``integrate`` fuses each scan (>= 1).
        free_within_range: A beam without a return frees only the cells whose centre lies
            within its length, not every cell it touches: whether a beam clipped at 1.0 m
            touches a cell whose centre is 1.05 m away depends on its exact angle, and such
            cells were most of what two flights' first maps of one world differ in.
    """

    log_odds_hit: float = 0.85
    log_odds_free: float = -0.40
    log_odds_min: float = -2.0
    log_odds_max: float = 3.5
    log_odds_prior: float = 0.0
    occupied_threshold: float = 0.0
    permanent_above: float | None = None
    max_range_m: float | None = 3.0
    fusions_per_scan: int = 1
    free_within_range: bool = False

    def __post_init__(self) -> None:
        """Validate the values; raise ``ConfigError`` on any inconsistency."""
        values = (
            self.log_odds_hit,
            self.log_odds_free,
            self.log_odds_min,
            self.log_odds_max,
            self.log_odds_prior,
            self.occupied_threshold,
        )
        if not all(math.isfinite(v) for v in values):
            raise ConfigError(f"MapperConfig values must be finite: {values}")
        if self.log_odds_hit <= 0.0 or self.log_odds_free >= 0.0:
            raise ConfigError("MapperConfig needs log_odds_hit > 0 and log_odds_free < 0")
        if not self.log_odds_min < self.log_odds_max:
            raise ConfigError("MapperConfig needs log_odds_min < log_odds_max")
        if not self.log_odds_min <= self.occupied_threshold < self.log_odds_max:
            raise ConfigError(
                "MapperConfig needs log_odds_min <= occupied_threshold < log_odds_max"
            )
        if self.permanent_above is not None and not (
            self.occupied_threshold <= self.permanent_above < self.log_odds_max
        ):
            raise ConfigError("MapperConfig.permanent_above must lie in [threshold, log_odds_max)")
        if self.max_range_m is not None and not (
            math.isfinite(self.max_range_m) and self.max_range_m > 0.0
        ):
            raise ConfigError(f"MapperConfig.max_range_m must be > 0, got {self.max_range_m}")
        if self.fusions_per_scan < 1:
            raise ConfigError(
                f"MapperConfig.fusions_per_scan must be >= 1: {self.fusions_per_scan}"
            )

    @classmethod
    def for_profile(cls, name: str) -> MapperConfig:
        """The mapper settings of a profile (``paper``, ``default`` or ``arena``).

        Args:
            name: Profile name.

        Returns:
            The profile's ``MapperConfig``.

        Raises:
            ConfigError: For an unknown profile name.
        """
        profile = check_profile(name)
        if profile == "paper":
            return cls(
                log_odds_hit=40.0,
                log_odds_free=-10.0,
                log_odds_min=0.0,
                log_odds_max=100.0,
                log_odds_prior=-1.0,
                occupied_threshold=30.0,
                permanent_above=80.0,
                max_range_m=3.0,
                fusions_per_scan=3,
            )
        if profile == "arena":
            return cls(max_range_m=ARENA_RANGE_M, free_within_range=True)
        return cls()
