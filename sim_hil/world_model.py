"""The world model: a forest of vertical poles and a start pose, its geometry and its JSON file.

The world is a square arena centred on (0, 0) in the ENU frame, with no walls: beyond the edge
there is simply nothing. Obstacles are vertical cylinders ("poles") of one radius spanning a
height band (the reference's 5 m poles centred at z = 0, so z in [-2.5, 2.5] m). Worlds are
drawn by ``sim_hil.world`` (which re-exports ``World``) and written as JSON here, or as an SDF
world for Gazebo by ``sim_hil.world_sdf``.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import numpy as np
import numpy.typing as npt

from flightstack.core.errors import ConfigError
from flightstack.core.profiles import DENSITIES, PROFILES
from flightstack.core.types import FloatArray, GridSpec, Pose

WORLD_FORMAT: Final[str] = "sim_hil.world"
WORLD_FORMAT_VERSION: Final[int] = 1

_POSE_KEYS: Final[tuple[str, ...]] = ("x", "y", "z", "yaw", "roll", "pitch", "timestamp_s")

# fmt: off
_RECORD_KEYS: Final[tuple[str, ...]] = (
    "format", "version", "profile", "density", "seed", "arena_side_m", "pole_radius_m",
    "pole_z_min_m", "pole_z_max_m", "poles_xy", "start",
)
# fmt: on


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
        require(poles.ndim == 2 and poles.shape[1] == 2, "poles_xy", poles.shape, "not (n, 2)")
        require(bool(np.all(np.isfinite(poles))), "poles_xy", "NaN/inf", "must be finite")
        poles.setflags(write=False)
        object.__setattr__(self, "poles_xy", poles)
        for key in ("arena_side_m", "pole_radius_m"):
            value = getattr(self, key)
            require(math.isfinite(value) and value > 0.0, key, value, "must be finite and > 0")
        require(self.pole_z_min_m < self.pole_z_max_m, "pole_z_max_m", self.pole_z_max_m, "")
        require(self.profile in PROFILES, "profile", self.profile, f"not one of {PROFILES}")
        require(self.density in DENSITIES, "density", self.density, f"not one of {DENSITIES}")
        require(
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
        require(resolution_m > 0.0, "resolution_m", resolution_m, "must be > 0")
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


def require(ok: bool, key: str, value: object, why: str) -> None:
    """Raise ``ConfigError`` naming ``key`` and its bad ``value`` unless ``ok``."""
    if not ok:
        raise ConfigError(f"'{key}': bad value {value!r} ({why})")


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
