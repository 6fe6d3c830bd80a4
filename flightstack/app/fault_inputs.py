"""Inputs of the fault matrix that are files, not emulator faults: a world, a model.

* ``pockets_world``: the seed's arena world with sealed rings of overlapping poles in its
  corners (the seed's poles inside a ring removed), each enclosing free space that no path
  reaches and no beam sees into;
* ``damaged_model``: a copy of the policy model cut short and scribbled over, as a file
  truncated by a failed copy would be.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

from flightstack.core.errors import FlightstackError

RING_RADIUS_M = 0.7
"""Radius of the circle the ring's pole centres lie on, m (0.45 m of free space inside)."""
RING_SPACING_M = 0.4
"""Arc between neighbouring ring poles, m: below a pole diameter, so the ring is sealed."""
_CLEAR_M = 0.4
_START_CLEAR_M = 1.0


def _sealed_ring(cx: float, cy: float) -> list[list[float]]:
    n = math.ceil(2.0 * math.pi * RING_RADIUS_M / RING_SPACING_M)
    return [
        [cx + RING_RADIUS_M * math.cos(2.0 * math.pi * k / n),
         cy + RING_RADIUS_M * math.sin(2.0 * math.pi * k / n)]
        for k in range(n)
    ]  # fmt: skip


def _ring_centres(data: dict[str, Any], count: int) -> list[tuple[float, float]]:
    """Up to ``count`` ring centres inside the arena, clear of the start and of each other.

    The corners first (farthest from the start first): a corner pocket leaves the rest of
    the arena connected.
    """
    half = float(data["arena_side_m"]) / 2.0
    outer = RING_RADIUS_M + float(data["pole_radius_m"])
    lim = half - outer - 0.05
    start = (float(data["start"]["x"]), float(data["start"]["y"]))
    corners = sorted(
        ((sx * lim, sy * lim) for sx in (-1.0, 1.0) for sy in (-1.0, 1.0)),
        key=lambda c: -math.dist(c, start),
    )
    chosen: list[tuple[float, float]] = []
    for c in corners:
        clear_start = math.dist(c, start) >= outer + _START_CLEAR_M
        if clear_start and all(math.dist(c, o) >= 2 * outer + _CLEAR_M for o in chosen):
            chosen.append(c)
        if len(chosen) == count:
            break
    return chosen


def pockets_world(profile: str, density: str, seed: int, out: Path, pockets: int = 2) -> int:
    """Write the seed's world with up to ``pockets`` sealed rings added; how many fit.

    Raises:
        FlightstackError: The emulator cannot write the world, or no ring fits.
    """
    cmd = [sys.executable, "-m", "sim_hil", "world", "--profile", profile, "--density", density,
           "--seed", str(seed), "--out", str(out)]  # fmt: skip
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=60, check=False)
    if done.returncode != 0:
        raise FlightstackError(f"sim_hil world failed: {done.stderr.strip()}")
    data = json.loads(out.read_text(encoding="utf-8"))
    centres = _ring_centres(data, pockets)
    if not centres:
        raise FlightstackError(f"no room for a pocket in the {profile} world of seed {seed}")
    outer = RING_RADIUS_M + float(data["pole_radius_m"])
    keep = [p for p in data["poles_xy"] if all(math.dist(p, c) > outer for c in centres)]
    data["poles_xy"] = keep + [p for cx, cy in centres for p in _sealed_ring(cx, cy)]
    out.write_text(json.dumps(data, indent=1) + "\n", encoding="utf-8")
    return len(centres)


def damaged_model(source: Path, out: Path) -> Path:
    """Write ``source`` cut to a third and scribbled over at its start: a damaged copy."""
    data = bytearray(source.read_bytes()[: max(64, source.stat().st_size // 3)])
    data[16:48] = bytes(range(32))
    out.write_bytes(bytes(data))
    return out
