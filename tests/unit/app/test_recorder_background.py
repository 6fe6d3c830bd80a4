"""The flight recorder's background writer: same log, in order, drained by ``close()``."""

from __future__ import annotations

import base64
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from flightstack.app.flightlog import read_log
from flightstack.app.recorder import FlightRecorder
from flightstack.core.types import GridSpec
from flightstack.mission.config import MissionConfig
from flightstack.mission.states import MissionState, Outcome


def _messages(path: Path) -> list[tuple[str, int, dict[str, object]]]:
    """Every message in file order, decoded (JSON, or protobuf by the logged schema)."""
    contents = read_log(path)
    assert contents.complete
    with path.open("rb") as f:  # the standard reader agrees on order and count
        order = [(ch.topic, m.log_time) for _s, ch, m in make_reader(f).iter_messages(
            log_time_order=False)]  # fmt: skip
    by_key: dict[tuple[str, int], list[dict[str, object]]] = {}
    for m in contents.messages:
        by_key.setdefault((m.topic, m.log_time_ns), []).append(m.data)
    return [(t, ns, by_key[(t, ns)].pop(0)) for t, ns in order]


@pytest.mark.parametrize("background", [False, True])
def test_background_writer_logs_the_same_messages_in_order(
    tmp_path: Path, background: bool
) -> None:
    # Arrange
    path = tmp_path / f"bg{background}.mcap"
    rec = FlightRecorder(path, map_period_s=1.0, background=background)
    spec = GridSpec(0.0, 0.0, 0.1, 20, 30)
    states = np.full((20, 30), -1, np.int8)
    states[5:10, 5:10] = 0
    states.setflags(write=False)
    # Act
    rec.write_config(MissionConfig.for_profile("default"))
    for i in range(50):
        rec.on_state(float(i), MissionState.SELECT, MissionState.PLAN, Outcome.SUCCEEDED, "")
    rec._snapshot(50.0, states, spec)
    rec.write_summary(51.0, {"done": True})
    rec.close()
    rec.close()  # idempotent
    # Assert
    msgs = _messages(path)
    topics = [t for t, _, _ in msgs]
    assert topics[0] == "/config"
    assert topics[-1] == "/summary"
    assert [m["t"] for t, _, m in msgs if t == "/state"] == [float(i) for i in range(50)]
    grid = next(m for t, _, m in msgs if t == "/map")
    assert grid["column_count"] == 30
    assert grid["cell_size"] == {"x": 0.1, "y": 0.1}
    rgba = np.frombuffer(base64.b64decode(str(grid["data"])), np.uint8).reshape(20, 30, 4)
    assert (rgba[7, 7] == [255, 255, 255, 200]).all()  # free
    assert (rgba[0, 0] == [160, 160, 160, 90]).all()  # unknown


def test_nothing_is_written_after_close(tmp_path: Path) -> None:
    rec = FlightRecorder(tmp_path / "c.mcap", background=True)
    rec.close()
    rec.write_summary(1.0, {"late": True})  # ignored, no error
    assert _messages(tmp_path / "c.mcap") == []
