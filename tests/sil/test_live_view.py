"""``flightstack sitl --live``: an independent Foxglove WebSocket client watches a real mission.

The client is the ``websockets`` package speaking the Foxglove WebSocket protocol by hand
(nothing of foxglove-sdk). foxglove-sdk serves it under the subprotocol name
``foxglove.sdk.v1``, the same protocol as ``foxglove.websocket.v1`` renamed; the client offers
both names. It reads ``serverInfo`` and ``advertise``, subscribes to every advertised channel,
and decodes the binary message frames (opcode 1: subscription id, timestamp, payload) with the
schema each channel advertised (protobuf ``FileDescriptorSet``s through ``google.protobuf``;
JSON for our own channels) while the vehicle flies the 5 x 5 m arena (at 5x real time, so the
mission is still flying when the watch ends).

The same mission is then killed with SIGKILL (one mission for both checks: CI time): its log
must read back to within 1 s (wall time) of the kill with ``flightstack
plot``, ``replay`` and ``recover``, and the recovered file with the ``mcap`` package's own
indexed reader. The five-moment crash run on the 20 x 20 m forest is ``scripts/crash_log.py``.
"""

from __future__ import annotations

import asyncio
import base64
import importlib.util
import json
import os
import re
import statistics
import struct
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest

from flightstack.app.schemas import TOPICS

websockets = pytest.importorskip("websockets")
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory  # noqa: E402
from websockets.asyncio.client import connect  # noqa: E402
from websockets.exceptions import ConnectionClosed  # noqa: E402

pytestmark = [pytest.mark.sil, pytest.mark.timeout(240)]

ROOT = Path(__file__).resolve().parents[2]
_SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]


def _protobuf_decoder(schema_name: str, schema_b64: str) -> Callable[[bytes], Any]:
    files = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(schema_b64))
    pool = descriptor_pool.DescriptorPool()
    for f in files.file:
        pool.Add(f)
    cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(schema_name))
    return cls.FromString  # type: ignore[no-any-return]


class Watch:
    """What the client saw."""

    def __init__(self) -> None:
        self.server_info: dict[str, Any] = {}
        self.subprotocol = ""
        self.advertised: dict[int, dict[str, Any]] = {}
        self.decoders: dict[int, Callable[[bytes], Any]] = {}
        self.by_sub: dict[int, int] = {}
        self.received: dict[str, int] = {}
        self.delays_ms: dict[str, list[float]] = {}
        self.last: dict[str, Any] = {}
        self.first_s: float | None = None
        self.end_s = 0.0

    def done(self) -> bool:
        """Pose, map, scan, status and two decision scenes seen, over at least 6 s."""
        wanted = {"/pose", "/map", "/decision/scene", "/status", "/scan"}
        if self.first_s is None or time.monotonic() - self.first_s < 6.0:
            return False
        return wanted <= set(self.last) and self.received.get("/decision/scene", 0) >= 2


async def _watch(url: str, watch: Watch, timeout_s: float) -> None:
    async with connect(url, subprotocols=_SUBPROTOCOLS, max_size=None) as ws:  # type: ignore[arg-type]
        assert ws.subprotocol in _SUBPROTOCOLS
        watch.subprotocol = str(ws.subprotocol)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and not watch.done():
            try:
                frame = await asyncio.wait_for(ws.recv(), timeout=2.0)
            except TimeoutError:
                continue
            except ConnectionClosed:  # the mission ended (and its server) before the watch did
                break
            if isinstance(frame, str):
                await _control(ws, json.loads(frame), watch)
            elif frame[0] == 1:  # message data
                _data(frame, watch)
        watch.end_s = time.monotonic()


async def _control(ws: Any, msg: dict[str, Any], watch: Watch) -> None:
    if msg["op"] == "serverInfo":
        watch.server_info = msg
    elif msg["op"] == "advertise":
        subs = []
        for ch in msg["channels"]:
            cid = int(ch["id"])
            watch.advertised[cid] = ch
            if ch["encoding"] == "protobuf":
                assert ch["schemaEncoding"] == "protobuf"
                watch.decoders[cid] = _protobuf_decoder(ch["schemaName"], ch["schema"])
            else:
                assert ch["encoding"] == "json"
                watch.decoders[cid] = json.loads
            sub_id = 100 + cid
            watch.by_sub[sub_id] = cid
            subs.append({"id": sub_id, "channelId": cid})
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))


def _data(frame: bytes, watch: Watch) -> None:
    now_ns = time.time_ns()
    if watch.first_s is None:
        watch.first_s = time.monotonic()
    sub_id, log_ns = struct.unpack_from("<IQ", frame, 1)
    cid = watch.by_sub[sub_id]
    topic = watch.advertised[cid]["topic"]
    watch.last[topic] = watch.decoders[cid](frame[13:])
    watch.received[topic] = watch.received.get(topic, 0) + 1
    watch.delays_ms.setdefault(topic, []).append((now_ns - log_ns) / 1e6)


def _crash_log() -> ModuleType:
    """``scripts/crash_log.py`` (kill, stop the orphaned emulator, read back)."""
    spec = importlib.util.spec_from_file_location("crash_log", ROOT / "scripts" / "crash_log.py")
    assert spec is not None
    assert spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["crash_log"] = module
    spec.loader.exec_module(module)
    return module


def _live_url(proc: subprocess.Popen[str], timeout_s: float) -> str:
    assert proc.stderr is not None
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        line = proc.stderr.readline()
        found = re.search(r"live view: (ws://127\.0\.0\.1:\d+)", line)
        if found:
            return found.group(1)
        if not line and proc.poll() is not None:
            break
    raise AssertionError("flightstack sitl --live printed no live view address")


def test_a_websocket_client_decodes_a_live_mission_and_its_log_survives_kill_9(
    tmp_path: Path,
) -> None:
    crash = _crash_log()
    # Arrange: a real SITL mission serving its live view on a free loopback port
    argv = [sys.executable, "-m", "flightstack", "sitl", "--link", "mavlink", "--profile",
            "arena", "--density", "low", "--seed", "3", "--vehicle", "crazyflie",
            "--selector", "nearest", "--out", str(tmp_path / "run"), "--timeout", "150",
            "--speedup", "5", "--live", "127.0.0.1:0"]  # fmt: skip
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen(argv, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True,
                            env=env, cwd=ROOT)  # fmt: skip
    watch = Watch()
    orphans: list[int] = []
    try:
        url = _live_url(proc, 90.0)
        # Act: watch while it flies, then kill -9 the flight stack mid-mission
        asyncio.run(_watch(url, watch, timeout_s=90.0))
        kill_ns, orphans = crash.kill_9(proc)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
        crash.stop_orphans(orphans)
        if proc.stderr is not None:
            proc.stderr.close()
    row = crash.read_back(tmp_path / "run" / "flight.mcap", kill_ns)
    _assert_live(watch)
    _assert_read_back(row)


def _assert_live(watch: Watch) -> None:
    """Every channel of the log advertised; pose, map, scene and status decoded."""
    topics = {ch["topic"] for ch in watch.advertised.values()}
    assert topics == set(TOPICS)
    assert watch.server_info["op"] == "serverInfo"
    pose, grid, scene = watch.last["/pose"], watch.last["/map"], watch.last["/decision/scene"]
    assert pose.frame_id == "world"
    assert -3.0 < pose.pose.position.x < 3.0  # inside the 5 x 5 m arena
    assert grid.column_count > 0
    assert grid.row_stride == grid.column_count * 4
    assert len(grid.data) % grid.row_stride == 0
    assert len(grid.data) > 0
    assert scene.entities[0].spheres
    assert scene.entities[0].texts[0].text.startswith("#")
    status = watch.last["/status"]
    assert status["state"] in {"spin_scan", "select", "plan", "fly", "return_home", "land"}
    assert 0.0 <= status["known_fraction"] <= 1.0
    span = watch.end_s - (watch.first_s or watch.end_s)
    figures = {t: {"received": n, "delay_ms_p50": round(statistics.median(watch.delays_ms[t]), 1),
                   "delay_ms_max": round(max(watch.delays_ms[t]), 1)}
               for t, n in sorted(watch.received.items())}  # fmt: skip
    print(json.dumps({"subprotocol": watch.subprotocol, "advertised": sorted(topics),
                      "watched_s": round(span, 1), "topics": figures}, indent=1))  # fmt: skip
    for t in ("/pose", "/map", "/decision/scene"):
        assert statistics.median(watch.delays_ms[t]) < 2000.0, figures[t]


def _assert_read_back(row: dict[str, Any]) -> None:
    """The killed log: read to within 1 s of the kill by every reader, no traceback."""
    print(json.dumps(row, indent=1))
    assert row["complete"] is False  # killed: no footer
    assert row["poses"] > 50
    # Within 1 s of wall time; in vehicle time (5x here) a host stall counts 5-fold, so the
    # recorder's own vehicle-time bound is tests/unit/app/test_flightlog.py's kill test.
    assert row["lost_wall_s"] <= 1.0, row
    for cmd in ("plot", "replay", "recover"):
        assert row[cmd]["rc"] == 0, row[cmd]
        assert not row[cmd]["traceback"], row[cmd]
    assert "decisions replayed" in row["replay"]["line"]
    assert row["mcap_reader"]["messages"] > row["poses"]
    assert row["mcap_reader"]["end_t_s"] == pytest.approx(row["end_t_s"])
