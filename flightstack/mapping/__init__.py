"""Occupancy mapping: fuse range scans taken at poses into a 2D grid (log-odds + states).

Public API: ``CellState``, ``MapperConfig``, ``OccupancyGrid`` (see docs/api_contracts.md).
"""

from flightstack.mapping.config import MapperConfig
from flightstack.mapping.grid import CellState, OccupancyGrid, StatesArray

__all__ = ["CellState", "MapperConfig", "OccupancyGrid", "StatesArray"]
