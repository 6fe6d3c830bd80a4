"""Grid path planning: inflation, 8-connected A*, distance fields, line-of-sight shortening.

Sits below ``exploration`` in the layers and imports only ``flightstack.core`` and
``flightstack.mapping``. Cell states are ``flightstack.mapping.CellState`` int8 codes
(-1 unknown, 0 free, 1 occupied; any other value counts as occupied).
"""

from flightstack.planning.astar import astar, distance_field
from flightstack.planning.config import PlannerConfig
from flightstack.planning.inflation import grow, keep_clear_of, traversable_mask
from flightstack.planning.planner import Path, path_length_cells, plan
from flightstack.planning.pocket import POCKET_MAX_CELLS, connect_pocket
from flightstack.planning.shortcut import line_of_sight, shortcut

__all__ = [
    "POCKET_MAX_CELLS",
    "Path",
    "PlannerConfig",
    "astar",
    "connect_pocket",
    "distance_field",
    "grow",
    "keep_clear_of",
    "line_of_sight",
    "path_length_cells",
    "plan",
    "shortcut",
    "traversable_mask",
]
