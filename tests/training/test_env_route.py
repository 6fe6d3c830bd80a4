"""The env's flight-like moves: the flown length, readings on the way, the stop when seen.

``EnvConfig.path_measure``, ``route_beams``, ``route_turn_rad`` and ``route_seen_radius_m``
model what a flight does between two decisions (issue 19); all are off in every profile
unless set, so these cases switch them on by hand.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from flightstack.core.errors import ConfigError
from flightstack.mapping import CellState
from flightstack.planning import path_length_cells
from training.env import FrontierSelectionEnv
from training.profiles import EnvConfig

pytestmark = pytest.mark.training

TURN = 1.74


def _env(**overrides: object) -> FrontierSelectionEnv:
    env = FrontierSelectionEnv(profile="arena", config=EnvConfig.for_profile("arena", **overrides))
    env.reset(seed=3)
    return env


def test_the_flown_measure_counts_the_line_of_sight_waypoints() -> None:
    cells_env, flown_env = _env(), _env(path_measure="flown")
    start = (flown_env.pose.x, flown_env.pose.y)
    _o, _r, _t, _tr, cells_info = cells_env.step(0)
    _o, _r, _t, _tr, flown_info = flown_env.step(0)
    flown_pts = np.asarray(flown_env.episode.trajectory)
    # Same goal, same stop; the flown path is the polyline of the shortcut's waypoints,
    # starting where the robot stood, and no longer than the cell path.
    assert (flown_env.pose.x, flown_env.pose.y) == pytest.approx(
        (cells_env.pose.x, cells_env.pose.y)
    )
    assert flown_info["path_length_m"] == pytest.approx(path_length_cells(flown_pts))
    assert flown_pts[0] == pytest.approx(start)
    assert flown_info["path_length_m"] <= cells_info["path_length_m"] + 1e-9
    cell_pts = np.asarray(cells_env.episode.trajectory)
    assert len(flown_pts) <= len(cell_pts)


def test_route_beams_map_along_the_way_at_the_heading_and_turn_at_each_stop() -> None:
    env = _env(route_beams=4, route_turn_rad=TURN)
    ep = env.episode
    assert ep.heading_rad == pytest.approx(ep.world.start.yaw + TURN)  # the first stop's spin
    before = ep.grid.states().copy()
    # A straight 1.5 m leg from the robot: the beams read every route_spacing_m.
    x0, y0 = ep.pose.x, ep.pose.y
    heading = ep.heading_rad
    along = np.array([math.cos(heading), math.sin(heading)])
    points = np.array([[x0, y0], [x0 + 1.5 * along[0], y0 + 1.5 * along[1]]])
    points = np.clip(points, -2.4, 2.4)
    total = path_length_cells(points)
    flown, length, end = env._fly_route(points, total, tuple(points[-1]), tuple(points[-1]))
    assert length == pytest.approx(total)  # no seen-stop asked: flown to the end
    assert end == pytest.approx(tuple(points[-1]))
    assert flown.shape == points.shape
    newly = (before == CellState.UNKNOWN) & (ep.grid.states() != CellState.UNKNOWN)
    assert np.count_nonzero(newly) > 10  # the beams mapped cells on the way
    env.step(0)
    assert env.episode.heading_rad == pytest.approx(heading + TURN)


def test_a_move_stops_where_its_goal_is_seen_on_the_way() -> None:
    env = _env(route_beams=4, route_turn_rad=TURN, route_seen_radius_m=0.5)
    cfg = env.config
    ep = env.episode
    # A goal on the robot's own cell, already mapped all round: seen at the first check.
    here = (ep.pose.x, ep.pose.y)
    points = np.array([here, (here[0] + 0.01, here[1] + 1.0)])
    points = np.clip(points, -2.4, 2.4)
    total = path_length_cells(points)
    flown, length, end = env._fly_route(points, 7.0, tuple(points[-1]), here)
    first_check = cfg.route_spacing_m * round(cfg.route_check_m / cfg.route_spacing_m)
    assert length == pytest.approx(7.0 * first_check / total)  # prorated to the stop
    assert math.dist(end, points[0]) == pytest.approx(first_check, abs=1e-9)
    assert flown[-1] == pytest.approx(end)
    # Off (radius 0): the same move flies to its end.
    plain = _env(route_beams=4, route_turn_rad=TURN)
    _f, length, end = plain._fly_route(points, 7.0, tuple(points[-1]), here)
    assert length == 7.0
    assert end == pytest.approx(tuple(points[-1]))


def test_the_profiles_keep_the_references_move() -> None:
    for profile in ("paper", "default", "arena"):
        cfg = EnvConfig.for_profile(profile)
        assert (cfg.path_measure, cfg.route_beams, cfg.route_seen_radius_m) == ("cells", 0, 0.0)
    cells = np.array([[0, 0], [1, 1], [2, 1]])
    assert path_length_cells(cells) == pytest.approx(math.sqrt(2) + 1)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("path_measure", "metres"),
        ("route_beams", -1),
        ("route_spacing_m", 0.0),
        ("route_check_m", float("nan")),
        ("route_seen_radius_m", -0.5),
        ("route_turn_rad", float("inf")),
    ],
)
def test_route_settings_are_validated(field: str, value: object) -> None:
    with pytest.raises(ConfigError, match=field):
        EnvConfig.for_profile("arena", **{field: value})
