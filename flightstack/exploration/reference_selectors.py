"""The reference code's IG, Hybrid and "TARE" heuristics, quirks included (not the paper's).

The paper's Table 3 numbers for Information Gain, Hybrid and TARE Local were produced by code
that differs from the paper's Eq. 5-10 (reference_spec.md section 7). These variants
reproduce that code so the reproduction can separate "our environment differs" from "the
method differs"; the paper's equations are the ``ig``, ``hybrid*`` and ``tare`` selectors.

* IG_ref(f): unknown cells in a disc of 10 cells (1 m at 0.1 m) around f, divided by
  pi 10^2; no line of sight; **measured at f with x and y swapped** (the reference indexes
  its image [col, row]); on our origin-centred square grids that is cell (col, row).
* Hybrid_ref alpha: ``alpha IG_ref - (1 - alpha) d``, with ``d`` the Euclidean distance in
  cells divided by sqrt(2) 200 (constants, not the per-step maxima of Eq. 7).
* TARE_ref: Hybrid_ref 0.25 plus 10,000 for frontiers within 60 cells (6 m).

Names: ``ig_ref``, ``hybrid25_ref``, ``hybrid50_ref``, ``hybrid75_ref``, ``tare_ref``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final

import numpy as np
import numpy.typing as npt

from flightstack.core.errors import ConfigError
from flightstack.exploration.selectors import (
    UNKNOWN,
    SelectionContext,
    euclidean_distances_m,
    require_frontiers,
)
from flightstack.exploration.visibility import make_kernel

FloatArray = npt.NDArray[np.float64]

REFERENCE_NAMES: Final[tuple[str, ...]] = (
    "ig_ref",
    "hybrid25_ref",
    "hybrid50_ref",
    "hybrid75_ref",
    "tare_ref",
)
"""The reference code's versions of ig / hybrid / tare, for the reproduction of Table 3 only."""

IG_RADIUS_CELLS: Final[int] = 10
DIST_NORM_CELLS: Final[float] = math.sqrt(2.0) * 200.0
HORIZON_CELLS: Final[float] = 60.0
HORIZON_BONUS: Final[float] = 10_000.0


def reference_ig(ctx: SelectionContext) -> FloatArray:
    """(n,) the reference's IG in [0, 1]: the unknown share of a 1 m disc at the swapped point."""
    offsets = make_kernel(float(IG_RADIUS_CELLS), 1.0).offsets
    unknown = ctx.states == UNKNOWN
    rows, cols = ctx.spec.shape
    out = np.zeros(len(ctx.frontiers))
    for i, (r, c) in enumerate(ctx.goal_cells):
        # The reference reads its image at [col, row]: x and y swapped.
        rr = int(c) + offsets[:, 0]
        cc = int(r) + offsets[:, 1]
        inside = (rr >= 0) & (rr < rows) & (cc >= 0) & (cc < cols)
        out[i] = unknown[rr[inside], cc[inside]].sum() / (math.pi * IG_RADIUS_CELLS**2)
    return out


def _distance_term(ctx: SelectionContext) -> FloatArray:
    cells = euclidean_distances_m(ctx) / ctx.spec.resolution_m
    return cells / DIST_NORM_CELLS


@dataclass
class ReferenceHybridSelector:
    """The reference's weighted utility (``alpha = 1`` is its IG, ``horizon`` its "TARE")."""

    alpha: float
    name: str
    horizon: bool = False

    def __post_init__(self) -> None:
        """Validate alpha."""
        if not 0.0 <= self.alpha <= 1.0:
            raise ConfigError(f"alpha must be in [0, 1], got {self.alpha}")

    def scores(self, ctx: SelectionContext) -> FloatArray:
        """(n,) utilities as the reference computes them."""
        d = _distance_term(ctx)
        util: FloatArray = self.alpha * reference_ig(ctx) - (1.0 - self.alpha) * d
        if self.horizon:
            util = util + np.where(d * DIST_NORM_CELLS <= HORIZON_CELLS, HORIZON_BONUS, 0.0)
        return util

    def select(self, ctx: SelectionContext) -> int:
        """Return the index of the best utility (ties to the lowest index)."""
        require_frontiers(ctx)
        return int(np.argmax(self.scores(ctx)))


def make_reference_selector(name: str) -> ReferenceHybridSelector:
    """Build one of ``REFERENCE_NAMES``.

    Raises:
        ConfigError: Unknown name.
    """
    table = {
        "ig_ref": (1.0, False),
        "hybrid25_ref": (0.25, False),
        "hybrid50_ref": (0.5, False),
        "hybrid75_ref": (0.75, False),
        "tare_ref": (0.25, True),
    }
    if name not in table:
        raise ConfigError(f"unknown reference selector {name!r}; expected {REFERENCE_NAMES}")
    alpha, horizon = table[name]
    return ReferenceHybridSelector(alpha=alpha, name=name, horizon=horizon)
