"""Goal selection for the mission: the named selector, its fallbacks, commitment, oscillation guard.

* The configured selector (the ONNX policy by default) is built once. If the model is missing,
  damaged or trained for another observation spec, the mission flies with ``fallback``
  (Nearest) and says so in ``note`` (shown by the CLI, written to the flight log and the
  summary). A policy failing later in flight switches to the fallback for good, too.
* Commitment: a goal chosen earlier and not reached (the flight was interrupted by a hold
  or a replan) is kept while a frontier still lies within ``oscillation_radius_m`` of it.
* Oscillation guard: when the last goals alternate between two places (A, B, A, B) the
  ``oscillation_selector`` (Nearest-by-path) decides the next ``oscillation_hold_decisions``.
* Detours (``DetourRule``) are measured on the flight's own paths: A* on ``Survey.safe`` to
  the goal's stand-off, the path PLAN would fly (``flight_distance_m``).
"""

from __future__ import annotations

import logging
import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np
import numpy.typing as npt

from flightstack.core.errors import ConfigError, InvalidInput, PolicyError
from flightstack.core.types import Frontier
from flightstack.exploration.observation import (
    Observation,
    ObservationSpec,
    encode,
    frontier_scores,
)
from flightstack.exploration.selectors import (
    FrontierSelector,
    SelectionContext,
    best_scored,
    euclidean_distances_m,
    path_distances_m,
)
from flightstack.mission.config import MissionConfig, SelectionConfig
from flightstack.mission.decision import Survey, flight_distance_m
from flightstack.planning import PlannerConfig
from flightstack.policy.registry import make_selector

logger = logging.getLogger(__name__)

SelectorFactory = Callable[..., FrontierSelector]


@runtime_checkable
class ScoringPolicy(Protocol):
    """A learned selector that exposes its logits (``OnnxPolicySelector``)."""

    name: str
    obs_spec: ObservationSpec

    def evaluate(self, observation: Observation) -> tuple[npt.NDArray[np.float32], float]:
        """(K,) logits (-inf on padded slots) and the state value."""
        ...


@dataclass(frozen=True, slots=True)
class Choice:
    """One selection.

    Attributes:
        index: Index into the survey's frontiers.
        frontier: The chosen frontier.
        selector: Name of the selector that decided.
        scores: Per-frontier scores when the selector has them (higher is better), else None.
        select_ms: Wall time of the selection, ms.
        note: Why another selector than the configured one decided, or why it passed over
            its best-scored frontier (a detour deferred); "" when neither.
    """

    index: int
    frontier: Frontier
    selector: str
    scores: tuple[float, ...] | None
    select_ms: float
    note: str = ""


def load_selector(
    cfg: SelectionConfig, obs_spec: ObservationSpec, factory: SelectorFactory = make_selector
) -> tuple[FrontierSelector, str]:
    """Build the configured selector, or the fallback with the reason when it cannot be built.

    Returns:
        (selector, note); ``note`` is empty when the configured selector was built.
    """
    if cfg.selector != "policy":
        return factory(cfg.selector), ""
    try:
        if cfg.model_path is None:
            raise PolicyError("no model path configured for the policy selector")
        selector = factory(
            "policy",
            model_path=cfg.model_path,
            obs_spec=obs_spec,
            views=cfg.policy_views,
            detour=cfg.detour_rule,
        )
        return selector, ""
    except (PolicyError, ConfigError) as e:
        note = f"policy unavailable ({e}); flying with {cfg.fallback!r} instead"
        logger.warning("%s", note)
        return factory(cfg.fallback), note


def survey_context(
    s: Survey, planner: PlannerConfig, sensor_range_m: float, rng: np.random.Generator
) -> SelectionContext:
    """The selector context of a survey (the mission's, and a replay's of a logged one)."""
    return SelectionContext(
        states=s.states,
        spec=s.spec,
        frontiers=s.frontiers,
        pose=s.pose,
        rng=rng,
        traversable=s.traversable,
        sensor_range_m=sensor_range_m,
        planner=planner,
    )


def flight_distances(
    s: Survey, planner: PlannerConfig, standoff_max_m: float
) -> Callable[[int], float]:
    """Frontier index of ``s`` -> length of the path PLAN would fly to it, m (inf: none)."""
    return lambda j: flight_distance_m(s, s.frontiers[j].goal_xy, planner, standoff_max_m)


class GoalSelector:
    """Selection with fallback, commitment and the oscillation guard (module docstring).

    Args:
        cfg: Selection settings.
        obs_spec: Observation spec for the policy.
        planner: Planner set-up (for path distances).
        sensor_range_m: Mapping range, m.
        rng: Randomness for selectors that use it.
        factory: Builds selectors by name (tests inject fakes).
        standoff_max_m: The mission's stand-off radius (``MissionConfig.standoff_max_m``),
            m: the detour rule measures the path flown to it.
    """

    def __init__(
        self,
        cfg: SelectionConfig,
        obs_spec: ObservationSpec,
        planner: PlannerConfig,
        sensor_range_m: float,
        rng: np.random.Generator,
        factory: SelectorFactory = make_selector,
        *,
        standoff_max_m: float = MissionConfig.standoff_max_m,
    ) -> None:
        self.cfg = cfg
        self._planner = planner
        self._standoff_m = standoff_max_m
        self._range = sensor_range_m
        self._rng = rng
        self.primary, self.load_note = load_selector(cfg, obs_spec, factory)
        self._fallback = factory(cfg.fallback)
        self._guard = factory(cfg.oscillation_selector)
        self._history: deque[tuple[float, float]] = deque(maxlen=cfg.oscillation_window)
        self._guard_left = 0
        self.policy_failure = ""

    @property
    def name(self) -> str:
        """Name of the selector in charge (after any load fallback)."""
        return self.primary.name

    def context(self, s: Survey) -> SelectionContext:
        """The selector context of a survey."""
        return survey_context(s, self._planner, self._range, self._rng)

    def choose(self, s: Survey, committed_xy: tuple[float, float] | None = None) -> Choice:
        """Pick a goal among ``s.frontiers`` (non-empty).

        Raises:
            InvalidInput: No frontier to choose from.
        """
        if not s.frontiers:
            raise InvalidInput("no frontier to choose from")
        t0 = time.perf_counter()
        ctx = self.context(s)
        if committed_xy is not None:
            kept = self._committed(s.frontiers, committed_xy)
            if kept is not None:
                return self._finish(ctx, kept, "committed", None, t0, "kept the committed goal")
        selector, note = self._pick_selector()
        distance = self.flight_distance(s)
        try:
            index, scores, why = run_selector(selector, ctx, distance)
        except PolicyError as e:
            self.policy_failure = f"policy failed in flight ({e}); using {self.cfg.fallback!r}"
            logger.warning("%s", self.policy_failure)
            self.primary = self._fallback
            selector, note = self._fallback, self.policy_failure
            index, scores, why = run_selector(selector, ctx, distance)
        note = "; ".join(text for text in (note, why) if text)
        return self._finish(ctx, index, selector.name, scores, t0, note)

    def flight_distance(self, s: Survey) -> Callable[[int], float]:
        """Frontier index -> length of the path the mission would fly to it, m (inf: none)."""
        return flight_distances(s, self._planner, self._standoff_m)

    def _committed(self, frontiers: list[Frontier], xy: tuple[float, float]) -> int | None:
        dists = [math.dist(f.goal_xy, xy) for f in frontiers]
        best = int(np.argmin(dists))
        return best if dists[best] <= self.cfg.oscillation_radius_m else None

    def _pick_selector(self) -> tuple[FrontierSelector, str]:
        if self._guard_left > 0:
            self._guard_left -= 1
            return self._guard, "oscillation guard: goals alternate between two places"
        return self.primary, self.load_note or self.policy_failure

    def _finish(
        self,
        ctx: SelectionContext,
        index: int,
        selector: str,
        scores: tuple[float, ...] | None,
        t0: float,
        note: str,
    ) -> Choice:
        frontier = ctx.frontiers[index]
        self._history.append(frontier.goal_xy)
        if self._oscillating():
            self._guard_left = self.cfg.oscillation_hold_decisions
            self._history.clear()
        ms = (time.perf_counter() - t0) * 1e3
        return Choice(index, frontier, selector, scores, ms, note)

    def _oscillating(self) -> bool:
        h = list(self._history)
        if len(h) < 4:
            return False
        r = self.cfg.oscillation_radius_m
        a1, b1, a2, b2 = h[-4], h[-3], h[-2], h[-1]
        return math.dist(a1, a2) <= r and math.dist(b1, b2) <= r and math.dist(a2, b2) > r


def run_selector(
    selector: FrontierSelector,
    ctx: SelectionContext,
    distance_m: Callable[[int], float] | None = None,
) -> tuple[int, tuple[float, ...] | None, str]:
    """Run one selector: (index into ``ctx.frontiers``, per-frontier scores or None, note).

    The note says why the policy passed over its best-scored frontier ("" otherwise).
    ``distance_m`` measures the path that would be flown to a frontier for the policy's
    detour rule (``best_scored``); None measures on the context's mask.

    Raises:
        InvalidInput: The selector returned an index outside the frontier list.
        PolicyError: The policy failed.
    """
    if isinstance(selector, ScoringPolicy):
        return _run_policy(selector, ctx, distance_m)
    index = selector.select(ctx)
    if not 0 <= index < len(ctx.frontiers):
        raise InvalidInput(f"selector {selector.name!r} returned index {index}")
    return index, heuristic_scores(selector.name, ctx), ""


def _run_policy(
    policy: ScoringPolicy, ctx: SelectionContext, distance_m: Callable[[int], float] | None
) -> tuple[int, tuple[float, ...], str]:
    """Encode once, evaluate once: the best frontier and the logits in frontier order.

    Detours are deferred by the rule of the policy's own ``select`` (``DetourRule``), on the
    paths ``distance_m`` measures.
    """
    obs = encode(ctx.states, ctx.spec, ctx.frontiers, ctx.pose, policy.obs_spec)
    if not np.any(obs.mask):
        raise InvalidInput("no valid frontier slot in the observation")
    logits, _ = policy.evaluate(obs)
    slot = int(np.argmax(logits))
    if not obs.mask[slot] or obs.frontier_index[slot] < 0:
        raise PolicyError(f"policy argmax fell on padded slot {slot}")
    scores = frontier_scores(obs, logits, len(ctx.frontiers))
    index, note = best_scored(ctx, scores, getattr(policy, "detour", None), distance_m)
    if note:
        logger.info("%s", note)
    return index, tuple(float(v) for v in scores), note


def heuristic_scores(name: str, ctx: SelectionContext) -> tuple[float, ...] | None:
    """Scores (higher is better) of the cheap heuristics, for the flight log; None otherwise."""
    values: Any
    if name == "nearest":
        values = -euclidean_distances_m(ctx)
    elif name == "nearest_path":
        values = -path_distances_m(ctx)
    else:
        return None
    return tuple(float(v) for v in values)
