"""Integrate one range scan into log-odds and state arrays (numba kernels).

Each beam is traversed exactly, cell by cell, with the Amanatides-Woo grid traversal
("A Fast Voxel Traversal Algorithm for Ray Tracing", Eurographics 1987) from the sensor to
the beam's end point. All arithmetic happens in continuous cell coordinates
``u = (x - origin_x) / resolution`` (along columns) and ``v = (y - origin_y) / resolution``
(along rows), so cell ``(row, col) = (floor(v), floor(u))`` as in ``GridSpec.world_to_cell``.

Rules (see ``grid.py`` for the cell semantics):

* Only valid beams are used. A beam with a return ("hit") closer than the range clip marks
  its end cell with ``log_odds_hit``; every other cell it crosses, including the sensor's
  own cell, gets ``log_odds_free``. A beam without a return (or clipped) frees every cell up
  to and including its end cell; with ``MapperConfig.free_within_range`` only the cells
  whose centre lies within its length (the edge of the known disc then does not hinge on
  the exact beam angle).
* A beam leaving the grid is truncated at the grid edge; a sensor outside the grid is fine
  (the beam is clipped to the grid box first). A hit outside the grid marks nothing.
* Within one fusion a cell gets at most one update and a hit beats free: hits are applied in
  a first pass, free cells in a second one, and a persistent int32 stamp array records which
  cells this fusion has already touched (so no full-grid scratch array per scan). This fixes
  the reference's "a grazing beam erases a hit of the same scan" (reference_spec.md 2.4).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TypeVar, cast

import numba
import numpy as np
import numpy.typing as npt

_F = TypeVar("_F", bound=Callable[..., object])

UNKNOWN_CODE = -1
FREE_CODE = 0
OCCUPIED_CODE = 1


def _jit(func: _F) -> _F:
    """Compile ``func`` with numba in nopython mode, cached on disk, keeping its type."""
    return cast(_F, numba.njit(cache=True, nogil=True)(func))


@_jit
def _clip_to_box(
    u0: float, v0: float, u1: float, v1: float, width: float, height: float
) -> tuple[float, float]:
    """Liang-Barsky: parameter range [t0, t1] of the segment inside [0, w] x [0, h].

    Returns ``(1.0, 0.0)`` (empty) when the segment misses the box.
    """
    t0 = 0.0
    t1 = 1.0
    du = u1 - u0
    dv = v1 - v0
    for p, q in ((-du, u0), (du, width - u0), (-dv, v0), (dv, height - v0)):
        if p == 0.0:
            if q < 0.0:
                return 1.0, 0.0
        else:
            t = q / p
            if p < 0.0:
                t0 = max(t0, t)
            else:
                t1 = min(t1, t)
    return t0, t1


@_jit
def _axis_start(p0: float, dp: float, cell: int, step: int) -> tuple[float, float]:
    """Segment parameter of the first cell boundary along one axis, and per cell.

    Both are inf when the step and the segment direction disagree, which only happens
    through rounding at a boundary (the walk then takes its remaining steps on that axis
    without consulting them).
    """
    if dp * step <= 0.0:
        return math.inf, math.inf
    t_delta = abs(1.0 / dp)
    return ((cell + 1 - p0) if step > 0 else (p0 - cell)) * t_delta, t_delta


@_jit
def _walk(
    u0: float,
    v0: float,
    u1: float,
    v1: float,
    rows: int,
    cols: int,
    out_r: npt.NDArray[np.int64],
    out_c: npt.NDArray[np.int64],
) -> int:
    """Cells crossed by the segment (u0, v0) -> (u1, v1), both inside the grid box.

    Writes the cells in traversal order into ``out_r``/``out_c`` (length >= rows + cols + 1)
    and returns how many. The first cell holds the start, the last the end point.
    """
    c = min(max(math.floor(u0), 0), cols - 1)
    r = min(max(math.floor(v0), 0), rows - 1)
    ce = min(max(math.floor(u1), 0), cols - 1)
    re = min(max(math.floor(v1), 0), rows - 1)
    step_c = 1 if ce > c else -1
    step_r = 1 if re > r else -1
    left_c = abs(ce - c)
    left_r = abs(re - r)
    t_max_u, t_delta_u = _axis_start(u0, u1 - u0, c, step_c)
    t_max_v, t_delta_v = _axis_start(v0, v1 - v0, r, step_r)
    n = 0
    out_r[n] = r
    out_c[n] = c
    n += 1
    while left_c > 0 or left_r > 0:
        if left_r == 0 or (left_c > 0 and t_max_u < t_max_v):
            c += step_c
            t_max_u += t_delta_u
            left_c -= 1
        else:
            r += step_r
            t_max_v += t_delta_v
            left_r -= 1
        out_r[n] = r
        out_c[n] = c
        n += 1
    return n


@_jit
def _update_cell(
    log_odds: npt.NDArray[np.float32],
    states: npt.NDArray[np.int8],
    r: int,
    c: int,
    delta: float,
    params: npt.NDArray[np.float64],
) -> int:
    """Add ``delta`` to one cell with clamping; returns 1 if the cell was unknown before."""
    lo_min, lo_max, permanent, threshold = params[0], params[1], params[2], params[3]
    value = float(log_odds[r, c])
    value = lo_max if value > permanent else min(max(value + delta, lo_min), lo_max)
    log_odds[r, c] = value
    was_unknown = 1 if states[r, c] == UNKNOWN_CODE else 0
    states[r, c] = OCCUPIED_CODE if value > threshold else FREE_CODE
    return was_unknown


@_jit
def integrate_beams(
    log_odds: npt.NDArray[np.float32],
    states: npt.NDArray[np.int8],
    stamp: npt.NDArray[np.int32],
    mark: int,
    su: float,
    sv: float,
    eu: npt.NDArray[np.float64],
    ev: npt.NDArray[np.float64],
    is_hit: npt.NDArray[np.bool_],
    increments: tuple[float, float],
    params: npt.NDArray[np.float64],
    within_range: bool = False,
) -> int:
    """Fuse one set of beams into the grid, in place.

    Args:
        log_odds: (rows, cols) float32 stored values, updated in place.
        states: (rows, cols) int8 cell states (-1/0/1), kept consistent with ``log_odds``.
        stamp: (rows, cols) int32 per-fusion marks; ``mark`` (hits) and ``mark + 1`` (free)
            must not occur in it yet.
        mark: This fusion's hit mark.
        su: Sensor position along columns, cell units.
        sv: Sensor position along rows, cell units.
        eu: (n,) beam end points along columns, cell units.
        ev: (n,) beam end points along rows, cell units.
        is_hit: (n,) True where the beam ends on a return.
        increments: (log_odds_hit, log_odds_free).
        params: [log_odds_min, log_odds_max, permanent_above (inf = off), occupied_threshold].
        within_range: A no-return beam frees only cells whose centre lies within its length.

    Returns:
        The number of cells that were unknown before and are observed now.
    """
    newly = _apply_hits(log_odds, states, stamp, mark, eu, ev, is_hit, increments[0], params)
    newly += _apply_free(
        log_odds, states, stamp, mark, (su, sv), eu, ev, is_hit, increments[1], params,
        within_range,
    )  # fmt: skip
    return newly


@_jit
def _end_inside(u: float, v: float, rows: int, cols: int) -> bool:
    """True when the end point (cell units) lies in a grid cell."""
    return 0.0 <= u < cols and 0.0 <= v < rows


@_jit
def _apply_hits(
    log_odds: npt.NDArray[np.float32],
    states: npt.NDArray[np.int8],
    stamp: npt.NDArray[np.int32],
    mark: int,
    eu: npt.NDArray[np.float64],
    ev: npt.NDArray[np.float64],
    is_hit: npt.NDArray[np.bool_],
    delta: float,
    params: npt.NDArray[np.float64],
) -> int:
    """First pass: each hit end cell inside the grid gets one hit update (stamped ``mark``)."""
    rows, cols = log_odds.shape
    newly = 0
    for i in range(eu.shape[0]):
        if is_hit[i] and _end_inside(eu[i], ev[i], rows, cols):
            r = math.floor(ev[i])
            c = math.floor(eu[i])
            if stamp[r, c] != mark:
                stamp[r, c] = mark
                newly += _update_cell(log_odds, states, r, c, delta, params)
    return newly


@_jit
def _apply_free(
    log_odds: npt.NDArray[np.float32],
    states: npt.NDArray[np.int8],
    stamp: npt.NDArray[np.int32],
    mark: int,
    sensor_uv: tuple[float, float],
    eu: npt.NDArray[np.float64],
    ev: npt.NDArray[np.float64],
    is_hit: npt.NDArray[np.bool_],
    delta: float,
    params: npt.NDArray[np.float64],
    within_range: bool,
) -> int:
    """Second pass: free cells along each beam, skipping cells this fusion already touched."""
    rows, cols = log_odds.shape
    su, sv = sensor_uv
    buf_r = np.empty(rows + cols + 2, dtype=np.int64)
    buf_c = np.empty(rows + cols + 2, dtype=np.int64)
    newly = 0
    for i in range(eu.shape[0]):
        t0, t1 = _clip_to_box(su, sv, eu[i], ev[i], float(cols), float(rows))
        if t0 > t1:
            continue
        du = eu[i] - su
        dv = ev[i] - sv
        # Keep the exact end points when unclipped so the walk ends in the hit cell.
        u0, v0 = (su, sv) if t0 <= 0.0 else (su + t0 * du, sv + t0 * dv)
        u1, v1 = (eu[i], ev[i]) if t1 >= 1.0 else (su + t1 * du, sv + t1 * dv)
        n = _walk(u0, v0, u1, v1, rows, cols, buf_r, buf_c)
        if is_hit[i] and _end_inside(eu[i], ev[i], rows, cols):
            n -= 1  # the end cell holds the hit, written in the first pass
        limit_sq = du * du + dv * dv if within_range and not is_hit[i] else math.inf
        for k in range(n):
            r = buf_r[k]
            c = buf_c[k]
            if (c + 0.5 - su) ** 2 + (r + 0.5 - sv) ** 2 > limit_sq:
                continue
            if stamp[r, c] != mark and stamp[r, c] != mark + 1:
                stamp[r, c] = mark + 1
                newly += _update_cell(log_odds, states, r, c, delta, params)
    return newly


@_jit
def beam_end_points(
    angles_rad: npt.NDArray[np.float64],
    ranges_m: npt.NDArray[np.float64],
    hit: npt.NDArray[np.bool_],
    valid: npt.NDArray[np.bool_],
    pose_xy_yaw: tuple[float, float, float],
    range_limit_m: float,
    grid_origin_res: tuple[float, float, float],
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.bool_]]:
    """End points of the valid beams in cell units, and which of them end on a return.

    Args:
        angles_rad: (n,) beam angles in the body frame, rad.
        ranges_m: (n,) ranges, m.
        hit: (n,) True where the beam returned.
        valid: (n,) False for beams to ignore.
        pose_xy_yaw: Sensor (x, y) in the world frame, m, and yaw, rad.
        range_limit_m: Range clip, m; a return at or beyond it counts as no return.
        grid_origin_res: (origin_x, origin_y, resolution_m) of the grid.

    Returns:
        (eu, ev, is_hit) for the valid beams only: end points along columns and rows in cell
        units, and the hit flags after clipping.
    """
    x, y, yaw = pose_xy_yaw
    ox, oy, res = grid_origin_res
    count = 0
    for i in range(angles_rad.shape[0]):
        if valid[i]:
            count += 1
    eu = np.empty(count, dtype=np.float64)
    ev = np.empty(count, dtype=np.float64)
    is_hit = np.empty(count, dtype=np.bool_)
    k = 0
    for i in range(angles_rad.shape[0]):
        if not valid[i]:
            continue
        rng = min(ranges_m[i], range_limit_m)
        is_hit[k] = hit[i] and ranges_m[i] < range_limit_m
        angle = yaw + angles_rad[i]
        eu[k] = (x + rng * math.cos(angle) - ox) / res
        ev[k] = (y + rng * math.sin(angle) - oy) / res
        k += 1
    return eu, ev, is_hit
