"""How forests are drawn: the world profiles ``paper``, ``default`` and ``arena``.

Profiles (see ``shared/reference_spec.md`` section 1):

* ``paper``: the reference set-up. 20x20 m, radius 0.25 m, 20/40/80 poles, centres uniform in
  [-10, 10]^2 rounded to 0.01 m, overlaps allowed; start uniform in the arena (it may sit right
  at the edge), rounded to 0.01 m, rejection-sampled until >= 1.0 m from every pole centre;
  yaw uniform in [0, 2pi) rounded to 0.01 rad (stored wrapped to [-pi, pi)).
* ``default``: our corrected set-up. As ``paper`` but pole centres >= 0.6 m apart and kept one
  radius inside the edge (the whole pole footprint is in the arena), and the start in free
  space: >= 0.75 m from every centre (0.5 m from the surface) and >= 0.5 m inside the edge.
  Positions are not rounded.
* ``arena``: the paper's 5x5 m real-flight arena with 5-6 poles: low 5, medium 5 or 6 (drawn
  from the generator), high 6. Poles >= 1.0 m apart so a 0.25 m safety radius leaves a gap,
  start rules as ``default``.

``WorldProfile.scaled(side_m)`` builds a bigger (or smaller) arena with the same pole density
per square metre, e.g. a 40x40 m ``default`` forest with 80/160/320 poles.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from flightstack.core.profiles import DENSITIES, check_density, check_profile
from sim_hil.world_model import require

CountRange = tuple[int, int]


@dataclass(frozen=True, slots=True)
class WorldProfile:
    """How to draw a forest. Build with ``for_profile(name)``; tweak with ``dataclasses.replace``.

    Attributes:
        name: Profile name (``paper``, ``default`` or ``arena``); recorded in generated worlds.
        arena_side_m: Side of the square arena centred on (0, 0), m.
        pole_radius_m: Radius of every pole, m.
        pole_counts: Inclusive (min, max) pole counts for the densities low, medium, high. When
            min < max the count is drawn uniformly from the generator.
        min_pole_spacing_m: Minimum centre-to-centre distance between poles, m (0 = overlaps
            allowed).
        pole_edge_margin_m: Pole centres lie at least this far inside the arena edge, m.
        start_clearance_m: The start lies at least this far from every pole centre, m.
        start_edge_margin_m: The start lies at least this far inside the arena edge, m.
        start_height_m: Height of the start pose above the ground, m.
        pole_z_min_m: Bottom of every pole, m (world z).
        pole_z_max_m: Top of every pole, m (world z).
        round_decimals: Positions (m) and yaw (rad) are rounded to this many decimals, as the
            reference does (2, i.e. 0.01 m); None for no rounding.
        max_attempts: Candidate cap per pole and for the start; beyond it generation raises
            ``ConfigError`` (the constraints are infeasible or nearly so).
    """

    name: str
    arena_side_m: float
    pole_radius_m: float
    pole_counts: tuple[CountRange, CountRange, CountRange]
    min_pole_spacing_m: float = 0.0
    pole_edge_margin_m: float = 0.0
    start_clearance_m: float = 1.0
    start_edge_margin_m: float = 0.0
    start_height_m: float = 1.0
    pole_z_min_m: float = -2.5
    pole_z_max_m: float = 2.5
    round_decimals: int | None = None
    max_attempts: int = 20_000

    def __post_init__(self) -> None:
        """Validate every field; raise ``ConfigError`` naming the bad one."""
        check_profile(self.name)
        require(self.arena_side_m > 0.0, "arena_side_m", self.arena_side_m, "must be > 0")
        require(self.pole_radius_m > 0.0, "pole_radius_m", self.pole_radius_m, "must be > 0")
        counts_ok = len(self.pole_counts) == len(DENSITIES) and all(
            len(c) == 2 and 0 <= c[0] <= c[1] for c in self.pole_counts
        )
        require(counts_ok, "pole_counts", self.pole_counts, "needs 3 (min, max), 0 <= min <= max")
        half = self.arena_side_m / 2.0
        for key in ("min_pole_spacing_m", "start_clearance_m"):
            require(getattr(self, key) >= 0.0, key, getattr(self, key), "must be >= 0")
        for key in ("pole_edge_margin_m", "start_edge_margin_m"):
            value = getattr(self, key)
            require(0.0 <= value < half, key, value, "must be in [0, arena_side_m / 2)")
        require(self.pole_z_min_m < self.pole_z_max_m, "pole_z_max_m", self.pole_z_max_m, "")
        require(math.isfinite(self.start_height_m), "start_height_m", self.start_height_m, "")
        ok = self.round_decimals is None or 0 <= self.round_decimals <= 12
        require(ok, "round_decimals", self.round_decimals, "must be None or in [0, 12]")
        require(self.max_attempts >= 1, "max_attempts", self.max_attempts, "must be >= 1")

    @classmethod
    def for_profile(cls, name: str) -> WorldProfile:
        """The world profile called ``name`` (``paper``, ``default`` or ``arena``)."""
        profile = check_profile(name)
        paper = cls("paper", 20.0, 0.25, ((20, 20), (40, 40), (80, 80)), round_decimals=2)
        if profile == "paper":
            return paper
        default = dataclasses.replace(
            paper,
            name="default",
            min_pole_spacing_m=0.6,
            pole_edge_margin_m=0.25,
            start_clearance_m=0.75,
            start_edge_margin_m=0.5,
            round_decimals=None,
        )
        if profile == "default":
            return default
        return dataclasses.replace(
            default,
            name="arena",
            arena_side_m=5.0,
            pole_counts=((5, 5), (5, 6), (6, 6)),
            min_pole_spacing_m=1.0,
        )

    def pole_count_range(self, density: str) -> CountRange:
        """Inclusive (min, max) pole count for ``density`` (low, medium or high)."""
        return self.pole_counts[DENSITIES.index(check_density(density))]

    def scaled(self, side_m: float) -> WorldProfile:
        """The same profile on a ``side_m`` arena, keeping the poles per square metre.

        Args:
            side_m: New arena side, m.

        Returns:
            A profile whose counts are the old ones times ``(side_m / arena_side_m) ** 2``,
            rounded to the nearest integer.
        """
        require(side_m > 0.0, "side_m", side_m, "must be > 0")
        factor = (side_m / self.arena_side_m) ** 2
        lo, mid, hi = ((round(c[0] * factor), round(c[1] * factor)) for c in self.pole_counts)
        return dataclasses.replace(self, arena_side_m=float(side_m), pole_counts=(lo, mid, hi))
