"""Pictures of a run: the map with the flown trajectory (PNG), from memory or from a flight log.

``flightstack plot LOG`` reads the last map snapshot and every pose of a flight log (MCAP) and
writes ``LOG.png`` next to it.
"""

from __future__ import annotations

import zlib
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only: no display on a flight computer or in CI

import matplotlib.pyplot as plt
import numpy as np
import numpy.typing as npt
from matplotlib.colors import ListedColormap
from matplotlib.patches import Circle

from flightstack.app import flightlog, schemas
from flightstack.app.coverage import TrueWorld
from flightstack.core.errors import InvalidInput
from flightstack.core.types import GridSpec

_CMAP = ListedColormap(["#b0b0b0", "#ffffff", "#202020"])  # unknown, free, occupied


def save_map_png(
    path: Path,
    states: npt.NDArray[np.int8],
    spec: GridSpec,
    trajectory_xy: Sequence[tuple[float, float]],
    world: TrueWorld | None = None,
    title: str = "",
    goals_xy: Sequence[tuple[float, float]] = (),
) -> Path:
    """Draw the map (grey unknown, white free, black occupied), the trajectory and the goals.

    Args:
        path: PNG to write.
        states: int8 (rows, cols) map states.
        spec: Map geometry.
        trajectory_xy: Flown (x, y), m.
        world: True poles drawn as red outlines when given.
        title: Figure title.
        goals_xy: Chosen goals, m.

    Returns:
        ``path``.
    """
    fig, ax = plt.subplots(figsize=(7, 7), dpi=110)
    try:
        extent = (spec.origin_x, spec.origin_x + spec.width_m,
                  spec.origin_y, spec.origin_y + spec.height_m)  # fmt: skip
        ax.imshow(np.clip(states.astype(np.int64) + 1, 0, 2), origin="lower", extent=extent,
                  cmap=_CMAP, vmin=0, vmax=2, interpolation="nearest")  # fmt: skip
        radius = world.pole_radius_m if world is not None else 0.0
        for px, py in world.poles_xy if world is not None else ():
            ax.add_patch(Circle((px, py), radius, fill=False, color="tab:red", lw=0.8))
        if len(trajectory_xy) > 1:
            xy = np.asarray(trajectory_xy)
            ax.plot(xy[:, 0], xy[:, 1], color="tab:blue", lw=1.2, label="flown")
            ax.plot(*xy[0], "o", color="tab:green", label="start")
            ax.plot(*xy[-1], "s", color="tab:purple", label="end")
        if goals_xy:
            g = np.asarray(goals_xy)
            ax.plot(g[:, 0], g[:, 1], "x", color="tab:orange", ms=5, label="goals")
        ax.set_xlabel("x east (m)")
        ax.set_ylabel("y north (m)")
        ax.set_aspect("equal")
        ax.set_title(title, fontsize=9)
        ax.legend(loc="upper right", fontsize=7)
        fig.tight_layout()
        fig.savefig(path)
    finally:
        plt.close(fig)
    return path


def plot_log(log: Path, out: Path | None = None) -> Path:
    """PNG of a flight log: its last map and its trajectory.

    Raises:
        InvalidInput: The log holds no map.
    """
    states = None
    spec = None
    trajectory: list[tuple[float, float]] = []
    goals: list[tuple[float, float]] = []
    contents = flightlog.read_log(log, topics=["/decision", "/pose"])
    for m in contents.messages:
        data = m.data
        try:
            if m.topic == "/pose":
                p = data["pose"]["position"]
                trajectory.append((float(p["x"]), float(p["y"])))
                continue
            s = data["spec"]
            spec = GridSpec(s["origin_x"], s["origin_y"], s["resolution_m"], s["rows"], s["cols"])
            states = schemas.unpack_states(data["states"], spec.rows, spec.cols)
            goals.append((float(data["goal_xy"][0]), float(data["goal_xy"][1])))
        except (KeyError, TypeError, ValueError, IndexError, AttributeError, zlib.error) as e:
            raise InvalidInput(f"{log}: a {m.topic} message is malformed ({e!r})") from e
    if states is None or spec is None:
        raise flightlog.lacking(contents, "no decision (no map to draw)")
    flightlog.warn_if_incomplete(contents)
    target = out if out is not None else log.with_suffix(".png")
    return save_map_png(target, states, spec, trajectory, None, log.name, goals)
