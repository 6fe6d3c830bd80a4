"""Ground truth for evaluating a run: the true world and the reachable free area.

``TrueWorld`` reads the emulator's world file (``python -m sim_hil world``; poles, radius,
arena, start) as plain JSON, so the flight stack needs nothing of the emulator's code.

Coverage = known map cells / reachable free cells, counted over the *reachable free area*:
the cells whose centre lies in no pole, 4-connected through such cells to the start. Pockets
walled off by poles do not count; cells beside a pole (inside the planner's inflation, but
visible) do.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy import ndimage

from flightstack.core.errors import ConfigError
from flightstack.core.types import GridSpec
from flightstack.mapping import CellState, OccupancyGrid

BoolArray = npt.NDArray[np.bool_]


@dataclass(frozen=True, eq=False)
class TrueWorld:
    """The emulator's world, as its JSON file describes it.

    Attributes:
        arena_side_m: Side of the square arena centred on the origin, m.
        poles_xy: (n, 2) pole centres, m, ENU.
        pole_radius_m: Pole radius, m.
        start_xy: Start position, m.
        profile: World profile name.
        density: Pole density name.
        seed: World seed.
    """

    arena_side_m: float
    poles_xy: npt.NDArray[np.float64]
    pole_radius_m: float
    start_xy: tuple[float, float]
    profile: str = ""
    density: str = ""
    seed: int = 0

    @classmethod
    def load(cls, path: Path) -> TrueWorld:
        """Read a world file.

        Raises:
            ConfigError: Unreadable, not JSON, or missing keys.
        """
        try:
            data: Any = json.loads(path.read_text(encoding="utf-8"))
            start = data["start"]
            return cls(
                float(data["arena_side_m"]),
                np.asarray(data["poles_xy"], dtype=np.float64).reshape(-1, 2),
                float(data["pole_radius_m"]),
                (float(start["x"]), float(start["y"])),
                str(data.get("profile", "")),
                str(data.get("density", "")),
                int(data.get("seed", 0)),
            )
        except (OSError, json.JSONDecodeError, KeyError, TypeError, ValueError) as e:
            raise ConfigError(f"cannot read the world file {path}: {e}") from e

    def occupied(self, spec: GridSpec) -> BoolArray:
        """Cells whose centre lies inside a pole, (rows, cols)."""
        xs, ys = spec.cell_to_world(np.arange(spec.rows)[:, None], np.arange(spec.cols)[None, :])
        out = np.zeros(spec.shape, dtype=np.bool_)
        r2 = self.pole_radius_m**2
        reach = self.pole_radius_m + spec.resolution_m
        for px, py in self.poles_xy:
            near = (np.abs(xs - px) <= reach) & (np.abs(ys - py) <= reach)
            out |= near & ((xs - px) ** 2 + (ys - py) ** 2 <= r2)
        return out

    def min_clearance_m(self, x: float, y: float) -> float:
        """Distance from (x, y) to the nearest pole surface, m (inf without poles)."""
        if len(self.poles_xy) == 0:
            return math.inf
        d = np.hypot(self.poles_xy[:, 0] - x, self.poles_xy[:, 1] - y) - self.pole_radius_m
        return float(d.min())


def reachable_free(world: TrueWorld, spec: GridSpec) -> BoolArray:
    """The reachable free area on ``spec`` (see the module docstring)."""
    free = ~world.occupied(spec)
    labels, _ = ndimage.label(free, structure=ndimage.generate_binary_structure(2, 1))
    r, c = spec.cell_of(*world.start_xy)
    r = min(max(r, 0), spec.rows - 1)
    c = min(max(c, 0), spec.cols - 1)
    start_label = labels[r, c]
    if start_label == 0:
        return np.zeros(spec.shape, dtype=np.bool_)
    return np.asarray(labels == start_label)


def reachable_coverage(grid: OccupancyGrid, world: TrueWorld) -> float:
    """Fraction of the reachable free area that the map knows (free or occupied), in [0, 1]."""
    area = reachable_free(world, grid.spec)
    total = int(area.sum())
    if total == 0:
        return 0.0
    known = grid.states() != CellState.UNKNOWN
    return float(np.count_nonzero(known & area)) / total
