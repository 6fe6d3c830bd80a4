"""Frontier selectors: the baselines of the paper's section 5.4 and what every selector shares.

A selector is a function of (grid, frontiers, pose) to an index into the frontier list,
packed as a :class:`SelectionContext`. The same objects run in the training evaluator and
in the flying executive. They are built by name with ``flightstack.policy.registry.make_selector``
(the registry sits above this module and the learned policy both). Methods (names used by the
evaluator, the executive and the CLI):

* ``random``: uniform over the frontiers (Eq. 3);
* ``nearest``: the smallest Euclidean distance from the robot (Eq. 4);
* ``nearest_path``: the smallest planner (8-connected path) distance; ours, not the paper's;
* ``ig``: the largest information gain, the number of unknown cells within the sensor range
  visible by line of sight from the frontier (Eq. 5-6, see ``visibility``);
* ``hybrid25`` / ``hybrid50`` / ``hybrid75``: Eq. 7 with alpha = 0.25 / 0.5 / 0.75, IG and
  distance normalised by their per-step maxima;
* ``tare``: TARE's local planner as the paper describes it (Eq. 8-10), see ``tare``;
* ``omniscient``: a reference that knows the true world, see ``omniscient``;
* ``policy``: the learned policy (``flightstack.policy.OnnxPolicySelector``).

Ties always go to the lowest index, so every deterministic selector is reproducible.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Final, Protocol, runtime_checkable

import numpy as np
import numpy.typing as npt

from flightstack.core.errors import ConfigError, InvalidInput, NoPathFound
from flightstack.core.profiles import check_profile
from flightstack.core.types import Frontier, GridSpec, Pose
from flightstack.exploration.visibility import count_visible, make_kernel
from flightstack.planning import PlannerConfig, astar, distance_field, traversable_mask

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
IntArray = npt.NDArray[np.int64]

UNKNOWN: Final = -1
OCCUPIED: Final = 1


@dataclass(frozen=True, eq=False, kw_only=True)
class SelectionContext:
    """Everything a selector may look at for one decision (all in the map's world frame).

    Attributes:
        states: (rows, cols) int8 cell states, -1 unknown, 0 free, 1 occupied.
        spec: Geometry of ``states``.
        frontiers: The candidates; the selector returns an index into this list.
        pose: The robot's pose, ENU, m.
        rng: The only source of randomness a selector may use.
        traversable: (rows, cols) bool planner mask for ``states`` (computed when None).
        distance_field: (rows, cols) float64 planner distance from the robot's cell, in
            cells (inf = unreachable); computed when None.
        sensor_range_m: Range of the mapping sensor, m (IG radius, TARE visibility).
        planner: Planner set-up used when a mask or a field must be computed here.
        true_occupied: (rows, cols) bool, the real obstacles rasterised on ``spec``; given
            only to the omniscient reference (flightstack never sees the simulator).
    """

    states: npt.NDArray[np.int8]
    spec: GridSpec
    frontiers: Sequence[Frontier]
    pose: Pose
    rng: np.random.Generator
    traversable: BoolArray | None = None
    distance_field: FloatArray | None = None
    sensor_range_m: float = 3.0
    planner: PlannerConfig | None = None
    true_occupied: BoolArray | None = None

    def __post_init__(self) -> None:
        """Check shapes: a mismatched mask would silently pick the wrong frontier."""
        shape = self.spec.shape
        if self.states.shape != shape:
            raise InvalidInput(f"states {self.states.shape} do not match spec {shape}")
        for name in ("traversable", "distance_field", "true_occupied"):
            value = getattr(self, name)
            if value is not None and value.shape != shape:
                raise InvalidInput(f"{name} {value.shape} does not match spec {shape}")
        if not (math.isfinite(self.sensor_range_m) and self.sensor_range_m > 0):
            raise InvalidInput(f"sensor_range_m must be > 0, got {self.sensor_range_m}")

    @property
    def robot_cell(self) -> tuple[int, int]:
        """(row, col) of the robot, clipped into the grid."""
        r, c = self.spec.cell_of(self.pose.x, self.pose.y)
        return (min(max(r, 0), self.spec.rows - 1), min(max(c, 0), self.spec.cols - 1))

    @functools.cached_property
    def planner_config(self) -> PlannerConfig:
        """The planner set-up (the default one when none was given)."""
        return self.planner if self.planner is not None else PlannerConfig()

    @functools.cached_property
    def traversable_mask(self) -> BoolArray:
        """The given traversable mask, or one computed from ``states``."""
        if self.traversable is not None:
            return self.traversable
        return traversable_mask(self.states, self.spec, self.planner_config, self.robot_cell)

    @functools.cached_property
    def robot_distance_field(self) -> FloatArray:
        """The given distance field (cells), or one computed from the robot's cell."""
        if self.distance_field is not None:
            return self.distance_field
        cut = self.planner_config.allow_corner_cutting
        return distance_field(self.traversable_mask, self.robot_cell, allow_corner_cutting=cut)

    @functools.cached_property
    def goals_xy(self) -> FloatArray:
        """(n, 2) frontier goal positions, m."""
        return np.array([f.goal_xy for f in self.frontiers], dtype=np.float64).reshape(-1, 2)

    @functools.cached_property
    def goal_cells(self) -> IntArray:
        """(n, 2) frontier goal cells (row, col)."""
        return np.array([f.goal_cell for f in self.frontiers], dtype=np.int64).reshape(-1, 2)


@runtime_checkable
class FrontierSelector(Protocol):
    """Picks the next frontier. ``select`` returns an index into ``ctx.frontiers``."""

    name: str

    def select(self, ctx: SelectionContext) -> int:
        """Return the index of the chosen frontier (raises ``InvalidInput`` if none)."""
        ...


def require_frontiers(ctx: SelectionContext) -> int:
    """Return the number of frontiers, raising ``InvalidInput`` when there are none."""
    n = len(ctx.frontiers)
    if n == 0:
        raise InvalidInput("cannot select among zero frontiers")
    return n


def euclidean_distances_m(ctx: SelectionContext) -> FloatArray:
    """(n,) Euclidean distance from the robot to each frontier goal, m."""
    return np.hypot(ctx.goals_xy[:, 0] - ctx.pose.x, ctx.goals_xy[:, 1] - ctx.pose.y)


def path_distances_m(ctx: SelectionContext) -> FloatArray:
    """(n,) planner distance from the robot to each frontier goal, m (inf = unreachable)."""
    cells = ctx.goal_cells
    inside = ctx.spec.contains_cell(cells[:, 0], cells[:, 1])
    out = np.full(cells.shape[0], np.inf)
    field = ctx.robot_distance_field
    out[inside] = field[cells[inside, 0], cells[inside, 1]] * ctx.spec.resolution_m
    return out


def planned_distance_m(ctx: SelectionContext, index: int) -> float:
    """Planner distance from the robot to frontier ``index``'s goal, m (inf = unreachable).

    Reads the context's distance field when it has one; otherwise runs one A* on its mask,
    which costs little for a goal nearby (the common case) and is never done for the rest.
    """
    if ctx.distance_field is not None:
        return float(path_distances_m(ctx)[index])
    goal = (int(ctx.goal_cells[index, 0]), int(ctx.goal_cells[index, 1]))
    if not ctx.spec.contains_cell(goal[0], goal[1]):
        return math.inf
    cut = ctx.planner_config.allow_corner_cutting
    try:
        cells = astar(ctx.traversable_mask, ctx.robot_cell, goal, allow_corner_cutting=cut)
    except NoPathFound:
        return math.inf
    steps = np.hypot(*np.diff(cells, axis=0).T) if cells.shape[0] > 1 else np.zeros(0)
    return float(steps.sum()) * ctx.spec.resolution_m


DETOUR_FACTOR: Final = 5.0
"""``DetourRule.factor`` by default."""
DETOUR_MARGIN_M: Final = 10.0
"""``DetourRule.margin_m`` by default, m."""


@dataclass(frozen=True, slots=True)
class DetourRule:
    """Defer a frontier whose planned path is a long detour round what lies between.

    The policy sees straight-line distances (Eq. 1) and a downsampled map, so a goal a metre
    away behind a pole next to the map edge looks cheap when the only known-free way there
    goes round the whole explored loop (a SITL flight, CRTP seed 9: a 50.2 m path to a goal
    1.5 m away; the flight ended 32 m over the env's median for that world). Such a
    frontier is usually seen from elsewhere on the way; it is taken only when every frontier
    is a detour. Cost: one A* per frontier looked at, about 0.2 ms per decision (0.35 ms p99
    over 109 env decisions at 200x200).

    Attributes:
        factor: A path longer than ``factor`` times the straight distance plus ``margin_m``
            is a detour.
        margin_m: See ``factor``, m.
    """

    factor: float = DETOUR_FACTOR
    margin_m: float = DETOUR_MARGIN_M

    def __post_init__(self) -> None:
        """Validate: a factor below 1 would defer every frontier with a path at all."""
        if not (math.isfinite(self.factor) and self.factor >= 1.0):
            raise ConfigError(f"DetourRule.factor must be >= 1, got {self.factor}")
        if not (math.isfinite(self.margin_m) and self.margin_m >= 0.0):
            raise ConfigError(f"DetourRule.margin_m must be >= 0, got {self.margin_m}")

    @classmethod
    def from_settings(cls, factor: float, margin_m: float) -> DetourRule | None:
        """The rule of a ``factor`` and ``margin_m`` setting; None when ``factor`` is 0 (off).

        Raises:
            ConfigError: Settings ``DetourRule`` refuses.
        """
        return None if factor == 0.0 else cls(factor, margin_m)

    @classmethod
    def for_profile(cls, name: str) -> DetourRule | None:
        """``paper``: None (the reference flies the plain argmax); others: the default rule.

        Raises:
            ConfigError: For an unknown profile name.
        """
        return None if check_profile(name) == "paper" else cls()

    def is_detour(self, path_m: float, straight_m: float) -> bool:
        """True when ``path_m`` exceeds ``factor * straight_m + margin_m`` (m).

        A goal with no path at all (inf) is not a detour: reachability is the frontier
        filter's and the planner's business (the ``paper`` profile keeps such goals).
        """
        return math.isfinite(path_m) and path_m > self.factor * straight_m + self.margin_m


def best_scored(
    ctx: SelectionContext,
    scores: npt.ArrayLike,
    rule: DetourRule | None,
    distance_m: Callable[[int], float] | None = None,
) -> tuple[int, str]:
    """The highest-scoring frontier, passing over detours (``DetourRule``) while others remain.

    Args:
        ctx: The decision's context.
        scores: (n,) per-frontier scores, higher is better; ``-inf`` marks frontiers that may
            not be chosen.
        rule: The detour rule, None for the plain argmax.
        distance_m: Length of the path that would be flown to frontier ``j``, m (inf: none);
            None measures on the context's mask (``planned_distance_m``, the env's move). The
            executive passes its own planner's (``flightstack.mission.decision``), whose
            paths keep clear of unknown cells and can be far longer.

    Returns:
        (index into ``ctx.frontiers``, note): the note says what was deferred, "" otherwise.
        Ties go to the lowest index; when every frontier is a detour the best one is taken.

    Raises:
        InvalidInput: ``scores`` does not match the frontiers or has no finite entry.
    """
    values = np.asarray(scores, dtype=np.float64)
    if values.shape != (len(ctx.frontiers),) or not np.isfinite(values).any():
        raise InvalidInput(f"scores {values.shape} for {len(ctx.frontiers)} frontiers")
    order = [int(j) for j in np.argsort(-values, kind="stable") if np.isfinite(values[j])]
    if rule is None:
        return order[0], ""
    straight = euclidean_distances_m(ctx)
    first = ""
    for rank, j in enumerate(order):
        path = planned_distance_m(ctx, j) if distance_m is None else distance_m(j)
        if not rule.is_detour(path, float(straight[j])):
            if rank == 0:
                return j, ""
            return j, f"deferred {rank} frontier(s) reached only by a detour ({first})"
        if rank == 0:
            first = f"{path:.1f} m of path for {straight[j]:.1f} m"
    return order[0], ""


def information_gain(ctx: SelectionContext, radius_m: float | None = None) -> IntArray:
    """Eq. 5: unknown cells within the sensor range visible from each frontier goal.

    Args:
        ctx: The decision context.
        radius_m: Sensor range, m; ``ctx.sensor_range_m`` when None.

    Returns:
        (n,) int64 cell counts; occupied cells block the rays, unknown ones do not.
    """
    kernel = make_kernel(radius_m or ctx.sensor_range_m, ctx.spec.resolution_m)
    blocked = ctx.states == OCCUPIED
    unknown = ctx.states == UNKNOWN
    return count_visible(blocked, unknown, ctx.goal_cells, kernel)


def hybrid_scores(ctx: SelectionContext, alpha: float) -> FloatArray:
    """Eq. 7: ``alpha IG/IG_max - (1 - alpha) d/d_max`` with per-step maxima.

    A zero maximum (no unknown cell in view of any frontier, or the robot on every goal)
    makes that term zero instead of dividing by zero.
    """
    ig = information_gain(ctx).astype(np.float64)
    dist = euclidean_distances_m(ctx)
    ig_max = float(ig.max())
    d_max = float(dist.max())
    ig_term = ig / ig_max if ig_max > 0 else np.zeros_like(ig)
    d_term = dist / d_max if d_max > 0 else np.zeros_like(dist)
    scores: FloatArray = alpha * ig_term - (1.0 - alpha) * d_term
    return scores


@dataclass
class RandomSelector:
    """Eq. 3: a frontier drawn uniformly at random (from ``ctx.rng``)."""

    name: str = "random"

    def select(self, ctx: SelectionContext) -> int:
        """Return a uniformly random index."""
        return int(ctx.rng.integers(require_frontiers(ctx)))


@dataclass
class NearestSelector:
    """Eq. 4: the frontier nearest the robot in Euclidean distance."""

    name: str = "nearest"

    def select(self, ctx: SelectionContext) -> int:
        """Return the index of the Euclidean-nearest frontier goal."""
        require_frontiers(ctx)
        return int(np.argmin(euclidean_distances_m(ctx)))


@dataclass
class NearestPathSelector:
    """The frontier with the shortest planned path (Euclidean nearest if none is reachable)."""

    name: str = "nearest_path"

    def select(self, ctx: SelectionContext) -> int:
        """Return the index of the frontier nearest along the planner's distance field."""
        require_frontiers(ctx)
        dist = path_distances_m(ctx)
        if not np.isfinite(dist).any():
            return int(np.argmin(euclidean_distances_m(ctx)))
        return int(np.argmin(dist))


@dataclass
class InformationGainSelector:
    """Eq. 6: the frontier with the largest line-of-sight information gain."""

    name: str = "ig"

    def select(self, ctx: SelectionContext) -> int:
        """Return the index of the frontier that would reveal the most unknown cells."""
        require_frontiers(ctx)
        return int(np.argmax(information_gain(ctx)))


@dataclass
class HybridSelector:
    """Eq. 7: trade information gain (weight alpha) against Euclidean distance."""

    alpha: float = 0.5
    name: str = ""

    def __post_init__(self) -> None:
        """Validate alpha and derive the method name (``hybrid50`` for 0.5)."""
        if not 0.0 <= self.alpha <= 1.0:
            raise ConfigError(f"HybridSelector.alpha must be in [0, 1], got {self.alpha}")
        if not self.name:
            self.name = f"hybrid{round(100 * self.alpha):02d}"

    def select(self, ctx: SelectionContext) -> int:
        """Return the index of the frontier with the best Eq. 7 utility."""
        require_frontiers(ctx)
        return int(np.argmax(hybrid_scores(ctx, self.alpha)))
