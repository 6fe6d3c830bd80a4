"""plan(): world points in, metric path out, clear failures."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flightstack.core.errors import InvalidInput, NoPathFound
from flightstack.core.types import GridSpec
from flightstack.mapping import CellState
from flightstack.planning import Path, PlannerConfig, plan, traversable_mask

UNK, FREE, OCC = int(CellState.UNKNOWN), int(CellState.FREE), int(CellState.OCCUPIED)


@pytest.fixture
def open_map() -> tuple[np.ndarray, GridSpec]:
    spec = GridSpec(-1.0, -1.0, 0.1, 20, 30)  # x in [-1, 2), y in [-1, 1)
    return np.zeros(spec.shape, dtype=np.int8), spec


def test_path_fields_and_metric_length(open_map) -> None:
    states, spec = open_map
    path = plan(states, spec, (-0.95, -0.95), (-0.55, -0.75), PlannerConfig())
    assert isinstance(path, Path)
    assert path.cells[0].tolist() == [0, 0]
    assert path.cells[-1].tolist() == [2, 4]
    np.testing.assert_allclose(path.points_xy[0], [-0.95, -0.95])
    np.testing.assert_allclose(path.points_xy[-1], [-0.55, -0.75])
    assert path.length_m == pytest.approx(0.1 * (2 + 2 * math.sqrt(2)))
    seg = np.hypot(*np.diff(path.points_xy, axis=0).T).sum()
    assert path.length_m == pytest.approx(seg)


def test_same_cell_gives_a_zero_length_path(open_map) -> None:
    states, spec = open_map
    path = plan(states, spec, (0.01, 0.01), (0.09, 0.02), PlannerConfig())
    assert path.cells.shape == (1, 2)
    assert path.length_m == 0.0


def test_uniform_cost_reports_metric_length() -> None:
    free = np.array(
        [
            [1, 1, 1, 1, 0, 0, 1],
            [1, 0, 1, 1, 1, 1, 1],
            [0, 1, 1, 1, 1, 1, 1],
            [0, 1, 0, 0, 1, 1, 1],
            [1, 1, 1, 1, 1, 0, 1],
            [0, 0, 1, 1, 1, 1, 1],
            [1, 1, 1, 1, 1, 1, 1],
        ],
        dtype=bool,
    )
    states = np.where(free, FREE, OCC).astype(np.int8)
    spec = GridSpec(0.0, 0.0, 0.1, 7, 7)
    start, goal = spec.center_of(0, 0), spec.center_of(5, 2)
    metric = plan(states, spec, start, goal, PlannerConfig(robot_radius_m=0.0))
    steps = PlannerConfig(robot_radius_m=0.0, uniform_cost=True)
    uniform = plan(states, spec, start, goal, steps)
    assert (len(metric.cells), metric.length_m) == (10, pytest.approx(0.9))
    assert (len(uniform.cells), uniform.length_m) == (9, pytest.approx(0.5 + 0.3 * math.sqrt(2)))


def test_blocked_goal_names_the_cell_and_reason(open_map) -> None:
    states, spec = open_map
    states[10, 10] = OCC
    states[15, 25] = UNK
    config = PlannerConfig(robot_radius_m=0.2)
    with pytest.raises(NoPathFound, match=r"cell \(10, 10\)\) is blocked: it is occupied"):
        plan(states, spec, (-0.95, -0.95), spec.center_of(10, 10), config)
    with pytest.raises(NoPathFound, match=r"cell \(10, 12\)\) is blocked: it is within the robot"):
        plan(states, spec, (-0.95, -0.95), spec.center_of(10, 12), config)
    with pytest.raises(NoPathFound, match=r"cell \(15, 25\)\) is blocked: it is unknown"):
        plan(states, spec, (-0.95, -0.95), spec.center_of(15, 25), config)


def test_disconnected_goal_raises(open_map) -> None:
    states, spec = open_map
    states[:, 15] = OCC
    with pytest.raises(NoPathFound, match=r"no path to goal point \(1\.5, 0\.0\)"):
        plan(states, spec, (-0.95, -0.95), (1.5, 0.0), PlannerConfig())


def test_points_outside_the_grid(open_map) -> None:
    states, spec = open_map
    with pytest.raises(NoPathFound, match=r"goal point \(5\.0, 0\.0\) m is outside"):
        plan(states, spec, (0.0, 0.0), (5.0, 0.0), PlannerConfig())
    with pytest.raises(InvalidInput, match=r"start point \(-1\.5, 0\.0\) m is outside"):
        plan(states, spec, (-1.5, 0.0), (0.0, 0.0), PlannerConfig())


def test_precomputed_traversable_is_used(open_map) -> None:
    states, spec = open_map
    config = PlannerConfig()
    trav = traversable_mask(states, spec, config)
    trav[:, 15] = False
    trav[0, 15] = True
    path = plan(states, spec, (-0.95, -0.05), (1.5, -0.05), config, traversable=trav)
    assert [0, 15] in path.cells.tolist()
    assert not path.cells.flags.writeable
    assert not path.points_xy.flags.writeable
    with pytest.raises(NoPathFound, match="free but not traversable in the given mask"):
        plan(states, spec, (-0.95, -0.05), spec.center_of(5, 15), config, traversable=trav)
    with pytest.raises(InvalidInput, match="traversable shape"):
        plan(states, spec, (0.0, 0.0), (0.5, 0.0), config, traversable=trav[:, :5])


def test_robot_inside_inflation_ring_can_leave(open_map) -> None:
    states, spec = open_map
    states[10, 10] = OCC
    config = PlannerConfig(robot_radius_m=0.3)
    start = spec.center_of(10, 11)  # one cell from the obstacle
    path = plan(states, spec, start, spec.center_of(10, 25), config)
    clear = np.hypot(path.cells[:, 0] - 10, path.cells[:, 1] - 10)
    inside = clear <= 3.0
    assert inside[0]
    assert not inside[-1]
    assert np.all(np.diff(clear[: np.argmin(inside)]) > 0), "moves away until out of the ring"
    assert not inside[np.argmin(inside) :].any(), "never re-enters the ring"


def test_paper_profile_cuts_corners(open_map) -> None:
    states, spec = open_map
    states[1, 0] = OCC
    states[0, 1] = OCC
    goal = spec.center_of(1, 1)
    with pytest.raises(NoPathFound):
        plan(states, spec, spec.center_of(0, 0), goal, PlannerConfig(robot_radius_m=0.0))
    path = plan(states, spec, spec.center_of(0, 0), goal, PlannerConfig.for_profile("paper"))
    assert path.cells.tolist() == [[0, 0], [1, 1]]
