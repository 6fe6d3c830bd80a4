"""Flight log round trip on a FakeVehicle mission: MCAP channels, replay, plot, summary, CLI."""

from __future__ import annotations

import json
import re
import types
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from flightstack.app import cli
from flightstack.app.bench_replay import host_jitter_ms, percentiles, replay_latency
from flightstack.app.coverage import TrueWorld, reachable_coverage, reachable_free
from flightstack.app.plots import plot_log
from flightstack.app.recorder import FlightRecorder
from flightstack.app.replay import format_report, replay
from flightstack.app.summary import build_summary
from flightstack.core.clock import ManualClock
from flightstack.core.errors import InvalidInput
from flightstack.core.types import GridSpec
from flightstack.exploration.selectors import DetourRule
from flightstack.mapping import MapperConfig, OccupancyGrid
from flightstack.mission import (
    MissionConfig,
    MissionContext,
    MissionExecutive,
    RunLimits,
    run_mission,
)
from flightstack.mission.config import MapConfig, SelectionConfig
from flightstack.transport.fake import FakeVehicle
from flightstack.transport.fake_model import FakeConfig
from flightstack.transport.fake_world import RoomWorld

WORLD = RoomWorld(-2.0, 2.0, -2.0, 2.0, poles=((0.6, 0.7, 0.12), (-0.7, -0.3, 0.12)))


@pytest.fixture(scope="module")
def flown(
    tmp_path_factory: pytest.TempPathFactory,
) -> tuple[Path, MissionExecutive, FlightRecorder]:
    out = tmp_path_factory.mktemp("flight")
    cfg = MissionConfig.for_profile(
        "default", map=MapConfig(side_m=4.0), mapper=MapperConfig(max_range_m=1.5),
        sensor_range_m=1.5, selection=SelectionConfig(selector="nearest", model_path=None),
    )  # fmt: skip
    clock = ManualClock()
    fake = FakeVehicle(clock, FakeConfig(start_x=-1.3, start_y=-1.3), WORLD)
    fake.connect()
    recorder = FlightRecorder(out / "flight.mcap", cfg.map_snapshot_period_s)
    recorder.write_config(cfg)
    executive = MissionExecutive(MissionContext(cfg, fake, observer=recorder))
    run_mission(executive, fake.clock, RunLimits(wall_timeout_s=60), recorder.ticker())
    summary = build_summary({"link": "fake:"}, executive, recorder, None, None, 1.0)
    recorder.write_summary(executive.ctx.now_s, summary)
    recorder.close()
    recorder.close()  # idempotent
    return out / "flight.mcap", executive, recorder


STANDARD = {"/pose": "foxglove.PoseInFrame", "/vehicle_pose": "foxglove.PoseInFrame",
            "/trajectory": "foxglove.PosesInFrame", "/scan": "foxglove.LaserScan",
            "/map": "foxglove.Grid", "/decision/scene": "foxglove.SceneUpdate",
            "/log": "foxglove.Log"}  # fmt: skip


def _protobuf_class(schema: object) -> type:
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    files = descriptor_pb2.FileDescriptorSet.FromString(schema.data)  # type: ignore[attr-defined]
    pool = descriptor_pool.DescriptorPool()
    for f in files.file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))  # type: ignore[attr-defined]


def test_standard_channels_are_foxglove_sdk_protobuf_and_ours_json(
    flown: tuple[Path, MissionExecutive, FlightRecorder],
) -> None:
    log, executive, _ = flown
    seen: dict[str, int] = {}
    last: dict[str, object] = {}
    with log.open("rb") as f:
        reader = make_reader(f)  # the standard reader: the log is whole, with its index
        for schema, channel, message in reader.iter_messages():
            seen[channel.topic] = seen.get(channel.topic, 0) + 1
            if channel.topic in STANDARD:
                assert channel.message_encoding == "protobuf"
                assert schema.name == STANDARD[channel.topic]
                assert schema.encoding == "protobuf"
                last[channel.topic] = _protobuf_class(schema).FromString(message.data)
            else:
                assert channel.message_encoding == "json"
                json.loads(message.data)
    for topic in (*STANDARD, "/decision", "/state", "/status", "/setpoint", "/summary",
                  "/config"):  # fmt: skip
        assert seen.get(topic, 0) > 0, topic
    assert seen["/decision"] == executive.ctx.decisions
    pose = last["/pose"]
    end = executive.ctx.estimate.pose
    assert pose.frame_id == "world"  # type: ignore[attr-defined]
    assert abs(pose.pose.position.x - end.x) < 0.2  # type: ignore[attr-defined]
    grid = last["/map"]
    spec = executive.ctx.spec
    assert grid.column_count == spec.cols  # type: ignore[attr-defined]
    assert len(grid.data) == spec.rows * spec.cols * 4  # type: ignore[attr-defined]
    scene = last["/decision/scene"]
    assert scene.entities[0].spheres  # type: ignore[attr-defined]
    assert scene.entities[0].texts[0].text.startswith("#")  # type: ignore[attr-defined]
    assert len(last["/trajectory"].poses) > 10  # type: ignore[attr-defined]


def test_summary_reports_the_mission(flown: tuple[Path, MissionExecutive, FlightRecorder]) -> None:
    _, executive, recorder = flown
    s = build_summary({}, executive, recorder, None, None, 2.0)
    assert s["landed"] is True
    assert s["termination_reason"] == "complete"
    assert s["decisions"] == executive.ctx.decisions > 0
    stages = {"map_ms", "frontiers_ms", "select_ms", "plan_ms", "total_ms", "cpu_ms"}
    assert set(s["latency_ms"]) == stages
    lat = s["latency_ms"]
    assert lat["total_ms"]["p99"] >= lat["total_ms"]["p50"]
    # The total spans the whole decision: at least its stages; the mission thread's CPU time
    # over the same span cannot exceed it (1 ms for the timers' granularity)
    assert lat["cpu_ms"]["p50"] > 0.0
    for t in recorder.memory.timings:
        decision_ms = t.total_ms - t.map_ms
        assert decision_ms >= t.frontiers_ms + t.select_ms + t.plan_ms - 0.01
        assert t.cpu_ms <= decision_ms + 1.0
    json.dumps(s)  # serialisable


def test_replay_with_the_same_selector_agrees_and_another_may_not(
    flown: tuple[Path, MissionExecutive, FlightRecorder],
) -> None:
    log, _executive, _ = flown
    same = replay(log, selector="nearest")
    assert same.decisions
    assert same.agreement == 1.0
    other = replay(log, selector="ig")
    assert len(other.decisions) == len(same.decisions)
    text = format_report(other)
    assert "replayed with ig" in text
    assert all(d.goal_distance_m > 0 for d in other.decisions if not d.same)
    assert other.to_dict()["agreement"] == other.agreement


def test_replay_of_a_missing_model_says_why(
    flown: tuple[Path, MissionExecutive, FlightRecorder], tmp_path: Path
) -> None:
    from flightstack.core.errors import PolicyError

    log, _, _ = flown
    with pytest.raises(PolicyError):
        replay(log, model=tmp_path / "nope.onnx")


def test_replay_scores_the_policy_over_the_flight_s_own_views(
    flown: tuple[Path, MissionExecutive, FlightRecorder], monkeypatch: pytest.MonkeyPatch
) -> None:
    from flightstack.app import replay as replay_mod

    log, _, _ = flown
    with log.open("rb") as f:
        config = next(
            json.loads(m.data) for _, c, m in make_reader(f).iter_messages() if c.topic == "/config"
        )
    assert config["selection"]["policy_views"] == 2  # the recorder logs the setting
    made: list[dict[str, object]] = []
    real = replay_mod.make_selector

    def fake(name: str, **kw: object) -> object:
        made.append({"name": name, **kw})
        return real("nearest")

    monkeypatch.setattr(replay_mod, "make_selector", fake)
    for selection, views in (({"policy_views": 4}, 4), ({}, 1), (None, 1)):
        made.clear()
        replay_mod._build(None, Path("m.onnx"), {"selection": selection})
        assert made[0]["name"] == "policy"
        assert made[0]["views"] == views
        assert made[0]["detour"] is None  # flown before the detour rule: replayed without
    made.clear()
    table = {"policy_views": 2, "detour_factor": 4.0, "detour_margin_m": 6.0}
    replay_mod._build(None, Path("m.onnx"), {"selection": table})
    assert made[0]["detour"] == DetourRule(4.0, 6.0)


def test_plot_and_cli(flown: tuple[Path, MissionExecutive, FlightRecorder], tmp_path: Path,
                      capsys: pytest.CaptureFixture[str]) -> None:  # fmt: skip
    log, _, _ = flown
    png = plot_log(log, tmp_path / "map.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert cli.main(["replay", str(log), "--selector", "nearest", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["agreement"] == 1.0
    assert cli.main(["plot", str(log), "--out", str(tmp_path / "again.png")]) == 0
    assert cli.main(["replay", str(tmp_path / "missing.mcap"), "--selector", "nearest"]) == 2


def test_cli_delegates_linktest_and_points_to_moved_commands(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    calls: list[tuple[str, list[str]]] = []

    def fake_import(name: str) -> types.SimpleNamespace:
        return types.SimpleNamespace(main=lambda argv: calls.append((name, argv)) or 3)

    monkeypatch.setattr(cli.importlib, "import_module", fake_import)
    assert cli.main(["linktest", "--link", "fake:"]) == 3
    assert cli.main(["bench", "--json"]) == 2  # moved to training: a pointer, nothing imported
    assert "python -m training.bench_core --json" in capsys.readouterr().err
    assert cli.main(["demo"]) == 2
    assert "python -m training.demo" in capsys.readouterr().err
    assert calls == [("flightstack.app.linktest", ["--link", "fake:"])]


def test_reachable_coverage_counts_known_cells_of_the_free_area(tmp_path: Path) -> None:
    spec = GridSpec.centered(4.0, 0.1)
    world = TrueWorld(4.0, np.array([[1.0, 1.0]]), 0.3, (-1.5, -1.5))
    area = reachable_free(world, spec)
    assert not area[spec.cell_of(1.0, 1.0)]  # inside the pole
    assert area.sum() == spec.rows * spec.cols - world.occupied(spec).sum()
    grid = OccupancyGrid(spec)
    assert reachable_coverage(grid, world) == 0.0
    path = tmp_path / "world.json"
    path.write_text(json.dumps({"arena_side_m": 4.0, "poles_xy": [[1.0, 1.0]], "pole_radius_m": 0.3,
                                "start": {"x": -1.5, "y": -1.5}, "seed": 3}))  # fmt: skip
    loaded = TrueWorld.load(path)
    assert loaded.seed == 3
    assert loaded.min_clearance_m(1.0, 0.0) == pytest.approx(0.7)


def test_fly_runs_the_preflight_then_the_mission(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from flightstack.app import fly

    # no rangefinders: the preflight says NO-GO and nothing arms
    assert cli.main(["fly", "--link", "fake:", "--yes", "--out", str(tmp_path / "a")]) == 1
    assert "NO rangefinders" in capsys.readouterr().out
    # the operator refuses: nothing arms
    monkeypatch.setattr(fly, "confirm", lambda prompt, timeout_s=60.0: False)
    assert cli.main(["fly", "--link", "fake:room", "--out", str(tmp_path / "b")]) == 1
    assert "not armed" in capsys.readouterr().out
    # the operator confirms: the mission flies and lands, served live on a free port
    monkeypatch.setattr(fly, "confirm", lambda prompt, timeout_s=60.0: True)
    argv = ["fly", "--link", "fake:room", "--out", str(tmp_path / "c"), "--live", "127.0.0.1:0"]
    assert cli.main(argv) == 0
    captured = capsys.readouterr()
    out = captured.out
    assert re.search(r"live view: ws://127\.0\.0\.1:\d+", captured.err)
    assert "PREFLIGHT" in out
    assert "result    GO" in out
    assert "LANDED" in out
    summary = json.loads((tmp_path / "c" / "summary.json").read_text())
    assert summary["landed"] is True
    assert (tmp_path / "c" / "flight.mcap").stat().st_size > 0


def test_replay_latency_reruns_every_decision_of_the_log(
    flown: tuple[Path, MissionExecutive, FlightRecorder],
) -> None:
    log, executive, _ = flown
    timings = replay_latency(log, repeats=3)
    # every logged decision had candidates; each is rerun three times
    assert len(timings) == 3 * executive.ctx.decisions
    for t in timings:
        assert t.frontiers_ms + t.select_ms + t.plan_ms <= t.total_ms + 0.01
        assert 0.0 < t.cpu_ms <= t.total_ms + 1.0
    table = percentiles(timings)
    assert set(table) == {"frontiers_ms", "select_ms", "plan_ms", "total_ms", "cpu_ms"}
    assert table["total_ms"]["p50"] <= table["total_ms"]["p99"] <= table["total_ms"]["max"]
    with pytest.raises(InvalidInput, match="repeats"):
        replay_latency(log, repeats=0)


def test_host_jitter_times_a_fixed_workload() -> None:
    jitter = host_jitter_ms(iterations=20)
    assert 0.0 < jitter["p50"] <= jitter["p99"] <= jitter["max"]
    assert jitter["p99_over_p50"] >= 1.0
