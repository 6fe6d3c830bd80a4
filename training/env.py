"""``FrontierSelection-v0``: the fast 2D frontier-selection environment (paper section 5.1).

One step is one decision: ``step(i)`` plans to frontier slot ``i`` with the flight stack's
planner, teleports the drone there, takes a lidar scan of the ``sim_hil`` world, fuses it
into the ``flightstack`` occupancy grid, detects the new frontiers and encodes the
observation. The same flight-stack code runs here and on the drone (DESIGN.md).

* Observation: ``{"map": (5, S, S) uint8, "frontiers": (K, 5) float32, "mask": (K,) uint8}``
  from ``flightstack.exploration.observation.encode``; action ``Discrete(K)`` with
  ``action_masks()`` (the sb3-contrib convention).
* Reward: ``-L / (sqrt(2) S)``, ``L`` the planned path length and ``S`` the arena side,
  both in metres (Eq. 2). A padded or masked slot, or (``paper``) an unreachable frontier,
  costs a penalty and leaves the drone where it is.
* ``default`` profile: frontiers the planner cannot reach are masked out. ``paper``: they are
  offered, as in the reference (reference_spec.md 5.4).
* Termination when no reachable frontier is left (the reference ends on "no frontier at
  all", and loops forever when only unreachable ones remain); truncation at the step cap.
* Seeds: ``reset(seed=s)`` makes the world, start and sensor noise a pure function of ``s``;
  without a seed, one is drawn from ``seed_range`` (``training.seeds.TRAINING`` by default).

Reachability is decided once per step from the traversable mask by connected components
(4-connected without corner cutting, 8-connected with it, exactly the planner's moves), so
the only search per step is the A* to the chosen goal. Selectors that want the Dijkstra
field get it lazily through their ``SelectionContext``.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import gymnasium as gym
import numpy as np
import numpy.typing as npt
from gymnasium import spaces

from flightstack.core.errors import ConfigError, NoPathFound
from flightstack.core.profiles import DENSITIES, check_density
from flightstack.core.types import Frontier, GridSpec, Pose
from flightstack.exploration.frontiers import frontier_cells_near
from flightstack.exploration.selectors import FrontierSelector, SelectionContext
from flightstack.mapping import OccupancyGrid
from flightstack.planning import astar
from sim_hil.sensors import Lidar
from sim_hil.world import World, world_for_seed
from training.env_state import (
    Decision,
    Episode,
    observe,
    path_points,
    plan_move,
    plan_standoff_move,
    true_occupancy,
)
from training.profiles import EnvConfig

ObsDict = dict[str, Any]  # "map", "frontiers", "mask" arrays
StepResult = tuple[ObsDict, float, bool, bool, dict[str, Any]]
DENSITY_MIXED = "mixed"


def _default_seed_range() -> tuple[int, int]:
    try:
        from training.seeds import TRAINING
    except ImportError:  # the policy helper's seed ranges are optional
        return (0, 2**31 - 1)
    return (TRAINING.start, TRAINING.stop)


class FrontierSelectionEnv(gym.Env[ObsDict, np.int64]):
    """Choose the next frontier to explore a forest of poles (see the module docstring).

    Args:
        profile: ``default``, ``paper`` or ``arena``.
        density: ``low``, ``medium``, ``high`` or ``mixed`` (uniform per episode).
        max_steps: Step cap (the profile's when None).
        seed_range: Half-open ``(lo, hi)`` to draw world seeds from when ``reset`` gets none.
        config: A full configuration (overrides ``profile``).
        render_mode: None or ``"rgb_array"``.
    """

    # gymnasium declares ``metadata`` an instance attribute and reads it from the class.
    metadata: dict[str, Any] = {"render_modes": ["rgb_array"], "render_fps": 4}  # noqa: RUF012

    def __init__(
        self,
        profile: str = "default",
        density: str = "medium",
        max_steps: int | None = None,
        seed_range: tuple[int, int] | None = None,
        config: EnvConfig | None = None,
        render_mode: str | None = None,
    ) -> None:
        cfg = config if config is not None else EnvConfig.for_profile(profile)
        if max_steps is not None:
            cfg = dataclasses.replace(cfg, max_steps=max_steps)
        if density != DENSITY_MIXED:
            check_density(density)
        if render_mode not in (None, "rgb_array"):
            raise ConfigError(f"unsupported render_mode {render_mode!r}")
        lo, hi = seed_range if seed_range is not None else _default_seed_range()
        if not 0 <= lo < hi:
            raise ConfigError(f"seed_range must satisfy 0 <= lo < hi, got {seed_range}")
        self.config = cfg
        self.density = density
        self.render_mode = render_mode
        self._seed_range = (int(lo), int(hi))
        spec = cfg.observation
        k = cfg.max_frontiers
        self.observation_space = spaces.Dict(
            {
                "map": spaces.Box(0, 255, (spec.channels, spec.size, spec.size), np.uint8),
                "frontiers": spaces.Box(0.0, 1.0, (k, spec.feature_dim), np.float32),
                "mask": spaces.Box(0, 1, (k,), np.uint8),
            }
        )
        self.action_space = spaces.Discrete(k)
        self._lidar = Lidar(cfg.lidar)
        self._route_lidar = (
            Lidar(
                dataclasses.replace(
                    cfg.lidar,
                    num_beams=cfg.route_beams,
                    angle_min_rad=0.0,
                    angle_max_rad=2.0 * math.pi,
                    endpoint=False,
                )
            )
            if cfg.route_beams > 0
            else None
        )
        self._ep: Episode | None = None
        self._dec: Decision | None = None
        self._ctx_index: list[int] = []

    # ------------------------------------------------------------------ gymnasium API

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[ObsDict, dict[str, Any]]:
        """Draw a world and a start (a pure function of the episode seed), take the first scan.

        Args:
            seed: Episode seed; drawn from ``seed_range`` with ``np_random`` when None.
            options: ``{"world": World}`` to run on a given world, ``{"density": d}`` to
                override the density of this episode, ``{"noise_draw": k}`` to draw the
                lidar noise from stream ``k`` (0, the default, is the seed's own stream): the
                same world and start with other noise, to measure how far the episode's
                path depends on the noise alone.

        Returns:
            The first observation and the info dict.
        """
        super().reset(seed=seed)
        opts = options or {}
        ep_seed = int(seed) if seed is not None else int(self.np_random.integers(*self._seed_range))
        density = str(opts.get("density", self.density))
        if density == DENSITY_MIXED:
            density = DENSITIES[int(np.random.default_rng([ep_seed, 7]).integers(3))]
        given = opts.get("world")
        noise_draw = opts.get("noise_draw", 0)
        integer = isinstance(noise_draw, (int, np.integer)) and not isinstance(noise_draw, bool)
        if not integer or noise_draw < 0:
            raise ConfigError(f"reset option noise_draw must be an int >= 0, got {noise_draw!r}")
        for attempt in range(self.config.max_reset_attempts):
            world = (
                given if isinstance(given, World) else self._draw_world(density, ep_seed, attempt)
            )
            self._start(world, ep_seed, int(noise_draw))
            if self._decision.any_reachable or isinstance(given, World):
                break
        return self._obs(), self._info()

    def step(self, action: int | np.integer) -> StepResult:
        """Go to the frontier in slot ``action`` (see the module docstring for the rules)."""
        dec = self._decision
        a = int(action)
        if not (0 <= a < dec.index.shape[0]) or not dec.action_mask[a]:
            return self._no_move(self.config.invalid_action_penalty, invalid=True)
        return self.step_frontier(int(dec.index[a]))

    def action_masks(self) -> npt.NDArray[np.bool_]:
        """(K,) bool, True where the slot holds a choosable frontier (sb3-contrib)."""
        return self._decision.action_mask.copy()

    def render(self) -> npt.NDArray[np.uint8] | None:
        """A top view (rows = +y up): free white, occupied black, unknown grey, path red."""
        if self.render_mode != "rgb_array":
            return None
        states = self._decision.states
        img = np.full((*states.shape, 3), 128, dtype=np.uint8)
        img[states == 0] = 255
        img[states == 1] = 0
        pts = np.asarray(self.episode.trajectory, dtype=np.float64).reshape(-1, 2)
        rows, cols = self.grid_spec.world_to_cell(pts[:, 0], pts[:, 1])
        inside = self.grid_spec.contains_cell(rows, cols)
        img[rows[inside], cols[inside]] = (220, 30, 30)
        return np.ascontiguousarray(img[::-1])

    # ------------------------------------------------------------------ evaluator API

    @property
    def episode(self) -> Episode:
        """The running episode's state (raises before the first reset)."""
        if self._ep is None:
            raise gym.error.ResetNeeded("call reset() first")
        return self._ep

    @property
    def _decision(self) -> Decision:
        if self._dec is None:
            raise gym.error.ResetNeeded("call reset() first")
        return self._dec

    @property
    def world(self) -> World:
        """The episode's world."""
        return self.episode.world

    @property
    def grid_spec(self) -> GridSpec:
        """Geometry of the map (``spec`` is gymnasium's ``EnvSpec``)."""
        return self.episode.grid.spec

    @property
    def pose(self) -> Pose:
        """The drone's pose, ENU, m."""
        return self.episode.pose

    @property
    def frontiers(self) -> list[Frontier]:
        """The candidates of the current decision (reachable ones only in ``default``)."""
        return list(self._decision.candidates)

    @property
    def has_reachable_frontier(self) -> bool:
        """False once the episode has terminated (no reachable frontier left)."""
        return self._decision.any_reachable

    def grid_states(self) -> npt.NDArray[np.int8]:
        """A copy of the current cell states (int8, -1/0/1)."""
        return self._decision.states.copy()

    def true_occupied(self) -> npt.NDArray[np.bool_]:
        """The world's poles rasterised on the map grid (for the omniscient reference)."""
        ep = self.episode
        if ep.true_occupied is None:
            ep.true_occupied = true_occupancy(ep.world, ep.grid.spec)
        return ep.true_occupied

    def selection_context(self, rng: np.random.Generator) -> SelectionContext:
        """The context a flight-stack selector decides on, for ``step_selection``.

        Candidates that failed since the last move (``paper`` profile) are left out, so a
        heuristic never retries the same unreachable frontier (the reference removes only
        the latest failure and can cycle between two, reference_spec.md 7).
        """
        dec, ep = self._decision, self.episode
        self._ctx_index = [i for i, f in enumerate(dec.candidates) if f.goal_cell not in ep.failed]
        return SelectionContext(
            states=dec.states,
            spec=self.grid_spec,
            frontiers=[dec.candidates[i] for i in self._ctx_index],
            pose=ep.pose,
            rng=rng,
            traversable=dec.traversable,
            sensor_range_m=self.config.sensor_range_m,
            planner=self.config.planner,
            true_occupied=self.true_occupied(),
        )

    def step_selection(self, index: int) -> StepResult:
        """Step to frontier ``index`` of the last ``selection_context``."""
        if not 0 <= index < len(self._ctx_index):
            raise ConfigError(f"selection index {index} out of range {len(self._ctx_index)}")
        return self.step_frontier(self._ctx_index[index])

    def run_selector(self, selector: FrontierSelector, rng: np.random.Generator) -> StepResult:
        """One decision by a flight-stack selector: build the context, select, step."""
        return self.step_selection(selector.select(self.selection_context(rng)))

    def step_frontier(self, j: int) -> StepResult:
        """Go to candidate ``j`` of ``frontiers`` (may exceed the K observation slots)."""
        dec, ep = self._decision, self.episode
        if not 0 <= j < len(dec.candidates):
            return self._no_move(self.config.invalid_action_penalty, invalid=True)
        goal = dec.candidates[j]
        moved = plan_standoff_move(dec, ep, goal, self.config)
        end_xy = goal.goal_xy if moved is None else (float(moved[0][-1, 0]), float(moved[0][-1, 1]))
        try:
            points, length_m = moved if moved is not None else plan_move(dec, ep, goal, self.config)
        except NoPathFound:
            ep.failed.add(goal.goal_cell)
            return self._no_move(self.config.unreachable_penalty, unreachable=True)
        points, length_m, end_xy = self._fly_route(points, length_m, end_xy, goal.goal_xy)
        ep.move_to(end_xy, points, length_m)
        self._scan_and_observe()
        reward = -length_m / self.config.reward_scale_m
        return self._obs(), reward, self._terminated(), self._truncated(), self._info(length_m)

    def _fly_route(
        self,
        points: npt.NDArray[np.float64],
        length_m: float,
        end_xy: tuple[float, float],
        goal_xy: tuple[float, float],
    ) -> tuple[npt.NDArray[np.float64], float, tuple[float, float]]:
        """Read the route beams along a move, and stop it where its goal is seen.

        Every ``route_spacing_m`` of the path the ``route_beams`` are read at the episode's
        heading and fused; every ``route_check_m``, with ``route_seen_radius_m`` set, the
        move ends there once no frontier cell is left near the goal (the flight's
        ``FLY --SEEN--> SPIN_SCAN``). Returns the points flown, their length (m, in the
        profile's measure, prorated) and where the move ends.
        """
        cfg, ep = self.config, self.episode
        if self._route_lidar is None or points.shape[0] < 2:
            return points, length_m, end_xy
        seg = np.hypot(*np.diff(points, axis=0).T)
        cum = np.concatenate([[0.0], np.cumsum(seg)])
        total = float(cum[-1])
        check_every = max(1, round(cfg.route_check_m / cfg.route_spacing_m))
        spec = ep.grid.spec
        for k, s_m in enumerate(np.arange(cfg.route_spacing_m, total, cfg.route_spacing_m), 1):
            i = min(int(np.searchsorted(cum, s_m, side="right")) - 1, seg.size - 1)
            f = (s_m - cum[i]) / seg[i] if seg[i] > 0.0 else 0.0
            x, y = points[i] + f * (points[i + 1] - points[i])
            pose = Pose(float(x), float(y), ep.pose.z, ep.heading_rad)
            ep.grid.integrate(self._route_lidar.scan(ep.world, pose, ep.rng), pose)
            if (
                cfg.route_seen_radius_m > 0.0
                and k % check_every == 0
                and not frontier_cells_near(
                    ep.grid.states(),
                    spec,
                    goal_xy,
                    cfg.route_seen_radius_m,
                    cfg.frontier.obstacle_clearance_m,
                )
            ):
                flown = np.vstack([points[: i + 1], [[x, y]]])
                return flown, length_m * s_m / total, (float(x), float(y))
        return points, length_m, end_xy

    def step_to_cell(
        self, cell: tuple[int, int], traversable: npt.NDArray[np.bool_] | None = None
    ) -> StepResult:
        """Fly to any cell, planning on ``traversable`` (the known map's when None).

        This is the omniscient reference's move (it plans on the true world and stops at
        its own viewpoints, not at frontiers); agents and selectors use ``step``.
        """
        dec, ep = self._decision, self.episode
        trav = dec.traversable if traversable is None else traversable
        target = (int(cell[0]), int(cell[1]))
        try:
            if target == dec.robot_cell:
                raise NoPathFound("already there")
            cells = astar(
                trav,
                dec.robot_cell,
                target,
                uniform_cost=self.config.planner.uniform_cost,
                allow_corner_cutting=self.config.planner.allow_corner_cutting,
            )
        except NoPathFound:
            return self._no_move(self.config.unreachable_penalty, unreachable=True)
        points, length_m = path_points(cells, self.grid_spec, self.config)
        ep.move_to(self.grid_spec.center_of(*target), points, length_m)
        self._scan_and_observe()
        reward = -length_m / self.config.reward_scale_m
        return self._obs(), reward, self._terminated(), self._truncated(), self._info(length_m)

    # ------------------------------------------------------------------ internals

    def _draw_world(self, density: str, ep_seed: int, attempt: int) -> World:
        seed = (
            ep_seed
            if attempt == 0
            else int(np.random.default_rng([ep_seed, attempt]).integers(2**31 - 1))
        )
        return world_for_seed(self.config.world, density, seed)

    def _start(self, world: World, ep_seed: int, noise_draw: int = 0) -> None:
        grid = OccupancyGrid(world.grid_spec(self.config.resolution_m), self.config.mapper)
        stream = [ep_seed, 1] if noise_draw == 0 else [ep_seed, 1, noise_draw]
        sensor_rng = np.random.default_rng(stream)
        self._ep = Episode(
            world=world,
            grid=grid,
            pose=world.start,
            seed=ep_seed,
            rng=sensor_rng,
            heading_rad=world.start.yaw,
        )
        self._scan_and_observe()

    def _scan_and_observe(self) -> None:
        ep = self.episode
        for _ in range(self.config.scans_per_stop):
            scan = self._lidar.scan(ep.world, ep.pose, ep.rng, timestamp_s=float(ep.steps))
            ep.grid.integrate(scan, ep.pose)
        ep.heading_rad += self.config.route_turn_rad  # the flight's spin at each stop
        self._dec = observe(ep, self.config)
        ep.record_coverage(ep.grid.known_fraction())

    def _no_move(
        self, penalty: float, *, invalid: bool = False, unreachable: bool = False
    ) -> StepResult:
        ep = self.episode
        ep.steps += 1
        ep.failed_steps += 1
        info = self._info(0.0)
        info["invalid_action"] = invalid
        info["unreachable"] = unreachable
        return self._obs(), float(penalty), self._terminated(), self._truncated(), info

    def _terminated(self) -> bool:
        return not self._decision.any_reachable

    def _truncated(self) -> bool:
        return not self._terminated() and self.episode.steps >= self.config.max_steps

    def _obs(self) -> ObsDict:
        dec = self._decision
        # Fresh arrays every call: a no-move step must not alias the previous observation.
        return {
            "map": dec.observation.map_u8.copy(),
            "frontiers": dec.observation.features.copy(),
            "mask": dec.action_mask.astype(np.uint8),
        }

    def _info(self, step_length_m: float = 0.0) -> dict[str, Any]:
        ep, dec = self.episode, self._decision
        return {
            "path_length_m": float(step_length_m),
            "total_path_m": float(ep.path_m),
            "known_fraction": float(ep.coverage[-1][1]) if ep.coverage else 0.0,
            "steps": ep.steps,
            "failed_steps": ep.failed_steps,
            "trajectory": list(ep.trajectory),
            "n_frontiers": len(dec.candidates),
            "n_reachable": int(dec.reachable.sum()),
            "seed": ep.seed,
            "world_seed": ep.world.seed,
            "density": ep.world.density,
            "n_poles": ep.world.n_poles,
            "invalid_action": False,
            "unreachable": False,
            "pose_xy": (ep.pose.x, ep.pose.y),
        }


def reward_to_metres(reward: float, arena_side_m: float) -> float:
    """Invert Eq. 2: the path length (m) a step reward stands for."""
    return -reward * math.sqrt(2.0) * arena_side_m
