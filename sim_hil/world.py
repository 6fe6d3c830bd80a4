"""Seeded forest worlds of vertical poles: profiles, generation, geometry queries and JSON files.

The world is a square arena centred on (0, 0) in the ENU frame, with no walls: beyond the edge
there is simply nothing. Obstacles are vertical cylinders ("poles") of one radius spanning a
height band (the reference's 5 m poles centred at z = 0, so z in [-2.5, 2.5] m).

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
import json
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import numpy as np
import numpy.typing as npt

from flightstack.core.errors import ConfigError
from flightstack.core.frames import wrap_angle
from flightstack.core.profiles import DENSITIES, PROFILES, check_density, check_profile
from flightstack.core.types import FloatArray, GridSpec, Pose

WORLD_FORMAT: Final[str] = "sim_hil.world"
WORLD_FORMAT_VERSION: Final[int] = 1
_BATCH: Final[int] = 32
# Densest packing of equal discs in the plane (hexagonal), used for a quick infeasibility check.
_HEX_PACKING_DENSITY: Final[float] = math.pi / (2.0 * math.sqrt(3.0))

_POSE_KEYS: Final[tuple[str, ...]] = ("x", "y", "z", "yaw", "roll", "pitch", "timestamp_s")

# fmt: off
_RECORD_KEYS: Final[tuple[str, ...]] = (
    "format", "version", "profile", "density", "seed", "arena_side_m", "pole_radius_m",
    "pole_z_min_m", "pole_z_max_m", "poles_xy", "start",
)
# fmt: on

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
        _require(self.arena_side_m > 0.0, "arena_side_m", self.arena_side_m, "must be > 0")
        _require(self.pole_radius_m > 0.0, "pole_radius_m", self.pole_radius_m, "must be > 0")
        counts_ok = len(self.pole_counts) == len(DENSITIES) and all(
            len(c) == 2 and 0 <= c[0] <= c[1] for c in self.pole_counts
        )
        _require(counts_ok, "pole_counts", self.pole_counts, "needs 3 (min, max), 0 <= min <= max")
        half = self.arena_side_m / 2.0
        for key in ("min_pole_spacing_m", "start_clearance_m"):
            _require(getattr(self, key) >= 0.0, key, getattr(self, key), "must be >= 0")
        for key in ("pole_edge_margin_m", "start_edge_margin_m"):
            value = getattr(self, key)
            _require(0.0 <= value < half, key, value, "must be in [0, arena_side_m / 2)")
        _require(self.pole_z_min_m < self.pole_z_max_m, "pole_z_max_m", self.pole_z_max_m, "")
        _require(math.isfinite(self.start_height_m), "start_height_m", self.start_height_m, "")
        ok = self.round_decimals is None or 0 <= self.round_decimals <= 12
        _require(ok, "round_decimals", self.round_decimals, "must be None or in [0, 12]")
        _require(self.max_attempts >= 1, "max_attempts", self.max_attempts, "must be >= 1")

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
        _require(side_m > 0.0, "side_m", side_m, "must be > 0")
        factor = (side_m / self.arena_side_m) ** 2
        lo, mid, hi = ((round(c[0] * factor), round(c[1] * factor)) for c in self.pole_counts)
        return dataclasses.replace(self, arena_side_m=float(side_m), pole_counts=(lo, mid, hi))


@dataclass(frozen=True, eq=False)
class World:
    """One forest: the poles, the start pose and where they came from.

    Attributes:
        arena_side_m: Side of the square arena centred on (0, 0), m.
        poles_xy: Pole centres, shape (n, 2), float64, ENU world frame, m (read-only).
        pole_radius_m: Radius of every pole, m.
        start: Start pose of the drone, ENU world frame.
        profile: Name of the profile that drew it.
        density: ``low``, ``medium`` or ``high``.
        seed: Seed of the generator that drew it, if known.
        pole_z_min_m: Bottom of every pole, m.
        pole_z_max_m: Top of every pole, m.
    """

    arena_side_m: float
    poles_xy: FloatArray
    pole_radius_m: float
    start: Pose
    profile: str
    density: str
    seed: int | None = None
    pole_z_min_m: float = -2.5
    pole_z_max_m: float = 2.5

    def __post_init__(self) -> None:
        """Validate the fields and freeze ``poles_xy`` as a read-only float64 copy."""
        poles = np.array(self.poles_xy, dtype=np.float64, copy=True)
        if poles.size == 0:
            poles = poles.reshape(0, 2)
        _require(poles.ndim == 2 and poles.shape[1] == 2, "poles_xy", poles.shape, "not (n, 2)")
        _require(bool(np.all(np.isfinite(poles))), "poles_xy", "NaN/inf", "must be finite")
        poles.setflags(write=False)
        object.__setattr__(self, "poles_xy", poles)
        for key in ("arena_side_m", "pole_radius_m"):
            value = getattr(self, key)
            _require(math.isfinite(value) and value > 0.0, key, value, "must be finite and > 0")
        _require(self.pole_z_min_m < self.pole_z_max_m, "pole_z_max_m", self.pole_z_max_m, "")
        _require(self.profile in PROFILES, "profile", self.profile, f"not one of {PROFILES}")
        _require(self.density in DENSITIES, "density", self.density, f"not one of {DENSITIES}")
        _require(
            self.seed is None or (isinstance(self.seed, int) and not isinstance(self.seed, bool)),
            "seed",
            self.seed,
            "must be an integer or null",
        )

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, World):
            return NotImplemented
        return _world_record(self) == _world_record(other)

    __hash__ = None  # type: ignore[assignment]

    @property
    def n_poles(self) -> int:
        """Number of poles."""
        return int(self.poles_xy.shape[0])

    @property
    def half_side_m(self) -> float:
        """Half the arena side, m: the arena is [-half, half]^2."""
        return self.arena_side_m / 2.0

    def grid_spec(self, resolution_m: float) -> GridSpec:
        """A grid centred on (0, 0) that covers the whole arena at ``resolution_m`` (m/cell)."""
        _require(resolution_m > 0.0, "resolution_m", resolution_m, "must be > 0")
        n = math.ceil(self.arena_side_m / resolution_m - 1e-9)
        half = n * resolution_m / 2.0
        return GridSpec(-half, -half, resolution_m, n, n)

    def distances_to_nearest_pole(self, points_xy: npt.ArrayLike) -> FloatArray:
        """Distance from each point to the nearest pole surface, m (negative inside a pole).

        Args:
            points_xy: World points, shape (m, 2) or (2,), m.

        Returns:
            Shape (m,) float64; ``inf`` everywhere when the world has no poles.
        """
        pts = np.asarray(points_xy, dtype=np.float64).reshape(-1, 2)
        if self.n_poles == 0:
            return np.full(pts.shape[0], np.inf)
        diff = pts[:, None, :] - self.poles_xy[None, :, :]
        centre = np.sqrt(np.einsum("mnk,mnk->mn", diff, diff)).min(axis=1)
        return np.asarray(centre - self.pole_radius_m, dtype=np.float64)

    def distance_to_nearest_pole(self, x: float, y: float) -> float:
        """Distance from (x, y) to the nearest pole surface, m (negative inside a pole)."""
        return float(self.distances_to_nearest_pole((x, y))[0])

    def is_free(self, x: float, y: float, margin_m: float = 0.0) -> bool:
        """True when (x, y) is at least ``margin_m`` from every pole surface (poles only)."""
        return self.distance_to_nearest_pole(x, y) >= margin_m

    def in_arena(self, x: float, y: float, margin_m: float = 0.0) -> bool:
        """True when (x, y) lies inside the arena, at least ``margin_m`` from its edge."""
        limit = self.half_side_m - margin_m
        return abs(x) <= limit and abs(y) <= limit

    def poles_at_height(self, z_m: float) -> FloatArray:
        """The poles a horizontal beam at height ``z_m`` (world z, m) can hit: all or none."""
        if self.pole_z_min_m <= z_m <= self.pole_z_max_m:
            return self.poles_xy
        return np.empty((0, 2), dtype=np.float64)

    def to_json(self) -> str:
        """Serialise to a JSON string; ``from_json`` gives back an equal world (floats exact)."""
        # One top-level key per line; the pole list stays on one line so files remain short.
        items = (f" {json.dumps(k)}: {json.dumps(v)}" for k, v in _world_record(self).items())
        return "{\n" + ",\n".join(items) + "\n}"

    @classmethod
    def from_json(cls, text: str) -> World:
        """Parse and validate a world written by ``to_json``.

        Raises:
            ConfigError: The text is not JSON, or a key is missing or holds a bad value (the
                message names the key).
        """
        try:
            data = json.loads(text)
        except json.JSONDecodeError as e:
            raise ConfigError(f"world JSON is not valid JSON: {e}") from e
        return _world_from_record(data)

    def save(self, path: str | Path) -> None:
        """Write the world as JSON to ``path``."""
        Path(path).write_text(self.to_json() + "\n", encoding="utf-8")

    @classmethod
    def load(cls, path: str | Path) -> World:
        """Read a world saved by ``save``; raise ``ConfigError`` if unreadable or invalid."""
        try:
            text = Path(path).read_text(encoding="utf-8")
        except OSError as e:
            raise ConfigError(f"cannot read world file {path}: {e}") from e
        return cls.from_json(text)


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


def _require(ok: bool, key: str, value: object, why: str) -> None:
    if not ok:
        raise ConfigError(f"'{key}': bad value {value!r} ({why})")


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


def _world_record(world: World) -> dict[str, Any]:
    record: dict[str, Any] = {"format": WORLD_FORMAT, "version": WORLD_FORMAT_VERSION}
    record.update({k: getattr(world, k) for k in _RECORD_KEYS[2:]})
    record["poles_xy"] = world.poles_xy.tolist()
    record["start"] = {k: getattr(world.start, k) for k in _POSE_KEYS}
    return record


def _check_keys(data: Any, keys: tuple[str, ...], where: str) -> None:
    if not isinstance(data, dict):
        name = where.rstrip(".") or "(document)"
        raise ConfigError(f"world JSON key '{name}': expected an object, got {data!r}")
    for key in keys:
        if key not in data:
            raise ConfigError(f"world JSON: missing key '{where}{key}'")


def _finite(value: Any, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ConfigError(f"world JSON key '{key}': expected a finite number, got {value!r}")
    return float(value)


def _poles(value: Any) -> FloatArray:
    if not isinstance(value, list) or not all(isinstance(p, list) and len(p) == 2 for p in value):
        raise ConfigError("world JSON key 'poles_xy': expected a list of [x, y] pairs")
    flat = [_finite(v, "poles_xy") for p in value for v in p]
    return np.array(flat, dtype=np.float64).reshape(-1, 2)


def _world_from_record(data: Any) -> World:
    _check_keys(data, _RECORD_KEYS, "")
    _check_keys(data["start"], _POSE_KEYS, "start.")
    for key, expected in (("format", WORLD_FORMAT), ("version", WORLD_FORMAT_VERSION)):
        if data[key] != expected:
            raise ConfigError(f"world JSON key '{key}': expected {expected!r}, got {data[key]!r}")
    for key in ("profile", "density"):
        if not isinstance(data[key], str):
            raise ConfigError(f"world JSON key '{key}': expected a string, got {data[key]!r}")
    start = Pose(**{k: _finite(data["start"][k], f"start.{k}") for k in _POSE_KEYS})
    floats = {k: _finite(data[k], k) for k in _RECORD_KEYS[5:9]}
    poles = _poles(data["poles_xy"])
    try:
        return World(
            arena_side_m=floats["arena_side_m"],
            poles_xy=poles,
            pole_radius_m=floats["pole_radius_m"],
            start=start,
            profile=data["profile"],
            density=data["density"],
            seed=data["seed"],
            pole_z_min_m=floats["pole_z_min_m"],
            pole_z_max_m=floats["pole_z_max_m"],
        )
    except ConfigError as e:
        raise ConfigError(f"world JSON key {e}") from e
