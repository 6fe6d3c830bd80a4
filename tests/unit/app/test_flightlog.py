"""Flight logs cut short, corrupt, or of the older JSON kind: read, recovered, one-line errors."""

from __future__ import annotations

import json
import logging
import os
import signal
import subprocess
import sys
import textwrap
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

from flightstack.app import cli, schemas
from flightstack.app.flightlog import read_log, recover
from flightstack.app.plots import plot_log
from flightstack.app.recorder import FLUSH_PERIOD_S, FlightRecorder
from flightstack.core.errors import InvalidInput
from flightstack.core.types import GridSpec, Pose
from flightstack.estimation import FilteredPose
from flightstack.mission.config import MissionConfig

SPEC = GridSpec(-1.0, -1.0, 0.1, 20, 20)


@pytest.fixture(autouse=True)
def _console_handlers() -> Iterator[None]:
    """``cli.main`` adds a console handler per call, on the stream of its test: set aside the
    ones earlier tests left (their streams are closed) and drop this test's."""
    root = logging.getLogger()
    before = list(root.handlers)
    stale = [h for h in before if type(h) is logging.StreamHandler]
    for h in stale:
        root.removeHandler(h)
    yield
    for h in list(root.handlers):
        if h not in before:
            root.removeHandler(h)
    for h in stale:
        root.addHandler(h)


def _estimate(x: float, y: float) -> FilteredPose:
    from flightstack.core.types import Twist

    return FilteredPose(Pose(x, y, 1.0, 0.3), Twist(0.0, 0.0, 0.0, 0.0), 0.01)


def _decision_json(t: float, states: np.ndarray) -> dict[str, object]:
    f = {"goal_cell": [5, 5], "goal_xy": [0.5, -0.5], "centroid_xy": [0.5, -0.5],
         "size_cells": 4, "cluster_id": 0}  # fmt: skip
    return {"t": t, "index": 0, "pose": {"x": 0.0, "y": 0.0, "z": 1.0, "yaw": 0.0},
            "spec": schemas.spec_json(SPEC), "states": schemas.pack_states(states),
            "frontiers": [f], "blacklisted": [], "detected": 1, "chosen": 0,
            "selector": "nearest", "scores": None, "note": "", "goal_xy": [0.5, -0.5],
            "path": None, "path_length_m": None, "known_fraction": 0.2, "failure": "",
            "timing_ms": {}}  # fmt: skip


def _states() -> np.ndarray:
    states = np.full((SPEC.rows, SPEC.cols), -1, np.int8)
    states[8:12, 8:12] = 0
    return states


def _recorded(path: Path, seconds: int = 20) -> Path:
    """A log with poses at 20 Hz and a map snapshot each second (foreground writer)."""
    rec = FlightRecorder(path, map_period_s=1.0)
    rec.write_config(MissionConfig.for_profile("default"))
    states = _states()
    states.setflags(write=False)
    for i in range(seconds * 20):
        t = i * 0.05
        rec.on_pose(t, _estimate(0.01 * i, 0.0), None)
        if i % 20 == 0:
            rec._snapshot(t, states, SPEC)
            rec._write("/decision", t, _decision_json(t, states))
    rec.close()
    return path


def test_a_whole_log_reads_complete_and_has_nothing_to_recover(tmp_path: Path) -> None:
    log = _recorded(tmp_path / "whole.mcap")
    contents = read_log(log, topics=["/pose"])
    assert contents.complete
    assert contents.note() == ""
    poses = contents.topic("/pose")
    assert len(poses) == 400
    assert poses[0]["pose"]["position"]["x"] == 0.0  # zero values kept
    assert poses[-1]["pose"]["position"]["x"] == pytest.approx(3.99)
    assert recover(log) == (recover(log)[0], None)


@pytest.mark.parametrize("keep", [0.35, 0.6, 0.93, 0.999])
def test_a_cut_log_reads_to_its_last_chunk_and_recovers_whole(
    tmp_path: Path, keep: float, capsys: pytest.CaptureFixture[str]
) -> None:
    whole = _recorded(tmp_path / "whole.mcap").read_bytes()
    log = tmp_path / "cut.mcap"
    log.write_bytes(whole[: int(len(whole) * keep)])
    contents = read_log(log, topics=["/pose", "/decision"])
    assert not contents.complete
    assert "incomplete log" in contents.note()
    poses = contents.topic("/pose")
    assert poses, "a cut log keeps what was flushed"
    # Chunks are finished every FLUSH_PERIOD_S of log time: what is lost is at most the
    # last chunk and the part cut off.
    end_s = poses[-1]["pose"]["position"]["x"] / 0.01 * 0.05
    assert end_s >= keep * 20.0 - 1.0 - 2 * FLUSH_PERIOD_S
    # plot and replay read it with one warning line, no traceback
    assert cli.main(["plot", str(log), "--out", str(tmp_path / "p.png")]) == 0
    err = capsys.readouterr().err
    assert "incomplete log" in err
    assert "Traceback" not in err
    assert cli.main(["replay", str(log), "--selector", "nearest"]) == 0
    assert "decisions replayed" in capsys.readouterr().out
    # recover writes a whole MCAP that the standard reader opens through its index
    assert cli.main(["recover", str(log)]) == 0
    assert "recovered every whole message" in capsys.readouterr().out
    fixed = tmp_path / "cut.recovered.mcap"
    with fixed.open("rb") as f:
        reader = make_reader(f)
        assert reader.get_summary() is not None
        n = sum(1 for _s, c, _m in reader.iter_messages(topics=["/pose"]))
    assert n == len(poses)
    assert read_log(fixed).complete


@pytest.mark.parametrize(
    "content",
    [b"", b"not a log at all", b"\x89MCAP0\r\n" + b"\xff" * 64, os.urandom(3000)],
    ids=["empty", "text", "bad-records", "random"],
)
def test_every_log_command_gives_a_one_line_error_for_a_broken_file(
    tmp_path: Path, content: bytes, capsys: pytest.CaptureFixture[str]
) -> None:
    log = tmp_path / "broken.mcap"
    log.write_bytes(content)
    for argv in (["plot", str(log)], ["replay", str(log), "--selector", "nearest"],
                 ["recover", str(log)]):  # fmt: skip
        code = cli.main(argv)
        err = capsys.readouterr().err
        assert code == 2, (argv, err)
        assert len(err.splitlines()) == 1, err
        assert err.startswith("error:"), err


def test_a_log_killed_before_its_first_decision_gets_one_line_each(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    whole = _recorded(tmp_path / "whole.mcap").read_bytes()
    log = tmp_path / "early.mcap"
    log.write_bytes(whole[:3000])  # header, schemas, channels, the config: no decision yet
    for argv in (["plot", str(log)], ["replay", str(log), "--selector", "nearest"]):
        assert cli.main(argv) == 2
        err = capsys.readouterr().err
        assert len(err.splitlines()) == 1, err
        assert "incomplete log" in err
        assert "no decision" in err
    assert cli.main(["recover", str(log)]) == 0
    assert len(capsys.readouterr().out.splitlines()) == 1


def test_a_corrupt_chunk_in_the_middle_ends_the_read_there(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = bytearray(_recorded(tmp_path / "whole.mcap").read_bytes())
    middle = len(data) // 2
    data[middle : middle + 200] = os.urandom(200)
    log = tmp_path / "corrupt.mcap"
    log.write_bytes(bytes(data))
    contents = read_log(log, topics=["/pose"])
    assert not contents.complete
    assert "corrupt record" in contents.problem or "cut short" in contents.problem
    assert 0 < len(contents.topic("/pose")) < 400
    assert cli.main(["plot", str(log), "--out", str(tmp_path / "c.png")]) == 0


def test_an_old_json_log_still_plots_and_replays(tmp_path: Path) -> None:
    """Logs of the hand-written JSON schemas (before foxglove-sdk) read as before."""
    log = tmp_path / "old.mcap"
    states = _states()
    with log.open("wb") as f:
        w = Writer(f)
        w.start(profile="", library="flightstack")
        pose_schema = w.register_schema("foxglove.PoseInFrame", "jsonschema", b"{}")
        own = w.register_schema("flightstack.Decision", "jsonschema", b"{}")
        pose = w.register_channel("/pose", "json", pose_schema)
        decision = w.register_channel("/decision", "json", own)
        for i in range(50):
            body = {"timestamp": {"sec": 0, "nsec": 0}, "frame_id": "world",
                    "pose": {"position": {"x": 0.02 * i, "y": 0.1, "z": 1.0},
                             "orientation": {"x": 0, "y": 0, "z": 0, "w": 1}}}  # fmt: skip
            w.add_message(pose, i * 50_000_000, json.dumps(body).encode(), i * 50_000_000)
        w.add_message(decision, 10**9, json.dumps(_decision_json(1.0, states)).encode(), 10**9)
        w.finish()
    contents = read_log(log, topics=["/pose"])
    assert contents.complete
    assert contents.topic("/pose")[-1]["pose"]["position"]["x"] == pytest.approx(0.98)
    assert plot_log(log, tmp_path / "old.png").stat().st_size > 0
    assert cli.main(["replay", str(log), "--selector", "nearest"]) == 0


def test_a_log_with_no_decision_says_so_in_one_line(tmp_path: Path) -> None:
    rec = FlightRecorder(tmp_path / "empty.mcap")
    rec.close()
    with pytest.raises(InvalidInput, match="no decision"):
        plot_log(tmp_path / "empty.mcap")


_CHILD = textwrap.dedent(
    """
    import sys, time
    from pathlib import Path
    from flightstack.app.recorder import FlightRecorder
    from flightstack.core.types import Pose, Twist
    from flightstack.estimation import FilteredPose
    rec = FlightRecorder(Path(sys.argv[1]), background=True)
    i = 0
    while True:
        t = i * 0.05  # 20 Hz of vehicle time at about 10x real time, as SITL flies
        rec.on_pose(t, FilteredPose(Pose(t, 0.0, 1.0, 0.0), Twist(0, 0, 0, 0), 0.01), None)
        print(f"{t:.2f}", flush=True)
        i += 1
        time.sleep(0.005)
    """
)


@pytest.mark.parametrize("after_s", [0.7, 1.9])
def test_kill_9_of_a_recording_process_loses_at_most_the_last_second(
    tmp_path: Path, after_s: float
) -> None:
    log = tmp_path / "killed.mcap"
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[3]))
    proc = subprocess.Popen([sys.executable, "-c", _CHILD, str(log)], stdout=subprocess.PIPE,
                            text=True, env=env)  # fmt: skip
    assert proc.stdout is not None
    printed: list[float] = []
    deadline = time.monotonic() + 60.0
    while time.monotonic() < deadline:  # the clock starts at the first message
        line = proc.stdout.readline()
        if line:
            printed.append(float(line))
            break
    kill_at = time.monotonic() + after_s
    while time.monotonic() < kill_at:
        printed.append(float(proc.stdout.readline()))
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=10)
    printed.extend(float(x) for x in proc.stdout.read().split())
    proc.stdout.close()
    contents = read_log(log, topics=["/pose"])
    assert not contents.complete
    last = contents.topic("/pose")[-1]["pose"]["position"]["x"]
    assert printed[-1] - last <= 1.0, (printed[-1], last)


@pytest.mark.parametrize(
    ("field", "value"),
    [("goal_xy", []), ("spec", {"rows": 3}), ("frontiers", [{"goal_cell": 1}]), ("states", "%%")],
)
def test_a_malformed_decision_is_a_one_line_error(
    tmp_path: Path, field: str, value: object, capsys: pytest.CaptureFixture[str]
) -> None:
    decision = _decision_json(1.0, _states())
    decision[field] = value
    log = tmp_path / "odd.mcap"
    with log.open("wb") as f:
        w = Writer(f)
        w.start(profile="", library="test")
        ch = w.register_channel("/decision", "json", w.register_schema("d", "jsonschema", b"{}"))
        w.add_message(ch, 10**9, json.dumps(decision).encode(), 10**9)
        w.finish()
    codes = [cli.main(["plot", str(log), "--out", str(tmp_path / "o.png")]),
             cli.main(["replay", str(log), "--selector", "nearest"])]  # fmt: skip
    err = capsys.readouterr().err
    assert 2 in codes, err
    assert "Traceback" not in err
    assert all(line.startswith("error:") for line in err.splitlines()), err
