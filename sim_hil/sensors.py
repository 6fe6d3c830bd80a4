"""Simulated range sensors: the planar 360° lidar and the Crazyflie Multi-ranger / flow decks.

Every beam is an exact ray-circle intersection against the world's poles (vertical cylinders),
vectorised over beams x poles with numpy. There are no walls: beyond the arena edge a beam sees
nothing. A horizontal beam at height z sees a pole only if z lies within the pole's height band.
Sensors are modelled level (roll and pitch are ignored for the horizontal beams), mounted at the
vehicle's (x, y).

Lidar (``shared/reference_spec.md`` 2.1): the reference's Gazebo ``planar_lidar`` has 720 beams
``linspace(-pi, pi, 720)`` (the first and last beam point the same way), range 0.04-30 m with
Gaussian noise sigma 0.01 m, clipped by the mapper to 3.0 m, 0.5 m below the drone. ``default``
spreads 720 beams over [-pi, pi) without the duplicate; ``arena`` reaches
``ARENA_RANGE_M`` (1.07 m), the mapping range that stands for the real configuration's 1.0 m
clip.

Multi-ranger (``shared/protocol_notes.md`` section 1, firmware ``range.c``): five VL53L1x
time-of-flight sensors (front, back, left, right, up) logged as ``range.<dir>`` uint16 in mm at
10 Hz, up to 4 m. Noise is Gaussian with sigma = 0.005 m + 1 % of the range (a VL53L1x-like
model; ``paper`` uses the reference simulation's flat 0.01 m). A reading at or beyond 4 m is out
of range: ``None`` in metres, ``OUT_OF_RANGE_MM`` (32767, what the VL53L1x deck driver logged for
a measurement without a valid target) in deck millimetres; cflib's ``Multiranger`` maps any value
>= 8000 to ``None``. The firmware stores ``(uint16)(range_m * 1000)``; we quantise to the nearest
mm first, as the sensor itself reports integer mm. The up sensor sees nothing outdoors unless a
``ceiling_m`` is configured. ``zrange`` models the flow deck's downward ranger over flat ground.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final

import numpy as np
import numpy.typing as npt

from flightstack.core.errors import ConfigError
from flightstack.core.profiles import ARENA_RANGE_M, check_profile
from flightstack.core.types import FloatArray, Pose, RangeScan
from sim_hil.world import World

OUT_OF_RANGE_MM: Final[int] = 32767
CFLIB_NOTHING_MM: Final[int] = 8000
UINT16_MAX: Final[int] = 65535
# Body-frame beam directions of the 4 horizontal Multi-ranger sensors, CCW from body +x.
MULTIRANGER_SCAN_ANGLES_RAD: Final[tuple[float, ...]] = (
    0.0,
    math.pi / 2.0,
    math.pi,
    -math.pi / 2.0,
)
# Order of the horizontal beams inside ``MultiRanger.read``: front, back, left, right.
_READ_ANGLES_RAD: Final[tuple[float, ...]] = (0.0, math.pi, math.pi / 2.0, -math.pi / 2.0)


def cast_rays(
    poles_xy: npt.ArrayLike,
    radius_m: float,
    origin_xy: tuple[float, float],
    angles_world_rad: npt.ArrayLike,
    max_range_m: float,
) -> FloatArray:
    """Distance along each ray to the first pole surface (exact ray-circle intersection).

    Args:
        poles_xy: Pole centres, shape (m, 2), world frame, m.
        radius_m: Pole radius, m.
        origin_xy: Ray origin (x, y), world frame, m.
        angles_world_rad: Ray directions, shape (n,), rad, CCW from world +x.
        max_range_m: Hits farther than this are ignored, m.

    Returns:
        Shape (n,) float64 distances, m; ``inf`` where no pole is hit within ``max_range_m``;
        0 for every ray when the origin lies inside a pole.
    """
    angles = np.asarray(angles_world_rad, dtype=np.float64).reshape(-1)
    return cast_directions(
        poles_xy, radius_m, origin_xy, np.cos(angles), np.sin(angles), max_range_m
    )


def cast_directions(
    poles_xy: npt.ArrayLike,
    radius_m: float,
    origin_xy: tuple[float, float],
    dir_x: FloatArray,
    dir_y: FloatArray,
    max_range_m: float,
) -> FloatArray:
    """``cast_rays`` with the ray directions given as unit vectors (dir_x, dir_y), shape (n,)."""
    poles = np.asarray(poles_xy, dtype=np.float64).reshape(-1, 2)
    rel_x = poles[:, 0] - origin_xy[0]
    rel_y = poles[:, 1] - origin_xy[1]
    centre_dist_sq = rel_x * rel_x + rel_y * rel_y
    r_sq = radius_m * radius_m
    out = np.full(dir_x.shape[0], np.inf)
    if np.any(centre_dist_sq < r_sq):
        out[:] = 0.0
        return out
    # A pole whose centre is farther than max range + radius cannot be hit within range.
    near = centre_dist_sq <= (max_range_m + radius_m) ** 2
    if not np.any(near):
        return out
    # Poles along axis 0: numpy reduces fast over the leading axis of a (k, n) array.
    px, py = rel_x[near][:, None], rel_y[near][:, None]
    along = px * dir_x + py * dir_y  # (k, n) distance to the point of closest approach
    across = py * dir_x - px * dir_y  # signed miss distance (2D cross product)
    disc = r_sq - across * across
    hits = (disc >= 0.0) & (along > 0.0)
    # With the origin outside every pole, along > sqrt(disc) whenever the ray hits.
    dist = np.where(hits, along - np.sqrt(np.maximum(disc, 0.0)), np.inf).min(axis=0)
    return np.asarray(np.where(dist <= max_range_m, dist, np.inf), dtype=np.float64)


def _rotated_dirs(
    cos_b: FloatArray, sin_b: FloatArray, yaw_rad: float
) -> tuple[FloatArray, FloatArray]:
    """Rotate body-frame unit vectors by ``yaw_rad`` into the world frame."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return cos_b * c - sin_b * s, sin_b * c + cos_b * s


@dataclass(frozen=True, slots=True)
class LidarConfig:
    """A planar 360° lidar.

    Attributes:
        num_beams: Number of beams per scan.
        angle_min_rad: First beam direction, body frame, rad.
        angle_max_rad: Last beam direction (``endpoint``) or the exclusive end of the fan, rad.
        endpoint: True to include ``angle_max_rad`` (the reference's ``linspace(-pi, pi, 720)``,
            which duplicates one direction); False for an even fan over [min, max).
        max_range_m: Range clip, m; beams that see nothing within it are no-hit beams.
        min_range_m: Shortest reported range, m (hits are clipped up to it).
        noise_sigma_m: Standard deviation of the Gaussian range noise on hits, m.
        mount_z_offset_m: Height of the sensor above the vehicle origin, m (negative = below).
        rate_hz: Scan rate, Hz (used by the emulator).
    """

    num_beams: int = 720
    angle_min_rad: float = -math.pi
    angle_max_rad: float = math.pi
    endpoint: bool = False
    max_range_m: float = 3.0
    min_range_m: float = 0.04
    noise_sigma_m: float = 0.01
    mount_z_offset_m: float = 0.0
    rate_hz: float = 30.0

    def __post_init__(self) -> None:
        """Validate the fields; raise ``ConfigError`` naming the bad one."""
        if self.num_beams < 1:
            raise ConfigError(f"num_beams must be >= 1, got {self.num_beams}")
        if not self.angle_min_rad < self.angle_max_rad:
            raise ConfigError("angle_max_rad must exceed angle_min_rad")
        if not 0.0 <= self.min_range_m < self.max_range_m or not math.isfinite(self.max_range_m):
            raise ConfigError(
                f"max_range_m/min_range_m: need 0 <= min < max < inf, got "
                f"{self.min_range_m}, {self.max_range_m}"
            )
        if not self.noise_sigma_m >= 0.0:
            raise ConfigError(f"noise_sigma_m must be >= 0, got {self.noise_sigma_m}")
        if not math.isfinite(self.mount_z_offset_m):
            raise ConfigError("mount_z_offset_m must be finite")
        if not self.rate_hz > 0.0:
            raise ConfigError(f"rate_hz must be > 0, got {self.rate_hz}")

    @classmethod
    def for_profile(cls, name: str) -> LidarConfig:
        """``paper``: the reference lidar; ``default``: no duplicate beam; ``arena``: 1.07 m."""
        profile = check_profile(name)
        if profile == "paper":
            return cls(endpoint=True, mount_z_offset_m=-0.5)
        if profile == "arena":
            return cls(max_range_m=ARENA_RANGE_M)
        return cls()

    def angles_rad(self) -> FloatArray:
        """Body-frame beam directions, shape (num_beams,), rad, CCW from body +x."""
        return np.linspace(
            self.angle_min_rad, self.angle_max_rad, self.num_beams, endpoint=self.endpoint
        )


class Lidar:
    """A planar lidar scanning a ``World`` (precomputes its beam directions)."""

    def __init__(self, config: LidarConfig) -> None:
        self.config = config
        self._angles = config.angles_rad()
        self._cos = np.cos(self._angles)
        self._sin = np.sin(self._angles)

    def scan(
        self, world: World, pose: Pose, rng: np.random.Generator, timestamp_s: float = 0.0
    ) -> RangeScan:
        """One scan from ``pose``.

        Args:
            world: The forest.
            pose: Vehicle pose, ENU world frame; the sensor sits at (x, y, z + mount offset).
            rng: Source of the range noise (one normal draw per beam, hit or not).
            timestamp_s: Time stamp given to the scan, s.

        Returns:
            A ``RangeScan`` in the body frame: hits carry noisy ranges clipped to
            [min_range_m, max_range_m); beams without a hit have ``hit`` False and range
            ``max_range_m``.
        """
        cfg = self.config
        poles = world.poles_at_height(pose.z + cfg.mount_z_offset_m)
        dir_x, dir_y = _rotated_dirs(self._cos, self._sin, pose.yaw)
        true_m = cast_directions(
            poles, world.pole_radius_m, (pose.x, pose.y), dir_x, dir_y, cfg.max_range_m
        )
        noise = rng.normal(0.0, cfg.noise_sigma_m, size=true_m.shape[0])
        hit = true_m < cfg.max_range_m
        below_max = math.nextafter(cfg.max_range_m, 0.0)
        noisy = np.clip(true_m + noise, cfg.min_range_m, below_max)
        ranges = np.where(hit, noisy, cfg.max_range_m)
        return RangeScan(
            angles_rad=self._angles.copy(),
            ranges_m=ranges,
            hit=hit,
            max_range_m=cfg.max_range_m,
            min_range_m=cfg.min_range_m,
            timestamp_s=timestamp_s,
            valid=np.ones(true_m.shape[0], dtype=bool),
        )


@dataclass(frozen=True, slots=True)
class MultiRangerConfig:
    """The Crazyflie Multi-ranger deck (also the noise model of the flow deck's ``zrange``).

    Attributes:
        max_range_m: Readings at or beyond this are out of range, m.
        min_range_m: Readings below this are invalid in ``scan``, m (the reference driver's).
        noise_sigma_m: Constant part of the Gaussian noise sigma, m.
        noise_range_fraction: Part of the sigma proportional to the true range (0.01 = 1 %).
        resolution_m: Quantisation step of a reading, m (the deck reports integer mm).
        rate_hz: Log rate of the deck, Hz (used by the emulator).
        ceiling_m: Height of a ceiling above the ground for the up sensor, m; None outdoors.
        mount_z_offset_m: Height of the deck above the vehicle origin, m.
    """

    max_range_m: float = 4.0
    min_range_m: float = 0.002
    noise_sigma_m: float = 0.005
    noise_range_fraction: float = 0.01
    resolution_m: float = 0.001
    rate_hz: float = 10.0
    ceiling_m: float | None = None
    mount_z_offset_m: float = 0.0

    def __post_init__(self) -> None:
        """Validate the fields; raise ``ConfigError`` naming the bad one."""
        if not 0.0 <= self.min_range_m < self.max_range_m or not math.isfinite(self.max_range_m):
            raise ConfigError(
                f"max_range_m/min_range_m: need 0 <= min < max < inf, got "
                f"{self.min_range_m}, {self.max_range_m}"
            )
        if self.max_range_m * 1000.0 >= CFLIB_NOTHING_MM:
            raise ConfigError(f"max_range_m must be below {CFLIB_NOTHING_MM / 1000} m (cflib)")
        if not (self.noise_sigma_m >= 0.0 and self.noise_range_fraction >= 0.0):
            raise ConfigError("noise_sigma_m and noise_range_fraction must be >= 0")
        if not 0.0 < self.resolution_m <= 0.1:
            raise ConfigError(f"resolution_m must be in (0, 0.1], got {self.resolution_m}")
        if not self.rate_hz > 0.0:
            raise ConfigError(f"rate_hz must be > 0, got {self.rate_hz}")
        if self.ceiling_m is not None and not math.isfinite(self.ceiling_m):
            raise ConfigError(f"ceiling_m must be finite or None, got {self.ceiling_m}")
        if not math.isfinite(self.mount_z_offset_m):
            raise ConfigError("mount_z_offset_m must be finite")

    @classmethod
    def for_profile(cls, name: str) -> MultiRangerConfig:
        """``paper``: the reference simulation's flat 0.01 m noise; others: VL53L1x-like."""
        if check_profile(name) == "paper":
            return cls(noise_sigma_m=0.01, noise_range_fraction=0.0)
        return cls()


@dataclass(frozen=True, slots=True)
class MultiRangerReading:
    """One Multi-ranger sample in metres (quantised to the deck's mm); None = out of range.

    Attributes:
        front_m: Along body +x, m.
        back_m: Along body -x, m.
        left_m: Along body +y, m.
        right_m: Along body -y, m.
        up_m: Along body +z, m.
    """

    front_m: float | None
    back_m: float | None
    left_m: float | None
    right_m: float | None
    up_m: float | None

    def to_deck_mm(self, out_of_range_mm: int = OUT_OF_RANGE_MM) -> dict[str, int]:
        """The firmware's ``range`` log variables: uint16 mm, ``out_of_range_mm`` for None.

        Args:
            out_of_range_mm: Value logged for an out-of-range sensor; must be >= 8000 so that
                cflib's ``Multiranger`` reads it as None.

        Returns:
            ``{"range.front": mm, "range.back": mm, "range.up": mm, "range.left": mm,
            "range.right": mm}`` (the firmware's log order).
        """
        if not CFLIB_NOTHING_MM <= out_of_range_mm <= UINT16_MAX:
            raise ConfigError(f"out_of_range_mm must be in [8000, 65535], got {out_of_range_mm}")
        values = {
            "front": self.front_m,
            "back": self.back_m,
            "up": self.up_m,
            "left": self.left_m,
            "right": self.right_m,
        }
        return {f"range.{k}": range_to_deck_mm(v, out_of_range_mm) for k, v in values.items()}


def range_to_deck_mm(range_m: float | None, out_of_range_mm: int = OUT_OF_RANGE_MM) -> int:
    """A range in metres as the deck logs it: uint16 mm, ``out_of_range_mm`` for None."""
    if range_m is None or not math.isfinite(range_m):
        return out_of_range_mm
    return min(max(round(range_m * 1000.0), 0), CFLIB_NOTHING_MM - 1)


class MultiRanger:
    """The Multi-ranger deck reading a ``World``: four horizontal beams and one up."""

    def __init__(self, config: MultiRangerConfig) -> None:
        self.config = config
        angles = np.asarray(_READ_ANGLES_RAD, dtype=np.float64)
        self._cos = np.cos(angles)
        self._sin = np.sin(angles)

    def read(self, world: World, pose: Pose, rng: np.random.Generator) -> MultiRangerReading:
        """One sample of the five sensors from ``pose`` (five normal draws from ``rng``).

        Args:
            world: The forest.
            pose: Vehicle pose, ENU world frame; beams are level, in the body frame.
            rng: Source of the range noise.

        Returns:
            The reading; a sensor whose noisy range is >= ``max_range_m`` reads None.
        """
        cfg = self.config
        z_m = pose.z + cfg.mount_z_offset_m
        dir_x, dir_y = _rotated_dirs(self._cos, self._sin, pose.yaw)
        true_m = cast_directions(
            world.poles_at_height(z_m),
            world.pole_radius_m,
            (pose.x, pose.y),
            dir_x,
            dir_y,
            cfg.max_range_m,
        )
        up_true = math.inf if cfg.ceiling_m is None or cfg.ceiling_m <= z_m else cfg.ceiling_m - z_m
        values = _measure(np.append(true_m, up_true), cfg, rng)
        front, back, left, right, up = values
        return MultiRangerReading(front, back, left, right, up)

    def scan(
        self, world: World, pose: Pose, rng: np.random.Generator, timestamp_s: float = 0.0
    ) -> RangeScan:
        """The four horizontal beams as a body-frame ``RangeScan`` (front, left, back, right).

        Beams that read None are no-hit beams at ``max_range_m`` (4 m; the mapper clips
        further). Consumes the same random draws as ``read``.
        """
        r = self.read(world, pose, rng)
        readings = [
            math.inf if v is None else v for v in (r.front_m, r.left_m, r.back_m, r.right_m)
        ]
        return RangeScan.from_readings(
            MULTIRANGER_SCAN_ANGLES_RAD,
            readings,
            self.config.max_range_m,
            self.config.min_range_m,
            timestamp_s,
        )


def zrange(
    pose: Pose, rng: np.random.Generator, config: MultiRangerConfig | None = None
) -> float | None:
    """The flow deck's downward range over flat ground at z = 0, m; None when out of range.

    Args:
        pose: Vehicle pose; the beam points along body -z, so tilt lengthens it.
        rng: Source of the range noise (one normal draw).
        config: Range, noise and quantisation (the flow deck v2 uses the same VL53L1x);
            defaults to ``MultiRangerConfig()``.

    Returns:
        The quantised range, m, or None beyond ``max_range_m`` or when tilted past 90°.
    """
    cfg = MultiRangerConfig() if config is None else config
    tilt_cos = math.cos(pose.roll) * math.cos(pose.pitch)
    true_m = max(pose.z + cfg.mount_z_offset_m, 0.0) / tilt_cos if tilt_cos > 1e-6 else math.inf
    return _measure(np.array([true_m]), cfg, rng)[0]


def _measure(
    true_m: FloatArray, cfg: MultiRangerConfig, rng: np.random.Generator
) -> list[float | None]:
    """Noisy, quantised readings (None = out of range) from true distances (inf = nothing)."""
    finite = np.isfinite(true_m)
    sigma = cfg.noise_sigma_m + cfg.noise_range_fraction * np.where(finite, true_m, 0.0)
    measured = np.where(finite, true_m + sigma * rng.standard_normal(true_m.shape[0]), np.inf)
    steps = np.round(np.maximum(measured, 0.0) / cfg.resolution_m)
    per_metre = 1.0 / cfg.resolution_m
    # Divide by an integral steps-per-metre when there is one, so 1234 mm reads exactly 1.234.
    quantised = (
        steps / round(per_metre)
        if abs(per_metre - round(per_metre)) < 1e-9
        else (steps * cfg.resolution_m)
    )
    return [float(v) if v < cfg.max_range_m else None for v in quantised]
