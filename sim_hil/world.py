"""Seeded forest worlds: ``generate_world`` draws one from a profile and a generator.

The world model (``World``: poles, start, geometry queries, JSON) is ``sim_hil.world_model``;
the profiles that say how to draw (``WorldProfile``: ``paper``, ``default``, ``arena``) are
``sim_hil.world_profile``. Both are re-exported here, the import path the rest of the project
uses. Generation is rejection sampling in batches from the one generator it is given, so the
same generator state gives the same world.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Final

import numpy as np
import numpy.typing as npt

from flightstack.core.errors import ConfigError
from flightstack.core.frames import wrap_angle
from flightstack.core.types import FloatArray, Pose
from sim_hil.world_model import WORLD_FORMAT, WORLD_FORMAT_VERSION, World
from sim_hil.world_profile import CountRange, WorldProfile

__all__ = [
    "WORLD_FORMAT",
    "WORLD_FORMAT_VERSION",
    "CountRange",
    "World",
    "WorldProfile",
    "generate_world",
    "world_for_seed",
]

_BATCH: Final[int] = 32
# Densest packing of equal discs in the plane (hexagonal), used for a quick infeasibility check.
_HEX_PACKING_DENSITY: Final[float] = math.pi / (2.0 * math.sqrt(3.0))


def generate_world(
    profile: str | WorldProfile,
    density: str,
    rng: np.random.Generator,
    seed: int | None = None,
) -> World:
    """Draw a forest: same generator state, same world.

    Args:
        profile: A profile name or a ``WorldProfile``.
        density: ``low``, ``medium`` or ``high``.
        rng: The only source of randomness.
        seed: Recorded in the world for provenance; does not affect the draw.

    Returns:
        The world, its start at ``profile.start_height_m`` with a uniform yaw.

    Raises:
        ConfigError: Unknown profile or density, or constraints that cannot be met.
    """
    prof = profile if isinstance(profile, WorldProfile) else WorldProfile.for_profile(profile)
    lo, hi = prof.pole_count_range(density)
    n = int(rng.integers(lo, hi + 1)) if hi > lo else lo
    poles = _draw_poles(prof, n, rng)
    x, y = _draw_start_xy(prof, poles, rng)
    yaw = _draw_yaw(prof, rng)
    return World(
        arena_side_m=prof.arena_side_m,
        poles_xy=poles,
        pole_radius_m=prof.pole_radius_m,
        start=Pose(x, y, prof.start_height_m, yaw),
        profile=prof.name,
        density=density,
        seed=seed,
        pole_z_min_m=prof.pole_z_min_m,
        pole_z_max_m=prof.pole_z_max_m,
    )


def world_for_seed(profile: str | WorldProfile, density: str, seed: int) -> World:
    """The world of an episode seed: ``generate_world`` with ``np.random.default_rng(seed)``."""
    return generate_world(profile, density, np.random.default_rng(seed), seed=seed)


def _round(prof: WorldProfile, values: FloatArray) -> FloatArray:
    if prof.round_decimals is None:
        return values
    return np.asarray(np.round(values, prof.round_decimals), dtype=np.float64)


def _draw_poles(prof: WorldProfile, n: int, rng: np.random.Generator) -> FloatArray:
    limit = prof.arena_side_m / 2.0 - prof.pole_edge_margin_m
    if prof.min_pole_spacing_m <= 0.0:
        return _round(prof, rng.uniform(-limit, limit, size=(n, 2)))
    _check_packing(prof, n, limit)
    spacing_sq = prof.min_pole_spacing_m**2
    poles = np.empty((n, 2), dtype=np.float64)
    for k in range(n):
        poles[k] = _first_valid(prof, rng, limit, _far_from(poles[:k], spacing_sq), f"pole {k}")
    return poles


def _check_packing(prof: WorldProfile, n: int, limit: float) -> None:
    # Discs of radius spacing/2 around the centres must fit in the square grown by that radius.
    half_gap = prof.min_pole_spacing_m / 2.0
    usable = (2.0 * (limit + half_gap)) ** 2 * _HEX_PACKING_DENSITY
    if n * math.pi * half_gap**2 > usable:
        raise ConfigError(
            f"min_pole_spacing_m: {n} poles {prof.min_pole_spacing_m} m apart cannot fit in a "
            f"{prof.arena_side_m} m arena"
        )


def _draw_start_xy(
    prof: WorldProfile, poles: FloatArray, rng: np.random.Generator
) -> tuple[float, float]:
    limit = prof.arena_side_m / 2.0 - prof.start_edge_margin_m
    clearance_sq = prof.start_clearance_m**2
    xy = _first_valid(prof, rng, limit, _far_from(poles, clearance_sq), "start")
    return float(xy[0]), float(xy[1])


def _draw_yaw(prof: WorldProfile, rng: np.random.Generator) -> float:
    if prof.round_decimals is None:
        return wrap_angle(float(rng.uniform(-math.pi, math.pi)))
    # The reference draws U(0, 2pi) and rounds to 0.01 rad; we wrap to [-pi, pi) first so the
    # stored value stays on the 0.01 grid.
    return round(wrap_angle(float(rng.uniform(0.0, 2.0 * math.pi))), prof.round_decimals)


def _far_from(
    points: FloatArray, min_sq_dist: float
) -> Callable[[FloatArray], npt.NDArray[np.bool_]]:
    """A vectorised test: which candidates (b, 2) lie >= sqrt(min_sq_dist) from all points."""

    def accept(candidates: FloatArray) -> npt.NDArray[np.bool_]:
        if points.shape[0] == 0:
            return np.ones(candidates.shape[0], dtype=bool)
        diff = candidates[:, None, :] - points[None, :, :]
        return np.asarray(np.einsum("bkd,bkd->bk", diff, diff).min(axis=1) >= min_sq_dist)

    return accept


def _first_valid(
    prof: WorldProfile,
    rng: np.random.Generator,
    limit: float,
    accept: Callable[[FloatArray], npt.NDArray[np.bool_]],
    what: str,
) -> FloatArray:
    """Rejection sampling in batches: the first candidate in [-limit, limit]^2 that ``accept``s."""
    drawn = 0
    while drawn < prof.max_attempts:
        candidates = _round(prof, rng.uniform(-limit, limit, size=(_BATCH, 2)))
        drawn += _BATCH
        ok = np.flatnonzero(accept(candidates))
        if ok.size:
            return np.asarray(candidates[ok[0]], dtype=np.float64)
    raise ConfigError(
        f"{what}: no valid position after {prof.max_attempts} candidates "
        f"(profile {prof.name!r}, {prof.arena_side_m} m arena); relax min_pole_spacing_m or "
        "start_clearance_m"
    )
