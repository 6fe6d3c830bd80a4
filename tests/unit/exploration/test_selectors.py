"""Frontier selectors, visibility and tours on hand-made grids with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flightstack.core.errors import ConfigError, InvalidInput, PolicyError
from flightstack.core.types import Frontier, GridSpec, Pose
from flightstack.exploration.cover import SetSystem
from flightstack.exploration.omniscient import (
    OmniscientConfig,
    OmniscientSelector,
    plan_coverage_tour,
)
from flightstack.exploration.reference_selectors import reference_ig
from flightstack.exploration.selectors import (
    DetourRule,
    FrontierSelector,
    HybridSelector,
    InformationGainSelector,
    NearestPathSelector,
    NearestSelector,
    RandomSelector,
    SelectionContext,
    best_scored,
    euclidean_distances_m,
    hybrid_scores,
    information_gain,
    planned_distance_m,
)
from flightstack.exploration.tare import TareConfig, TareLocalSelector
from flightstack.exploration.tour import solve_open_tour, tour_cost
from flightstack.exploration.visibility import count_visible, make_kernel, visible_mask
from flightstack.planning import PlannerConfig, distance_field
from flightstack.policy.registry import SELECTOR_NAMES, make_selector

RES = 0.1
PLANNER = PlannerConfig(robot_radius_m=0.0)


def _spec(n: int) -> GridSpec:
    return GridSpec(0.0, 0.0, RES, n, n)


def _frontier(spec: GridSpec, cell: tuple[int, int]) -> Frontier:
    xy = spec.center_of(*cell)
    return Frontier(goal_cell=cell, goal_xy=xy, centroid_xy=xy, size_cells=10)


def _ctx(
    states: np.ndarray,
    cells: list[tuple[int, int]],
    robot: tuple[int, int],
    *,
    sensor_range_m: float = 1.0,
    seed: int = 0,
    true_occupied: np.ndarray | None = None,
) -> SelectionContext:
    spec = _spec(states.shape[0])
    x, y = spec.center_of(*robot)
    return SelectionContext(
        states=states.astype(np.int8),
        spec=spec,
        frontiers=[_frontier(spec, c) for c in cells],
        pose=Pose(x, y),
        rng=np.random.default_rng(seed),
        sensor_range_m=sensor_range_m,
        planner=PLANNER,
        true_occupied=true_occupied,
    )


# ----------------------------------------------------------------------------- visibility


def test_kernel_parents_precede_children_and_stay_in_disc() -> None:
    k = make_kernel(1.5, RES)
    assert k.parent[0] == -1
    assert np.all(k.parent[1:] < np.arange(1, k.size))
    assert np.all((k.offsets**2).sum(axis=1) <= 15**2)
    # Every parent is one Chebyshev step closer to the centre.
    cheb = np.abs(k.offsets).max(axis=1)
    assert np.all(cheb[k.parent[1:]] == cheb[1:] - 1)


def test_wall_casts_a_shadow_but_is_itself_visible() -> None:
    blocked = np.zeros((41, 41), dtype=bool)
    blocked[20, 10:31] = True  # a wall across the row below the viewpoint
    vis = visible_mask(blocked, (10, 20), make_kernel(1.5, RES))
    assert vis[20, 20]  # the hit surface
    assert not vis[21:, 20].any()  # everything behind it
    assert vis[19, 20]
    assert vis[10, 5]


def test_count_visible_counts_only_targets_in_range() -> None:
    blocked = np.zeros((31, 31), dtype=bool)
    target = np.zeros((31, 31), dtype=bool)
    target[15, 25] = True  # 1.0 m away: inside a 1.0 m range
    target[15, 27] = True  # 1.2 m away: outside
    counts = count_visible(blocked, target, [(15, 15), (0, 0)], make_kernel(1.0, RES))
    assert counts.tolist() == [1, 0]


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_more_obstacles_never_reveal_more(seed: int) -> None:
    rng = np.random.default_rng(seed)
    blocked = rng.random((40, 40)) < 0.05
    more = blocked | (rng.random((40, 40)) < 0.05)
    target = np.ones((40, 40), dtype=bool)
    cells = rng.integers(0, 40, size=(5, 2))
    k = make_kernel(1.2, RES)
    assert np.all(count_visible(more, target, cells, k) <= count_visible(blocked, target, cells, k))


# ----------------------------------------------------------------------------- tours


def test_open_tour_on_a_line_visits_in_order() -> None:
    xs = np.array([0.0, 5.0, 1.0, 3.0, 2.0, 4.0])
    cost = np.abs(xs[:, None] - xs[None, :])
    order = solve_open_tour(cost)
    assert order[0] == 0
    assert xs[order].tolist() == sorted(xs.tolist())
    assert tour_cost(cost, order) == pytest.approx(5.0)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(2, 12))
def test_open_tour_is_a_permutation_no_worse_than_nearest_neighbour(seed: int, n: int) -> None:
    pts = np.random.default_rng(seed).random((n, 2))
    cost = np.hypot(*(pts[:, None, :] - pts[None, :, :]).transpose(2, 0, 1))
    order = solve_open_tour(cost)
    assert order[0] == 0
    assert sorted(order.tolist()) == list(range(n))
    assert tour_cost(cost, order) <= tour_cost(cost, solve_open_tour(cost, max_rounds=0)) + 1e-9


def test_greedy_cover_takes_the_biggest_gain_until_enough_is_covered() -> None:
    sets = [[0, 1, 2, 3], [3, 4], [4, 5], [5]]
    indptr = np.cumsum([0] + [len(x) for x in sets])
    system = SetSystem(indptr, np.concatenate(sets).astype(np.int64), 6)
    cover = system.cover(need=6)
    assert cover.chosen.tolist() == [0, 2]
    assert cover.step.tolist() == [0, 0, 0, 0, 1, 1]
    assert cover.covered == 6
    pre = np.array([True, True, True, False, False, False])
    assert system.cover(need=6, covered0=pre).chosen.tolist()[0] == 1  # ties: lowest index
    second = system.cover(need=6, rcl_size=2, draws=np.full(4, 0.99))
    assert second.chosen.tolist()[0] == 1  # the runner-up of the restricted list
    assert system.cover(need=6, min_gain=3).chosen.tolist() == [0]


# ----------------------------------------------------------------------------- selectors


def test_nearest_picks_the_euclidean_nearest_and_breaks_ties_low() -> None:
    states = np.zeros((50, 50))
    ctx = _ctx(states, [(10, 40), (20, 22), (40, 40), (20, 18)], robot=(20, 20))
    assert NearestSelector().select(ctx) == 1  # (20, 22) and (20, 18) tie: lowest index
    assert euclidean_distances_m(ctx)[1] == pytest.approx(0.2)


def test_nearest_path_goes_around_a_wall() -> None:
    states = np.zeros((50, 50))
    states[5:45, 25] = 1  # a wall between the robot and the Euclidean-nearest frontier
    ctx = _ctx(states, [(25, 30), (25, 10)], robot=(25, 22))
    assert NearestSelector().select(ctx) == 0
    assert NearestPathSelector().select(ctx) == 1


def test_random_is_uniform_and_reproducible() -> None:
    states = np.zeros((20, 20))
    cells = [(2, 2), (5, 5), (9, 9), (15, 15)]
    picks = [RandomSelector().select(_ctx(states, cells, (0, 0), seed=s)) for s in range(400)]
    again = [RandomSelector().select(_ctx(states, cells, (0, 0), seed=s)) for s in range(400)]
    assert picks == again
    counts = np.bincount(picks, minlength=4)
    assert counts.min() > 60  # about 100 each


def test_ig_counts_only_visible_unknown_cells() -> None:
    states = np.zeros((60, 60))
    # Pocket A: unknown cells sealed behind a ring of occupied cells (occluded).
    states[8:19, 8:19] = 1
    states[10:17, 10:17] = -1
    # Pocket B: the same unknown block in the open.
    states[40:47, 40:47] = -1
    ctx = _ctx(states, [(13, 22), (43, 35)], robot=(30, 30), sensor_range_m=1.5)
    ig = information_gain(ctx)
    assert ig[0] == 0  # the sealed pocket scores zero
    assert ig[1] == 49  # all 7x7 unknown cells are in range and in view
    assert InformationGainSelector().select(ctx) == 1


def test_hybrid_weights_trade_as_eq7() -> None:
    states = np.zeros((80, 80))
    states[60:80, 60:80] = -1  # lots of unknown near the far frontier
    states[30:33, 18:20] = -1  # a little unknown near the close one
    cells = [(31, 22), (58, 58)]
    ctx = _ctx(states, cells, robot=(30, 30), sensor_range_m=1.5)
    ig = information_gain(ctx).astype(float)
    d = euclidean_distances_m(ctx)
    for alpha in (0.25, 0.5, 0.75):
        expected = alpha * ig / ig.max() - (1 - alpha) * d / d.max()
        np.testing.assert_allclose(hybrid_scores(ctx, alpha), expected)
    assert ig[1] > ig[0] > 0
    assert d[1] > d[0]
    assert HybridSelector(alpha=0.25).select(ctx) == 0  # distance dominates
    assert HybridSelector(alpha=1.0).select(ctx) == 1  # pure IG
    assert HybridSelector(alpha=0.0).select(ctx) == 0  # pure distance
    assert HybridSelector(alpha=0.75).name == "hybrid75"


def test_hybrid_survives_zero_maxima() -> None:
    ctx = _ctx(np.zeros((30, 30)), [(5, 5), (10, 10)], robot=(10, 10))
    assert np.isfinite(hybrid_scores(ctx, 0.5)).all()
    assert HybridSelector(alpha=0.5).select(ctx) == 1


def test_selectors_refuse_an_empty_frontier_list() -> None:
    ctx = _ctx(np.zeros((10, 10)), [], robot=(5, 5))
    with pytest.raises(InvalidInput):
        NearestSelector().select(ctx)


def test_context_refuses_mismatched_arrays() -> None:
    spec = _spec(10)
    with pytest.raises(InvalidInput):
        SelectionContext(
            states=np.zeros((10, 10), np.int8),
            spec=spec,
            frontiers=[],
            pose=Pose(0.5, 0.5),
            rng=np.random.default_rng(0),
            traversable=np.ones((9, 10), bool),
        )


# ----------------------------------------------------------------------------- TARE


def _tare_world() -> tuple[np.ndarray, list[tuple[int, int]]]:
    states = np.full((80, 80), -1)
    states[20:60, 20:60] = 0  # the known square around the robot
    states[38:42, 45:48] = 1  # one pole
    cells = [(20, 40), (59, 40), (40, 20), (40, 59)]
    return states, cells


def test_tare_tour_visits_its_selected_viewpoints() -> None:
    states, cells = _tare_world()
    ctx = _ctx(states, cells, robot=(40, 40), sensor_range_m=1.5)
    sel = TareLocalSelector(TareConfig(window_half_m=3.5, n_samples=80))
    plan = sel.plan(ctx)
    assert plan is not None
    assert tuple(plan.tour_cells[0]) == ctx.robot_cell
    np.testing.assert_array_equal(plan.tour_cells[1:], plan.viewpoints)
    assert len({tuple(v) for v in plan.viewpoints}) == len(plan.viewpoints)
    # The tour length is the sum of planner distances between consecutive stops.
    legs = 0.0
    for a, b in zip(plan.tour_cells[:-1], plan.tour_cells[1:], strict=True):
        legs += distance_field(ctx.traversable_mask, tuple(a))[tuple(b)] * RES
    assert plan.tour_length_m == pytest.approx(legs, rel=1e-6)
    assert plan.covered_fraction >= 0.95
    # The chosen frontier is the one nearest the first stop.
    first = np.array(ctx.spec.center_of(*plan.viewpoints[0]))
    d = np.hypot(*(ctx.goals_xy - first).T)
    assert sel.select(_ctx(states, cells, robot=(40, 40), sensor_range_m=1.5)) == int(np.argmin(d))


def test_tare_falls_back_to_nearest_path_when_nothing_is_unseen_locally() -> None:
    states = np.zeros((100, 100))
    states[:, 95:] = -1  # unknown only far away, outside a 2 m window
    ctx = _ctx(states, [(50, 94), (10, 94)], robot=(50, 20), sensor_range_m=1.0)
    sel = TareLocalSelector(TareConfig(window_half_m=2.0))
    assert sel.plan(ctx) is None
    assert sel.select(ctx) == 0


# ----------------------------------------------------------------------------- omniscient


def test_omniscient_tour_covers_the_true_world() -> None:
    true_occ = np.zeros((60, 60), dtype=bool)
    true_occ[28:32, 10:50] = True  # a long wall: the tour must see both sides
    tour = plan_coverage_tour(
        true_occ, _spec(60), (10, 10), PLANNER, 1.5, OmniscientConfig(min_gain_cells=1)
    )
    assert tour.covered_fraction >= 0.995
    assert tour.viewpoints.shape[0] == len(tour.assigned) == tour.fields.shape[0] >= 2
    assert (tour.viewpoints[:, 0] > 31).any()  # some viewpoint lies beyond the wall
    assert math.isfinite(tour.length_m)
    assert tour.length_m > 0


def test_omniscient_needs_the_true_world_and_heads_along_its_tour() -> None:
    states = np.full((60, 60), -1)
    states[0:20, 0:20] = 0
    cells = [(19, 5), (5, 19)]
    with pytest.raises(InvalidInput):
        OmniscientSelector(OmniscientConfig()).select(_ctx(states, cells, robot=(10, 10)))
    true_occ = np.zeros((60, 60), dtype=bool)
    true_occ[20:60, 21:23] = True  # the world beyond row 20 is a narrow corridor strip
    ctx = _ctx(states, cells, robot=(10, 10), sensor_range_m=1.5, true_occupied=true_occ)
    sel = OmniscientSelector(OmniscientConfig())
    choice = sel.select(ctx)
    assert choice in (0, 1)
    assert sel.select(ctx) == choice  # stateless given the map


# ----------------------------------------------------------------------------- reference code


def test_reference_ig_reads_the_swapped_location_without_line_of_sight() -> None:
    states = np.zeros((200, 200))
    states[5:16, 35:46] = -1  # an unknown block around (row 10, col 40)
    states[9:12, 30:50] = 1  # an occupied bar: the reference ignores occlusion
    ctx = _ctx(states, [(40, 10), (10, 40)], robot=(100, 100))
    ig = reference_ig(ctx)
    assert ig[0] > 0.2  # read at (10, 40): the block
    assert ig[1] == 0.0  # read at (40, 10): nothing unknown there
    assert make_selector("ig_ref").select(ctx) == 0


def test_reference_tare_is_hybrid25_with_a_6m_bonus() -> None:
    states = np.zeros((200, 200))
    states[150:200, 150:200] = -1
    cells = [(120, 120), (20, 20), (175, 175)]  # 2.8 m, 11.3 m and 10.6 m from the robot
    ctx = _ctx(states, cells, robot=(100, 100))
    hybrid = make_selector("hybrid25_ref")
    tare = make_selector("tare_ref")
    d = euclidean_distances_m(ctx) / RES / (math.sqrt(2) * 200)
    np.testing.assert_allclose(hybrid.scores(ctx), 0.25 * reference_ig(ctx) - 0.75 * d)
    np.testing.assert_allclose(tare.scores(ctx) - hybrid.scores(ctx), [10_000.0, 0.0, 0.0])
    assert tare.select(ctx) == 0
    assert make_selector("hybrid75_ref").select(ctx) == 2  # IG weighs more


# ----------------------------------------------------------------------------- registry


@pytest.mark.parametrize("name", [n for n in SELECTOR_NAMES if n != "policy"])
def test_registry_builds_every_method(name: str) -> None:
    sel = make_selector(name)
    assert isinstance(sel, FrontierSelector)
    assert sel.name == name
    states, cells = _tare_world()
    true_occ = np.zeros((80, 80), dtype=bool)
    ctx = _ctx(states, cells, robot=(40, 40), sensor_range_m=1.5, true_occupied=true_occ)
    assert 0 <= sel.select(ctx) < len(cells)


def test_registry_refuses_unknown_names_and_bad_arguments() -> None:
    with pytest.raises(ConfigError):
        make_selector("greedy")
    with pytest.raises(ConfigError):
        make_selector("tare", window_half_m=-1.0)
    with pytest.raises(ConfigError):
        make_selector("nearest", bogus=1)


def test_registry_builds_the_policy_and_names_a_missing_model() -> None:
    # The registry sits above exploration and policy both: neither imports the other.
    with pytest.raises(PolicyError, match=r"missing\.onnx: file not found"):
        make_selector("policy", model_path="missing.onnx")


def _detour_scene() -> SelectionContext:
    """150x150 free grid split by a wall at column 20, open only at rows 145-149.

    The robot at (10, 18); frontier 0 at (10, 22) is 0.4 m away in a straight line and about
    27 m by path (round the wall's end); frontier 1 at (40, 10) is 3.2 m away either way.
    """
    states = np.zeros((150, 150), dtype=np.int8)
    states[0:145, 20] = 1
    return _ctx(states, [(10, 22), (40, 10)], (10, 18))


def test_planned_distance_goes_round_the_wall_like_the_distance_field() -> None:
    ctx = _detour_scene()
    field = distance_field(ctx.traversable_mask, ctx.robot_cell)
    for j, (r, c) in enumerate([(10, 22), (40, 10)]):
        assert planned_distance_m(ctx, j) == pytest.approx(field[r, c] * RES)
    assert planned_distance_m(ctx, 0) > 25.0
    assert planned_distance_m(ctx, 1) == pytest.approx((22 + 8 * math.sqrt(2.0)) * RES)


def test_best_scored_passes_over_a_detour_while_another_frontier_remains() -> None:
    ctx = _detour_scene()
    rule = DetourRule(factor=5.0, margin_m=10.0)
    assert best_scored(ctx, [1.0, 0.0], None) == (0, "")  # plain argmax
    index, note = best_scored(ctx, [1.0, 0.0], rule)
    assert index == 1
    assert note.startswith("deferred 1 frontier(s) reached only by a detour (")
    assert "for 0.4 m" in note
    # the detour is taken when it is the only choice, or when the rule is generous enough
    assert best_scored(ctx, [1.0, -math.inf], rule) == (0, "")
    assert best_scored(ctx, [1.0, 0.0], DetourRule(factor=1.0, margin_m=30.0)) == (0, "")
    # ties go to the lowest index, as everywhere
    assert best_scored(ctx, [0.0, 0.0], None) == (0, "")


def test_best_scored_measures_on_the_given_paths_and_only_those_it_looks_at() -> None:
    ctx = _detour_scene()
    rule = DetourRule(factor=5.0, margin_m=10.0)
    asked: list[int] = []

    def flown(j: int) -> float:  # the flight's planner: frontier 1 is the long way round
        asked.append(j)
        return 40.0 if j == 1 else 0.5

    # Frontier 1 scores best and is 3.2 m by the context's mask, but 40 m as flown.
    assert best_scored(ctx, [0.0, 1.0], rule) == (1, "")
    index, note = best_scored(ctx, [0.0, 1.0], rule, flown)
    assert index == 0
    assert "40.0 m of path for 3.1 m" in note  # straight, cell centre to cell centre
    assert asked == [1, 0]
    asked.clear()
    assert best_scored(ctx, [1.0, 0.0], rule, flown) == (0, "")  # no detour: one path asked
    assert asked == [0]


def test_a_goal_without_a_path_is_not_a_detour() -> None:
    rule = DetourRule()
    assert not rule.is_detour(math.inf, 0.1)
    assert rule.is_detour(10.6, 0.1)
    assert not rule.is_detour(10.4, 0.1)


@pytest.mark.parametrize(("factor", "margin"), [(0.5, 0.0), (math.nan, 1.0), (2.0, -1.0)])
def test_detour_rule_refuses_bad_settings_by_name(factor: float, margin: float) -> None:
    with pytest.raises(ConfigError, match="DetourRule"):
        DetourRule(factor=factor, margin_m=margin)


def test_best_scored_refuses_scores_that_do_not_match_the_frontiers() -> None:
    ctx = _detour_scene()
    with pytest.raises(InvalidInput, match="scores"):
        best_scored(ctx, [1.0], DetourRule())
    with pytest.raises(InvalidInput, match="scores"):
        best_scored(ctx, [-math.inf, -math.inf], DetourRule())


def test_detour_rule_from_settings_and_per_profile() -> None:
    assert DetourRule.from_settings(0.0, 10.0) is None
    assert DetourRule.from_settings(3.0, 2.0) == DetourRule(3.0, 2.0)
    assert DetourRule.for_profile("paper") is None
    assert DetourRule.for_profile("default") == DetourRule.for_profile("arena") == DetourRule()
    with pytest.raises(ConfigError):
        DetourRule.for_profile("nonsense")
