"""Plain value types shared by every package.

Conventions (documented once here, see DESIGN.md):

* World frame: ENU (x east, y north, z up), metres. Yaw in radians, counter-clockwise from
  +x, wrapped to [-pi, pi). Time in seconds.
* Body frame: x forward, y left, z up. Beam angles are measured counter-clockwise from the
  body x axis, in radians.
* Grid cell ``(row, col)`` covers the square ``origin + (col, row) * resolution`` to
  ``origin + (col + 1, row + 1) * resolution``: columns grow with x, rows grow with y.
  ``GridSpec`` is the one place that converts world <-> cell.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from flightstack.core.errors import InvalidInput

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]


def _require_finite(name: str, *values: float) -> None:
    for value in values:
        if not math.isfinite(value):
            raise InvalidInput(f"{name} must be finite, got {value!r}")


@dataclass(frozen=True, slots=True)
class Pose:
    """A vehicle pose in the ENU world frame.

    Attributes:
        x: East position, m.
        y: North position, m.
        z: Height above the ground, m.
        yaw: Heading, rad, counter-clockwise from +x (east).
        roll: Roll angle, rad (body x axis).
        pitch: Pitch angle, rad (body y axis, positive nose-down in ENU/FLU).
        timestamp_s: Time of validity on the source clock, s.
    """

    x: float
    y: float
    z: float = 0.0
    yaw: float = 0.0
    roll: float = 0.0
    pitch: float = 0.0
    timestamp_s: float = 0.0

    def __post_init__(self) -> None:
        """Refuse NaN or infinite components: a bad pose must never reach the map."""
        _require_finite("Pose", self.x, self.y, self.z, self.yaw, self.roll, self.pitch)

    @property
    def xy(self) -> tuple[float, float]:
        """The horizontal position (x, y), m."""
        return (self.x, self.y)

    def distance_xy(self, other: Pose) -> float:
        """Horizontal Euclidean distance to ``other``, m."""
        return math.hypot(self.x - other.x, self.y - other.y)


@dataclass(frozen=True, slots=True)
class Twist:
    """A velocity in the ENU world frame.

    Attributes:
        vx: East velocity, m/s.
        vy: North velocity, m/s.
        vz: Up velocity, m/s.
        yaw_rate: Yaw rate, rad/s, counter-clockwise positive.
        timestamp_s: Time of validity, s.
    """

    vx: float = 0.0
    vy: float = 0.0
    vz: float = 0.0
    yaw_rate: float = 0.0
    timestamp_s: float = 0.0

    def __post_init__(self) -> None:
        """Refuse non-finite components."""
        _require_finite("Twist", self.vx, self.vy, self.vz, self.yaw_rate)


@dataclass(frozen=True, eq=False)
class RangeScan:
    """One sweep of range readings taken at a single instant, in the body frame.

    A beam that saw nothing within ``max_range_m`` is marked explicitly by ``hit[i] = False``;
    its ``ranges_m[i]`` then holds ``max_range_m`` (the distance known to be free), never a
    magic number. Readings below ``min_range_m`` are invalid and carry ``valid[i] = False``.

    Attributes:
        angles_rad: Beam directions, shape (n,), rad, counter-clockwise from body +x.
        ranges_m: Measured distances, shape (n,), m, in [0, max_range_m].
        hit: Shape (n,), True where the beam returned from an obstacle within range.
        max_range_m: The largest distance the sensor (or the mapper's clip) trusts, m.
        min_range_m: Readings below this are invalid, m.
        timestamp_s: Time the scan was taken, s.
        valid: Shape (n,), False for dropped or too-short readings (not used for mapping).
    """

    angles_rad: FloatArray
    ranges_m: FloatArray
    hit: BoolArray
    max_range_m: float
    min_range_m: float = 0.0
    timestamp_s: float = 0.0
    valid: BoolArray = field(default_factory=lambda: np.ones(0, dtype=bool))

    def __post_init__(self) -> None:
        """Check shapes and values; build ``valid`` when it was not given."""
        n = self.angles_rad.shape[0]
        if self.angles_rad.ndim != 1 or self.ranges_m.shape != (n,) or self.hit.shape != (n,):
            raise InvalidInput(
                f"RangeScan arrays disagree: angles {self.angles_rad.shape}, "
                f"ranges {self.ranges_m.shape}, hit {self.hit.shape}"
            )
        _require_finite("RangeScan.max_range_m", self.max_range_m)
        if not 0.0 <= self.min_range_m < self.max_range_m:
            raise InvalidInput(
                f"RangeScan needs 0 <= min_range_m < max_range_m, got "
                f"{self.min_range_m} and {self.max_range_m}"
            )
        if not np.all(np.isfinite(self.angles_rad)):
            raise InvalidInput("RangeScan.angles_rad contains NaN or inf")
        if self.valid.shape != (n,):
            object.__setattr__(self, "valid", np.ones(n, dtype=bool))
        if np.any(np.isnan(self.ranges_m)) or np.any(self.ranges_m < 0.0):
            raise InvalidInput("RangeScan.ranges_m contains NaN or negative values")
        if np.any(self.ranges_m > self.max_range_m + 1e-9):
            raise InvalidInput("RangeScan.ranges_m exceeds max_range_m; use from_readings()")

    @property
    def size(self) -> int:
        """Number of beams."""
        return int(self.angles_rad.shape[0])

    @classmethod
    def from_readings(
        cls,
        angles_rad: npt.ArrayLike,
        readings_m: npt.ArrayLike,
        max_range_m: float,
        min_range_m: float = 0.0,
        timestamp_s: float = 0.0,
    ) -> RangeScan:
        """Build a scan from raw readings, where ``inf`` or anything >= max range means no hit.

        NaN readings (a dropped beam) become invalid beams instead of raising, because a real
        sensor does drop beams; an invalid beam is ignored by the mapper.

        Args:
            angles_rad: Beam directions in the body frame, rad.
            readings_m: Raw distances, m; ``inf`` (or >= ``max_range_m``) for no return.
            max_range_m: Range clip, m.
            min_range_m: Readings below this are invalid, m.
            timestamp_s: Time of the scan, s.

        Returns:
            A validated ``RangeScan``.
        """
        angles = np.asarray(angles_rad, dtype=np.float64).reshape(-1)
        raw = np.asarray(readings_m, dtype=np.float64).reshape(-1)
        if raw.shape != angles.shape:
            raise InvalidInput(f"{raw.shape[0]} readings for {angles.shape[0]} beam angles")
        valid = ~np.isnan(raw) & (raw >= min_range_m)
        hit = valid & (raw < max_range_m)
        ranges = np.where(hit, raw, max_range_m)
        ranges = np.where(valid, ranges, 0.0)
        return cls(angles, ranges, hit, max_range_m, min_range_m, timestamp_s, valid)


class SetpointKind(enum.Enum):
    """How the vehicle should interpret a ``Setpoint``."""

    POSITION = "position"
    VELOCITY = "velocity"


@dataclass(frozen=True, slots=True)
class Setpoint:
    """A command for the vehicle's own controller, ENU world frame.

    For ``POSITION`` the vehicle tracks (x, y, z, yaw), with (vx, vy, vz) as feed-forward.
    For ``VELOCITY`` it tracks (vx, vy, yaw_rate) and holds height ``z``.

    Attributes:
        x: East position, m.
        y: North position, m.
        z: Height, m.
        yaw: Heading, rad.
        vx: East velocity, m/s.
        vy: North velocity, m/s.
        vz: Up velocity, m/s.
        yaw_rate: Yaw rate, rad/s.
        kind: Position or velocity control.
        timestamp_s: Time the setpoint was produced, s.
    """

    x: float
    y: float
    z: float
    yaw: float = 0.0
    vx: float = 0.0
    vy: float = 0.0
    vz: float = 0.0
    yaw_rate: float = 0.0
    kind: SetpointKind = SetpointKind.POSITION
    timestamp_s: float = 0.0

    def __post_init__(self) -> None:
        """Refuse non-finite components: a NaN setpoint must never reach a vehicle."""
        _require_finite(
            "Setpoint", self.x, self.y, self.z, self.yaw, self.vx, self.vy, self.vz, self.yaw_rate
        )


@dataclass(frozen=True, slots=True)
class Frontier:
    """A frontier chunk: a run of free cells bordering unknown space, and its goal.

    Attributes:
        goal_cell: (row, col) of the goal, a free (and, when required, reachable) cell.
        goal_xy: World position of the goal cell's centre, m.
        centroid_xy: Mean world position of the chunk's cells, m.
        size_cells: Number of frontier cells in the chunk.
        cluster_id: Index of the 8-connected cluster the chunk was cut from.
    """

    goal_cell: tuple[int, int]
    goal_xy: tuple[float, float]
    centroid_xy: tuple[float, float]
    size_cells: int
    cluster_id: int = 0


@dataclass(frozen=True, slots=True)
class GridSpec:
    """Geometry of a 2D grid: where it is, how fine, how big.

    Attributes:
        origin_x: World x of the lower-left corner of cell (0, 0), m.
        origin_y: World y of the lower-left corner of cell (0, 0), m.
        resolution_m: Cell side, m.
        rows: Number of rows (along y).
        cols: Number of columns (along x).
    """

    origin_x: float
    origin_y: float
    resolution_m: float
    rows: int
    cols: int

    def __post_init__(self) -> None:
        """Validate the geometry."""
        _require_finite("GridSpec", self.origin_x, self.origin_y, self.resolution_m)
        if self.resolution_m <= 0.0:
            raise InvalidInput(f"GridSpec.resolution_m must be > 0, got {self.resolution_m}")
        if self.rows <= 0 or self.cols <= 0:
            raise InvalidInput(f"GridSpec shape must be positive, got {self.rows}x{self.cols}")

    @classmethod
    def centered(
        cls, side_m: float, resolution_m: float, center_xy: tuple[float, float] = (0.0, 0.0)
    ) -> GridSpec:
        """A square grid of side ``side_m`` centred on ``center_xy``.

        Args:
            side_m: Side of the square, m.
            resolution_m: Cell side, m.
            center_xy: World centre of the grid, m.

        Returns:
            The ``GridSpec``; the cell count is ``round(side_m / resolution_m)``.
        """
        n = round(side_m / resolution_m)
        half = n * resolution_m / 2.0
        return cls(center_xy[0] - half, center_xy[1] - half, resolution_m, n, n)

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, cols)."""
        return (self.rows, self.cols)

    @property
    def width_m(self) -> float:
        """Extent along x, m."""
        return self.cols * self.resolution_m

    @property
    def height_m(self) -> float:
        """Extent along y, m."""
        return self.rows * self.resolution_m

    def world_to_cell(self, x: npt.ArrayLike, y: npt.ArrayLike) -> tuple[IntArray, IntArray]:
        """Convert world positions to (row, col) indices by flooring; may be out of bounds.

        Args:
            x: World x, m (scalar or array).
            y: World y, m (scalar or array).

        Returns:
            (rows, cols) as int64 arrays of the broadcast shape.
        """
        col = np.floor((np.asarray(x, dtype=np.float64) - self.origin_x) / self.resolution_m)
        row = np.floor((np.asarray(y, dtype=np.float64) - self.origin_y) / self.resolution_m)
        return row.astype(np.int64), col.astype(np.int64)

    def cell_of(self, x: float, y: float) -> tuple[int, int]:
        """The (row, col) of one world point; may be out of bounds."""
        row, col = self.world_to_cell(x, y)
        return int(row), int(col)

    def cell_to_world(
        self, row: npt.ArrayLike, col: npt.ArrayLike
    ) -> tuple[FloatArray, FloatArray]:
        """World (x, y) of cell centres, m.

        Args:
            row: Row indices (scalar or array).
            col: Column indices (scalar or array).

        Returns:
            (x, y) as float64 arrays.
        """
        x = self.origin_x + (np.asarray(col, dtype=np.float64) + 0.5) * self.resolution_m
        y = self.origin_y + (np.asarray(row, dtype=np.float64) + 0.5) * self.resolution_m
        return x, y

    def center_of(self, row: int, col: int) -> tuple[float, float]:
        """World (x, y) of one cell centre, m."""
        x, y = self.cell_to_world(row, col)
        return float(x), float(y)

    def contains_cell(self, row: npt.ArrayLike, col: npt.ArrayLike) -> BoolArray:
        """True where (row, col) lies inside the grid."""
        r = np.asarray(row)
        c = np.asarray(col)
        return np.asarray((r >= 0) & (r < self.rows) & (c >= 0) & (c < self.cols))

    def contains_xy(self, x: float, y: float) -> bool:
        """True when the world point lies inside the grid."""
        row, col = self.cell_of(x, y)
        return bool(self.contains_cell(row, col))
