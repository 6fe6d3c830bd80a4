"""Traversable mask: inflation radius, unknown handling, start escape, config profiles."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy import ndimage

from flightstack.core.errors import ConfigError, InvalidInput
from flightstack.core.types import GridSpec
from flightstack.mapping import CellState
from flightstack.planning import PlannerConfig, traversable_mask

UNK, FREE, OCC = int(CellState.UNKNOWN), int(CellState.FREE), int(CellState.OCCUPIED)


def spec_for(shape: tuple[int, int], res: float = 0.1) -> GridSpec:
    return GridSpec(0.0, 0.0, res, shape[0], shape[1])


@pytest.mark.parametrize(("radius_m", "blocked"), [(0.0, 1), (0.1, 5), (0.2, 13), (0.25, 21)])
def test_single_obstacle_is_inflated_by_a_disc(radius_m: float, blocked: int) -> None:
    states = np.zeros((11, 11), dtype=np.int8)
    states[5, 5] = OCC
    trav = traversable_mask(states, spec_for(states.shape), PlannerConfig(robot_radius_m=radius_m))
    assert (~trav).sum() == blocked
    rows, cols = np.indices(states.shape)
    centre_dist_m = np.hypot(rows - 5, cols - 5) * 0.1
    np.testing.assert_array_equal(~trav, centre_dist_m <= radius_m + 1e-9)


def test_unknown_is_blocked_by_default_and_never_inflated() -> None:
    states = np.zeros((7, 7), dtype=np.int8)
    states[3, 3] = UNK
    spec = spec_for(states.shape)
    trav = traversable_mask(states, spec, PlannerConfig(robot_radius_m=0.2))
    assert (~trav).sum() == 1
    assert not trav[3, 3]
    allowed = PlannerConfig(robot_radius_m=0.2, unknown_is_blocked=False)
    assert traversable_mask(states, spec, allowed).all()


cell_values = st.sampled_from([UNK, FREE, FREE, FREE, OCC])


@settings(max_examples=60, deadline=None)
@given(
    arrays(np.int8, st.tuples(st.integers(1, 14), st.integers(1, 14)), elements=cell_values),
    st.sampled_from([0.0, 0.1, 0.15, 0.2, 0.25, 0.32]),
    st.booleans(),
)
def test_mask_matches_distance_transform(states, radius_m, unknown_blocked) -> None:
    config = PlannerConfig(robot_radius_m=radius_m, unknown_is_blocked=unknown_blocked)
    trav = traversable_mask(states, spec_for(states.shape), config)
    occupied = states == OCC
    passable = (states == FREE) | ((states == UNK) & (not unknown_blocked))
    if occupied.any():
        clear_m = ndimage.distance_transform_edt(~occupied) * 0.1
        expected = passable & (clear_m > radius_m + 1e-9)
    else:
        expected = passable
    np.testing.assert_array_equal(trav, expected)


def test_start_cell_is_forced_traversable() -> None:
    states = np.full((5, 5), UNK, dtype=np.int8)
    trav = traversable_mask(states, spec_for(states.shape), PlannerConfig(), start_cell=(2, 2))
    assert trav.sum() == 1
    assert trav[2, 2]


def test_start_inside_ring_gets_an_outward_escape_only() -> None:
    states = np.zeros((15, 15), dtype=np.int8)
    states[7, 7] = OCC
    spec = spec_for(states.shape)
    config = PlannerConfig(robot_radius_m=0.3)  # 3 cells
    base = traversable_mask(states, spec, config)
    trav = traversable_mask(states, spec, config, start_cell=(7, 8))  # right next to it
    opened = trav & ~base
    assert opened[7, 8]
    assert opened[7, 9]
    assert opened[7, 10]
    opened[7, 8] = False
    rows, cols = np.nonzero(opened)
    clearance = np.hypot(rows - 7, cols - 7)
    # The robot never gets closer to the obstacle than it starts (clearance 1 cell).
    assert clearance.min() > 1.0
    assert (clearance <= 3.0).all()
    assert not opened[7, :7].any()
    assert not opened[6:9, 6].any()


def test_start_in_gap_narrower_than_robot_has_no_escape() -> None:
    states = np.zeros((11, 20), dtype=np.int8)
    states[3, :10] = OCC
    states[7, :10] = OCC  # corridor rows 4-6, every cell within 2 cells of a wall
    spec = spec_for(states.shape)
    trav = traversable_mask(states, spec, PlannerConfig(robot_radius_m=0.2), start_cell=(5, 2))
    assert trav[5, 2]
    assert trav[4:7, :10].sum() == 1


def test_mask_input_validation() -> None:
    spec = spec_for((4, 4))
    with pytest.raises(InvalidInput, match="does not match"):
        traversable_mask(np.zeros((4, 5), dtype=np.int8), spec, PlannerConfig())
    with pytest.raises(InvalidInput, match="integer"):
        traversable_mask(np.zeros((4, 4)), spec, PlannerConfig())
    with pytest.raises(InvalidInput, match="start cell"):
        traversable_mask(np.zeros((4, 4), dtype=np.int8), spec, PlannerConfig(), (4, 0))


def test_profiles_and_validation() -> None:
    paper = PlannerConfig.for_profile("paper")
    assert (paper.robot_radius_m, paper.uniform_cost, paper.allow_corner_cutting) == (
        0.0,
        True,
        True,
    )
    assert paper.unknown_is_blocked
    default = PlannerConfig.for_profile("default")
    assert default == PlannerConfig()
    assert default.robot_radius_m == 0.2
    assert not default.uniform_cost
    assert not default.allow_corner_cutting
    assert PlannerConfig.for_profile("arena").robot_radius_m == 0.25
    with pytest.raises(ConfigError):
        PlannerConfig.for_profile("nope")
    for bad in (-0.1, float("nan"), float("inf")):
        with pytest.raises(ConfigError):
            PlannerConfig(robot_radius_m=bad)
    with pytest.raises(ConfigError):
        PlannerConfig(uniform_cost=1)  # type: ignore[arg-type]
