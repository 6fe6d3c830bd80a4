"""The flight recorder's background writer: same log, in order, drained by ``close()``."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from flightstack.app import schemas
from flightstack.app.recorder import FlightRecorder
from flightstack.core.types import GridSpec
from flightstack.mission.config import MissionConfig
from flightstack.mission.states import MissionState, Outcome


def _messages(path: Path) -> list[tuple[str, int, dict[str, object]]]:
    with path.open("rb") as f:
        return [
            (ch.topic, m.log_time, json.loads(m.data))
            for _s, ch, m in make_reader(f).iter_messages(log_time_order=False)
        ]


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
    assert grid == json.loads(json.dumps(schemas.grid(50.0, states, spec)))


def test_nothing_is_written_after_close(tmp_path: Path) -> None:
    rec = FlightRecorder(tmp_path / "c.mcap", background=True)
    rec.close()
    rec.write_summary(1.0, {"late": True})  # ignored, no error
    assert _messages(tmp_path / "c.mcap") == []
