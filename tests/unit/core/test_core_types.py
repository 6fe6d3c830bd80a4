"""Core value types: the one world <-> cell conversion, scan validation, frames."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from flightstack.core.errors import InvalidInput
from flightstack.core.frames import (
    enu_to_ned,
    euler_from_quat,
    ned_to_enu,
    quat_from_euler,
    wrap_angle,
    yaw_enu_to_ned,
    yaw_ned_to_enu,
)
from flightstack.core.types import GridSpec, Pose, RangeScan, Setpoint

finite = st.floats(-50.0, 50.0, allow_nan=False)


@given(
    ox=finite,
    oy=finite,
    res=st.floats(0.01, 1.0),
    row=st.integers(0, 999),
    col=st.integers(0, 999),
)
def test_cell_centre_round_trips_to_the_same_cell(
    ox: float, oy: float, res: float, row: int, col: int
) -> None:
    spec = GridSpec(ox, oy, res, 1000, 1000)
    x, y = spec.center_of(row, col)
    assert spec.cell_of(x, y) == (row, col)


@given(x=finite, y=finite)
def test_a_point_lies_inside_the_cell_it_maps_to(x: float, y: float) -> None:
    spec = GridSpec(-50.0, -50.0, 0.1, 1000, 1000)
    row, col = spec.cell_of(x, y)
    cx, cy = spec.center_of(row, col)
    assert abs(x - cx) <= 0.05 + 1e-9
    assert abs(y - cy) <= 0.05 + 1e-9


def test_columns_grow_with_x_and_rows_with_y() -> None:
    spec = GridSpec.centered(20.0, 0.1)
    assert spec.shape == (200, 200)
    assert (spec.origin_x, spec.origin_y) == (-10.0, -10.0)
    assert spec.cell_of(-9.95, -9.95) == (0, 0)
    assert spec.cell_of(9.95, -9.95) == (0, 199)
    assert spec.cell_of(-9.95, 9.95) == (199, 0)
    assert not spec.contains_xy(10.01, 0.0)
    assert spec.contains_xy(9.99, 0.0)


def test_vectorised_conversion_matches_scalar() -> None:
    spec = GridSpec(1.0, 2.0, 0.25, 40, 30)
    xs = np.array([1.0, 1.3, 8.4])
    ys = np.array([2.0, 5.5, 11.9])
    rows, cols = spec.world_to_cell(xs, ys)
    assert [(int(r), int(c)) for r, c in zip(rows, cols, strict=True)] == [
        spec.cell_of(x, y) for x, y in zip(xs, ys, strict=True)
    ]
    assert spec.contains_cell(rows, cols).tolist() == [True, True, True]


@pytest.mark.parametrize(
    "bad",
    [
        {"resolution_m": 0.0},
        {"rows": 0},
        {"origin_x": math.nan},
    ],
)
def test_gridspec_refuses_bad_geometry(bad: dict[str, float]) -> None:
    args: dict[str, float] = {
        "origin_x": 0.0,
        "origin_y": 0.0,
        "resolution_m": 0.1,
        "rows": 10,
        "cols": 10,
    }
    args.update(bad)
    with pytest.raises(InvalidInput):
        GridSpec(**args)  # type: ignore[arg-type]


def test_scan_from_readings_makes_out_of_range_explicit() -> None:
    scan = RangeScan.from_readings([0.0, 1.0, 2.0, 3.0], [1.5, math.inf, 7.0, math.nan], 4.0)
    assert scan.hit.tolist() == [True, False, False, False]
    assert scan.valid.tolist() == [True, True, True, False]
    assert scan.ranges_m.tolist()[:3] == [1.5, 4.0, 4.0]


def test_scan_refuses_mismatched_or_nan_arrays() -> None:
    with pytest.raises(InvalidInput, match="disagree"):
        RangeScan(np.zeros(3), np.zeros(2), np.zeros(3, bool), 3.0)
    with pytest.raises(InvalidInput, match="NaN"):
        RangeScan(np.zeros(2), np.array([1.0, math.nan]), np.ones(2, bool), 3.0)
    with pytest.raises(InvalidInput, match="readings"):
        RangeScan.from_readings([0.0, 1.0], [1.0], 3.0)


def test_pose_and_setpoint_refuse_nan() -> None:
    with pytest.raises(InvalidInput, match="Pose"):
        Pose(math.nan, 0.0)
    with pytest.raises(InvalidInput, match="Setpoint"):
        Setpoint(0.0, 0.0, 1.0, yaw=math.inf)
    assert Pose(3.0, 4.0).distance_xy(Pose(0.0, 0.0)) == pytest.approx(5.0)


@given(x=finite, y=finite, z=finite)
def test_enu_ned_round_trip(x: float, y: float, z: float) -> None:
    assert ned_to_enu(*enu_to_ned(x, y, z)) == (x, y, z)
    assert enu_to_ned(1.0, 2.0, 3.0) == (2.0, 1.0, -3.0)


@given(yaw=st.floats(-math.pi, math.pi - 1e-6))
def test_yaw_conversion_round_trips(yaw: float) -> None:
    back = yaw_ned_to_enu(yaw_enu_to_ned(yaw))
    assert abs(wrap_angle(back - yaw)) < 1e-9
    assert yaw_enu_to_ned(0.0) == pytest.approx(math.pi / 2)  # east is NED yaw 90 deg


@given(
    roll=st.floats(-1.5, 1.5),
    pitch=st.floats(-1.5, 1.5),
    yaw=st.floats(-3.1, 3.1),
)
def test_quaternion_euler_round_trip(roll: float, pitch: float, yaw: float) -> None:
    out = euler_from_quat(*quat_from_euler(roll, pitch, yaw))
    assert out == pytest.approx((roll, pitch, yaw), abs=1e-9)
