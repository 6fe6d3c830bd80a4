"""The occupancy grid: log-odds per cell, an explicit "observed" state, and a cell-state view.

Storage (all ``(rows, cols)``, indexed ``[row, col]`` as in ``GridSpec``):

* ``log_odds`` float32, the accumulated evidence (clamped, see ``MapperConfig``);
* ``states`` int8, ``CellState`` codes, updated by the same kernel that changes ``log_odds``:
  UNKNOWN (-1) until a beam first touches the cell, then OCCUPIED (1) while
  ``log_odds > occupied_threshold`` and FREE (0) otherwise. The observed set only grows, so
  free evidence never turns a cell back to unknown (reference_spec.md 2.5 has that quirk);
* ``stamp`` int32, per-fusion de-duplication marks (``raycast.py``).

The 2D map ignores roll, pitch and height: beams are taken as horizontal from the pose's
(x, y), at world angle ``pose.yaw + beam angle``.
"""

from __future__ import annotations

import enum
import math

import numpy as np
import numpy.typing as npt

from flightstack.core.errors import InvalidInput
from flightstack.core.types import BoolArray, GridSpec, Pose, RangeScan
from flightstack.mapping.config import MapperConfig
from flightstack.mapping.raycast import beam_end_points, integrate_beams

StatesArray = npt.NDArray[np.int8]
_MAX_MARK = np.iinfo(np.int32).max - 2


class CellState(enum.IntEnum):
    """Three-valued cell state; a "states" array holds these codes as int8."""

    UNKNOWN = -1
    FREE = 0
    OCCUPIED = 1


class OccupancyGrid:
    """A 2D occupancy grid fed with range scans.

    Args:
        spec: Geometry of the grid (any size; 2000x2000 and more work).
        config: Mapper settings; ``MapperConfig()`` (the default profile) when omitted.
    """

    def __init__(self, spec: GridSpec, config: MapperConfig | None = None) -> None:
        self._spec = spec
        self._config = config if config is not None else MapperConfig()
        self._log_odds = np.full(spec.shape, self._config.log_odds_prior, dtype=np.float32)
        self._states = np.full(spec.shape, CellState.UNKNOWN, dtype=np.int8)
        self._stamp = np.zeros(spec.shape, dtype=np.int32)
        self._next_mark = 1
        self._observed = 0
        self._version = 0
        self._snapshot: StatesArray | None = None
        self._snapshot_version = -1
        cfg = self._config
        permanent = math.inf if cfg.permanent_above is None else cfg.permanent_above
        self._increments = (cfg.log_odds_hit, cfg.log_odds_free)
        self._params = np.array(
            [cfg.log_odds_min, cfg.log_odds_max, permanent, cfg.occupied_threshold],
            dtype=np.float64,
        )

    @classmethod
    def from_states(
        cls, spec: GridSpec, states: npt.NDArray[np.integer], config: MapperConfig | None = None
    ) -> OccupancyGrid:
        """A grid holding a logged three-valued map (e.g. a flight log's decision map).

        Observed cells get the clamp on their side of ``occupied_threshold`` (FREE:
        ``log_odds_min``, OCCUPIED: ``log_odds_max``), unknown cells the prior.

        Raises:
            InvalidInput: ``states`` does not match ``spec`` or holds other codes.
        """
        codes = np.asarray(states)
        if codes.shape != spec.shape:
            raise InvalidInput(f"states of shape {codes.shape} for a {spec.shape} grid")
        known = (CellState.UNKNOWN, CellState.FREE, CellState.OCCUPIED)
        if not np.isin(codes, np.array(known, dtype=np.int8)).all():
            raise InvalidInput("states hold codes other than UNKNOWN, FREE and OCCUPIED")
        grid = cls(spec, config)
        cfg = grid._config
        grid._states[...] = codes
        grid._log_odds[codes == CellState.FREE] = cfg.log_odds_min
        grid._log_odds[codes == CellState.OCCUPIED] = cfg.log_odds_max
        grid._observed = int(np.count_nonzero(codes != CellState.UNKNOWN))
        grid._version += 1
        return grid

    @property
    def spec(self) -> GridSpec:
        """Geometry of the grid."""
        return self._spec

    @property
    def config(self) -> MapperConfig:
        """The mapper settings."""
        return self._config

    @property
    def version(self) -> int:
        """Change counter: bumps on every ``integrate`` and ``reset`` (key caches on it)."""
        return self._version

    @property
    def observed_cells(self) -> int:
        """Number of cells that are not unknown."""
        return self._observed

    def integrate(self, scan: RangeScan, pose: Pose) -> int:
        """Fuse one scan taken at ``pose`` (``config.fusions_per_scan`` times).

        Args:
            scan: Range readings in the body frame; invalid beams are ignored.
            pose: Sensor pose in the ENU world frame; only x, y and yaw are used. It may lie
                outside the grid: beams are clipped to the grid box.

        Returns:
            How many cells were unknown before and are observed now.

        Raises:
            InvalidInput: If ``scan`` or ``pose`` have the wrong type.
        """
        if not isinstance(scan, RangeScan) or not isinstance(pose, Pose):
            raise InvalidInput("integrate() needs a RangeScan and a Pose")
        clip = self._config.max_range_m
        limit = scan.max_range_m if clip is None else min(clip, scan.max_range_m)
        spec = self._spec
        eu, ev, is_hit = beam_end_points(
            scan.angles_rad.astype(np.float64, copy=False),
            scan.ranges_m.astype(np.float64, copy=False),
            scan.hit.astype(np.bool_, copy=False),
            scan.valid.astype(np.bool_, copy=False),
            (float(pose.x), float(pose.y), float(pose.yaw)),
            float(limit),
            (spec.origin_x, spec.origin_y, spec.resolution_m),
        )
        su = (pose.x - spec.origin_x) / spec.resolution_m
        sv = (pose.y - spec.origin_y) / spec.resolution_m
        newly = 0
        for _ in range(self._config.fusions_per_scan):
            newly += integrate_beams(
                self._log_odds,
                self._states,
                self._stamp,
                self._take_mark(),
                su,
                sv,
                eu,
                ev,
                is_hit,
                self._increments,
                self._params,
                self._config.free_within_range,
            )
        self._observed += newly
        self._version += 1
        return int(newly)

    def _take_mark(self) -> int:
        """Two fresh stamp values (hit, free) for one fusion; recycles the stamp array."""
        if self._next_mark >= _MAX_MARK:
            self._stamp.fill(0)
            self._next_mark = 1
        mark = self._next_mark
        self._next_mark += 2
        return mark

    def states(self) -> StatesArray:
        """The three-valued view, int8 ``CellState`` codes, shape (rows, cols).

        Returns:
            A read-only snapshot of the current map. It never changes afterwards (later
            scans go to a new snapshot) and is shared between calls at the same ``version``;
            copy it to modify it.
        """
        if self._snapshot is None or self._snapshot_version != self._version:
            snapshot = self._states.copy()
            snapshot.flags.writeable = False
            self._snapshot = snapshot
            self._snapshot_version = self._version
        return self._snapshot

    def log_odds(self) -> npt.NDArray[np.float32]:
        """A read-only copy of the stored values, float32 (rows, cols)."""
        values = self._log_odds.copy()
        values.flags.writeable = False
        return values

    def known_fraction(self) -> float:
        """Fraction of the grid's cells that are not unknown, in [0, 1]."""
        return self._observed / float(self._spec.rows * self._spec.cols)

    def free_mask(self) -> BoolArray:
        """Bool (rows, cols), True on FREE cells."""
        return np.asarray(self._states == CellState.FREE)

    def occupied_mask(self) -> BoolArray:
        """Bool (rows, cols), True on OCCUPIED cells."""
        return np.asarray(self._states == CellState.OCCUPIED)

    def unknown_mask(self) -> BoolArray:
        """Bool (rows, cols), True on UNKNOWN cells."""
        return np.asarray(self._states == CellState.UNKNOWN)

    def copy(self) -> OccupancyGrid:
        """An independent deep copy (same spec, config, contents and ``version``)."""
        other = OccupancyGrid(self._spec, self._config)
        other._log_odds[...] = self._log_odds
        other._states[...] = self._states
        other._observed = self._observed
        other._version = self._version
        return other

    def reset(self) -> None:
        """Forget everything: every cell back to unknown at the prior; bumps ``version``."""
        self._log_odds.fill(self._config.log_odds_prior)
        self._states.fill(CellState.UNKNOWN)
        self._stamp.fill(0)
        self._next_mark = 1
        self._observed = 0
        self._version += 1
